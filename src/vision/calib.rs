//! Pool calibration: reference points with known pixel and world positions, and the
//! homography between the image and the pool plane.
//!
//! File format (TOML), at least 4 points:
//! ```toml
//! units = "m"            # m | cm | mm: the unit of every `world` value
//! [[point]]
//! name = "M1"
//! pixel = [71.95, 422.43] # image column u, row v \[px\]
//! world = [0.12, 0.12]    # pool x, y in `units`
//! ```
//! The homography is OpenCV's `findHomography` (least squares for 4 points, RANSAC from 5 on),
//! estimated world → image, so that its RANSAC threshold is in pixels.

use crate::vision::cv;
use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum CalibError {
    #[error("{}: cannot read the calibration: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    Parse { path: PathBuf, message: String },
    #[error("{}: point `{point}`: {message}", path.display())]
    Point {
        path: PathBuf,
        point: String,
        message: String,
    },
    #[error("{}: {message}", path.display())]
    Degenerate { path: PathBuf, message: String },
    #[error("no calibration found for {}; looked for {}. Pass --calib FILE or put one there; `eeltrack calibrate {} --layout LAYOUT.toml` makes one from the pool's marker layout (a calibration without pixels, e.g. layouts/experiment.layout.toml)", video.display(), tried.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "), video.display())]
    NotFound { video: PathBuf, tried: Vec<PathBuf> },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibFile {
    units: String,
    /// The pool direction towards the image's top (checked against the points).
    #[serde(default)]
    image_up: Option<String>,
    #[serde(default)]
    point: Vec<PointSpec>,
    #[serde(default)]
    pool: Option<PoolSpec>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoolSpec {
    /// Corners of the region the robot can be in, world `units`, in order around it.
    outline: Vec<Vec<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PointSpec {
    name: String,
    pixel: Vec<f64>,
    world: Vec<f64>,
}

/// One reference point, world coordinates in metres.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RefPoint {
    pub name: String,
    pub pixel: [f64; 2],
    pub world_m: [f64; 2],
}

/// A validated calibration with its homographies and their errors.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    pub path: PathBuf,
    pub points: Vec<RefPoint>,
    /// Pool (m) → image (px).
    #[serde(skip)]
    pub image_from_pool: Matrix3<f64>,
    /// Image (px) → pool (m).
    #[serde(skip)]
    pub pool_from_image: Matrix3<f64>,
    /// RMS reprojection error of the reference points in the image \[px\].
    pub reprojection_rms_px: f64,
    /// RMS error of the reference points mapped into the pool \[mm\].
    pub reprojection_rms_mm: f64,
    /// Points RANSAC left out (empty with 4 points or when all agree).
    pub outliers: Vec<String>,
    /// Where the robot can be, pool frame \[m\], in order around it: the file's `[pool]
    /// outline`, or the reference points' convex hull grown by [`HULL_MARGIN_M`].
    pub pool_outline_m: Vec<[f64; 2]>,
    /// `"file"` or `"reference points"`.
    pub outline_source: &'static str,
    /// The clicked points refined to the markers' centres in the video, when that was done.
    pub marker_refinement: Option<MarkerRefinement>,
}

/// The default region reaches this far beyond the reference points' hull \[m\]: markers sit
/// near the walls, and a robot brushing past one is still inside.
pub const HULL_MARGIN_M: f64 = 0.05;

/// What refining the clicked reference points did.
#[derive(Debug, Clone, Serialize)]
pub struct MarkerRefinement {
    /// RMS reprojection error with the clicked pixels \[px\].
    pub clicked_reprojection_rms_px: f64,
    /// Per point: name, shift from the click \[px\] (None: kept as clicked), dark core radius \[px\].
    pub points: Vec<(String, Option<f64>, Option<f64>)>,
}

/// The pool direction that points to the image's top.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageUp {
    PosX,
    NegX,
    PosY,
    NegY,
}

