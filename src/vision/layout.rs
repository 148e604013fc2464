//! A pool's marker layout (a calibration file without pixels) and its match to the markers
//! found in a video: which found marker is which layout point.
//!
//! File format (TOML): a calibration file whose `pixel` lines are deleted is a layout.
//! ```toml
//! units = "m"           # m | cm | mm: the unit of every `world` value
//! image_up = "+y"       # optional: the pool direction towards the image's top (+x, -x, +y, -y)
//! [[point]]
//! name = "M1"
//! world = [0.12, 0.12]  # pool x, y in `units`
//! [pool]                # optional, copied into the calibration
//! outline = [[0, 0], [3, 0], [3, 2], [0, 2]]
//! ```
//!
//! The match: every 4 well-spread layout points against every 4 found markers whose triangles
//! turn the way a camera above the pool turns them (not mirrored) fix a homography; the layout
//! projected by it counts the markers it lands on (RANSAC over all such samples, exhaustive
//! because they are few); the best assignments are refitted by least squares over their
//! markers until they stop changing. Invariant: an assignment is returned only when at least
//! five layout points (or every matched point hinted by the user) agree with one
//! orientation-preserving homography, and no other assignment agrees as well — unless the
//! layout's `image_up` (default `+y`) singles one out, which the result then says.

use crate::vision::calib::{apply, outline_in_metres, unit_scale};
use crate::vision::cv;
use nalgebra::{Matrix3, SMatrix, SVector, Vector2};
use serde::Deserialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum LayoutError {
    #[error("{}: cannot read the layout: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    Parse { path: PathBuf, message: String },
}

pub use crate::vision::calib::ImageUp;

/// One marker of the layout, world position in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct LayoutPoint {
    pub name: String,
    pub world_m: [f64; 2],
}

/// A validated layout.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    pub path: PathBuf,
    pub points: Vec<LayoutPoint>,
    /// The `[pool] outline` in metres, when the layout has one.
    pub outline_m: Option<Vec<[f64; 2]>>,
    /// The file's `image_up`, when it says.
    pub image_up: Option<ImageUp>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LayoutFile {
    units: String,
    #[serde(default)]
    image_up: Option<String>,
    #[serde(default)]
    point: Vec<LayoutPointSpec>,
    #[serde(default)]
    pool: Option<PoolSpec>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LayoutPointSpec {
    name: String,
    world: Vec<f64>,
    /// A calibration is a layout too: its pixels are ignored.
    #[serde(default)]
    #[allow(dead_code)]
    pixel: Option<Vec<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoolSpec {
    outline: Vec<Vec<f64>>,
}

impl Layout {
    pub fn load(path: &Path) -> Result<Layout, LayoutError> {
        if let Ok(m) = std::fs::metadata(path) {
            if !m.is_file() {
                return Err(LayoutError::Parse {
                    path: path.to_path_buf(),
                    message: "is not a regular file (a folder, fifo or device); give the layout's TOML file".into(),
                });
            }
        }
        let text = std::fs::read_to_string(path).map_err(|source| LayoutError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Layout::from_toml(&text, path)
    }

    pub fn from_toml(text: &str, path: &Path) -> Result<Layout, LayoutError> {
        let err = |message: String| LayoutError::Parse {
            path: path.to_path_buf(),
            message,
        };
        let file: LayoutFile = toml::from_str(text).map_err(|e| err(e.to_string()))?;
        let scale = unit_scale(&file.units).map_err(err)?;
        let image_up = file
            .image_up
            .as_deref()
            .map(ImageUp::from_key)
            .transpose()
            .map_err(err)?;
        let mut points: Vec<LayoutPoint> = Vec::new();
        for p in file.point {
            if p.world.len() != 2 {
                return Err(err(format!(
                    "point `{}`: `world` has {} numbers; it takes two ([x, y] in `units`)",
                    p.name,
                    p.world.len()
                )));
            }
            let w = [p.world[0] * scale, p.world[1] * scale];
            if w.iter()
                .any(|v| !v.is_finite() || v.abs() > crate::limits::MAX_POSITION_M)
            {
                return Err(err(format!(
                    "point `{}`: world {:?} is not finite or out of range",
                    p.name, p.world
                )));
            }
            if p.name.trim().is_empty() || p.name.chars().any(char::is_control) {
                return Err(err(format!(
                    "point {:?}: a marker's name must be non-empty and printable",
                    p.name
                )));
            }
            if let Some(q) = points.iter().find(|q| q.name == p.name) {
                return Err(err(format!("point `{}`: the name is used twice", q.name)));
            }
            if let Some(q) = points
                .iter()
                .find(|q| (q.world_m[0] - w[0]).hypot(q.world_m[1] - w[1]) < 1e-9)
            {
                return Err(err(format!(
                    "point `{}`: duplicates the world position of `{}`",
                    p.name, q.name
                )));
            }
            points.push(LayoutPoint {
                name: p.name,
                world_m: w,
            });
        }
        if points.len() < 4 {
            return Err(err(format!(
                "a layout needs at least 4 markers (5 for a calibration that checks itself), found {}",
                points.len()
            )));
        }
        if points.len() > crate::limits::MAX_CALIB_POINTS {
            return Err(err(format!(
                "{} markers: a layout takes at most {}",
                points.len(),
                crate::limits::MAX_CALIB_POINTS
            )));
        }
        let outline_m = file
            .pool
            .map(|pool| outline_in_metres(&pool.outline, scale))
            .transpose()
            .map_err(err)?;
        let layout = Layout {
            path: path.to_path_buf(),
            points,
            outline_m,
            image_up,
        };
        if layout.quadruples().is_empty() {
            return Err(err(
                "the markers lie (nearly) on one line: no four of them fix a homography".into(),
            ));
        }
        Ok(layout)
    }

    fn world(&self, i: usize) -> Vector2<f64> {
        Vector2::new(self.points[i].world_m[0], self.points[i].world_m[1])
    }

    /// Four-point samples of the layout, best spread first: every 4-subset whose smallest
    /// triangle is at least 2 % of the layout's largest, at most [`MAX_SAMPLES`].
    fn quadruples(&self) -> Vec<[usize; 4]> {
        // At most MAX_LAYOUT_FOR_SAMPLES markers, spread over the layout (farthest-point
        // order from the first), so that a large grid is not sampled along one row.
        let mut pick: Vec<usize> = vec![0];
        let mut dist: Vec<f64> = (0..self.points.len())
            .map(|i| (self.world(i) - self.world(0)).norm())
            .collect();
        while pick.len() < self.points.len().min(MAX_LAYOUT_FOR_SAMPLES) {
            let Some((far, _)) = dist.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)) else {
                break;
            };
            pick.push(far);
            for (i, d) in dist.iter_mut().enumerate() {
                *d = d.min((self.world(i) - self.world(far)).norm());
            }
        }
        pick.sort_unstable();
        pick.dedup();
        let n = pick.len();
        let tri = |a: usize, b: usize, c: usize| {
            cross(
                self.world(pick[a]),
                self.world(pick[b]),
                self.world(pick[c]),
            )
            .abs()
        };
        let mut largest = 0.0f64;
        for a in 0..n {
            for b in a + 1..n {
                for c in b + 1..n {
                    largest = largest.max(tri(a, b, c));
                }
            }
        }
        let mut out: Vec<([usize; 4], f64)> = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                for c in b + 1..n {
                    for d in c + 1..n {
                        let s = tri(a, b, c)
                            .min(tri(a, b, d))
                            .min(tri(a, c, d))
                            .min(tri(b, c, d));
                        if s >= 0.02 * largest && largest > 0.0 {
                            out.push(([pick[a], pick[b], pick[c], pick[d]], s));
                        }
                    }
                }
            }
        }
        out.sort_by(|x, y| y.1.total_cmp(&x.1));
        out.truncate(MAX_SAMPLES);
        out.into_iter().map(|q| q.0).collect()
    }
}

