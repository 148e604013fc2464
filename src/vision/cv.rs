//! The one place that talks to OpenCV: video in and out, the per-frame edge/blob pipeline, the
//! homography estimate and the drawing primitives. `opencv::Error` never leaves this module.

use nalgebra::{Matrix3, Vector2};
use opencv::core::{self, Mat, Point, Point2d, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{calib3d, imgcodecs, imgproc, videoio};
use std::path::{Path, PathBuf};

type CvResult<T> = Result<T, String>;

fn msg(e: opencv::Error) -> String {
    e.message
}

static INIT: std::sync::Once = std::sync::Once::new();

/// Make OpenCV single-threaded, once per process and before any other OpenCV call (every
/// public entry here calls it first). Parallelism is ours (rayon); OpenCV's own thread pool
/// inside rayon workers would oversubscribe the cores, and `setNumThreads` racing with a
/// parallel region running elsewhere can crash, hence once and first.
pub fn init() {
    INIT.call_once(|| {
        let _ = core::set_num_threads(1);
    });
}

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
        return Err("OpenCV found no homography (degenerate points)".into());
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

/// Properties of an opened source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SourceInfo {
    /// Frames per second from the container (0 when unknown) [Hz].
    pub fps: f64,
    /// Frame count the container announces (0 when unknown).
    pub frame_count: usize,
    pub width: i32,
    pub height: i32,
}

/// A decoded frame.
pub struct Frame {
    /// Position in the sequence: decode order for video, the file's number for image folders.
    pub index: usize,
    /// Container timestamp [s], when the container has one.
    pub timestamp: Option<f64>,
    pub image: Mat,
}

/// Where frames come from: a video file or a folder of numbered images.
pub enum FrameSource {
    Video {
        cap: videoio::VideoCapture,
        next: usize,
    },
    Images {
        files: Vec<(usize, PathBuf)>,
        pos: usize,
    },
}

/// Why a source could not be opened or read.
#[derive(Debug)]
pub enum SourceError {
    NotFound,
    CannotOpen(String),
    Empty,
    Decode { frame: usize, message: String },
}

fn numbered_images(dir: &Path) -> Result<Vec<(usize, PathBuf)>, SourceError> {
    let rd = std::fs::read_dir(dir).map_err(|e| SourceError::CannotOpen(e.to_string()))?;
    let mut files = Vec::new();
    for entry in rd.flatten() {
        let p = entry.path();
        let ext = p
            .extension()
            .map(|e| e.to_string_lossy().to_lowercase())
            .unwrap_or_default();
        if !["png", "jpg", "jpeg", "bmp", "tif", "tiff", "pgm", "ppm"].contains(&ext.as_str()) {
            continue;
        }
        let stem = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let digits: String = stem
            .chars()
            .rev()
            .take_while(|c| c.is_ascii_digit())
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        if let Ok(n) = digits.parse::<usize>() {
            files.push((n, p));
        }
    }
    files.sort();
    Ok(files)
}

impl FrameSource {
    pub fn open(path: &Path) -> Result<(FrameSource, SourceInfo), SourceError> {
        init();
        if !path.exists() {
            return Err(SourceError::NotFound);
        }
        if path.is_dir() {
            let files = numbered_images(path)?;
            let first = files.first().ok_or(SourceError::Empty)?;
            let img = imgcodecs::imread(&first.1, imgcodecs::IMREAD_COLOR)
                .map_err(|e| SourceError::CannotOpen(msg(e)))?;
            if img.empty() {
                return Err(SourceError::Decode {
                    frame: first.0,
                    message: format!("{} is not a readable image", first.1.display()),
                });
            }
            let info = SourceInfo {
                fps: 0.0,
                frame_count: files.len(),
                width: img.cols(),
                height: img.rows(),
            };
            return Ok((FrameSource::Images { files, pos: 0 }, info));
        }
        let cap =
            videoio::VideoCapture::from_file(path.to_string_lossy().as_ref(), videoio::CAP_FFMPEG)
                .map_err(|e| SourceError::CannotOpen(msg(e)))?;
        if !cap.is_opened().unwrap_or(false) {
            return Err(SourceError::CannotOpen(
                "OpenCV's FFmpeg backend cannot decode it (not a video, or an unsupported codec)"
                    .into(),
            ));
        }
        let get = |p| cap.get(p).unwrap_or(0.0);
        let info = SourceInfo {
            fps: get(videoio::CAP_PROP_FPS),
            frame_count: get(videoio::CAP_PROP_FRAME_COUNT).max(0.0) as usize,
            width: get(videoio::CAP_PROP_FRAME_WIDTH) as i32,
            height: get(videoio::CAP_PROP_FRAME_HEIGHT) as i32,
        };
        Ok((FrameSource::Video { cap, next: 0 }, info))
    }

