//! OpenCV for the silhouette by edges: the edge detector's parameters, Canny and
//! morphological closing to blob contours, and the moments of a blob refined on the frame.

use super::draw::SHIFT;
use super::{init, msg, to_gray, CvResult};
use nalgebra::{Matrix3, Vector2};
use opencv::core::{self, Mat, Point, Scalar, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;

/// Which detector finds the robot's blob.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum DetectorKind {
    /// Darkness against the video's own background (the default; see `vision::detect`).
    Background,
    /// The first version's edge pipeline: Canny → closing → contours (plain floors only).
    Edges,
}

/// Settings of the blob stage. Pixels are image pixels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EdgeParams {
    /// The detector (default `background`).
    pub detector: DetectorKind,
    /// Background detector: frames within ± this time lend their uncovered pixels to a
    /// frame's background \[s\].
    pub background_half_window_s: f64,
    /// Background detector: the faintest robot, darkness against the background [gray levels].
    pub min_contrast: f64,
    /// Radius masked around a reference marker whose size could not be measured \[m\].
    pub marker_mask_m: f64,
    /// Refine the clicked reference points to the markers' centres in the first frame.
    pub refine_markers: bool,
    /// σ of the Gaussian blur before Canny \[px\] (0: none).
    pub blur_sigma: f64,
    /// Canny hysteresis thresholds (gray levels of gradient).
    pub canny_low: f64,
    pub canny_high: f64,
    /// Diameter of the elliptical closing kernel \[px\].
    pub close_px: i32,
    /// Outer contours enclosing less than this are dropped before any other test \[px²\].
    pub min_area_px: f64,
    /// Refine each blob's moments from gray levels (see [`refine_moments`]).
    pub subpixel: bool,
    /// Background detector: fit the model's chain to each blob (joint angles, the posture
    /// CSV); `false` skips it (every posture row `missing`).
    pub posture: bool,
}

impl Default for EdgeParams {
    fn default() -> Self {
        EdgeParams {
            detector: DetectorKind::Background,
            background_half_window_s: 1.0,
            min_contrast: 12.0,
            marker_mask_m: 0.05,
            refine_markers: true,
            blur_sigma: 1.0,
            canny_low: 20.0,
            canny_high: 60.0,
            close_px: 5,
            min_area_px: 30.0,
            subpixel: true,
            posture: true,
        }
    }
}

/// Grayscale → blur → Canny → closing → outer boundaries at every nesting level (pixels).
/// Returns the grayscale image too, for [`refine_moments`].
pub fn blob_contours(frame: &Mat, p: &EdgeParams) -> CvResult<(Mat, Vec<Vec<Vector2<f64>>>)> {
    init();
    let gray = to_gray(frame)?;
    let mut blurred = Mat::default();
    if p.blur_sigma > 0.0 {
        // Kernel radius 2σ (OpenCV's default for 8-bit images is 3σ): the tails add nothing
        // an edge detector can see and cost a third of the time.
        let k = 2 * (2.0 * p.blur_sigma).ceil() as i32 + 1;
        imgproc::gaussian_blur(
            &gray,
            &mut blurred,
            Size::new(k, k),
            p.blur_sigma,
            p.blur_sigma,
            core::BORDER_REPLICATE,
        )
        .map_err(msg)?;
    } else {
        blurred = gray.clone();
    }
    let mut edges = Mat::default();
    imgproc::canny(&blurred, &mut edges, p.canny_low, p.canny_high, 3, false).map_err(msg)?;
    let mut closed = Mat::default();
    let k = p.close_px.max(1);
    let kernel = imgproc::get_structuring_element(
        imgproc::MORPH_ELLIPSE,
        Size::new(k, k),
        Point::new(-1, -1),
    )
    .map_err(msg)?;
    imgproc::morphology_ex(
        &edges,
        &mut closed,
        imgproc::MORPH_CLOSE,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value().map_err(msg)?,
    )
    .map_err(msg)?;
    // The whole hierarchy: a robot inside a closed edge loop (the pool's wall, a shadow line)
    // is an outer boundary at an even depth, not at depth 0.
    let mut contours: Vector<Vector<Point>> = Vector::new();
    let mut hierarchy: Vector<core::Vec4i> = Vector::new();
    imgproc::find_contours_with_hierarchy(
        &closed,
        &mut contours,
        &mut hierarchy,
        imgproc::RETR_TREE,
        imgproc::CHAIN_APPROX_NONE,
        Point::new(0, 0),
    )
    .map_err(msg)?;
    let parent: Vec<i32> = hierarchy.iter().map(|h| h[3]).collect();
    let depth = |mut i: usize| {
        let mut d = 0;
        while parent[i] >= 0 {
            i = parent[i] as usize;
            d += 1;
        }
        d
    };
    let mut out = Vec::new();
    for (i, c) in contours.iter().enumerate() {
        if depth(i) % 2 == 1 {
            continue; // a hole
        }
        let area = imgproc::contour_area(&c, false).map_err(msg)?;
        if area < p.min_area_px {
            continue;
        }
        out.push(
            c.iter()
                .map(|q| Vector2::new(q.x as f64, q.y as f64))
                .collect(),
        );
    }
    Ok((gray, out))
}

