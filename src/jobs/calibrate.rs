//! `eeltrack calibrate`: a video and its pool's layout (a calibration without pixels) in, the
//! calibration file out, with a picture to check it — or, with `--page`, a page on which the
//! user clicks the markers.
//!
//! Invariant: a calibration is written only when the layout's markers found in the video
//! agree with one homography of a camera above the pool with a point to spare (or every
//! matched point is the user's hint) and nothing else fits as well; the file replaces nothing
//! without `--force`, and it is written atomically.

use crate::output::{self, WriteError};
use crate::vision::calib::{apply, CalibError, Calibration, RefPoint};
use crate::vision::cv::{self, CvError, SourceError};
use crate::vision::layout::{self, ImageUp, Layout, LayoutError, MatchError, Offered};
use crate::vision::markers;
use nalgebra::Vector2;
use serde::Serialize;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum CalibrateError {
    #[error(transparent)]
    Layout(#[from] LayoutError),
    #[error("{}: {source}", path.display())]
    Video { path: PathBuf, source: SourceError },
    #[error("{}: {source}", path.display())]
    Cv { path: PathBuf, source: CvError },
    #[error("{}: {message}", video.display())]
    Match { video: PathBuf, message: String },
    #[error("--hint {given}: {message}")]
    Hint { given: String, message: String },
    #[error(transparent)]
    Calib(#[from] CalibError),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error("{} exists; pass --force to replace it, or -o to write elsewhere", path.display())]
    Exists { path: PathBuf },
}

/// A user's pixel for a layout marker (`--hint NAME=U,V`).
#[derive(Debug, Clone, PartialEq)]
pub struct Hint {
    pub name: String,
    pub px: [f64; 2],
}

impl std::str::FromStr for Hint {
    type Err = String;
    fn from_str(s: &str) -> Result<Hint, String> {
        let (name, uv) = s.split_once('=').ok_or_else(|| {
            format!("`{s}`: a hint is NAME=U,V (a marker's pixel column and row)")
        })?;
        let nums: Vec<f64> = uv
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("`{s}`: U,V must be two numbers (pixels), e.g. M1=72.1,422.6"))?;
        if nums.len() != 2 || nums.iter().any(|v| !v.is_finite()) {
            return Err(format!(
                "`{s}`: U,V must be two finite numbers (pixels), e.g. M1=72.1,422.6"
            ));
        }
        Ok(Hint {
            name: name.trim().to_string(),
            px: [nums[0], nums[1]],
        })
    }
}

#[derive(Debug, Clone)]
pub struct CalibrateJob {
    pub video: PathBuf,
    pub layout: PathBuf,
    /// The calibration to write (default `<stem>.calib.toml` beside the video).
    pub output: PathBuf,
    /// The picture to check it (default `<output stem>.png`, i.e. `<stem>.calib.png`).
    pub picture: PathBuf,
    pub hints: Vec<Hint>,
    pub force: bool,
}

/// The default outputs of `calibrate VIDEO`: `<stem>.calib.toml` and `<stem>.calib.png`.
pub fn default_outputs(video: &Path) -> (PathBuf, PathBuf) {
    let stem = video
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "video".into());
    let dir = video.parent().unwrap_or(Path::new(""));
    (
        crate::names::beside(dir, &stem, crate::names::CALIB_TOML),
        crate::names::beside(dir, &stem, crate::names::CALIB_PNG),
    )
}

/// The picture beside a calibration file: `X.calib.toml` → `X.calib.png`.
pub fn picture_beside(calib: &Path) -> PathBuf {
    calib.with_extension("png")
}

/// One layout marker, as found.
#[derive(Debug, Clone, Serialize)]
pub struct FoundMarker {
    pub name: String,
    pub pixel: [f64; 2],
    pub world_m: [f64; 2],
    /// Distance from the homography's projection \[px\] and in the pool \[mm\].
    pub error_px: f64,
    pub error_mm: f64,
    /// `"detected"`, `"hint, refined"` or `"hint, as given"`.
    pub source: &'static str,
}

/// A layout marker not found: where the calibration puts it, and whether that is in view.
#[derive(Debug, Clone, Serialize)]
pub struct MissingMarker {
    pub name: String,
    pub predicted_px: [f64; 2],
    pub in_view: bool,
}

