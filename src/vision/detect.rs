//! The background detector's fine stage: for one frame, the robot's silhouette measured against
//! a background that the video itself shows.
//!
//! Why: on a real pool floor (tiles with grout, caustics, the robot's shadow) the edges of the
//! floor are as strong as the robot's, and a local background level cannot follow the texture.
//! The camera is fixed and the robot moves, so every floor pixel is seen uncovered in some
//! frames: the background of a pixel is the median of its gray levels over the frames within
//! ±`half_window` in which the coarse stage saw no blob there (each frame's blobs, dilated,
//! lend nothing). Slowly moving caustics stay in that median; where no frame of the window
//! shows the floor (a robot turning in place always covers its pivot), the patch's closing
//! stands in (dark structures narrower than the kernel filled from around them).
//!
//! With the background B and the frame I, darkness d = B − I. The robot's contrast C is a high
//! quantile of the darkness over its blob. A semi-transparent body darkens a bright floor more
//! than a dark one (d = α (B − body)), so each pixel's full-coverage darkness D(B) = a·B + b is
//! fitted over the core (an opaque body gives a = 1); a pixel's coverage is the ramp
//! w = (d/D − ¼)/½ clamped to [0, 1] (half-dark pixels are half covered, which is what blur and
//! anti-aliasing make of an edge; a lighter shadow, a grout line and caustic residue stay below
//! a quarter). Without D(B), caustics passing under the head or the tail pulled the centroid
//! along the body: position RMSE 1.3–2.1 mm on the practice runs, 0.8–1.4 mm with it. The
//! moments are Σ w·|det J|·(1, X, X Xᵀ) with X the pixel centre in the pool and |det J| its
//! area there. Pixels within the blob's vicinity brighter by a quarter of C than the window
//! ever shows them (frames within 2 of this one left out: a glare lasts a frame or two;
//! caustics sweeping past come back) are glare; a blob
//! with glare over it is marked, and the tracker does not take it.
//!
//! Pure Rust on gray bytes; the only OpenCV call (the closing) goes through `cv`.

use super::cv::{self, CoarseBlob, CoarseFrame};
use super::posture::{self, PoolPixel, PostureSpec};
use super::track::Candidate;
use crate::geometry::MomentSum;
use nalgebra::{Matrix3, Vector2};

/// What the fine stage knows of the robot and the video.
#[derive(Debug, Clone)]
pub struct FineSpec {
    /// The body's width in the image \[px\] (the widest link, at the pool's centre).
    pub body_width_px: f64,
    /// Smallest robot contrast [gray levels].
    pub min_contrast: f64,
    /// A blob with at least this share of glare pixels (relative to its area) is marked.
    pub glare_share: f64,
    /// Keep the outline (for the QA overlay).
    pub keep_contours: bool,
    /// Fit the posture (the model's chain, and the free-length chain that measures the body:
    /// `vision::link_lengths`) to the coverage, when given.
    pub posture: Option<PostureSpec>,
}

/// Groups of coarse blobs that belong together (a body split at a thin joint): blobs whose
/// bounding boxes, grown by `gap` px, overlap.
pub fn cluster(blobs: &[CoarseBlob], gap: i32) -> Vec<CoarseBlob> {
    let mut out: Vec<CoarseBlob> = Vec::new();
    for b in blobs {
        let mut cur = *b;
        loop {
            let hit = out.iter().position(|o| {
                cur.bbox[0] - gap < o.bbox[2]
                    && o.bbox[0] - gap < cur.bbox[2]
                    && cur.bbox[1] - gap < o.bbox[3]
                    && o.bbox[1] - gap < cur.bbox[3]
            });
            match hit {
                Some(i) => {
                    let o = out.swap_remove(i);
                    cur = CoarseBlob {
                        bbox: [
                            cur.bbox[0].min(o.bbox[0]),
                            cur.bbox[1].min(o.bbox[1]),
                            cur.bbox[2].max(o.bbox[2]),
                            cur.bbox[3].max(o.bbox[3]),
                        ],
                        area_px: cur.area_px + o.area_px,
                    };
                }
                None => break,
            }
        }
        out.push(cur);
    }
    out
}

/// [`median_of_first`] of all of `v` (which grows to a multiple of 16).
#[cfg(test)]
fn median_of(v: &mut Vec<u8>) -> f64 {
    let n = v.len();
    v.resize(n.next_multiple_of(16), 255);
    median_of_first(v, n)
}