pub(super) fn morph(src: &Mat, op: i32, diameter: i32) -> CvResult<Mat> {
    let kernel = imgproc::get_structuring_element(
        imgproc::MORPH_ELLIPSE,
        Size::new(diameter, diameter),
        Point::new(-1, -1),
    )
    .map_err(msg)?;
    let mut dst = Mat::default();
    imgproc::morphology_ex(
        src,
        &mut dst,
        op,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        Scalar::all(0.0),
    )
    .map_err(msg)?;
    Ok(dst)
}

pub(super) fn median_u8(v: &mut [u8]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable(mid).1 as f64)
}

/// Sub-pixel moments of a blob in pool coordinates, from gray levels.
///
/// The contour of closed Canny edges is quantised to whole pixels and sits about a pixel
/// outside the true outline. Around the blob each pixel's coverage is estimated from its gray
/// level between the local background B (normalised convolution of the pixels ≥ 4 px outside
/// the blob) and the blob's own level (the median of its core), w = (I − B)/(I_obj − B); the moments are Σ w·|det J|·(1, X, X Xᵀ) with X the
/// pixel centre mapped into the pool and |det J| = |det H| / (h₃·p̃)³ the pixel's area there, so
/// perspective is accounted for exactly to first order. Coverage is not clipped at 0, so
/// zero-mean noise on the background does not bias the result.
pub fn refine_moments(
    gray: &Mat,
    contour: &[Vector2<f64>],
    pool_from_image: &Matrix3<f64>,
) -> CvResult<Option<crate::geometry::Moments>> {
    init();
    const PAD: i32 = 8;
    let pts: Vector<Point> = contour
        .iter()
        .map(|p| Point::new(p.x as i32, p.y as i32))
        .collect();
    let r = imgproc::bounding_rect(&pts).map_err(msg)?;
    let x0 = (r.x - PAD).max(0);
    let y0 = (r.y - PAD).max(0);
    let x1 = (r.x + r.width + PAD).min(gray.cols());
    let y1 = (r.y + r.height + PAD).min(gray.rows());
    let (w, h) = (x1 - x0, y1 - y0);
    if w <= 0 || h <= 0 {
        return Ok(None);
    }
    let roi = Mat::roi(gray, core::Rect::new(x0, y0, w, h))
        .map_err(msg)?
        .try_clone()
        .map_err(msg)?;
    let mut filled =
        Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).map_err(msg)?;
    let shifted: Vector<Vector<Point>> =
        std::iter::once(pts.iter().map(|p| Point::new(p.x - x0, p.y - y0)).collect()).collect();
    imgproc::fill_poly(
        &mut filled,
        &shifted,
        Scalar::all(255.0),
        imgproc::LINE_8,
        0,
        Point::new(0, 0),
    )
    .map_err(msg)?;
    let core_m = morph(&filled, imgproc::MORPH_ERODE, 5)?;
    let region = morph(&filled, imgproc::MORPH_DILATE, 5)?;
    let near = morph(&filled, imgproc::MORPH_DILATE, 9)?;
    let far = morph(&filled, imgproc::MORPH_DILATE, 13)?;
    let (g, core_b, reg_b, near_b, far_b) = (
        roi.data_bytes().map_err(msg)?,
        core_m.data_bytes().map_err(msg)?,
        region.data_bytes().map_err(msg)?,
        near.data_bytes().map_err(msg)?,
        far.data_bytes().map_err(msg)?,
    );
    let fill_b = filled.data_bytes().map_err(msg)?;
    // Local background by normalised convolution of the pixels ≥ 4 px outside the blob: it
    // follows lighting gradients and caustics across the blob, which a single level would not.
    let mut bg_mask = Mat::default();
    core::compare(&near, &Scalar::all(0.0), &mut bg_mask, core::CMP_EQ).map_err(msg)?;
    let mut mask_f = Mat::default();
    bg_mask
        .convert_to(&mut mask_f, core::CV_32F, 1.0 / 255.0, 0.0)
        .map_err(msg)?;
    let mut img_f = Mat::default();
    roi.convert_to(&mut img_f, core::CV_32F, 1.0, 0.0)
        .map_err(msg)?;
    let mut masked = Mat::default();
    core::multiply(&img_f, &mask_f, &mut masked, 1.0, -1).map_err(msg)?;
    let (mut num, mut den) = (Mat::default(), Mat::default());
    imgproc::gaussian_blur(
        &masked,
        &mut num,
        Size::new(0, 0),
        5.0,
        5.0,
        core::BORDER_REPLICATE,
    )
    .map_err(msg)?;
    imgproc::gaussian_blur(
        &mask_f,
        &mut den,
        Size::new(0, 0),
        5.0,
        5.0,
        core::BORDER_REPLICATE,
    )
    .map_err(msg)?;
    let num_b: &[f32] = num.data_typed().map_err(msg)?;
    let den_b: &[f32] = den.data_typed().map_err(msg)?;
    let mut obj = Vec::new();
    let mut bg_levels = Vec::new();
    for i in 0..g.len() {
        if core_b[i] != 0 {
            obj.push(g[i]);
        }
        if far_b[i] != 0 && near_b[i] == 0 {
            bg_levels.push(g[i]);
        }
    }
    if obj.is_empty() {
        for i in 0..g.len() {
            if fill_b[i] != 0 {
                obj.push(g[i]);
            }
        }
    }
    let (Some(i_bg), Some(i_obj)) = (median_u8(&mut bg_levels), median_u8(&mut obj)) else {
        return Ok(None);
    };
    if (i_obj - i_bg).abs() < 10.0 {
        return Ok(None);
    }
    let mut sum = crate::geometry::MomentSum::new(
        pool_from_image,
        Vector2::new((x0 + w / 2) as f64, (y0 + h / 2) as f64),
    );
    for row in 0..h {
        for col in 0..w {
            let i = (row * w + col) as usize;
            if reg_b[i] == 0 {
                continue;
            }
            let b = if den_b[i] > 1e-3 {
                (num_b[i] / den_b[i]) as f64
            } else {
                i_bg
            };
            if (i_obj - b).abs() < 5.0 {
                continue;
            }
            let cover = ((g[i] as f64 - b) / (i_obj - b)).clamp(-0.5, 1.5);
            sum.add((x0 + col) as f64, (y0 + row) as f64, cover);
        }
    }
    Ok(sum.moments())
}