#[derive(Debug, Clone)]
pub struct CalibrateDone {
    pub calibration: Calibration,
    pub found: Vec<FoundMarker>,
    pub missing: Vec<MissingMarker>,
    /// Dark blobs that are no marker of the layout.
    pub others: Vec<[f64; 2]>,
    /// How the layout's symmetry was decided, when it had to be.
    pub symmetry_note: Option<String>,
    /// What the user should check although a calibration was written.
    pub warnings: Vec<String>,
    /// The expected number of chance assignments as good as this one (a-contrario).
    pub chance_fits: f64,
    pub frames_in_background: usize,
    pub output: PathBuf,
    pub picture: PathBuf,
}

/// A pool between 0.3 m and 200 m across: anything else is a layout whose `units` disagree
/// with its values (metres declared as cm make a 3 cm pool).
fn check_layout_size(layout: &Layout) -> Result<(), CalibrateError> {
    let extent = layout::layout_extent(layout);
    if !(0.3..=200.0).contains(&extent) {
        return Err(CalibrateError::Layout(LayoutError::Parse {
            path: layout.path.clone(),
            message: format!(
                "its markers span {extent:.3} m: a pool is 0.3–200 m across; the values look like another unit than `units` says (metres declared as cm make a 3 cm pool, centimetres declared as m a 290 m one)"
            ),
        }));
    }
    Ok(())
}

/// No output inside an input folder (an image folder's frames are inputs).
fn check_not_inside(outputs: &[&Path], input: &Path) -> Result<(), CalibrateError> {
    if !input.is_dir() {
        return Ok(());
    }
    let Ok(dir) = std::fs::canonicalize(input) else {
        return Ok(());
    };
    for out in outputs {
        let parent = out
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        if std::fs::canonicalize(parent).is_ok_and(|p| p.starts_with(&dir)) {
            return Err(CalibrateError::Write(WriteError {
                path: out.to_path_buf(),
                message: format!(
                    "this output would go inside the image folder {} whose files are the video's frames; choose another -o",
                    input.display()
                ),
            }));
        }
    }
    Ok(())
}

fn check_new(path: &Path, force: bool) -> Result<(), CalibrateError> {
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !parent.is_dir() {
        return Err(CalibrateError::Write(WriteError {
            path: path.to_path_buf(),
            message: format!(
                "the folder {} does not exist; create it or choose another -o",
                parent.display()
            ),
        }));
    }
    if !force && std::fs::symlink_metadata(path).is_ok() {
        return Err(CalibrateError::Exists {
            path: path.to_path_buf(),
        });
    }
    Ok(())
}