/// The median of the gray levels `buf[..n]` (the element at index ⌊n/2⌋ of their sorted
/// order, as `select_nth_unstable` gives it), by a binary search on the value: the largest v
/// with fewer than ⌊n/2⌋ + 1 levels below it, one bit at a time, each step a count over the
/// levels in blocks of 16 that the compiler vectorises (no data-dependent branch, where a
/// selection mispredicts). `buf` is at least `n` rounded up to 16 long; its tail past `n` is
/// overwritten with 255s, which no candidate value exceeds, so they count nowhere.
fn median_of_first(buf: &mut [u8], n: usize) -> f64 {
    let k = n / 2;
    let end = n.next_multiple_of(16);
    buf[n..end].fill(255);
    let v = &buf[..end];
    let mut value = 0u8;
    for bit in (0..8).rev() {
        let candidate = value | (1 << bit);
        let mut lanes = [0u16; 16];
        for c in v.chunks_exact(16) {
            for (l, &x) in lanes.iter_mut().zip(c) {
                *l += u16::from(x < candidate);
            }
        }
        let below: usize = lanes.iter().map(|&l| usize::from(l)).sum();
        if below <= k {
            value = candidate;
        }
    }
    value as f64
}

fn median_f32(v: &mut [f32]) -> f64 {
    let mid = v.len() / 2;
    *v.select_nth_unstable_by(mid, f32::total_cmp).1 as f64
}

/// Reusable buffers of the fine stage (one per worker thread).
#[derive(Default)]
pub struct FineScratch {
    samples: Vec<u8>,
    background: Vec<f32>,
    /// The brightest the window shows each pixel, frames next to this one left out (NaN
    /// where no frame shows the floor).
    upper: Vec<f32>,
    missing: Vec<bool>,
    darkness: Vec<f32>,
    vicinity: Vec<bool>,
    levels: Vec<f32>,
    pixels: Vec<PoolPixel>,
}

/// Each pixel's background over the patch `[x0, y0, x1, y1)` of frame `window[center]`, where
/// its dilated mask holds the pixel: the median of the pixel's levels in the other frames of
/// the window that show the floor there, into `s.background`, with the brightest of them
/// (frames within 2 of this one left out when others show it) into `s.upper`; with fewer than
/// three such frames, `s.missing` (the patch's row-major order, all three). Returns the box of
/// the missing pixels, `[x0, y0, x1, y1)` within the patch (empty: x1 ≤ x0).
fn window_background(
    window: &[&CoarseFrame],
    center: usize,
    [x0, y0, x1, y1]: [i32; 4],
    s: &mut FineScratch,
) -> [i32; 4] {
    let f = window[center];
    let wf = f.width;
    let hw = f.half_width as usize;
    let (w, h) = (x1 - x0, y1 - y0);
    let n = (w * h) as usize;
    s.background.clear();
    s.background.resize(n, 0.0);
    s.missing.clear();
    s.missing.resize(n, false);
    s.upper.clear();
    s.upper.resize(n, f32::NAN);
    // The box of the pixels no frame of the window shows.
    let mut missing_box = [w, h, 0, 0];
    // The other frames of the window: gray, dilated mask, and whether it is far enough from
    // this one to vouch for a glare (a glare lasts a frame or two).
    let others: Vec<(&[u8], &[u8], bool)> = window
        .iter()
        .enumerate()
        .filter(|&(j, _)| j != center)
        .map(|(j, o)| (&o.gray[..], &o.mask_half[..], j.abs_diff(center) > 2))
        .collect();
    // The pixels that share a half-resolution mask pixel (2 × 2, 3 wide at an odd width's
    // last column) share the frames that show the floor: each frame's mask is read once for
    // them all, and their levels lie on two cache lines.
    let stride = others.len().next_multiple_of(16).max(16);
    s.samples.clear();
    let hu_of = |u: i32| (u as usize / 2).min(hw - 1);
    let mut block: Vec<(i32, i32)> = Vec::new();
    let (mut top_any, mut top_far) = (Vec::new(), Vec::new());
    for hv in (y0 / 2)..=((y1 - 1) / 2) {
        let mut u = x0;
        while u < x1 {
            let hu = hu_of(u);
            let u_end = (u + 1..x1).find(|&x| hu_of(x) != hu).unwrap_or(x1);
            let hi = hv as usize * hw + hu;
            let block_cols = u..u_end;
            u = u_end;
            if f.mask_half.get(hi).is_none_or(|&m| m == 0) {
                continue;
            }
            block.clear();
            for v in (2 * hv).max(y0)..(2 * hv + 2).min(y1) {
                for x in block_cols.clone() {
                    block.push((x, v));
                }
            }
            if s.samples.len() < block.len() * stride {
                s.samples.resize(block.len() * stride, 255);
            }
            top_any.clear();
            top_any.resize(block.len(), 0u8);
            top_far.clear();
            top_far.resize(block.len(), 0u8);
            let (mut count, mut any_far) = (0usize, false);
            for &(gray, mask, far) in &others {
                if mask.get(hi).is_none_or(|&m| m != 0) {
                    continue;
                }
                for (p, &(x, v)) in block.iter().enumerate() {
                    let g = gray[(v * wf + x) as usize];
                    s.samples[p * stride + count] = g;
                    top_any[p] = top_any[p].max(g);
                    if far {
                        top_far[p] = top_far[p].max(g);
                    }
                }
                count += 1;
                any_far |= far;
            }
            for (p, &(x, v)) in block.iter().enumerate() {
                let (col, row) = (x - x0, v - y0);
                let i = (row * w + col) as usize;
                if count >= 3 {
                    let levels = &mut s.samples[p * stride..(p + 1) * stride];
                    s.background[i] = median_of_first(levels, count) as f32;
                    // What the pixel shows at its brightest in the window (caustics passing);
                    // without frames farther away (a short window), the neighbours must do.
                    s.upper[i] = if any_far { top_far[p] } else { top_any[p] } as f32;
                } else {
                    s.missing[i] = true;
                    missing_box = [
                        missing_box[0].min(col),
                        missing_box[1].min(row),
                        missing_box[2].max(col + 1),
                        missing_box[3].max(row + 1),
                    ];
                }
            }
        }
    }
    missing_box
}