/// Layout samples tried (each against every ordered 4 of the found markers).
pub const MAX_SAMPLES: usize = 60;
/// An assignment is evidence when fewer than this many as good are expected by chance.
pub const MAX_CHANCE_FITS: f64 = 0.01;
/// Assignments refined at most.
const MAX_REFINED: usize = 2000;
/// The largest ratio of a camera's stretch of the pool along one direction to another (at
/// the layout's centre): 5 is a view 78° from the vertical.
pub const MAX_STRETCH: f64 = 5.0;
/// Samples are drawn from the layout's first this many markers.
const MAX_LAYOUT_FOR_SAMPLES: usize = 16;
/// Found markers considered (the largest first).
pub const MAX_CANDIDATES: usize = 24;

fn cross(o: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    (a - o).perp(&(b - o))
}

/// A found marker offered to the match: its pixel, and the layout point it is reserved for
/// when it comes from a user's hint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Offered {
    pub px: Vector2<f64>,
    pub hint_for: Option<usize>,
}

/// A layout point matched to a found marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pair {
    pub layout: usize,
    pub offered: usize,
}

/// One assignment with its least-squares homography.
#[derive(Debug, Clone)]
pub struct Assignment {
    pub pairs: Vec<Pair>,
    /// Image (px) ← pool (m).
    pub image_from_pool: Matrix3<f64>,
    /// RMS distance of the matched markers from the layout's projection \[px\].
    pub rms_px: f64,
    /// The largest of those distances \[px\].
    pub max_residual_px: f64,
}

/// What the match found.
#[derive(Debug, Clone)]
pub struct Matched {
    pub assignment: Assignment,
    /// Other assignments that fit as well, which `image_up` set aside (their count), and the
    /// direction used.
    pub symmetric_alternatives: usize,
    pub image_up_used: Option<ImageUp>,
    /// Whether `image_up` was the default rather than the layout's.
    pub image_up_default: bool,
    /// What the user should know although the match decided (e.g. the default `image_up`
    /// contradicted).
    pub warnings: Vec<String>,
    /// The evidence: the expected number of chance assignments as good (a-contrario NFA).
    pub chance_fits: f64,
}

