//! OpenCV for drawing: the canvas the overlays, QA frames and check pictures are drawn on
//! (sub-pixel lines, text, PNG).

use super::{init, msg, CvResult};
use nalgebra::Vector2;
use opencv::core::{self, Mat, Point, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};

/// An 8-bit BGR image to draw on, with sub-pixel anti-aliased primitives.
pub struct Canvas {
    pub mat: Mat,
}

pub(super) const SHIFT: i32 = 6;

pub(super) fn fixed(p: Vector2<f64>) -> Point {
    let s = (1 << SHIFT) as f64;
    Point::new((p.x * s).round() as i32, (p.y * s).round() as i32)
}

pub(super) fn bgr(c: [f64; 3]) -> Scalar {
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
    /// A colour canvas of a frame, gray or colour (drawings on a gray frame keep their colour).
    pub fn colour_of(frame: &Mat) -> CvResult<Canvas> {
        init();
        if frame.channels() == 3 {
            return Ok(Canvas::from_frame(frame));
        }
        let mut mat = Mat::default();
        imgproc::cvt_color(frame, &mut mat, imgproc::COLOR_GRAY2BGR, 0).map_err(msg)?;
        Ok(Canvas { mat })
    }
    /// Fill a polygon with exact-area anti-aliasing: rasterised at 8× resolution, then the
    /// coverage is averaged down (INTER_AREA) and blended. (OpenCV's LINE_AA fill grows a
    /// polygon by about half a pixel, which would bias every ground truth.)
    pub fn fill_poly(&mut self, poly: &[Vector2<f64>], color: [f64; 3]) -> CvResult<()> {
        self.fill_layers(&[vec![poly.to_vec()]], color, 1.0)
    }

    /// Blend `color` with `opacity` over the mean coverage of `layers`, each layer the union
    /// of its polygons, rasterised with exact-area anti-aliasing like [`Canvas::fill_poly`].
    /// One layer per instant of an exposure gives motion blur; a layer's polygons (links,
    /// joint housings) are one silhouette, blended once however they overlap.
    pub fn fill_layers(
        &mut self,
        layers: &[Vec<Vec<Vector2<f64>>>],
        color: [f64; 3],
        opacity: f64,
    ) -> CvResult<()> {
        const SS: i32 = 8;
        let (mut lo, mut hi) = (
            Vector2::new(f64::MAX, f64::MAX),
            Vector2::new(f64::MIN, f64::MIN),
        );
        for p in layers.iter().flatten().flatten() {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        if layers.is_empty() || lo.x > hi.x {
            return Ok(());
        }
        let x0 = (lo.x.floor() as i32 - 1).max(0);
        let y0 = (lo.y.floor() as i32 - 1).max(0);
        let x1 = (hi.x.ceil() as i32 + 2).min(self.mat.cols());
        let y1 = (hi.y.ceil() as i32 + 2).min(self.mat.rows());
        let (w, h) = (x1 - x0, y1 - y0);
        if w <= 0 || h <= 0 {
            return Ok(());
        }
        // Pixel centre (i, j) covers [i − ½, i + ½]; at SS× the sub-pixel centres sit at
        // SS·(x − x0 + ½) − ½.
        let s = (1 << SHIFT) as f64;
        let mut alpha =
            Mat::new_rows_cols_with_default(h, w, core::CV_32F, Scalar::all(0.0)).map_err(msg)?;
        for layer in layers {
            let mut big =
                Mat::new_rows_cols_with_default(h * SS, w * SS, core::CV_8UC1, Scalar::all(0.0))
                    .map_err(msg)?;
            let pts: Vector<Vector<Point>> = layer
                .iter()
                .map(|poly| {
                    poly.iter()
                        .map(|p| {
                            let q = (p - Vector2::new(x0 as f64, y0 as f64)
                                + Vector2::new(0.5, 0.5))
                                * SS as f64
                                - Vector2::new(0.5, 0.5);
                            Point::new((q.x * s).round() as i32, (q.y * s).round() as i32)
                        })
                        .collect()
                })
                .collect();
            for one in pts.iter() {
                let single: Vector<Vector<Point>> = std::iter::once(one).collect();
                imgproc::fill_poly(
                    &mut big,
                    &single,
                    Scalar::all(255.0),
                    imgproc::LINE_8,
                    SHIFT,
                    Point::new(0, 0),
                )
                .map_err(msg)?;
            }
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
            let mut cover_f = Mat::default();
            cover
                .convert_to(
                    &mut cover_f,
                    core::CV_32F,
                    opacity / (255.0 * layers.len() as f64),
                    0.0,
                )
                .map_err(msg)?;
            let mut sum = Mat::default();
            core::add(&alpha, &cover_f, &mut sum, &core::no_array(), -1).map_err(msg)?;
            alpha = sum;
        }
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
    /// The canvas encoded as PNG (for stills in reports).
    pub fn png(&self) -> CvResult<Vec<u8>> {
        let mut buf: Vector<u8> = Vector::new();
        imgcodecs::imencode(".png", &self.mat, &mut buf, &Vector::new()).map_err(msg)?;
        Ok(buf.to_vec())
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
