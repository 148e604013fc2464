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

/// The median of gray levels (the element at index ⌊n/2⌋ of their sorted order, as
/// `select_nth_unstable` gives it), by a binary search on the value: the largest v with fewer
/// than ⌊n/2⌋ + 1 levels below it, one bit at a time, each step a count over the levels in
/// blocks of 16 that the compiler vectorises (no data-dependent branch, where a selection
/// mispredicts). `v` grows to a multiple of 16 with 255s, which no candidate value exceeds,
/// so they count nowhere.
fn median_of(v: &mut Vec<u8>) -> f64 {
    let k = v.len() / 2;
    v.resize(v.len().next_multiple_of(16), 255);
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
    s.background.clear();
    s.background.resize(n, 0.0);
    s.missing.clear();
    s.missing.resize(n, false);
    s.upper.clear();
    s.upper.resize(n, f32::NAN);
    // The box of the pixels no frame of the window shows: [x0, y0, x1, y1) in the patch.
    let mut missing_box = [w, h, 0, 0];
    for row in 0..h {
        for col in 0..w {
            let (u, v) = (x0 + col, y0 + row);
            let pi = (v * wf + u) as usize;
            let hi = half(u, v);
            if f.mask_half.get(hi).is_none_or(|&m| m == 0) {
                continue;
            }
            s.samples.clear();
            let (mut top_far, mut top_any) = (None::<u8>, 0u8);
            for (j, o) in window.iter().enumerate() {
                if j != center && o.mask_half.get(hi).is_some_and(|&m| m == 0) {
                    let g = o.gray[pi];
                    s.samples.push(g);
                    top_any = top_any.max(g);
                    // A glare lasts a frame or two: its neighbours do not vouch for it.
                    if j.abs_diff(center) > 2 {
                        top_far = Some(top_far.map_or(g, |t| t.max(g)));
                    }
                }
            }
            // Without frames farther away (a short window), the neighbours must do.
            let top = top_far.unwrap_or(top_any);
            let i = (row * w + col) as usize;
            if s.samples.len() >= 3 {
                s.background[i] = median_of(&mut s.samples) as f32;
                // What the pixel shows at its brightest in the window (caustics passing).
                s.upper[i] = top as f32;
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