/// Why no calibration can be made.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MatchError {
    #[error("{0}")]
    TooFew(String),
    #[error("{0}")]
    Mirrored(String),
    #[error("{0}")]
    Ambiguous(String),
}

/// Homography dst ← src from exactly 4 pairs (h₃₃ = 1), `None` when degenerate.
fn homography4(src: &[Vector2<f64>; 4], dst: &[Vector2<f64>; 4]) -> Option<Matrix3<f64>> {
    // Normalise both sides (centroid at 0, mean distance √2) for conditioning.
    let norm = |p: &[Vector2<f64>; 4]| {
        let c = p.iter().sum::<Vector2<f64>>() / 4.0;
        let d = p.iter().map(|q| (q - c).norm()).sum::<f64>() / 4.0;
        let s = if d > 0.0 {
            std::f64::consts::SQRT_2 / d
        } else {
            1.0
        };
        Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0)
    };
    let (ts, td) = (norm(src), norm(dst));
    let mut a = SMatrix::<f64, 8, 8>::zeros();
    let mut b = SVector::<f64, 8>::zeros();
    for k in 0..4 {
        let s = apply(&ts, src[k]);
        let d = apply(&td, dst[k]);
        let (x, y, u, v) = (s.x, s.y, d.x, d.y);
        let r = 2 * k;
        a.row_mut(r)
            .copy_from_slice(&[x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y]);
        a.row_mut(r + 1)
            .copy_from_slice(&[0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y]);
        b[r] = u;
        b[r + 1] = v;
    }
    let h = a.lu().solve(&b)?;
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0);
    let out = td.try_inverse()? * hn * ts;
    out.iter().all(|v| v.is_finite()).then_some(out)
}

/// The third homogeneous coordinate of `h` at `p`.
fn depth(h: &Matrix3<f64>, p: Vector2<f64>) -> f64 {
    h[(2, 0)] * p.x + h[(2, 1)] * p.y + h[(2, 2)]
}

struct Search<'a> {
    layout: &'a Layout,
    offered: &'a [Offered],
    /// Image orientation of a layout triangle: −1 for a camera above the pool (rows grow
    /// downwards), +1 for its mirror.
    turn: f64,
    /// Homographies tried (for the chance of a fit as good as the best).
    tried: std::cell::Cell<usize>,
}