/// Morphological closing of a gray patch (row-major `w`×`h`) with an elliptical kernel of
/// diameter `k` px — the patch with its dark structures narrower than `k` filled in from
/// around them (the spatial stand-in for a background no frame shows) — at the pixels of the
/// rectangle `at` (x, y, width, height, within the patch) only, row-major. The dilation runs
/// where the erosion there reads it (`at` grown by the kernel's radius) and the erosion at
/// `at`, each on a region of interest of the patch: OpenCV reads the pixels around a region
/// from its parent image and extrapolates only beyond the parent's edges, so the values equal
/// the whole patch's closing there, at the cost of the region.
pub fn closing_within(patch: &[u8], w: i32, h: i32, k: i32, at: [i32; 4]) -> CvResult<Vec<u8>> {
    init();
    let src = Mat::new_rows_cols_with_data(h, w, patch).map_err(msg)?;
    let k = k.max(3) | 1;
    let r = (k - 1) / 2;
    let kernel = imgproc::get_structuring_element(
        imgproc::MORPH_ELLIPSE,
        Size::new(k, k),
        Point::new(-1, -1),
    )
    .map_err(msg)?;
    let border = imgproc::morphology_default_border_value().map_err(msg)?;
    let inner = core::Rect::new(at[0], at[1], at[2], at[3]);
    let grown = super::grown_within(inner, r, w, h);
    let mut dilated =
        Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).map_err(msg)?;
    {
        let from = Mat::roi(&src, grown).map_err(msg)?;
        let mut to = Mat::roi_mut(&mut dilated, grown).map_err(msg)?;
        imgproc::dilate(
            &from,
            &mut to,
            &kernel,
            Point::new(-1, -1),
            1,
            core::BORDER_REPLICATE,
            border,
        )
        .map_err(msg)?;
    }
    let from = Mat::roi(&dilated, inner).map_err(msg)?;
    let mut closed = Mat::default();
    imgproc::erode(
        &from,
        &mut closed,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_REPLICATE,
        border,
    )
    .map_err(msg)?;
    Ok(closed.data_bytes().map_err(msg)?.to_vec())
}