impl ImageUp {
    pub fn parse(s: &str) -> Option<ImageUp> {
        Some(match s.trim() {
            "+x" | "x" => ImageUp::PosX,
            "-x" => ImageUp::NegX,
            "+y" | "y" => ImageUp::PosY,
            "-y" => ImageUp::NegY,
            _ => return None,
        })
    }
    /// A file's `image_up` value, or the message saying what it takes.
    pub fn from_key(s: &str) -> Result<ImageUp, String> {
        ImageUp::parse(s).ok_or_else(|| {
            format!(
                "image_up = \"{s}\": it takes the pool direction towards the image's top, one of \"+x\", \"-x\", \"+y\", \"-y\""
            )
        })
    }
    pub fn as_str(self) -> &'static str {
        match self {
            ImageUp::PosX => "+x",
            ImageUp::NegX => "-x",
            ImageUp::PosY => "+y",
            ImageUp::NegY => "-y",
        }
    }
    pub fn vector(self) -> Vector2<f64> {
        match self {
            ImageUp::PosX => Vector2::new(1.0, 0.0),
            ImageUp::NegX => Vector2::new(-1.0, 0.0),
            ImageUp::PosY => Vector2::new(0.0, 1.0),
            ImageUp::NegY => Vector2::new(0.0, -1.0),
        }
    }
}

/// Whether `p` lies inside the polygon `poly` (even–odd rule).
fn inside_polygon(poly: &[[f64; 2]], p: Vector2<f64>) -> bool {
    let mut inside = false;
    let mut j = poly.len().wrapping_sub(1);
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p.y) != (b[1] > p.y) && p.x < (b[0] - a[0]) * (p.y - a[1]) / (b[1] - a[1]) + a[0]
        {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Metres per unit of a file's `units` (shared by calibration and layout files).
pub fn unit_scale(units: &str) -> Result<f64, String> {
    match units {
        "m" => Ok(1.0),
        "cm" => Ok(0.01),
        "mm" => Ok(0.001),
        other => Err(format!(
            "unknown unit `{other}`; use \"m\", \"cm\" or \"mm\""
        )),
    }
}

/// A file's `[pool] outline` in metres, checked: at least 3 corners of two finite numbers in
/// range (shared by calibration and layout files).
pub fn outline_in_metres(outline: &[Vec<f64>], scale: f64) -> Result<Vec<[f64; 2]>, String> {
    if outline.len() < 3 {
        return Err("[pool] outline needs at least 3 corners".into());
    }
    if let Some((k, c)) = outline.iter().enumerate().find(|(_, c)| c.len() != 2) {
        return Err(format!(
            "[pool] outline corner {} has {} numbers; each corner takes two ([x, y] in `units`)",
            k + 1,
            c.len()
        ));
    }
    if outline
        .iter()
        .flatten()
        .any(|v| !v.is_finite() || v.abs() > crate::limits::MAX_POSITION_M)
    {
        return Err("[pool] outline has a non-finite or out-of-range coordinate".into());
    }
    Ok(outline
        .iter()
        .map(|p| [p[0] * scale, p[1] * scale])
        .collect())
}

/// Apply a homography to a point.
#[inline]
pub fn apply(h: &Matrix3<f64>, p: Vector2<f64>) -> Vector2<f64> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    Vector2::new(q.x / q.z, q.y / q.z)
}

fn cross(o: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    (a - o).perp(&(b - o))
}

/// Convex hull of points (Andrew's monotone chain), counter-clockwise, grown outwards by
/// [`HULL_MARGIN_M`] (each vertex moved along its corner's bisector).
fn grown_hull(pts: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut p: Vec<Vector2<f64>> = pts.iter().map(|q| Vector2::new(q[0], q[1])).collect();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return pts.to_vec();
    }
    let mut hull: Vec<Vector2<f64>> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vector2<f64>>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for q in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], *q) <= 0.0
            {
                hull.pop();
            }
            hull.push(*q);
        }
        hull.pop();
    }
    let n = hull.len();
    (0..n)
        .map(|i| {
            let (a, b, c) = (hull[(i + n - 1) % n], hull[i], hull[(i + 1) % n]);
            let out = |e: Vector2<f64>| Vector2::new(e.y, -e.x).normalize();
            let bis = out(b - a) + out(c - b);
            let k = bis.norm_squared();
            let g = if k > 1e-12 {
                b + bis * (2.0 * HULL_MARGIN_M / k)
            } else {
                b
            };
            [g.x, g.y]
        })
        .collect()
}