impl Search<'_> {
    fn may_pair(&self, l: usize, o: usize) -> bool {
        match self.offered[o].hint_for {
            Some(h) => h == l,
            None => !self.offered.iter().any(|q| q.hint_for == Some(l)),
        }
    }

    /// The layout projected by `h`, each point matched to the nearest offered marker within
    /// the tolerance (one-to-one, the nearer claim winning), `None` for a projection that
    /// folds the layout or crowds two markers into one.
    fn score(&self, h: &Matrix3<f64>, tol_scale: f64) -> Option<(Vec<Pair>, f64)> {
        let n = self.layout.points.len();
        let w0 = depth(h, self.layout.world(0));
        let mut proj = Vec::with_capacity(n);
        for i in 0..n {
            let w = self.layout.world(i);
            if depth(h, w) * w0 <= 0.0 {
                return None;
            }
            proj.push(apply(h, w));
        }
        let mut spacing = f64::INFINITY;
        for i in 0..n {
            for j in 0..i {
                spacing = spacing.min((proj[i] - proj[j]).norm());
            }
        }
        if spacing < 4.0 {
            return None;
        }
        let tol = (tol_scale * spacing).max(2.0).min(0.25 * spacing);
        let mut claims: Vec<(usize, usize, f64)> = Vec::new();
        for (i, p) in proj.iter().enumerate() {
            let best = (0..self.offered.len())
                .filter(|&o| self.may_pair(i, o))
                .map(|o| (o, (self.offered[o].px - p).norm()))
                .filter(|x| x.1 <= tol)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((o, d)) = best {
                claims.push((i, o, d));
            }
        }
        claims.sort_by(|a, b| a.2.total_cmp(&b.2));
        let mut taken = vec![false; self.offered.len()];
        let mut pairs = Vec::new();
        let mut ss = 0.0;
        for (i, o, d) in claims {
            if !taken[o] {
                taken[o] = true;
                pairs.push(Pair {
                    layout: i,
                    offered: o,
                });
                ss += d * d;
            }
        }
        // Every hinted point must be matched to its hint.
        for (o, q) in self.offered.iter().enumerate() {
            if q.hint_for.is_some() && !taken[o] {
                return None;
            }
        }
        pairs.sort_by_key(|p| p.layout);
        Some((pairs, ss))
    }

    /// Least-squares homography over the pairs (OpenCV), rescored, until the pairs stop
    /// changing.
    fn refine(&self, mut pairs: Vec<Pair>) -> Option<Assignment> {
        let mut last: Option<Assignment> = None;
        for _ in 0..5 {
            if pairs.len() < 4 {
                return last;
            }
            let a = self.fit(pairs.clone())?;
            let (next, _) = self.score(&a.image_from_pool, 0.04)?;
            let stable = next == pairs;
            last = Some(a);
            if stable || next.len() < pairs.len() {
                break;
            }
            pairs = next;
        }
        let a = last?;
        // The sample's tolerance (4 % of the spacing) finds the markers; the fit decides
        // which agree: a marker further from the least-squares homography than 4 robust σ
        // (and 1 px) is none of the layout's (a wrong layout value, a look-alike blob).
        let res: Vec<f64> = a
            .pairs
            .iter()
            .map(|p| {
                (apply(&a.image_from_pool, self.layout.world(p.layout))
                    - self.offered[p.offered].px)
                    .norm()
            })
            .collect();
        let mut sorted = res.clone();
        sorted.sort_by(f64::total_cmp);
        let sigma = 1.4826 * sorted[sorted.len() / 2];
        let bound = (4.0 * sigma).max(1.0);
        let kept: Vec<Pair> = a
            .pairs
            .iter()
            .zip(&res)
            .filter(|(p, r)| **r <= bound || self.offered[p.offered].hint_for.is_some())
            .map(|(p, _)| *p)
            .collect();
        if kept.len() < 4 {
            return None;
        }
        self.fit(kept)
    }

    /// The least-squares homography over `pairs` and its residuals.
    fn fit(&self, pairs: Vec<Pair>) -> Option<Assignment> {
        let src: Vec<[f64; 2]> = pairs
            .iter()
            .map(|p| self.layout.points[p.layout].world_m)
            .collect();
        let dst: Vec<[f64; 2]> = pairs
            .iter()
            .map(|p| [self.offered[p.offered].px.x, self.offered[p.offered].px.y])
            .collect();
        let (h, _) = cv::find_homography(&src, &dst, false, 1.0).ok()?;
        let res: Vec<f64> = pairs
            .iter()
            .map(|p| (apply(&h, self.layout.world(p.layout)) - self.offered[p.offered].px).norm())
            .collect();
        let rms = (res.iter().map(|r| r * r).sum::<f64>() / res.len() as f64).sqrt();
        Some(Assignment {
            max_residual_px: res.iter().copied().fold(0.0, f64::max),
            pairs,
            image_from_pool: h,
            rms_px: rms,
        })
    }

    /// A camera above the pool, not one looking along it: at the layout's centre the image's
    /// stretch along any direction is within [`MAX_STRETCH`] of its stretch across it (a
    /// camera tilted 78° from the vertical). Homographies that crush the layout into a sliver,
    /// where any few blobs fit, fail here.
    fn camera_like(&self, h: &Matrix3<f64>) -> bool {
        let n = self.layout.points.len();
        let c = (0..n).map(|i| self.layout.world(i)).sum::<Vector2<f64>>() / n as f64;
        let d = 1e-3;
        let p0 = apply(h, c);
        let ju = (apply(h, c + Vector2::new(d, 0.0)) - p0) / d;
        let jv = (apply(h, c + Vector2::new(0.0, d)) - p0) / d;
        let j = nalgebra::Matrix2::from_columns(&[ju, jv]);
        let sv = j.singular_values();
        let (hi, lo) = (sv.max(), sv.min());
        lo > 0.0 && hi / lo <= MAX_STRETCH
    }

    /// Every distinct assignment that some 4-point sample explains, refined, best first.
    fn run(&self) -> Vec<Assignment> {
        let m = self.offered.len();
        let mut seen: HashMap<Vec<(usize, usize)>, usize> = HashMap::new();
        // Stop once a sample explains every layout point that can be explained: no other
        // sample can do better, and a symmetric layout's rival comes from the same sample
        // (the same markers read in another order), so it is already found. Otherwise every
        // sample is tried (a sample with a hidden marker explains nothing).
        let reachable = self.layout.points.len().min(m);
        for q in self.layout.quadruples() {
            if seen.keys().map(Vec::len).max().unwrap_or(0) >= reachable {
                break;
            }
            let w: [Vector2<f64>; 4] = q.map(|i| self.layout.world(i));
            let tri = [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)];
            let sign: Vec<f64> = tri
                .iter()
                .map(|&(a, b, c)| cross(w[a], w[b], w[c]).signum() * self.turn)
                .collect();
            for i in 0..m {
                if !self.may_pair(q[0], i) {
                    continue;
                }
                for j in 0..m {
                    if j == i || !self.may_pair(q[1], j) {
                        continue;
                    }
                    for k in 0..m {
                        if k == i || k == j || !self.may_pair(q[2], k) {
                            continue;
                        }
                        let (pi, pj, pk) =
                            (self.offered[i].px, self.offered[j].px, self.offered[k].px);
                        if cross(pi, pj, pk).signum() != sign[0] {
                            continue;
                        }
                        for l in 0..m {
                            if l == i || l == j || l == k || !self.may_pair(q[3], l) {
                                continue;
                            }
                            let pl = self.offered[l].px;
                            if cross(pi, pj, pl).signum() != sign[1]
                                || cross(pi, pk, pl).signum() != sign[2]
                                || cross(pj, pk, pl).signum() != sign[3]
                            {
                                continue;
                            }
                            let Some(h) = homography4(&w, &[pi, pj, pk, pl]) else {
                                continue;
                            };
                            self.tried.set(self.tried.get() + 1);
                            let Some((pairs, _)) = self.score(&h, 0.04) else {
                                continue;
                            };
                            if pairs.len() >= 5.min(self.layout.points.len()) {
                                let key: Vec<(usize, usize)> =
                                    pairs.iter().map(|p| (p.layout, p.offered)).collect();
                                *seen.entry(key).or_insert(0) += 1;
                            }
                        }
                    }
                }
            }
        }
        let mut keys: Vec<(Vec<(usize, usize)>, usize)> = seen.into_iter().collect();
        keys.sort_by(|a, b| b.0.len().cmp(&a.0.len()).then(b.1.cmp(&a.1)));
        // Every assignment with the most markers (and one fewer: refining may grow it) is
        // refined, up to a bound that only a video with hundreds of look-alike blobs reaches.
        let top = keys.first().map_or(0, |k| k.0.len());
        keys.retain(|k| k.0.len() + 1 >= top);
        keys.truncate(MAX_REFINED);
        let mut out: Vec<Assignment> = Vec::new();
        for (key, _) in keys {
            let pairs = key
                .iter()
                .map(|&(layout, offered)| Pair { layout, offered })
                .collect();
            if let Some(a) = self.refine(pairs) {
                if self.camera_like(&a.image_from_pool) && !out.iter().any(|b| b.pairs == a.pairs) {
                    out.push(a);
                }
            }
        }
        out.sort_by(|a, b| {
            b.pairs
                .len()
                .cmp(&a.pairs.len())
                .then(a.rms_px.total_cmp(&b.rms_px))
        });
        out
    }
}

