//! OpenCV for the calibration: the homography from point pairs (RANSAC), the reference
//! markers found and refined on a frame.

use super::edges::median_u8;
use super::{init, msg, CvError, CvResult};
use nalgebra::{Matrix3, Vector2};
use opencv::core::{self, Mat, Point2d, Vector};
use opencv::prelude::*;
use opencv::{calib3d, imgproc};

/// Homography dst ← src (3×3) from point pairs, with RANSAC (threshold in dst units) when
/// `ransac`; also which pairs it kept.
pub fn find_homography(
    src: &[[f64; 2]],
    dst: &[[f64; 2]],
    ransac: bool,
    threshold: f64,
) -> CvResult<(Matrix3<f64>, Vec<bool>)> {
    init();
    let s: Vector<Point2d> = src.iter().map(|p| Point2d::new(p[0], p[1])).collect();
    let d: Vector<Point2d> = dst.iter().map(|p| Point2d::new(p[0], p[1])).collect();
    let mut mask = Mat::default();
    let method = if ransac { calib3d::RANSAC } else { 0 };
    let h = calib3d::find_homography(&s, &d, &mut mask, method, threshold).map_err(msg)?;
    if h.rows() != 3 || h.cols() != 3 {
        return Err(CvError::NoHomography);
    }
    let mut m = Matrix3::zeros();
    for r in 0..3 {
        for c in 0..3 {
            m[(r, c)] = *h.at_2d::<f64>(r as i32, c as i32).map_err(msg)?;
        }
    }
    let keep = (0..src.len())
        .map(|i| mask.at::<u8>(i as i32).map(|v| *v != 0).unwrap_or(true))
        .collect();
    Ok((m, keep))
}

/// The weights of a marker's centroid ([`refine_marker`]) ramp from the dark core's level
/// (1) to this share of the way to its surroundings' level (0). `calibrate` uses 0.7: a pixel
/// less than 30 % as dark as the marker weighs nothing, so a grout line or a caustic beside a
/// marker does not pull its centre (the ramp is a symmetric function of a pixel's coverage by
/// the marker: unbiased for a round one). On the shipped renders (tiles 0.15 m, markers 2–5 cm
/// from grout) it puts the centres 0.03–0.05 px RMS from the truth, where the full ramp gave
/// 0.15–0.17 px.
pub const MARKER_WEIGHT_TOP: f64 = 0.7;

/// The full ramp, to the surroundings' level: `process`'s refinement of clicked points, kept
/// as it was measured (switching it to [`MARKER_WEIGHT_TOP`] improved the practice tracks by
/// 0.03–0.07 mm but changes what the diagnosis of the practice runs p3 + p4 adopts; see the
/// closing note of issue 29).
pub const CLICK_WEIGHT_TOP: f64 = 1.0;