    /// The next frame, or `None` at the end.
    pub fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        match self {
            FrameSource::Video { cap, next } => {
                let mut image = Mat::default();
                let ok = cap.read(&mut image).map_err(|e| SourceError::Decode {
                    frame: *next,
                    message: msg(e),
                })?;
                if !ok || image.empty() {
                    return Ok(None);
                }
                let ms = cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(-1.0);
                let f = Frame {
                    index: *next,
                    timestamp: (ms >= 0.0 && ms.is_finite()).then_some(ms / 1000.0),
                    image,
                };
                *next += 1;
                Ok(Some(f))
            }
            FrameSource::Images { files, pos } => {
                let Some((n, p)) = files.get(*pos) else {
                    return Ok(None);
                };
                let image = imgcodecs::imread(p, imgcodecs::IMREAD_COLOR).map_err(|e| {
                    SourceError::Decode {
                        frame: *n,
                        message: msg(e),
                    }
                })?;
                if image.empty() {
                    return Err(SourceError::Decode {
                        frame: *n,
                        message: format!("{} is not a readable image", p.display()),
                    });
                }
                *pos += 1;
                Ok(Some(Frame {
                    index: *n,
                    timestamp: None,
                    image,
                }))
            }
        }
    }
}

/// The pixel bytes of a continuous frame.
pub fn pixels(m: &Mat) -> Option<&[u8]> {
    m.data_bytes().ok()
}

/// Settings of the edge → blob stage. Pixels are image pixels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EdgeParams {
    /// σ of the Gaussian blur before Canny [px] (0: none).
    pub blur_sigma: f64,
    /// Canny hysteresis thresholds (gray levels of gradient).
    pub canny_low: f64,
    pub canny_high: f64,
    /// Diameter of the elliptical closing kernel [px].
    pub close_px: i32,
    /// Outer contours enclosing less than this are dropped before any other test [px²].
    pub min_area_px: f64,
    /// Refine each blob's moments from gray levels (see [`refine_moments`]).
    pub subpixel: bool,
}

impl Default for EdgeParams {
    fn default() -> Self {
        EdgeParams {
            blur_sigma: 1.0,
            canny_low: 20.0,
            canny_high: 60.0,
            close_px: 5,
            min_area_px: 30.0,
            subpixel: true,
        }
    }
}