/// The angle between the image's top and the pool direction `up` as `h` shows it at the
/// layout's centre \[rad\].
fn up_angle(layout: &Layout, h: &Matrix3<f64>, up: ImageUp) -> f64 {
    let n = layout.points.len() as f64;
    let c = (0..layout.points.len())
        .map(|i| layout.world(i))
        .sum::<Vector2<f64>>()
        / n;
    let scale = (0..layout.points.len())
        .map(|i| (layout.world(i) - c).norm())
        .fold(0.0, f64::max)
        .max(1e-6);
    let d = apply(h, c + 0.01 * scale * up.vector()) - apply(h, c);
    // The image's top is −v.
    d.x.abs().atan2(-d.y)
}

/// Whether `rival` reads the same markers as `best` under a symmetry of the layout: the
/// layout points the two assign to one marker correspond by a homography of the pool onto
/// itself (within 0.5 % of the layout's size), which is not the identity. Otherwise the rival
/// is a chance fit among look-alike blobs.
fn is_symmetry(layout: &Layout, best: &Assignment, rival: &Assignment) -> bool {
    let mut from = Vec::new();
    let mut to = Vec::new();
    for p in &best.pairs {
        if let Some(q) = rival.pairs.iter().find(|q| q.offered == p.offered) {
            from.push(layout.points[p.layout].world_m);
            to.push(layout.points[q.layout].world_m);
        }
    }
    if from.len() < 4 || from == to {
        return false;
    }
    let Ok((h, _)) = cv::find_homography(&from, &to, false, 1.0) else {
        return false;
    };
    let extent = layout_extent(layout);
    from.iter().zip(&to).all(|(a, b)| {
        (apply(&h, Vector2::new(a[0], a[1])) - Vector2::new(b[0], b[1])).norm() <= 0.005 * extent
    })
}

/// The largest distance between two layout markers \[m\] (within √2, in linear time).
pub fn layout_extent(layout: &Layout) -> f64 {
    let (mut lo, mut hi) = (layout.world(0), layout.world(0));
    for i in 0..layout.points.len() {
        lo = lo.inf(&layout.world(i));
        hi = hi.sup(&layout.world(i));
    }
    (hi - lo).norm()
}

/// The number of false alarms of an assignment (a-contrario): the expected number of
/// assignments as good among the `tried` homographies if the blobs were scattered at random —
/// `tried` × C(N − 4, k − 4) × p^(k − 4), p the chance that a blob lies within r of a
/// projected marker (r twice the largest residual, at least 0.2 px). Under
/// [`MAX_CHANCE_FITS`]: evidence.
fn chance_fits(a: &Assignment, n: usize, blobs: usize, tried: usize, image_area: f64) -> f64 {
    let k = a.pairs.len();
    if k <= 4 {
        return f64::INFINITY;
    }
    let r = (2.0 * a.max_residual_px).max(0.2);
    let p = (blobs as f64 * std::f64::consts::PI * r * r / image_area.max(1.0)).min(1.0);
    let mut comb = 1.0;
    for i in 0..(k - 4) {
        comb *= (n - 4 - i) as f64 / (i + 1) as f64;
    }
    tried.max(1) as f64 * comb * p.powi((k - 4) as i32)
}