/// Sub-pixel centre of a dark reference marker near a clicked pixel, and the radius of its
/// dark core \[px\]: within a window of `radius` px, Otsu's threshold splits dark from light,
/// the dark component nearest the click is the marker, and its darkness-weighted centroid over
/// the component grown by 2 px (weights ramping from the core's level to `top` of the way to
/// its surroundings': [`MARKER_WEIGHT_TOP`], [`CLICK_WEIGHT_TOP`]) is the centre. `None` when
/// nothing marker-like is there.
pub fn refine_marker(
    gray: &Mat,
    click: Vector2<f64>,
    radius: i32,
    top: f64,
) -> CvResult<Option<(Vector2<f64>, f64)>> {
    init();
    let (u0, v0) = (click.x.round() as i32, click.y.round() as i32);
    let (x0, y0) = (u0 - radius, v0 - radius);
    let side = 2 * radius + 1;
    if x0 < 0 || y0 < 0 || x0 + side > gray.cols() || y0 + side > gray.rows() {
        return Ok(None);
    }
    let roi = Mat::roi(gray, core::Rect::new(x0, y0, side, side))
        .map_err(msg)?
        .try_clone()
        .map_err(msg)?;
    let mut dark = Mat::default();
    imgproc::threshold(
        &roi,
        &mut dark,
        0.0,
        255.0,
        imgproc::THRESH_BINARY_INV | imgproc::THRESH_OTSU,
    )
    .map_err(msg)?;
    let (mut labels, mut stats, mut cents) = (Mat::default(), Mat::default(), Mat::default());
    let n = imgproc::connected_components_with_stats(
        &dark,
        &mut labels,
        &mut stats,
        &mut cents,
        8,
        core::CV_32S,
    )
    .map_err(msg)?;
    let mut best: Option<(i32, f64)> = None;
    for i in 1..n {
        let cx = *cents.at_2d::<f64>(i, 0).map_err(msg)?;
        let cy = *cents.at_2d::<f64>(i, 1).map_err(msg)?;
        let area = *stats.at_2d::<i32>(i, imgproc::CC_STAT_AREA).map_err(msg)?;
        let dist = ((cx - radius as f64).powi(2) + (cy - radius as f64).powi(2)).sqrt();
        if area >= 4 && dist < 0.6 * radius as f64 && best.is_none_or(|b| dist < b.1) {
            best = Some((i, dist));
        }
    }
    let Some((label, _)) = best else {
        return Ok(None);
    };
    let g = roi.data_bytes().map_err(msg)?;
    let lab: &[i32] = labels.data_typed().map_err(msg)?;
    let s = side as usize;
    let inside: Vec<bool> = lab.iter().map(|&l| l == label).collect();
    // Rings of 2 px (region) and 4 px (surroundings) around the component.
    let near = |i: usize, r: i64| {
        let (y, x) = ((i / s) as i64, (i % s) as i64);
        for dy in -r..=r {
            for dx in -r..=r {
                let (yy, xx) = (y + dy, x + dx);
                if yy >= 0
                    && xx >= 0
                    && (yy as usize) < s
                    && (xx as usize) < s
                    && inside[yy as usize * s + xx as usize]
                {
                    return true;
                }
            }
        }
        false
    };
    let mut core_levels = Vec::new();
    let mut around = Vec::new();
    let mut region = vec![false; s * s];
    for i in 0..s * s {
        if inside[i] {
            core_levels.push(g[i]);
            region[i] = true;
        } else if near(i, 2) {
            region[i] = true;
        } else if near(i, 4) {
            around.push(g[i]);
        }
    }
    let (Some(lo), Some(hi)) = (median_u8(&mut core_levels), median_u8(&mut around)) else {
        return Ok(None);
    };
    if hi - lo < 20.0 {
        return Ok(None);
    }
    let (mut a, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for i in 0..s * s {
        if !region[i] {
            continue;
        }
        let level = lo + top * (hi - lo);
        let w = ((level - g[i] as f64) / (level - lo)).clamp(0.0, 1.0);
        a += w;
        sx += w * (i % s) as f64;
        sy += w * (i / s) as f64;
    }
    if a <= 0.0 {
        return Ok(None);
    }
    let r = (core_levels.len() as f64 / std::f64::consts::PI).sqrt();
    Ok(Some((
        Vector2::new(x0 as f64 + sx / a, y0 as f64 + sy / a),
        r,
    )))
}

/// Dark round blobs of a gray image (OpenCV's `SimpleBlobDetector`): centre \[px\] and
/// diameter \[px\]. Thresholds 10, 20, …, 230 gray levels, a blob kept when it persists over
/// at least two; 3 px² up to 1 % of the image; round (circularity ≥ 0.6; a circle seen by a
/// tilted camera is an ellipse, so inertia ratio ≥ 0.25) and convex (≥ 0.85).
pub fn dark_round_blobs(gray: &Mat) -> CvResult<Vec<(Vector2<f64>, f64)>> {
    use opencv::features2d::{SimpleBlobDetector, SimpleBlobDetector_Params};
    init();
    let mut p = SimpleBlobDetector_Params::default().map_err(msg)?;
    p.threshold_step = 10.0;
    p.min_threshold = 10.0;
    p.max_threshold = 230.0;
    p.min_repeatability = 2;
    p.min_dist_between_blobs = 3.0;
    p.filter_by_color = true;
    p.blob_color = 0;
    p.filter_by_area = true;
    p.min_area = 3.0;
    p.max_area = (0.01 * gray.cols() as f64 * gray.rows() as f64) as f32;
    p.filter_by_circularity = true;
    p.min_circularity = 0.6;
    p.max_circularity = f32::MAX;
    p.filter_by_inertia = true;
    p.min_inertia_ratio = 0.25;
    p.max_inertia_ratio = f32::MAX;
    p.filter_by_convexity = true;
    p.min_convexity = 0.85;
    p.max_convexity = f32::MAX;
    let mut det = SimpleBlobDetector::create(p).map_err(msg)?;
    let mut kps: Vector<core::KeyPoint> = Vector::new();
    det.detect(gray, &mut kps, &core::no_array()).map_err(msg)?;
    Ok(kps
        .iter()
        .map(|k| {
            (
                Vector2::new(k.pt().x as f64, k.pt().y as f64),
                k.size() as f64,
            )
        })
        .collect())
}