/// Outer outlines of a binary patch (row-major `w`×`h`, non-zero = inside), shifted by
/// `offset` into frame pixels; the largest first.
pub fn outlines_of(
    binary: &[u8],
    w: i32,
    h: i32,
    offset: (i32, i32),
) -> CvResult<Vec<Vec<Vector2<f64>>>> {
    init();
    let src = Mat::new_rows_cols_with_data(h, w, binary)
        .map_err(msg)?
        .try_clone()
        .map_err(msg)?;
    let mut contours: Vector<Vector<Point>> = Vector::new();
    imgproc::find_contours(
        &src,
        &mut contours,
        imgproc::RETR_EXTERNAL,
        imgproc::CHAIN_APPROX_NONE,
        Point::new(offset.0, offset.1),
    )
    .map_err(msg)?;
    let mut out: Vec<(f64, Vec<Vector2<f64>>)> = contours
        .iter()
        .map(|c| {
            let a = imgproc::contour_area(&c, false).unwrap_or(0.0);
            (
                a,
                c.iter()
                    .map(|q| Vector2::new(q.x as f64, q.y as f64))
                    .collect(),
            )
        })
        .collect();
    out.sort_by(|a, b| b.0.total_cmp(&a.0));
    Ok(out.into_iter().map(|c| c.1).collect())
}