/// Match the layout to the offered markers (found ones and hints) in an image of
/// `image_area` px².
pub fn match_layout(
    layout: &Layout,
    offered: &[Offered],
    image_area: f64,
) -> Result<Matched, MatchError> {
    let n = layout.points.len();
    let names = |v: &[usize]| {
        v.iter()
            .map(|&i| layout.points[i].name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let search = |turn: f64| {
        let s = Search {
            layout,
            offered,
            turn,
            tried: std::cell::Cell::new(0),
        };
        let found = s.run();
        (found, s.tried.get())
    };
    let (direct, tried) = search(-1.0);
    let blobs = offered.len();
    let hints = offered.iter().filter(|o| o.hint_for.is_some()).count();
    let all_hinted = |a: &Assignment| {
        a.pairs
            .iter()
            .all(|p| offered[p.offered].hint_for.is_some())
    };
    let nfa = |a: &Assignment, t: usize| chance_fits(a, n, blobs, t, image_area);
    let enough = |a: &Assignment, t: usize| {
        (a.pairs.len() >= 5 && nfa(a, t) < MAX_CHANCE_FITS) || (a.pairs.len() >= 4 && all_hinted(a))
    };
    let got = direct
        .iter()
        .filter(|a| enough(a, tried))
        .map(|a| a.pairs.len())
        .max()
        .unwrap_or(0);
    // The mirror can only explain more markers than the layout when the layout leaves some
    // unexplained.
    let (mirror, tried_m) = if got < n.min(blobs) {
        search(1.0)
    } else {
        (Vec::new(), 0)
    };
    if let Some(m) = mirror
        .first()
        .filter(|a| enough(a, tried_m) && a.pairs.len() > got)
    {
        return Err(MatchError::Mirrored(format!(
            "the markers match the layout's mirror image better ({} of {} markers, {:.2} px RMS) than the layout ({got}): a camera above the pool cannot see a mirror image; one world axis of the layout is reversed (x or y measured from the other wall?) — check the layout's `world` values",
            m.pairs.len(),
            n,
            m.rms_px
        )));
    }
    let Some(best) = direct.iter().find(|a| enough(a, tried)).cloned() else {
        let found = blobs - hints;
        // Any 4 blobs fit some homography.
        let close = direct
            .first()
            .map_or(0, |a| a.pairs.len())
            .max(found.min(4));
        return Err(MatchError::TooFew(format!(
            "found {found} marker-like dark blobs; at most {close} of them fit the layout's {n} markers with one homography{}, too few to be told from chance{}. Pass --hint NAME=U,V (a marker's pixel) for markers the detection missed, or make the calibration by clicking: eeltrack calibrate VIDEO --layout LAYOUT --page",
            direct.first().map_or(String::new(), |a| format!(" ({:.2} px RMS)", a.rms_px)),
            if n < 5 { " (this layout has only 4 markers: hint all four)" } else { " (5 agreeing markers, more among look-alike blobs)" }
        )));
    };
    let chance = nfa(&best, tried);
    let mut warnings = Vec::new();
    // Assignments that fit as well as the best: an exactly symmetric layout gives its rival
    // the same residuals (the same pixels under other labels); the allowance covers a layout
    // symmetric to within a few millimetres.
    let tie = |a: &Assignment| {
        a.pairs.len() == best.pairs.len()
            && a.pairs != best.pairs
            && a.rms_px <= 1.25 * best.rms_px + 0.1
    };
    let rivals: Vec<&Assignment> = direct.iter().filter(|a| tie(a)).collect();
    let up = layout.image_up.unwrap_or(ImageUp::PosY);
    if rivals.is_empty() {
        let angle = up_angle(layout, &best.image_from_pool, up);
        if angle > std::f64::consts::FRAC_PI_2 {
            let text = format!(
                "the markers put the pool's {} towards the image's bottom ({:.0}° from its top)",
                up.as_str(),
                angle.to_degrees()
            );
            if layout.image_up.is_some() {
                return Err(MatchError::Ambiguous(format!(
                    "{text}, but the layout {} says image_up = \"{}\": the layout's world values or its image_up are wrong, or the markers that would show its asymmetry are hidden",
                    layout.path.display(),
                    up.as_str()
                )));
            }
            warnings.push(format!(
                "{text}: a camera turned round, or a layout whose world values are wrong; if the camera is not turned, set image_up = \"+y\" in the layout to make this an error"
            ));
        }
        return Ok(Matched {
            assignment: best,
            symmetric_alternatives: 0,
            image_up_used: None,
            image_up_default: false,
            warnings,
            chance_fits: chance,
        });
    }
    let mut all: Vec<&Assignment> = vec![&best];
    all.extend(rivals.iter().copied());
    let anchor = best.pairs[0].layout;
    if !rivals.iter().all(|r| is_symmetry(layout, &best, r)) {
        return Err(MatchError::Ambiguous(format!(
            "the markers found do not decide the camera: {} assignments of {} layout markers to the {} dark blobs found fit equally well ({:.2} px RMS){}. Give the pixel of a marker or two: --hint {}=U,V, or make the calibration by clicking (--page)",
            all.len(),
            best.pairs.len(),
            blobs - hints,
            best.rms_px,
            if best.pairs.len() < n {
                format!("; {} of the layout's {n} markers matched, the others hidden or not marker-like", best.pairs.len())
            } else {
                String::new()
            },
            layout.points[anchor].name
        )));
    }
    let limit = 60f64.to_radians();
    let near: Vec<&&Assignment> = all
        .iter()
        .filter(|a| up_angle(layout, &a.image_from_pool, up) < limit)
        .collect();
    if near.len() == 1 {
        return Ok(Matched {
            assignment: (*near[0]).clone(),
            symmetric_alternatives: rivals.len(),
            image_up_used: Some(up),
            image_up_default: layout.image_up.is_none(),
            warnings,
            chance_fits: chance,
        });
    }
    let first_of = |a: &Assignment, i: usize| {
        a.pairs
            .iter()
            .find(|p| p.layout == i)
            .map(|p| offered[p.offered].px)
    };
    let mut places: Vec<String> = all
        .iter()
        .filter_map(|a| first_of(a, anchor))
        .map(|p| format!("({:.1}, {:.1})", p.x, p.y))
        .collect();
    places.sort();
    places.dedup();
    places.truncate(8);
    let moved: Vec<usize> = (0..n)
        .filter(|&i| {
            let a = first_of(&best, i);
            rivals.iter().any(|r| first_of(r, i) != a)
        })
        .collect();
    Err(MatchError::Ambiguous(format!(
        "the layout is symmetric: {} assignments of the markers fit equally well ({:.2} px RMS), and image_up = \"{}\"{} does not single one out; marker {} may be at any of {}. Markers in doubt: {}. Say which: --hint {}=U,V (its pixel), or set image_up in the layout to the pool direction towards the image's top",
        all.len(),
        best.rms_px,
        up.as_str(),
        if layout.image_up.is_none() { " (the default)" } else { "" },
        layout.points[anchor].name,
        places.join(" or "),
        names(&moved),
        layout.points[anchor].name
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout(text: &str) -> Layout {
        Layout::from_toml(text, Path::new("l.layout.toml")).unwrap()
    }

    const AREA: f64 = 640.0 * 480.0;

    const RECT: &str = "units = \"m\"\n[[point]]\nname=\"A\"\nworld=[0.1,0.1]\n[[point]]\nname=\"B\"\nworld=[2.9,0.1]\n[[point]]\nname=\"C\"\nworld=[2.9,1.9]\n[[point]]\nname=\"D\"\nworld=[0.1,1.9]\n[[point]]\nname=\"E\"\nworld=[1.5,0.1]\n[[point]]\nname=\"F\"\nworld=[1.5,1.9]\n";

    fn camera() -> Matrix3<f64> {
        // A tilted camera above the pool: world y up the image.
        let w = [[0.0, 0.0], [3.0, 0.0], [3.0, 2.0], [0.0, 2.0]];
        let p = [[30.0, 460.0], [610.0, 455.0], [550.0, 45.0], [95.0, 40.0]];
        cv::find_homography(&w, &p, false, 1.0).unwrap().0
    }

    fn offered(l: &Layout, h: &Matrix3<f64>) -> Vec<Offered> {
        l.points
            .iter()
            .map(|p| Offered {
                px: apply(h, Vector2::new(p.world_m[0], p.world_m[1])),
                hint_for: None,
            })
            .collect()
    }

    #[test]
    fn four_point_homography_reproduces_its_points() {
        let h = camera();
        let w = [
            Vector2::new(0.3, 0.2),
            Vector2::new(2.5, 0.4),
            Vector2::new(2.0, 1.7),
            Vector2::new(0.5, 1.5),
        ];
        let p = w.map(|q| apply(&h, q));
        let g = homography4(&w, &p).unwrap();
        for (a, b) in w.iter().zip(&p) {
            assert!((apply(&g, *a) - b).norm() < 1e-9);
        }
        // Another point too: the same homography.
        let q = Vector2::new(1.1, 0.9);
        assert!((apply(&g, q) - apply(&h, q)).norm() < 1e-8);
    }

    #[test]
    fn a_symmetric_layout_is_decided_by_image_up_and_refused_without_a_direction() {
        let l = layout(RECT);
        let h = camera();
        // Shuffle the offered markers: the match must not rely on their order.
        let mut o = offered(&l, &h);
        o.rotate_left(2);
        let m = match_layout(&l, &o, AREA).unwrap();
        assert_eq!(m.symmetric_alternatives, 1);
        assert!(m.image_up_default);
        for p in &m.assignment.pairs {
            let want = apply(&h, l.world(p.layout));
            assert!((o[p.offered].px - want).norm() < 1e-6, "{p:?}");
        }
        // The same pool seen by a camera turned 90°: +y points sideways, nothing decides.
        let turn = Matrix3::new(0.0, -1.0, 640.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        let o = offered(&l, &(turn * h));
        let e = match_layout(&l, &o, AREA).unwrap_err();
        assert!(matches!(e, MatchError::Ambiguous(_)), "{e}");
        assert!(e.to_string().contains("--hint A=U,V"), "{e}");
        // With image_up = "-x" (the pool's -x towards the image's top) it is decided.
        let mut l2 = l.clone();
        l2.image_up = Some(ImageUp::NegX);
        let m = match_layout(&l2, &o, AREA).unwrap();
        for p in &m.assignment.pairs {
            let want = apply(&(turn * h), l.world(p.layout));
            assert!((o[p.offered].px - want).norm() < 1e-6);
        }
        // A hint decides too, whatever image_up says.
        let mut o3 = o.clone();
        let a = apply(&(turn * h), l.world(0));
        let k = o3.iter().position(|q| (q.px - a).norm() < 1e-9).unwrap();
        o3[k].hint_for = Some(0);
        let m = match_layout(&l, &o3, AREA).unwrap();
        assert_eq!(m.symmetric_alternatives, 0);
        for p in &m.assignment.pairs {
            let want = apply(&(turn * h), l.world(p.layout));
            assert!((o3[p.offered].px - want).norm() < 1e-6);
        }
    }

    #[test]
    fn half_and_quarter_turn_rivals_are_symmetries_even_with_the_off_centre_marker_hidden() {
        let h = camera();
        // An off-centre marker breaks the half turn; hidden, the visible markers keep it,
        // and image_up decides.
        let off = layout(&format!("{RECT}[[point]]\nname=\"G\"\nworld=[0.6,1.2]\n"));
        let mut o = offered(&off, &h);
        o.pop();
        let m = match_layout(&off, &o, AREA).unwrap();
        assert_eq!(m.symmetric_alternatives, 1);
        for p in &m.assignment.pairs {
            assert!((o[p.offered].px - apply(&h, off.world(p.layout))).norm() < 1e-6);
        }
        // A square's corners and centre: three quarter turns rival the truth.
        let square = "units = \"m\"\n[[point]]\nname=\"A\"\nworld=[0.5,0]\n[[point]]\nname=\"B\"\nworld=[2.5,0]\n[[point]]\nname=\"C\"\nworld=[2.5,2]\n[[point]]\nname=\"D\"\nworld=[0.5,2]\n[[point]]\nname=\"E\"\nworld=[1.5,1]\n";
        let sq = layout(square);
        let o = offered(&sq, &h);
        let m = match_layout(&sq, &o, AREA).unwrap();
        assert_eq!(m.symmetric_alternatives, 3);
        for p in &m.assignment.pairs {
            assert!((o[p.offered].px - apply(&h, sq.world(p.layout))).norm() < 1e-6);
        }
    }

    #[test]
    fn a_mirrored_layout_is_refused_and_too_few_markers_are_named() {
        // An extra marker off the middle: a layout unlike its mirror image (a mirror-symmetric
        // layout seen mirrored is the same layout).
        let l = layout(&format!("{RECT}[[point]]\nname=\"G\"\nworld=[0.6,1.2]\n"));
        let h = camera();
        let mirror = Matrix3::new(-1.0, 0.0, 3.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        // The video shows the pool with x measured from the other wall.
        let o = offered(&l, &(h * mirror));
        let e = match_layout(&l, &o, AREA).unwrap_err();
        assert!(matches!(e, MatchError::Mirrored(_)), "{e}");
        let o = offered(&l, &h)[..4].to_vec();
        let e = match_layout(&l, &o, AREA).unwrap_err();
        assert!(matches!(e, MatchError::TooFew(_)), "{e}");
    }

    #[test]
    fn a_layout_file_without_pixels_and_a_calibration_both_parse() {
        let l = layout(RECT);
        assert_eq!(l.points.len(), 6);
        let calib = "units = \"cm\"\nimage_up = \"-y\"\n[[point]]\nname=\"A\"\npixel=[1,2]\nworld=[10,10]\n[[point]]\nname=\"B\"\npixel=[5,2]\nworld=[290,10]\n[[point]]\nname=\"C\"\npixel=[5,9]\nworld=[290,190]\n[[point]]\nname=\"D\"\npixel=[1,9]\nworld=[10,190]\n";
        let l = layout(calib);
        assert!((l.points[2].world_m[0] - 2.9).abs() < 1e-12);
        assert!((l.points[2].world_m[1] - 1.9).abs() < 1e-12);
        assert_eq!(l.image_up, Some(ImageUp::NegY));
        let bad = Layout::from_toml("units = \"m\"\nimage_up = \"up\"\n", Path::new("x"));
        assert!(bad.unwrap_err().to_string().contains("image_up"));
        let line = "units = \"m\"\n[[point]]\nname=\"A\"\nworld=[0,0]\n[[point]]\nname=\"B\"\nworld=[1,0]\n[[point]]\nname=\"C\"\nworld=[2,0]\n[[point]]\nname=\"D\"\nworld=[3,0.001]\n";
        assert!(Layout::from_toml(line, Path::new("x")).is_err());
    }
}