/// The hints as offered markers: each moved to the detected marker within 8 px when there
/// is one (which then leaves `found`), else taken as given.
fn offered_hints(
    hints: &[Hint],
    layout: &Layout,
    found: &mut Vec<markers::Candidate>,
    size: (i32, i32),
) -> Result<Vec<(Offered, &'static str)>, CalibrateError> {
    let mut out = Vec::new();
    for (k, h) in hints.iter().enumerate() {
        let given = format!("{}={},{}", h.name, h.px[0], h.px[1]);
        let Some(i) = layout.points.iter().position(|p| p.name == h.name) else {
            return Err(CalibrateError::Hint {
                given,
                message: format!(
                    "the layout {} has no marker `{}`; its markers are {}",
                    layout.path.display(),
                    h.name,
                    layout
                        .points
                        .iter()
                        .map(|p| p.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            });
        };
        if let Some(o) = hints[..k]
            .iter()
            .find(|o| o.name != h.name && (o.px[0] - h.px[0]).hypot(o.px[1] - h.px[1]) < 2.0)
        {
            return Err(CalibrateError::Hint {
                given,
                message: format!(
                    "`{}` is hinted at the same pixel; two markers cannot be at one place",
                    o.name
                ),
            });
        }
        if hints[..k].iter().any(|o| o.name == h.name) {
            return Err(CalibrateError::Hint {
                given,
                message: "this marker is hinted twice; give one pixel per marker".into(),
            });
        }
        let (w, hh) = (size.0 as f64, size.1 as f64);
        if h.px[0] < 0.0 || h.px[1] < 0.0 || h.px[0] > w || h.px[1] > hh {
            return Err(CalibrateError::Hint {
                given,
                message: format!("the pixel lies outside the {}×{} image", size.0, size.1),
            });
        }
        let at = Vector2::new(h.px[0], h.px[1]);
        let nearest = found
            .iter()
            .enumerate()
            .map(|(j, c)| (j, (c.px - at).norm()))
            .filter(|x| x.1 <= HINT_REACH_PX)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let (px, how) = match nearest {
            Some((j, _)) => (found.remove(j).px, "hint, refined"),
            None => (at, "hint, as given"),
        };
        out.push((
            Offered {
                px,
                hint_for: Some(i),
            },
            how,
        ));
    }
    Ok(out)
}

/// The hints against what the detected markers say without them: when those decide the
/// camera on their own (no rival), every hint must lie within [`HINT_REACH_PX`] of where they
/// put its marker — a hint at the wrong marker, or far from any, is refused rather than obeyed.
fn check_hints(
    layout: &Layout,
    hints: &[Hint],
    hinted: &[(Offered, &'static str)],
    found: &[markers::Candidate],
    area: f64,
    with_hints: &layout::Assignment,
) -> Result<(), CalibrateError> {
    let mut plain: Vec<Offered> = found
        .iter()
        .map(|c| Offered {
            px: c.px,
            hint_for: None,
        })
        .collect();
    // A hint moved onto a detected marker is that marker.
    plain.extend(
        hinted
            .iter()
            .filter(|(_, how)| *how == "hint, refined")
            .map(|(o, _)| Offered {
                px: o.px,
                hint_for: None,
            }),
    );
    let Ok(m) = layout::match_layout(layout, &plain, area) else {
        return Ok(());
    };
    // Hints that force a fit much worse than the markers' own (a hint at the wrong marker
    // relabels them all) are refused, whether or not the layout is symmetric.
    let u = &m.assignment;
    if u.pairs.len() >= with_hints.pairs.len() && with_hints.rms_px > 3.0 * u.rms_px + 0.3 {
        let given: Vec<String> = hints
            .iter()
            .map(|h| format!("{}={},{}", h.name, h.px[0], h.px[1]))
            .collect();
        return Err(CalibrateError::Hint {
            given: given.join(" --hint "),
            message: format!(
                "with the hints the markers fit one camera to {:.2} px RMS, without them to {:.3} px ({} of the layout's {}): a hint names the wrong marker or the wrong pixel; check it, or drop it",
                with_hints.rms_px,
                u.rms_px,
                u.pairs.len(),
                layout.points.len()
            ),
        });
    }
    if m.symmetric_alternatives > 0 {
        return Ok(());
    }
    for (h, (o, _)) in hints.iter().zip(hinted) {
        let Some(i) = o.hint_for else { continue };
        let w = layout.points[i].world_m;
        let q = apply(&m.assignment.image_from_pool, Vector2::new(w[0], w[1]));
        let d = (q - o.px).norm();
        if d > HINT_REACH_PX {
            return Err(CalibrateError::Hint {
                given: format!("{}={},{}", h.name, h.px[0], h.px[1]),
                message: format!(
                    "the other markers ({} of the layout's {}, {:.2} px RMS, without the hints) put {} at ({:.1}, {:.1}), {d:.0} px from the hint: check the marker's name and that U,V is its column and row; drop the hint if the detection is right",
                    m.assignment.pairs.len(),
                    layout.points.len(),
                    m.assignment.rms_px,
                    h.name,
                    q.x,
                    q.y
                ),
            });
        }
    }
    Ok(())
}

/// A hint moves to a detected marker this close \[px\].
pub const HINT_REACH_PX: f64 = 8.0;

/// Find the layout's markers in the video and write the calibration and its picture.
pub fn calibrate(job: &CalibrateJob) -> Result<CalibrateDone, CalibrateError> {
    let layout = Layout::load(&job.layout)?;
    check_layout_size(&layout)?;
    output::check_outputs(
        &[(&job.output, "-o"), (&job.picture, "the picture")],
        &[&job.video, &job.layout],
    )?;
    check_not_inside(&[&job.output, &job.picture], &job.video)?;
    check_new(&job.output, job.force)?;
    check_new(&job.picture, job.force)?;
    let video_err = |source| CalibrateError::Video {
        path: job.video.clone(),
        source,
    };
    let (bg, info, frames) = markers::background(&job.video).map_err(video_err)?;
    let cv_err = |source| CalibrateError::Cv {
        path: job.video.clone(),
        source,
    };
    let size = markers::size_of(&bg);
    let mut found = markers::candidates(&bg).map_err(cv_err)?;
    let hinted = offered_hints(&job.hints, &layout, &mut found, size)?;
    found.sort_by(|a, b| b.size_px.total_cmp(&a.size_px));
    found.truncate(layout::MAX_CANDIDATES);
    let mut offered: Vec<Offered> = hinted.iter().map(|h| h.0).collect();
    offered.extend(found.iter().map(|c| Offered {
        px: c.px,
        hint_for: None,
    }));
    let area = size.0 as f64 * size.1 as f64;
    let matched =
        layout::match_layout(&layout, &offered, area).map_err(|e| CalibrateError::Match {
            video: job.video.clone(),
            message: match e {
                MatchError::TooFew(m) | MatchError::Mirrored(m) | MatchError::Ambiguous(m) => m,
            },
        })?;
    if !hinted.is_empty() {
        check_hints(
            &layout,
            &job.hints,
            &hinted,
            &found,
            area,
            &matched.assignment,
        )?;
    }
    let a = &matched.assignment;
    let points: Vec<RefPoint> = a
        .pairs
        .iter()
        .map(|p| RefPoint {
            name: layout.points[p.layout].name.clone(),
            pixel: [offered[p.offered].px.x, offered[p.offered].px.y],
            world_m: layout.points[p.layout].world_m,
        })
        .collect();
    let not_a_camera = |e: CalibError| {
        CalibrateError::Match {
        video: job.video.clone(),
        message: format!(
            "the markers matched to the layout {} make no calibration of a camera above the pool ({}); nothing was written. Check the layout's world values, or give --hint for a marker or two",
            job.layout.display(),
            e.to_string()
                .trim_start_matches(&format!("{}: ", job.output.display()))
        ),
    }
    };
    let mut calib = Calibration::from_points(points, &job.output).map_err(not_a_camera)?;
    if !calib.outliers.is_empty() {
        return Err(CalibrateError::Match {
            video: job.video.clone(),
            message: format!(
                "the markers matched to the layout do not agree with one homography: {} fit{} none of the others' camera; nothing was written. Check those markers' world values in {}, or give --hint for them",
                calib.outliers.join(", "),
                if calib.outliers.len() == 1 { "s" } else { "" },
                job.layout.display()
            ),
        });
    }
    if let Some(o) = &layout.outline_m {
        calib.pool_outline_m = o.clone();
        calib.outline_source = "file";
    }
    calib
        .check_image(info.width.max(size.0), info.height.max(size.1))
        .map_err(not_a_camera)?;
    let found_markers: Vec<FoundMarker> = a
        .pairs
        .iter()
        .map(|p| {
            let lp = &layout.points[p.layout];
            let px = offered[p.offered].px;
            let w = Vector2::new(lp.world_m[0], lp.world_m[1]);
            FoundMarker {
                name: lp.name.clone(),
                pixel: [px.x, px.y],
                world_m: lp.world_m,
                error_px: (apply(&calib.image_from_pool, w) - px).norm(),
                error_mm: 1000.0 * (apply(&calib.pool_from_image, px) - w).norm(),
                source: if p.offered < hinted.len() {
                    hinted[p.offered].1
                } else {
                    "detected"
                },
            }
        })
        .collect();
    let missing: Vec<MissingMarker> = layout
        .points
        .iter()
        .enumerate()
        .filter(|(i, _)| !a.pairs.iter().any(|p| p.layout == *i))
        .map(|(_, lp)| {
            let q = calib.pixel_from_pool(Vector2::new(lp.world_m[0], lp.world_m[1]));
            MissingMarker {
                name: lp.name.clone(),
                predicted_px: [q.x, q.y],
                in_view: q.x >= 0.0 && q.y >= 0.0 && q.x <= size.0 as f64 && q.y <= size.1 as f64,
            }
        })
        .collect();
    let others: Vec<[f64; 2]> = (0..offered.len())
        .filter(|o| !a.pairs.iter().any(|p| p.offered == *o))
        .map(|o| [offered[o].px.x, offered[o].px.y])
        .collect();
    let symmetry_note = matched.image_up_used.map(|up| {
        format!(
            "the layout is symmetric ({} other assignment{} fits as well); chose the one with the pool's {} towards the image's top ({})",
            matched.symmetric_alternatives,
            if matched.symmetric_alternatives == 1 { "" } else { "s" },
            up.as_str(),
            if matched.image_up_default {
                "image_up is not in the layout: its default; if the camera looks the other way, set image_up in the layout or pass --hint"
            } else {
                "the layout's image_up"
            }
        )
    });
    let done = CalibrateDone {
        calibration: calib,
        found: found_markers,
        missing,
        others,
        symmetry_note,
        warnings: matched.warnings.clone(),
        chance_fits: matched.chance_fits,
        frames_in_background: frames,
        output: job.output.clone(),
        picture: job.picture.clone(),
    };
    let text = calibration_toml(&done, &layout, &job.video, matched.image_up_used);
    // The text must load as the calibration it describes.
    Calibration::from_toml(&text, &job.output)?;
    output::atomic_write_str(&job.output, &text)?;
    let png = picture(&bg, &done, &layout).map_err(cv_err)?;
    output::atomic_write(&job.picture, |w| w.write_all(&png))?;
    Ok(done)
}

/// The calibration file: every found marker with its errors, the missing ones in comments.
fn calibration_toml(
    done: &CalibrateDone,
    layout: &Layout,
    video: &Path,
    up: Option<ImageUp>,
) -> String {
    let c = &done.calibration;
    let mut s = format!(
        "# Pool reference points: pixel = [u, v] (px), world = [x, y] (m)\n# Written by `eeltrack calibrate` from {} (the median of {} frames of its first seconds) with the layout {}.\n# {} of {} markers found; reprojection RMS {:.3} px, {:.2} mm.\n",
        video.display(),
        done.frames_in_background,
        layout.path.display(),
        done.found.len(),
        layout.points.len(),
        c.reprojection_rms_px,
        c.reprojection_rms_mm
    );
    for m in &done.missing {
        s.push_str(&format!(
            "# Not found: {} (the calibration puts it at ({:.1}, {:.1}) px{})\n",
            m.name,
            m.predicted_px[0],
            m.predicted_px[1],
            if m.in_view {
                ": hidden, or no marker there"
            } else {
                ", outside the image"
            }
        ));
    }
    if let Some(n) = &done.symmetry_note {
        s.push_str(&format!("# Note: {n}.\n"));
    }
    for w in &done.warnings {
        s.push_str(&format!("# Warning: {w}.\n"));
    }
    s.push_str("units = \"m\"\n");
    if let Some(u) = layout.image_up.or(up) {
        s.push_str(&format!("image_up = \"{}\"\n", u.as_str()));
    }
    for m in &done.found {
        s.push_str(&format!(
            "\n[[point]]\nname = {}\npixel = [{:.3}, {:.3}] # {}; off the homography by {:.3} px, {:.2} mm\nworld = [{:.6}, {:.6}]\n",
            toml_string(&m.name),
            m.pixel[0],
            m.pixel[1],
            m.source,
            m.error_px,
            m.error_mm,
            m.world_m[0],
            m.world_m[1]
        ));
    }
    if let Some(o) = &layout.outline_m {
        let corners: Vec<String> = o
            .iter()
            .map(|p| format!("[{:.6}, {:.6}]", p[0], p[1]))
            .collect();
        s.push_str(&format!("\n[pool]\noutline = [{}]\n", corners.join(", ")));
    }
    s
}

/// A TOML basic string (quotes, backslashes and control characters escaped).
fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

/// The check picture: the background frame, the pool outline and a 0.5 m grid projected,
/// every found marker ringed green with its name, missing ones crossed red where the
/// calibration puts them, other dark blobs ringed gray.
fn picture(
    bg: &opencv::core::Mat,
    done: &CalibrateDone,
    layout: &Layout,
) -> Result<Vec<u8>, CvError> {
    let c = &done.calibration;
    let mut canvas = cv::Canvas::colour_of(bg)?;
    let outline: Vec<[f64; 2]> = c.pool_outline_m.clone();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in outline
        .iter()
        .chain(layout.points.iter().map(|p| &p.world_m))
    {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let to_px = |x: f64, y: f64| c.pixel_from_pool(Vector2::new(x, y));
    let line = |canvas: &mut cv::Canvas, a: [f64; 2], b: [f64; 2], color, t| {
        let pts: Vec<Vector2<f64>> = (0..=16)
            .map(|k| {
                let s = k as f64 / 16.0;
                to_px(a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]))
            })
            .collect();
        canvas.polyline(&pts, false, color, t)
    };
    let grid = [255.0, 200.0, 0.0];
    let step = 0.5;
    let mut x = (lo[0] / step).ceil() * step;
    while x <= hi[0] + 1e-9 {
        line(&mut canvas, [x, lo[1]], [x, hi[1]], grid, 1)?;
        x += step;
    }
    let mut y = (lo[1] / step).ceil() * step;
    while y <= hi[1] + 1e-9 {
        line(&mut canvas, [lo[0], y], [hi[0], y], grid, 1)?;
        y += step;
    }
    let ring = |canvas: &mut cv::Canvas, at: Vector2<f64>, r: f64, color| {
        let pts: Vec<Vector2<f64>> = (0..32)
            .map(|k| {
                let a = k as f64 / 32.0 * std::f64::consts::TAU;
                at + r * Vector2::new(a.cos(), a.sin())
            })
            .collect();
        canvas.polyline(&pts, true, color, 1)
    };
    let out: Vec<Vector2<f64>> = outline.iter().map(|p| to_px(p[0], p[1])).collect();
    canvas.polyline(&out, true, [0.0, 160.0, 255.0], 2)?;
    for o in &done.others {
        ring(
            &mut canvas,
            Vector2::new(o[0], o[1]),
            6.0,
            [160.0, 160.0, 160.0],
        )?;
    }
    for m in &done.found {
        let at = Vector2::new(m.pixel[0], m.pixel[1]);
        ring(&mut canvas, at, 9.0, [0.0, 220.0, 0.0])?;
        canvas.disc(at, 1.2, [0.0, 220.0, 0.0])?;
        canvas.text(at + Vector2::new(11.0, -8.0), &m.name, [0.0, 255.0, 0.0])?;
    }
    for m in &done.missing {
        let at = Vector2::new(m.predicted_px[0], m.predicted_px[1]);
        let red = [0.0, 0.0, 255.0];
        let d = Vector2::new(7.0, 7.0);
        let e = Vector2::new(7.0, -7.0);
        canvas.polyline(&[at - d, at + d], false, red, 2)?;
        canvas.polyline(&[at - e, at + e], false, red, 2)?;
        canvas.text(at + Vector2::new(10.0, -8.0), &format!("{}?", m.name), red)?;
    }
    canvas.png()
}

/// `calibrate --page`: one self-contained HTML page with the video's first-seconds
/// background, on which the user clicks the layout's markers in order and copies the TOML.
pub fn page(
    video: &Path,
    layout_path: &Path,
    out: &Path,
    force: bool,
) -> Result<(), CalibrateError> {
    let layout = Layout::load(layout_path)?;
    output::check_outputs(&[(out, "-o")], &[video, layout_path])?;
    check_new(out, force)?;
    let (bg, _, _) = markers::background(video).map_err(|source| CalibrateError::Video {
        path: video.to_path_buf(),
        source,
    })?;
    let png = cv::Canvas::from_frame(&bg)
        .png()
        .map_err(|source| CalibrateError::Cv {
            path: video.to_path_buf(),
            source,
        })?;
    let html = crate::report::calib_page::page(
        &png,
        &layout,
        &video
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
    );
    output::atomic_write_str(out, &html)?;
    Ok(())
}

impl CalibrateDone {
    /// The terminal's table: every marker found (pixel, world position, error, how found),
    /// every one missing (where the calibration puts it), the symmetry note.
    pub fn table_lines(&self) -> Vec<String> {
        let mut out = Vec::new();
        for m in &self.found {
            out.push(format!(
                "  {:<8} ({:8.2}, {:8.2}) px  world ({:.3}, {:.3}) m  off by {:.3} px, {:.2} mm  [{}]",
                m.name,
                m.pixel[0],
                m.pixel[1],
                m.world_m[0],
                m.world_m[1],
                m.error_px,
                m.error_mm,
                m.source
            ));
        }
        for m in &self.missing {
            out.push(format!(
                "  {:<8} not found; the calibration puts it at ({:.1}, {:.1}) px{}",
                m.name,
                m.predicted_px[0],
                m.predicted_px[1],
                if m.in_view { "" } else { ", outside the image" }
            ));
        }
        if let Some(n) = &self.symmetry_note {
            out.push(format!("note: {n}"));
        }
        out
    }

    /// The terminal's summary: markers found, reprojection error, chance fits, files written.
    pub fn summary_lines(&self) -> Vec<String> {
        let c = &self.calibration;
        vec![
            format!(
                "{} of {} markers; reprojection RMS {:.3} px, {:.2} mm; {} other dark blob(s) ignored; fits this good expected by chance: {:.1e}",
                self.found.len(),
                self.found.len() + self.missing.len(),
                c.reprojection_rms_px,
                c.reprojection_rms_mm,
                self.others.len(),
                self.chance_fits
            ),
            format!("wrote {}", self.output.display()),
            format!("check it: {}", self.picture.display()),
        ]
    }
}

/// The page's default path: `<stem>.calib.html` beside the video.
pub fn default_page(video: &Path) -> PathBuf {
    default_outputs(video).0.with_extension("html")
}