/// Moments of the union of `polys` (pool metres), rasterised on a grid of `cell` m with
/// sub-cell vertex precision: the ground truth of a silhouette that is not one simple polygon
/// (links and round joint housings). Its error is a small fraction of `cell`.
pub fn union_moments(
    polys: &[Vec<Vector2<f64>>],
    cell: f64,
) -> CvResult<Option<crate::geometry::Moments>> {
    init();
    let (mut lo, mut hi) = (
        Vector2::new(f64::MAX, f64::MAX),
        Vector2::new(f64::MIN, f64::MIN),
    );
    for p in polys.iter().flatten() {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    if lo.x > hi.x {
        return Ok(None);
    }
    let w = ((hi.x - lo.x) / cell).ceil() as i32 + 2;
    let h = ((hi.y - lo.y) / cell).ceil() as i32 + 2;
    let mut m =
        Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).map_err(msg)?;
    let s = (1 << SHIFT) as f64;
    for poly in polys {
        let pts: Vector<Vector<Point>> = std::iter::once(
            poly.iter()
                .map(|p| {
                    // Cell (i, j) is centred at lo + (i, j)·cell.
                    let q = (p - lo) / cell;
                    Point::new((q.x * s).round() as i32, (q.y * s).round() as i32)
                })
                .collect(),
        )
        .collect();
        imgproc::fill_poly(
            &mut m,
            &pts,
            Scalar::all(1.0),
            imgproc::LINE_8,
            SHIFT,
            Point::new(0, 0),
        )
        .map_err(msg)?;
    }
    let mo = imgproc::moments(&m, true).map_err(msg)?;
    if mo.m00 <= 0.0 {
        return Ok(None);
    }
    let a = cell * cell;
    let (cx, cy) = (mo.m10 / mo.m00, mo.m01 / mo.m00);
    Ok(Some(crate::geometry::Moments {
        area: mo.m00 * a,
        centroid: lo + Vector2::new(cx, cy) * cell,
        mu20: mo.mu20 * a * cell * cell,
        mu02: mo.mu02 * a * cell * cell,
        mu11: mo.mu11 * a * cell * cell,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The whole patch's closing (the reference): morphological closing of a gray patch (row-major `w`×`h`) with an elliptical kernel of
    /// diameter `k` px: the patch with its dark structures narrower than `k` filled in from
    /// around them (the spatial stand-in for a background no frame shows).
    fn closing_of(patch: &[u8], w: i32, h: i32, k: i32) -> CvResult<Vec<u8>> {
        init();
        let src = Mat::new_rows_cols_with_data(h, w, patch).map_err(msg)?;
        let k = k.max(3) | 1;
        let kernel = imgproc::get_structuring_element(
            imgproc::MORPH_ELLIPSE,
            Size::new(k, k),
            Point::new(-1, -1),
        )
        .map_err(msg)?;
        let mut dst = Mat::default();
        imgproc::morphology_ex(
            &src,
            &mut dst,
            imgproc::MORPH_CLOSE,
            &kernel,
            Point::new(-1, -1),
            1,
            core::BORDER_REPLICATE,
            imgproc::morphology_default_border_value().map_err(msg)?,
        )
        .map_err(msg)?;
        Ok(dst.data_bytes().map_err(msg)?.to_vec())
    }

    /// The closing where it is needed equals the whole patch's closing there: inside, along the
    /// patch's edges (where both extrapolate), and on a one-pixel box; on a textured patch with
    /// dark bars narrower than the kernel, so that the closing changes what it fills.
    #[test]
    fn closing_within_equals_the_whole_closing_there() {
        let (w, h) = (97, 61);
        let patch: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let tile = ((x * 7 + y * 13) % 23) as u8 * 5 + 120;
                if (20..26).contains(&x) || (30..34).contains(&y) {
                    tile / 3
                } else {
                    tile
                }
            })
            .collect();
        let k = 15;
        let whole = closing_of(&patch, w, h, k).unwrap();
        let filled = (0..(w * h) as usize)
            .filter(|&i| whole[i] != patch[i])
            .count();
        assert!(
            filled > 300,
            "the closing must fill the bars ({filled} px changed)"
        );
        for at in [
            [30, 20, 25, 12],
            [0, 0, 10, 8],
            [80, 50, 17, 11],
            [45, 30, 1, 1],
            [0, 0, w, h],
        ] {
            let part = closing_within(&patch, w, h, k, at).unwrap();
            assert_eq!(part.len(), (at[2] * at[3]) as usize);
            for row in 0..at[3] {
                for col in 0..at[2] {
                    let a = whole[((at[1] + row) * w + at[0] + col) as usize];
                    let b = part[(row * at[2] + col) as usize];
                    assert_eq!(a, b, "box {at:?}, pixel ({col}, {row})");
                }
            }
        }
    }
}