/// Grayscale version of a frame.
pub fn to_gray(frame: &Mat) -> CvResult<Mat> {
    init();
    let mut gray = Mat::default();
    if frame.channels() == 3 {
        imgproc::cvt_color(frame, &mut gray, imgproc::COLOR_BGR2GRAY, 0).map_err(msg)?;
    } else {
        gray = frame.clone();
    }
    Ok(gray)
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

fn morph(src: &Mat, op: i32, diameter: i32) -> CvResult<Mat> {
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

fn median_u8(v: &mut [u8]) -> Option<f64> {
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
    let det_h = pool_from_image.determinant().abs();
    let (mut a, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    // Accumulate about a local origin for precision.
    let o = crate::calib::apply(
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
            let (u, v) = ((x0 + col) as f64, (y0 + row) as f64);
            let q = pool_from_image * nalgebra::Vector3::new(u, v, 1.0);
            let x = Vector2::new(q.x / q.z, q.y / q.z) - o;
            let da = cover * det_h / q.z.abs().powi(3);
            a += da;
            sx += da * x.x;
            sy += da * x.y;
            sxx += da * x.x * x.x;
            syy += da * x.y * x.y;
            sxy += da * x.x * x.y;
        }
    }
    if a <= 0.0 {
        return Ok(None);
    }
    let (cx, cy) = (sx / a, sy / a);
    Ok(Some(crate::geometry::Moments {
        area: a,
        centroid: Vector2::new(cx, cy) + o,
        mu20: sxx - a * cx * cx,
        mu02: syy - a * cy * cy,
        mu11: sxy - a * cx * cy,
    }))
}

/// An 8-bit BGR image to draw on, with sub-pixel anti-aliased primitives.
pub struct Canvas {
    pub mat: Mat,
}

const SHIFT: i32 = 6;
fn fixed(p: Vector2<f64>) -> Point {
    let s = (1 << SHIFT) as f64;
    Point::new((p.x * s).round() as i32, (p.y * s).round() as i32)
}

fn bgr(c: [f64; 3]) -> Scalar {
    Scalar::new(c[0], c[1], c[2], 0.0)
}

impl Canvas {
    /// A canvas from rows of gray levels per pixel, or a copy of a frame.
    pub fn from_gray(width: i32, height: i32, gray: &[f32]) -> CvResult<Canvas> {
        init();
        let m = Mat::new_rows_cols_with_data(height, width, gray).map_err(msg)?;
        let mut u8m = Mat::default();
        m.convert_to(&mut u8m, core::CV_8U, 1.0, 0.0).map_err(msg)?;
        let mut c = Mat::default();
        imgproc::cvt_color(&u8m, &mut c, imgproc::COLOR_GRAY2BGR, 0).map_err(msg)?;
        Ok(Canvas { mat: c })
    }
    pub fn from_frame(frame: &Mat) -> Canvas {
        init();
        Canvas { mat: frame.clone() }
    }
    /// Fill a polygon with exact-area anti-aliasing: rasterised at 8× resolution, then the
    /// coverage is averaged down (INTER_AREA) and blended. (OpenCV's LINE_AA fill grows a
    /// polygon by about half a pixel, which would bias every ground truth.)
    pub fn fill_poly(&mut self, poly: &[Vector2<f64>], color: [f64; 3]) -> CvResult<()> {
        const SS: i32 = 8;
        let (mut lo, mut hi) = (
            Vector2::new(f64::MAX, f64::MAX),
            Vector2::new(f64::MIN, f64::MIN),
        );
        for p in poly {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let x0 = (lo.x.floor() as i32 - 1).max(0);
        let y0 = (lo.y.floor() as i32 - 1).max(0);
        let x1 = (hi.x.ceil() as i32 + 2).min(self.mat.cols());
        let y1 = (hi.y.ceil() as i32 + 2).min(self.mat.rows());
        let (w, h) = (x1 - x0, y1 - y0);
        if w <= 0 || h <= 0 {
            return Ok(());
        }
        let mut big =
            Mat::new_rows_cols_with_default(h * SS, w * SS, core::CV_8UC1, Scalar::all(0.0))
                .map_err(msg)?;
        // Pixel centre (i, j) covers [i − ½, i + ½]; at SS× the sub-pixel centres sit at
        // SS·(x − x0 + ½) − ½.
        let s = (1 << SHIFT) as f64;
        let pts: Vector<Vector<Point>> = std::iter::once(
            poly.iter()
                .map(|p| {
                    let q = (p - Vector2::new(x0 as f64, y0 as f64) + Vector2::new(0.5, 0.5))
                        * SS as f64
                        - Vector2::new(0.5, 0.5);
                    Point::new((q.x * s).round() as i32, (q.y * s).round() as i32)
                })
                .collect(),
        )
        .collect();
        imgproc::fill_poly(
            &mut big,
            &pts,
            Scalar::all(255.0),
            imgproc::LINE_8,
            SHIFT,
            Point::new(0, 0),
        )
        .map_err(msg)?;
        let mut cover = Mat::default();
        imgproc::resize(
            &big,
            &mut cover,
            Size::new(w, h),
            0.0,
            0.0,
            imgproc::INTER_AREA,
        )
        .map_err(msg)?;
        let mut alpha = Mat::default();
        cover
            .convert_to(&mut alpha, core::CV_32F, 1.0 / 255.0, 0.0)
            .map_err(msg)?;
        let mut roi = Mat::roi_mut(&mut self.mat, core::Rect::new(x0, y0, w, h)).map_err(msg)?;
        for r in 0..h {
            for c in 0..w {
                let a = *alpha.at_2d::<f32>(r, c).map_err(msg)? as f64;
                if a <= 0.0 {
                    continue;
                }
                let px = roi.at_2d_mut::<core::Vec3b>(r, c).map_err(msg)?;
                for k in 0..3 {
                    px[k] = (px[k] as f64 * (1.0 - a) + color[k] * a)
                        .round()
                        .clamp(0.0, 255.0) as u8;
                }
            }
        }
        Ok(())
    }
    pub fn polyline(
        &mut self,
        pts: &[Vector2<f64>],
        closed: bool,
        color: [f64; 3],
        thickness: i32,
    ) -> CvResult<()> {
        let v: Vector<Vector<Point>> =
            std::iter::once(pts.iter().map(|p| fixed(*p)).collect()).collect();
        imgproc::polylines(
            &mut self.mat,
            &v,
            closed,
            bgr(color),
            thickness,
            imgproc::LINE_AA,
            SHIFT,
        )
        .map_err(msg)
    }
    pub fn disc(&mut self, c: Vector2<f64>, radius: f64, color: [f64; 3]) -> CvResult<()> {
        let r = (radius * (1 << SHIFT) as f64).round() as i32;
        imgproc::circle(
            &mut self.mat,
            fixed(c),
            r,
            bgr(color),
            -1,
            imgproc::LINE_AA,
            SHIFT,
        )
        .map_err(msg)
    }
    pub fn ellipse(
        &mut self,
        c: Vector2<f64>,
        axes: (f64, f64),
        angle_deg: f64,
        color: [f64; 3],
    ) -> CvResult<()> {
        let s = (1 << SHIFT) as f64;
        let ax = Size::new((axes.0 * s) as i32, (axes.1 * s) as i32);
        imgproc::ellipse(
            &mut self.mat,
            fixed(c),
            ax,
            angle_deg,
            0.0,
            360.0,
            bgr(color),
            -1,
            imgproc::LINE_AA,
            SHIFT,
        )
        .map_err(msg)
    }
    pub fn arrow(
        &mut self,
        a: Vector2<f64>,
        b: Vector2<f64>,
        color: [f64; 3],
        thickness: i32,
    ) -> CvResult<()> {
        imgproc::arrowed_line(
            &mut self.mat,
            fixed(a),
            fixed(b),
            bgr(color),
            thickness,
            imgproc::LINE_AA,
            SHIFT,
            0.25,
        )
        .map_err(msg)
    }
    pub fn text(&mut self, at: Vector2<f64>, text: &str, color: [f64; 3]) -> CvResult<()> {
        imgproc::put_text(
            &mut self.mat,
            text,
            Point::new(at.x as i32, at.y as i32),
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.45,
            bgr(color),
            1,
            imgproc::LINE_AA,
            false,
        )
        .map_err(msg)
    }
    /// Add zero-mean Gaussian luminance noise of σ gray levels (OpenCV's RNG, seeded by the caller).
    pub fn add_noise(&mut self, sigma: f64, seed: i32) -> CvResult<()> {
        core::set_rng_seed(seed).map_err(msg)?;
        // Luminance noise (the same on every channel), as a sensor's dominant noise.
        let mut noise1 = Mat::new_size_with_default(
            self.mat.size().map_err(msg)?,
            core::CV_32FC1,
            Scalar::all(0.0),
        )
        .map_err(msg)?;
        core::randn(&mut noise1, &Scalar::all(0.0), &Scalar::all(sigma)).map_err(msg)?;
        let mut noise = Mat::default();
        imgproc::cvt_color(&noise1, &mut noise, imgproc::COLOR_GRAY2BGR, 0).map_err(msg)?;
        let mut acc = Mat::default();
        self.mat
            .convert_to(&mut acc, core::CV_32FC3, 1.0, 0.0)
            .map_err(msg)?;
        let mut sum = Mat::default();
        core::add(&acc, &noise, &mut sum, &core::no_array(), -1).map_err(msg)?;
        sum.convert_to(&mut self.mat, core::CV_8UC3, 1.0, 0.0)
            .map_err(msg)
    }
}

/// An MJPG AVI writer.
pub struct VideoOut {
    writer: videoio::VideoWriter,
}

impl VideoOut {
    pub fn create(
        path: &Path,
        fps: f64,
        width: i32,
        height: i32,
        quality: i32,
    ) -> CvResult<VideoOut> {
        init();
        let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').map_err(msg)?;
        // OpenCV's own MJPEG encoder takes a quality setting (FFmpeg's writer does not, in
        // OpenCV 4.6); FFmpeg's decoder reads its files.
        let params: Vector<i32> = Vector::from_slice(&[videoio::VIDEOWRITER_PROP_QUALITY, quality]);
        let writer = videoio::VideoWriter::new_with_backend_params(
            path.to_string_lossy().as_ref(),
            videoio::CAP_OPENCV_MJPEG,
            fourcc,
            fps,
            Size::new(width, height),
            &params,
        )
        .map_err(msg)?;
        if !writer.is_opened().map_err(msg)? {
            return Err(format!(
                "cannot open {} for writing an MJPG video",
                path.display()
            ));
        }
        let mut writer = writer;
        writer
            .set(videoio::VIDEOWRITER_PROP_QUALITY, quality as f64)
            .map_err(msg)?;
        Ok(VideoOut { writer })
    }
    pub fn write(&mut self, frame: &Mat) -> CvResult<()> {
        self.writer.write(frame).map_err(msg)
    }
    pub fn finish(mut self) -> CvResult<()> {
        self.writer.release().map_err(msg)
    }
}