/// Measure one cluster of frame `window[center]` against the background of `window`.
/// `Ok(None)`: nothing robot-like there (too faint).
pub fn refine(
    window: &[&CoarseFrame],
    center: usize,
    blob: &CoarseBlob,
    pool_from_image: &Matrix3<f64>,
    spec: &FineSpec,
    s: &mut FineScratch,
) -> Result<Option<Candidate>, crate::vision::cv::CvError> {
    let f = window[center];
    let (wf, hf) = (f.width, f.height);
    let pad = (2.0 * spec.body_width_px).ceil() as i32 + 3;
    let x0 = (blob.bbox[0] - pad).max(0);
    let y0 = (blob.bbox[1] - pad).max(0);
    let x1 = (blob.bbox[2] + pad).min(wf);
    let y1 = (blob.bbox[3] + pad).min(hf);
    let (w, h) = (x1 - x0, y1 - y0);
    if w <= 2 || h <= 2 {
        return Ok(None);
    }
    let n = (w * h) as usize;
    let hw = f.half_width as usize;
    let half = |u: i32, v: i32| (v as usize / 2) * hw + (u as usize / 2).min(hw - 1);
    // 1. Background: per pixel of the blob's vicinity (the frame's own dilated mask: nothing
    //    outside it is read below), the median over the frames that do not cover it.
    let missing_box = window_background(window, center, [x0, y0, x1, y1], s);
    let [mx0, my0, mx1, my1] = missing_box;
    if mx1 > mx0 {
        let mut patch = Vec::with_capacity(n);
        for row in 0..h {
            let start = ((y0 + row) * wf + x0) as usize;
            patch.extend_from_slice(&f.gray[start..start + w as usize]);
        }
        let k = (2.5 * spec.body_width_px).round() as i32;
        // The patch's closing, where it is needed only.
        let (bw, bh) = (mx1 - mx0, my1 - my0);
        let closed = cv::closing_within(&patch, w, h, k, [mx0, my0, bw, bh])?;
        for row in my0..my1 {
            for col in mx0..mx1 {
                let i = (row * w + col) as usize;
                if s.missing[i] {
                    s.background[i] = closed[((row - my0) * bw + col - mx0) as usize] as f32;
                }
            }
        }
    }
    // 2. Darkness, the vicinity of this blob (the frame's own dilated mask within the box),
    //    and the robot's contrast from its core.
    s.darkness.clear();
    s.vicinity.clear();
    s.levels.clear();
    for row in 0..h {
        for col in 0..w {
            let (u, v) = (x0 + col, y0 + row);
            let i = (row * w + col) as usize;
            let g = f.gray[(v * wf + u) as usize] as f32;
            let d = s.background[i] - g;
            s.darkness.push(d);
            let hi = half(u, v);
            s.vicinity
                .push(f.mask_half.get(hi).is_some_and(|&m| m != 0));
            if f.own_half.get(hi).is_some_and(|&m| m != 0) {
                s.levels.push(d);
            }
        }
    }
    if s.levels.len() < 4 {
        return Ok(None);
    }
    let c0 = median_f32(&mut s.levels);
    if c0 < spec.min_contrast {
        return Ok(None);
    }
    s.levels.clear();
    for i in 0..n {
        if s.vicinity[i] && s.darkness[i] as f64 > 0.5 * c0 {
            s.levels.push(s.darkness[i]);
        }
    }
    if s.levels.len() < 4 {
        return Ok(None);
    }
    let c = {
        let k = ((s.levels.len() - 1) as f64 * 0.75) as usize;
        *s.levels.select_nth_unstable_by(k, f32::total_cmp).1 as f64
    };
    if c < spec.min_contrast {
        return Ok(None);
    }
    // 3. A semi-transparent body darkens a brighter floor more (d = α (B − body)): over the
    //    core (darker than ¾ C), d = a·B + b by least squares gives each pixel its own
    //    full-coverage darkness, so caustics seen through the body do not pull the centroid.
    let (mut sb, mut sd, mut sbb, mut sbd, mut nc) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for i in 0..n {
        if s.vicinity[i] && s.darkness[i] as f64 > 0.75 * c {
            let (bg, d) = (s.background[i] as f64, s.darkness[i] as f64);
            sb += bg;
            sd += d;
            sbb += bg * bg;
            sbd += bg * d;
            nc += 1.0;
        }
    }
    let var = sbb - sb * sb / nc.max(1.0);
    let (slope, icpt) = if nc >= 8.0 && var > nc {
        let k = ((sbd - sb * sd / nc) / var).clamp(0.0, 1.0);
        (k, (sd - k * sb) / nc)
    } else {
        (0.0, c)
    };
    // 4. Coverage-weighted moments in the pool, glare count.
    let mut sum = MomentSum::new(
        pool_from_image,
        Vector2::new((x0 + w / 2) as f64, (y0 + h / 2) as f64),
    );
    let (mut covered_px, mut glare_px) = (0.0, 0usize);
    s.pixels.clear();
    let mut binary = if spec.keep_contours {
        vec![0u8; n]
    } else {
        Vec::new()
    };
    for row in 0..h {
        for col in 0..w {
            let i = (row * w + col) as usize;
            if !s.vicinity[i] {
                continue;
            }
            let d = s.darkness[i] as f64;
            let g = f.gray[((y0 + row) * wf + x0 + col) as usize];
            // Glare: brighter than the pixel ever is in the window (moving caustics are not).
            let top = if s.upper[i].is_nan() {
                s.background[i]
            } else {
                s.upper[i]
            };
            if g as f64 - top as f64 > 0.25 * c || g >= 250 {
                glare_px += 1;
            }
            let full = slope * s.background[i] as f64 + icpt;
            let full = if full > 0.5 * c { full } else { c };
            let cover = ((d / full - 0.25) / 0.5).clamp(0.0, 1.0);
            if cover <= 0.0 {
                continue;
            }
            if spec.keep_contours && cover >= 0.5 {
                binary[i] = 255;
            }
            covered_px += cover;
            let (p, da) = sum.add((x0 + col) as f64, (y0 + row) as f64, cover);
            if spec.posture.is_some() {
                s.pixels.push(PoolPixel { p, cover, w: da });
            }
        }
    }
    let Some(moments) = sum.moments() else {
        return Ok(None);
    };
    let contour_px = if spec.keep_contours {
        cv::outlines_of(&binary, w, h, (x0, y0))?
            .into_iter()
            .next()
            .unwrap_or_default()
    } else {
        Vec::new()
    };
    let posture = spec
        .posture
        .as_ref()
        .and_then(|ps| posture::fit(&s.pixels, moments.centroid, moments.axis_angle(), ps));
    Ok(Some(Candidate {
        moments,
        contour_px,
        glare: glare_px as f64 >= (spec.glare_share * covered_px).max(6.0),
        outside_region: false,
        posture,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bitwise median is the sorted order's element ⌊n/2⌋ on levels of every spread
    /// (ties, the extremes 0 and 255, one level, narrow and wide ranges), at every length
    /// a window gives.
    #[test]
    fn the_bitwise_median_is_the_selection() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for n in 1..=130 {
            for spread in [1u16, 2, 3, 17, 256] {
                let base: u8 = rng.random_range(0..=(256 - spread) as u8);
                let mut v: Vec<u8> = (0..n)
                    .map(|_| base + rng.random_range(0..spread) as u8)
                    .collect();
                if n > 3 && spread == 256 {
                    v[0] = 0;
                    v[1] = 255;
                }
                let mut sorted = v.clone();
                let m = median_of(&mut v);
                sorted.sort_unstable();
                assert_eq!(m, sorted[n / 2] as f64, "{v:?}");
            }
        }
    }

    /// The window's background, gathered by blocks of pixels that share a mask pixel, equals
    /// the plain reading: per pixel, the sorted levels of the frames whose mask leaves it
    /// free; on odd and even sizes (an odd width's last column shares the mask's last
    /// column), patches at the frame's edges, and windows with and without far frames.
    #[test]
    fn window_background_is_the_per_pixel_median() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for (w, h) in [(41, 23), (40, 24), (7, 5), (33, 30)] {
            let hw = (w / 2).max(1);
            let hh = (h / 2).max(1);
            for frames in [4usize, 5, 9, 21] {
                let window: Vec<CoarseFrame> = (0..frames)
                    .map(|_| CoarseFrame {
                        width: w,
                        height: h,
                        gray: (0..w * h).map(|_| rng.random_range(0..=255u8)).collect(),
                        half_width: hw,
                        own_half: vec![0; (hw * hh) as usize],
                        mask_half: (0..hw * hh)
                            .map(|_| if rng.random_range(0..3) == 0 { 0 } else { 255 })
                            .collect(),
                        blobs: vec![],
                    })
                    .collect();
                let refs: Vec<&CoarseFrame> = window.iter().collect();
                for _ in 0..6 {
                    let center = rng.random_range(0..frames);
                    let x0 = rng.random_range(0..w - 2);
                    let y0 = rng.random_range(0..h - 2);
                    let x1 = rng.random_range(x0 + 1..=w);
                    let y1 = rng.random_range(y0 + 1..=h);
                    let mut s = FineScratch::default();
                    let missing_box = window_background(&refs, center, [x0, y0, x1, y1], &mut s);
                    let half = |u: i32, v: i32| {
                        (v as usize / 2) * hw as usize + (u as usize / 2).min(hw as usize - 1)
                    };
                    let mut want_box = [x1 - x0, y1 - y0, 0, 0];
                    for v in y0..y1 {
                        for u in x0..x1 {
                            let i = ((v - y0) * (x1 - x0) + u - x0) as usize;
                            let hi = half(u, v);
                            if refs[center].mask_half.get(hi).is_none_or(|&m| m == 0) {
                                assert!(!s.missing[i] && s.upper[i].is_nan());
                                continue;
                            }
                            let shown: Vec<(usize, u8)> = (0..frames)
                                .filter(|&j| j != center)
                                .filter(|&j| refs[j].mask_half.get(hi) == Some(&0))
                                .map(|j| (j, refs[j].gray[(v * w + u) as usize]))
                                .collect();
                            if shown.len() < 3 {
                                assert!(s.missing[i]);
                                want_box = [
                                    want_box[0].min(u - x0),
                                    want_box[1].min(v - y0),
                                    want_box[2].max(u - x0 + 1),
                                    want_box[3].max(v - y0 + 1),
                                ];
                                continue;
                            }
                            let mut levels: Vec<u8> = shown.iter().map(|p| p.1).collect();
                            levels.sort_unstable();
                            assert_eq!(s.background[i], levels[levels.len() / 2] as f32);
                            let far: Vec<u8> = shown
                                .iter()
                                .filter(|p| p.0.abs_diff(center) > 2)
                                .map(|p| p.1)
                                .collect();
                            let top = if far.is_empty() { &levels } else { &far };
                            assert_eq!(s.upper[i], *top.iter().max().unwrap() as f32);
                            assert!(!s.missing[i]);
                        }
                    }
                    if want_box[2] > want_box[0] {
                        assert_eq!(missing_box, want_box);
                    } else {
                        assert!(missing_box[2] <= missing_box[0]);
                    }
                }
            }
        }
    }

    #[test]
    fn clusters_merge_nearby_boxes_only() {
        let b = |x0, y0, x1, y1| CoarseBlob {
            bbox: [x0, y0, x1, y1],
            area_px: 1.0,
        };
        let c = cluster(
            &[b(0, 0, 10, 10), b(12, 0, 20, 10), b(100, 100, 110, 110)],
            4,
        );
        assert_eq!(c.len(), 2);
        assert!(c
            .iter()
            .any(|o| o.bbox == [0, 0, 20, 10] && o.area_px == 2.0));
    }

    /// A dark bar on a textured floor (contrast 110 or 140 from tile to tile), the same floor
    /// in the other frames without the bar: the moments are the bar's within 0.01 px and 1 %
    /// of area (the one contrast C weighs the half-covered end pixels on light and dark
    /// tiles slightly differently; a plain local background is off by whole pixels here).
    #[test]
    fn bar_on_texture_is_measured_exactly() {
        let (w, h) = (80, 60);
        let floor = |u: i32, v: i32| 150.0 + 30.0 * (((u / 7 + v / 5) % 2) as f64);
        let frame = |bar: bool| {
            let mut gray = vec![0u8; (w * h) as usize];
            let hw = w / 2;
            let mut own = vec![0u8; (hw * (h / 2)) as usize];
            for v in 0..h {
                for u in 0..w {
                    // Bar covering u ∈ [20.5, 60.5), v ∈ [28, 33): exact half pixels at the ends.
                    let mut cover: f64 = 0.0;
                    if bar && (28..33).contains(&v) {
                        cover = if (21..60).contains(&u) {
                            1.0
                        } else if u == 20 || u == 60 {
                            0.5
                        } else {
                            0.0
                        };
                    }
                    let b = floor(u, v);
                    gray[(v * w + u) as usize] = (b - cover * (b - 40.0)).round() as u8;
                    if cover > 0.0 {
                        own[((v / 2) * hw + u / 2) as usize] = 255;
                    }
                }
            }
            let mut mask = own.clone();
            // dilate by 2 half-px
            for v in 0..h / 2 {
                for u in 0..hw {
                    let hit = (-2..=2).any(|dv: i32| {
                        (-2..=2).any(|du: i32| {
                            let (uu, vv) = (u + du, v + dv);
                            uu >= 0
                                && vv >= 0
                                && uu < hw
                                && vv < h / 2
                                && own[(vv * hw + uu) as usize] != 0
                        })
                    });
                    if hit {
                        mask[(v * hw + u) as usize] = 255;
                    }
                }
            }
            CoarseFrame {
                width: w,
                height: h,
                gray,
                half_width: hw,
                own_half: own,
                mask_half: mask,
                blobs: vec![CoarseBlob {
                    bbox: [20, 28, 61, 33],
                    area_px: 200.0,
                }],
            }
        };
        let with = frame(true);
        let without: Vec<CoarseFrame> = (0..4).map(|_| frame(false)).collect();
        let mut window: Vec<&CoarseFrame> = without.iter().collect();
        window.insert(2, &with);
        let spec = FineSpec {
            body_width_px: 5.0,
            min_contrast: 10.0,
            glare_share: 0.05,
            keep_contours: true,
            posture: None,
        };
        let c = refine(
            &window,
            2,
            &with.blobs[0],
            &Matrix3::identity(),
            &spec,
            &mut FineScratch::default(),
        )
        .unwrap()
        .unwrap();
        // Pixel centres: u from 20 (half) to 60 (half) → centroid 40, area 40 × 5.
        assert!(
            (c.moments.centroid.x - 40.0).abs() < 0.01,
            "{:?}",
            c.moments
        );
        assert!(
            (c.moments.centroid.y - 30.0).abs() < 0.01,
            "{:?}",
            c.moments
        );
        assert!((c.moments.area - 200.0).abs() < 2.0, "{:?}", c.moments);
        assert!(!c.glare);
        assert!(!c.contour_px.is_empty());
    }
}