impl Calibration {
    /// Find the calibration of `video`: `explicit`, else `<stem>.calib.toml`, else `calib.toml`
    /// beside the video.
    pub fn locate(video: &Path, explicit: Option<&Path>) -> Result<PathBuf, CalibError> {
        if let Some(p) = explicit {
            return Ok(p.to_path_buf());
        }
        let dir = video.parent().unwrap_or(Path::new("."));
        let stem = video
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tried = vec![
            dir.join(format!("{stem}.calib.toml")),
            dir.join("calib.toml"),
        ];
        tried
            .iter()
            .find(|p| p.is_file())
            .cloned()
            .ok_or(CalibError::NotFound {
                video: video.to_path_buf(),
                tried,
            })
    }

    pub fn load(path: &Path) -> Result<Calibration, CalibError> {
        let text = std::fs::read_to_string(path).map_err(|e| CalibError::Io {
            path: path.to_path_buf(),
            source: e,
        })?;
        Calibration::from_toml(&text, path)
    }

    pub fn from_toml(text: &str, path: &Path) -> Result<Calibration, CalibError> {
        let file: CalibFile = toml::from_str(text).map_err(|e| CalibError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let parse_err = |message: String| CalibError::Parse {
            path: path.to_path_buf(),
            message,
        };
        let scale = unit_scale(&file.units).map_err(parse_err)?;
        let mut points: Vec<RefPoint> = Vec::with_capacity(file.point.len());
        for p in file.point {
            for (what, v) in [("pixel", &p.pixel), ("world", &p.world)] {
                if v.len() != 2 {
                    return Err(CalibError::Point {
                        path: path.to_path_buf(),
                        point: p.name.clone(),
                        message: format!(
                            "`{what}` has {} numbers; it takes two ({})",
                            v.len(),
                            if what == "pixel" {
                                "[u, v] in px"
                            } else {
                                "[x, y] in `units`"
                            }
                        ),
                    });
                }
            }
            points.push(RefPoint {
                name: p.name,
                pixel: [p.pixel[0], p.pixel[1]],
                world_m: [p.world[0] * scale, p.world[1] * scale],
            });
        }
        let mut c = Calibration::from_points(points, path)?;
        if let Some(up) = &file.image_up {
            let dir = ImageUp::from_key(up).map_err(parse_err)?;
            c.check_image_up(dir)?;
        }
        if let Some(pool) = file.pool {
            let outline = outline_in_metres(&pool.outline, scale).map_err(parse_err)?;
            // The region must meet the reference points' hull (grown by its margin): an
            // outline away from every point is a unit or sign error, not a pool (it used to
            // end minutes later in "no blob").
            let hull = &c.pool_outline_m;
            let v = |p: &[f64; 2]| Vector2::new(p[0], p[1]);
            let meets = outline.iter().any(|p| inside_polygon(hull, v(p)))
                || hull.iter().any(|p| inside_polygon(&outline, v(p)))
                || c.points
                    .iter()
                    .any(|p| inside_polygon(&outline, v(&p.world_m)));
            if !meets {
                return Err(CalibError::Parse {
                    path: path.to_path_buf(),
                    message: "[pool] outline lies away from every reference point (the region the robot can be in would hold no part of the calibrated pool); check its coordinates, their order and `units`".into(),
                });
            }
            c.pool_outline_m = outline;
            c.outline_source = "file";
        }
        Ok(c)
    }

    /// Validate the points and estimate the homography.
    pub fn from_points(points: Vec<RefPoint>, path: &Path) -> Result<Calibration, CalibError> {
        let point_err = |p: &RefPoint, message: String| CalibError::Point {
            path: path.to_path_buf(),
            point: p.name.clone(),
            message,
        };
        if points.len() < 4 {
            return Err(CalibError::Degenerate {
                path: path.to_path_buf(),
                message: format!(
                    "needs at least 4 reference points for a homography, found {}",
                    points.len()
                ),
            });
        }
        if points.len() > crate::limits::MAX_CALIB_POINTS {
            return Err(CalibError::Degenerate {
                path: path.to_path_buf(),
                message: format!(
                    "{} reference points: a calibration takes at most {} (a dozen well spread markers are plenty)",
                    points.len(),
                    crate::limits::MAX_CALIB_POINTS
                ),
            });
        }
        for p in &points {
            if p.pixel.iter().chain(&p.world_m).any(|v| !v.is_finite()) {
                return Err(point_err(
                    p,
                    "has a non-finite coordinate (NaN or infinity)".into(),
                ));
            }
            if p.world_m
                .iter()
                .any(|v| v.abs() > crate::limits::MAX_POSITION_M)
                || p.pixel.iter().any(|v| v.abs() > 1e6)
            {
                return Err(point_err(
                    p,
                    format!(
                        "world {:?} m or pixel {:?} px is out of range (|world| ≤ {} m, |pixel| ≤ 1e6 px); check the units",
                        p.world_m,
                        p.pixel,
                        crate::limits::MAX_POSITION_M
                    ),
                ));
            }
        }
        let px = |p: &RefPoint| Vector2::new(p.pixel[0], p.pixel[1]);
        let wd = |p: &RefPoint| Vector2::new(p.world_m[0], p.world_m[1]);
        for (i, a) in points.iter().enumerate() {
            for b in &points[..i] {
                if a.name == b.name {
                    return Err(point_err(a, "the name is used twice".into()));
                }
                if (px(a) - px(b)).norm() < 1e-6 {
                    return Err(point_err(
                        a,
                        format!("duplicates the pixel of `{}`", b.name),
                    ));
                }
                if (wd(a) - wd(b)).norm() < 1e-9 {
                    return Err(point_err(
                        a,
                        format!("duplicates the world position of `{}`", b.name),
                    ));
                }
            }
        }
        // Degenerate geometry: all collinear, or (with exactly 4) any three collinear.
        let collinear = |a: Vector2<f64>, b: Vector2<f64>, c: Vector2<f64>, scale: f64| {
            cross(a, b, c).abs() < 1e-6 * scale * scale
        };
        // The diagonal of the bounding box: within √2 of the largest distance, in linear time.
        let extent = |f: &dyn Fn(&RefPoint) -> Vector2<f64>| {
            let (mut lo, mut hi) = (f(&points[0]), f(&points[0]));
            for p in &points {
                lo = lo.inf(&f(p));
                hi = hi.sup(&f(p));
            }
            (hi - lo).norm()
        };
        let (sw, sp) = (extent(&wd), extent(&px));
        let n = points.len();
        let mut all_collinear = true;
        if n == 4 {
            for i in 0..n {
                for j in i + 1..n {
                    for k in j + 1..n {
                        let (a, b, c) = (&points[i], &points[j], &points[k]);
                        if collinear(wd(a), wd(b), wd(c), sw) || collinear(px(a), px(b), px(c), sp)
                        {
                            return Err(point_err(
                                c,
                                format!(
                                    "is collinear with `{}` and `{}`: 4 points need no three on a line",
                                    a.name, b.name
                                ),
                            ));
                        }
                    }
                }
            }
            all_collinear = false;
        } else {
            // Collinear unless some point leaves the line through the first point and the
            // point farthest from it (linear in the number of points).
            let a = &points[0];
            let far = |f: &dyn Fn(&RefPoint) -> Vector2<f64>| {
                points
                    .iter()
                    .max_by(|p, q| (f(p) - f(a)).norm().total_cmp(&(f(q) - f(a)).norm()))
                    .unwrap_or(a)
            };
            let (bw, bp) = (far(&wd), far(&px));
            for c in &points {
                if !collinear(wd(a), wd(bw), wd(c), sw) && !collinear(px(a), px(bp), px(c), sp) {
                    all_collinear = false;
                    break;
                }
            }
        }
        if all_collinear {
            return Err(CalibError::Degenerate {
                path: path.to_path_buf(),
                message: "all reference points lie on one line".into(),
            });
        }
        let world: Vec<[f64; 2]> = points.iter().map(|p| p.world_m).collect();
        let pixel: Vec<[f64; 2]> = points.iter().map(|p| p.pixel).collect();
        let (h, inliers) = cv::find_homography(&world, &pixel, n >= 5, 2.0).map_err(|m| {
            CalibError::Degenerate {
                path: path.to_path_buf(),
                message: format!("no homography: {m}"),
            }
        })?;
        let inv = h.try_inverse().ok_or_else(|| CalibError::Degenerate {
            path: path.to_path_buf(),
            message: "the homography is singular".into(),
        })?;
        let (mut e_px, mut e_m, mut count) = (0.0, 0.0, 0usize);
        let mut outliers = Vec::new();
        for (p, &inl) in points.iter().zip(&inliers) {
            if !inl {
                outliers.push(p.name.clone());
                continue;
            }
            e_px += (apply(&h, wd(p)) - px(p)).norm_squared();
            e_m += (apply(&inv, px(p)) - wd(p)).norm_squared();
            count += 1;
        }
        if count < 4 {
            return Err(CalibError::Degenerate {
                path: path.to_path_buf(),
                message: format!(
                    "only {count} points agree with one homography; check the points {outliers:?}"
                ),
            });
        }
        Ok(Calibration {
            path: path.to_path_buf(),
            image_from_pool: h,
            pool_from_image: inv,
            reprojection_rms_px: (e_px / count as f64).sqrt(),
            reprojection_rms_mm: 1000.0 * (e_m / count as f64).sqrt(),
            outliers,
            pool_outline_m: grown_hull(&points.iter().map(|p| p.world_m).collect::<Vec<_>>()),
            outline_source: "reference points",
            marker_refinement: None,
            points,
        })
    }

    /// The calibration fits a camera above the pool that sees this `width`×`height` image:
    /// every reference point is inside the image, the homography's horizon crosses neither
    /// the image nor the pool region (one orientation everywhere, no fold), and the pool is
    /// not mirrored (seen from above, the pool's x axis turns to its y axis clockwise in an
    /// image whose rows grow downwards: the Jacobian of image → pool has a negative
    /// determinant).
    pub fn check_image(&self, width: i32, height: i32) -> Result<(), CalibError> {
        let err = |message: String| CalibError::Degenerate {
            path: self.path.clone(),
            message,
        };
        let (w, h) = (width as f64, height as f64);
        let (mx, my) = (0.05 * w, 0.05 * h);
        for p in &self.points {
            let [u, v] = p.pixel;
            if u < -mx || u > w + mx || v < -my || v > h + my {
                return Err(CalibError::Point {
                    path: self.path.clone(),
                    point: p.name.clone(),
                    message: format!(
                        "pixel ({u:.1}, {v:.1}) lies outside the {width}×{height} image; check the points' pixel columns and rows (and that this is the calibration of this video)"
                    ),
                });
            }
        }
        // The third homogeneous coordinate keeps one sign over a convex region iff the
        // horizon (where it is 0) misses it: check the image's corners and the region's.
        let wz = |m: &Matrix3<f64>, p: Vector2<f64>| (m * Vector3::new(p.x, p.y, 1.0)).z;
        let corners = [
            Vector2::new(0.0, 0.0),
            Vector2::new(w, 0.0),
            Vector2::new(w, h),
            Vector2::new(0.0, h),
        ];
        let s0 = wz(&self.pool_from_image, corners[0]).signum();
        if corners
            .iter()
            .any(|&c| wz(&self.pool_from_image, c).signum() != s0)
        {
            return Err(err(
                "the homography's horizon crosses the image (a bow-tie: some points are given in another order or belong to another camera); check the points' pixels and world positions".into(),
            ));
        }
        let r0 = self.pool_outline_m.first().map_or(1.0, |p| {
            wz(&self.image_from_pool, Vector2::new(p[0], p[1])).signum()
        });
        if self
            .pool_outline_m
            .iter()
            .any(|p| wz(&self.image_from_pool, Vector2::new(p[0], p[1])).signum() != r0)
        {
            return Err(err(
                "the homography's horizon crosses the pool region: parts of the pool would be seen behind the camera; check the points and the [pool] outline".into(),
            ));
        }
        // Orientation at the image centre (the same everywhere, the horizon missing the image).
        let c = Vector2::new(0.5 * w, 0.5 * h);
        let d = 1e-3 * w.max(h).max(1.0);
        let p0 = self.pool_from_pixel(c.x, c.y);
        let pu = self.pool_from_pixel(c.x + d, c.y) - p0;
        let pv = self.pool_from_pixel(c.x, c.y + d) - p0;
        if pu.perp(&pv) > 0.0 {
            return Err(err(
                "the calibration is mirrored: a camera above the pool sees its x axis turn to its y axis clockwise, this one counter-clockwise; one world axis is flipped (e.g. x measured from the other wall): check the world coordinates".into(),
            ));
        }
        Ok(())
    }

    /// The file's `image_up` agrees with its points: at the points' centre, the pool direction
    /// `up` points into the image's upper half (a swapped pair of points, or a layout
    /// copied from another camera mount, fails here).
    pub fn check_image_up(&self, up: ImageUp) -> Result<(), CalibError> {
        let n = self.points.len() as f64;
        let c = self
            .points
            .iter()
            .map(|p| Vector2::new(p.world_m[0], p.world_m[1]))
            .sum::<Vector2<f64>>()
            / n;
        let d = self.pixel_from_pool(c + 1e-3 * up.vector()) - self.pixel_from_pool(c);
        if d.y >= 0.0 {
            return Err(CalibError::Degenerate {
                path: self.path.clone(),
                message: format!(
                    "image_up = \"{}\" says the pool's {} points towards the image's top, but the points put it towards the bottom; check the points' pixels (a swapped pair?) or image_up",
                    up.as_str(),
                    up.as_str()
                ),
            });
        }
        Ok(())
    }

    /// Whether a pool position lies inside the region the robot can be in.
    pub fn in_region(&self, p: Vector2<f64>) -> bool {
        inside_polygon(&self.pool_outline_m, p)
    }

    /// The region the robot can be in, as an image polygon \[px\].
    pub fn region_px(&self) -> Vec<Vector2<f64>> {
        self.pool_outline_m
            .iter()
            .map(|p| self.pixel_from_pool(Vector2::new(p[0], p[1])))
            .collect()
    }

    /// The reference markers in the image \[px\], each with the radius to mask around it \[px\]
    /// when the refinement measured the marker (twice its dark core, which covers a light
    /// ring around it, plus 2 px).
    pub fn markers_px(&self) -> Vec<(Vector2<f64>, Option<f64>)> {
        let radii = self.marker_refinement.as_ref().map(|r| &r.points);
        self.points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let r = radii
                    .and_then(|v| v.get(i))
                    .and_then(|q| q.2)
                    .map(|r| 2.0 * r + 2.0);
                (Vector2::new(p.pixel[0], p.pixel[1]), r)
            })
            .collect()
    }

    /// The calibration with every clicked point moved to the centre of the dark marker under
    /// it in `gray` (when one is found within 2 px of the click), if that makes the points
    /// agree better with one homography; otherwise this calibration, with the markers' sizes.
    pub fn with_refined_markers(&self, gray: &opencv::core::Mat) -> Calibration {
        let mut moved = self.points.clone();
        let mut report = Vec::new();
        for p in moved.iter_mut() {
            let click = Vector2::new(p.pixel[0], p.pixel[1]);
            let found = cv::refine_marker(gray, click, 14, cv::CLICK_WEIGHT_TOP)
                .ok()
                .flatten();
            match found {
                Some((c, r)) if (c - click).norm() <= 2.0 => {
                    report.push((p.name.clone(), Some((c - click).norm()), Some(r)));
                    p.pixel = [c.x, c.y];
                }
                other => report.push((p.name.clone(), None, other.map(|o| o.1))),
            }
        }
        let refined = Calibration::from_points(moved, &self.path)
            .ok()
            .filter(|c| c.reprojection_rms_px <= self.reprojection_rms_px);
        let mut out = match refined {
            Some(mut c) => {
                c.pool_outline_m = self.pool_outline_m.clone();
                c.outline_source = self.outline_source;
                c
            }
            None => {
                for r in report.iter_mut() {
                    r.1 = None;
                }
                self.clone()
            }
        };
        out.marker_refinement = Some(MarkerRefinement {
            clicked_reprojection_rms_px: self.reprojection_rms_px,
            points: report,
        });
        out
    }

    /// Write a calibration file for these points (metres).
    pub fn to_toml(points: &[RefPoint]) -> String {
        let mut s = String::from(
            "# Pool reference points: pixel = [u, v] (px), world = [x, y] (m)\nunits = \"m\"\n",
        );
        for p in points {
            s.push_str(&format!(
                "\n[[point]]\nname = \"{}\"\npixel = [{:.3}, {:.3}]\nworld = [{:.4}, {:.4}]\n",
                p.name, p.pixel[0], p.pixel[1], p.world_m[0], p.world_m[1]
            ));
        }
        s
    }

    pub fn pool_from_pixel(&self, u: f64, v: f64) -> Vector2<f64> {
        apply(&self.pool_from_image, Vector2::new(u, v))
    }
    pub fn pixel_from_pool(&self, p: Vector2<f64>) -> Vector2<f64> {
        apply(&self.image_from_pool, p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene_calibration() -> Calibration {
        let text = crate::vision::render::Scene::default()
            .calibration_toml()
            .unwrap();
        Calibration::from_toml(&text, Path::new("scene.calib.toml")).unwrap()
    }

    #[test]
    fn the_region_holds_the_pool_and_nothing_beyond_its_margin() {
        let c = scene_calibration();
        assert!(c.in_region(Vector2::new(1.5, 1.0)));
        assert!(c.in_region(Vector2::new(0.1, 0.1)));
        assert!(!c.in_region(Vector2::new(-0.5, 1.0)));
        assert!(!c.in_region(Vector2::new(1.5, 2.5)));
        assert!(!c.in_region(Vector2::new(72.6, -51.2)));
    }

    #[test]
    fn a_camera_above_the_pool_passes_the_image_checks_and_its_mirror_does_not() {
        let c = scene_calibration();
        c.check_image(640, 480).unwrap();
        let mirrored: Vec<RefPoint> = c
            .points
            .iter()
            .map(|p| RefPoint {
                world_m: [p.world_m[0], 2.0 - p.world_m[1]],
                ..p.clone()
            })
            .collect();
        let m = Calibration::from_points(mirrored, Path::new("m.toml")).unwrap();
        let e = m.check_image(640, 480).unwrap_err().to_string();
        assert!(e.contains("mirrored"), "{e}");
        // A smaller image than the one the points were clicked in.
        let e = c.check_image(320, 240).unwrap_err().to_string();
        assert!(e.contains("outside the 320×240 image"), "{e}");
    }
}
