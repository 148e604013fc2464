//! `eeltrack process`: one video (or image folder) → `<stem>.track.csv` + `<stem>.track.json`,
//! and optionally the QA overlay video.
//!
//! Track CSV columns (one row per frame, none dropped):
//! `frame` (number), `t` [s], `x`, `y` [m, pool frame], `theta` [rad, towards the head,
//! unwrapped], `u`, `v` [px, the centroid in the image], `area` [m²], `status`
//! (`ok|missing|rejected|interpolated`). Fields without a trustworthy value are empty.

use crate::calib::Calibration;
use crate::output::{atomic_write, atomic_write_str, commit, sha256_file, temp_sibling};
use crate::vision::cv::{Canvas, EdgeParams, FrameSource, VideoOut};
use crate::vision::pipeline::{detect, DetectConfig, Detections, VisionError};
use crate::vision::track::{track, Status, Track, TrackParams};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Thresholds from a config file (`--config`), every field optional.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessConfigFile {
    pub edges: EdgeParams,
    pub track: TrackParams,
}

impl ProcessConfigFile {
    pub fn load(path: &Path) -> Result<ProcessConfigFile, VisionError> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            VisionError::Other(format!("{}: cannot read the config: {e}", path.display()))
        })?;
        toml::from_str(&text).map_err(|e| VisionError::Other(format!("{}: {e}", path.display())))
    }
}

/// Everything `process` needs, validated.
#[derive(Debug, Clone)]
pub struct ProcessJob {
    pub input: PathBuf,
    pub calib: PathBuf,
    pub output: PathBuf,
    pub overlay: Option<PathBuf>,
    pub edges: EdgeParams,
    pub track: TrackParams,
    pub fps: Option<f64>,
}

impl ProcessJob {
    /// Default output: `<stem>.track.csv` beside the input.
    pub fn default_output(input: &Path) -> PathBuf {
        let stem = input
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "track".into());
        let dir = input.parent().unwrap_or(Path::new("."));
        dir.join(format!("{stem}.track.csv"))
    }
    /// The JSON sidecar of an output CSV: `x.track.csv` → `x.track.json`.
    pub fn sidecar(output: &Path) -> PathBuf {
        output.with_extension("json")
    }
}

/// Provenance and summary written beside the track.
#[derive(Debug, Clone, Serialize)]
pub struct Sidecar {
    pub tool: BTreeMap<&'static str, String>,
    pub input: InputInfo,
    pub calibration: Calibration,
    pub parameters: Parameters,
    pub counts: BTreeMap<&'static str, usize>,
    pub dropped_frames: Vec<usize>,
    pub flips_resolved: usize,
    pub issues: Vec<Issue>,
    pub output: PathBuf,
}

#[derive(Debug, Clone, Serialize)]
pub struct InputInfo {
    pub path: PathBuf,
    pub sha256: String,
    pub frames: usize,
    pub fps: f64,
    pub width: i32,
    pub height: i32,
}

#[derive(Debug, Clone, Serialize)]
pub struct Parameters {
    pub edges: EdgeParams,
    pub track: TrackParams,
    pub fps_override: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Issue {
    pub frame: usize,
    pub status: &'static str,
    pub reason: String,
}

/// What a finished `process` hands back.
#[derive(Debug, Clone)]
pub struct Processed {
    pub track: Track,
    pub detections: Detections,
    pub calibration: Calibration,
    pub sidecar: Sidecar,
}

/// Write the track CSV.
pub fn write_track_csv(path: &Path, track: &Track, calib: &Calibration) -> Result<(), VisionError> {
    atomic_write(path, |w| -> Result<(), csv::Error> {
        let mut wr = csv::Writer::from_writer(w);
        wr.write_record(["frame", "t", "x", "y", "theta", "u", "v", "area", "status"])?;
        for r in &track.rows {
            let f =
                |v: Option<f64>, prec: usize| v.map(|x| format!("{x:.prec$}")).unwrap_or_default();
            let uv = r
                .pose
                .map(|p| calib.pixel_from_pool(Vector2::new(p[0], p[1])));
            wr.write_record([
                r.frame.to_string(),
                format!("{:.6}", r.t),
                f(r.pose.map(|p| p[0]), 6),
                f(r.pose.map(|p| p[1]), 6),
                f(r.pose.map(|p| p[2]), 6),
                f(uv.map(|p| p.x), 3),
                f(uv.map(|p| p.y), 3),
                f(r.area, 7),
                r.status.as_str().to_string(),
            ])?;
        }
        wr.flush()?;
        Ok(())
    })?;
    Ok(())
}

/// Run the whole job.
pub fn process(
    job: &ProcessJob,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Processed, VisionError> {
    process_with_workers(job, progress, None)
}

/// As [`process`] with a given number of detector threads (a batch running several videos at
/// once gives each a share of the cores).
pub fn process_with_workers(
    job: &ProcessJob,
    progress: &(dyn Fn(usize) + Sync),
    workers: Option<usize>,
) -> Result<Processed, VisionError> {
    // Fail before any work when an output folder cannot take files.
    for out in std::iter::once(&job.output).chain(job.overlay.iter()) {
        let dir = match out.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let probe = tempfile::Builder::new()
            .prefix(".eeltrack-probe-")
            .tempfile_in(&dir);
        if let Err(e) = probe {
            return Err(VisionError::Other(format!(
                "{}: cannot write into {}: {e}; choose another output with -o",
                out.display(),
                dir.display()
            )));
        }
    }
    let calibration = Calibration::load(&job.calib)?;
    let cfg = DetectConfig {
        edges: job.edges,
        fps: job.fps,
        keep_contours: job.overlay.is_some(),
        workers,
        min_area_m2: job.track.min_area_m2,
        max_area_m2: job.track.max_area_m2,
        min_elongation: job.track.min_elongation,
    };
    // The input's hash (provenance) is computed while the video is decoded.
    let (detections, sha) = std::thread::scope(|scope| {
        let hasher = scope.spawn(|| sha256_file(&job.input));
        let det = detect(&job.input, &calibration, &cfg, progress);
        (det, hasher.join())
    });
    let detections = detections?;
    let track = track(&detections.frames, &job.track);
    let mut counts = BTreeMap::new();
    for s in ["ok", "missing", "rejected", "interpolated"] {
        counts.insert(s, 0);
    }
    let mut issues = Vec::new();
    for r in &track.rows {
        *counts.entry(r.status.as_str()).or_insert(0) += 1;
        if r.status != Status::Ok {
            issues.push(Issue {
                frame: r.frame,
                status: r.status.as_str(),
                reason: r.reason.clone().unwrap_or_default(),
            });
        }
    }
    let sha = match sha {
        Ok(Ok(h)) => h,
        _ => "unavailable (a folder, or unreadable)".into(),
    };
    let sidecar = Sidecar {
        tool: BTreeMap::from([
            ("name", "eeltrack".to_string()),
            ("version", env!("CARGO_PKG_VERSION").to_string()),
        ]),
        input: InputInfo {
            path: job.input.clone(),
            sha256: sha,
            frames: track.rows.len(),
            fps: detections.fps,
            width: detections.info.width,
            height: detections.info.height,
        },
        calibration: calibration.clone(),
        parameters: Parameters {
            edges: job.edges,
            track: job.track,
            fps_override: job.fps,
        },
        counts,
        dropped_frames: detections.dropped.iter().map(|d| d.0).collect(),
        flips_resolved: track.flips_resolved,
        issues,
        output: job.output.clone(),
    };
    if let Some(ov) = &job.overlay {
        write_overlay(&job.input, ov, &detections, &track, &calibration)?;
    }
    write_track_csv(&job.output, &track, &calibration)?;
    let json =
        serde_json::to_string_pretty(&sidecar).map_err(|e| VisionError::Other(e.to_string()))?;
    atomic_write_str(&ProcessJob::sidecar(&job.output), &json)?;
    Ok(Processed {
        track,
        detections,
        calibration,
        sidecar,
    })
}

/// The QA overlay: every frame with the detected outline, centroid, heading arrow, the path so
/// far and the reprojected pool grid.
pub fn write_overlay(
    input: &Path,
    path: &Path,
    det: &Detections,
    track: &Track,
    calib: &Calibration,
) -> Result<(), VisionError> {
    let cv_err = |m: String| VisionError::Other(format!("{}: overlay: {m}", path.display()));
    let (mut source, info) = FrameSource::open(input).map_err(|_| {
        VisionError::Other(format!(
            "{}: cannot reopen for the overlay",
            input.display()
        ))
    })?;
    let tmp = temp_sibling(path)?;
    let mut out = VideoOut::create(&tmp, det.fps, info.width, info.height, 85).map_err(cv_err)?;
    let by_frame: BTreeMap<usize, usize> = track
        .rows
        .iter()
        .enumerate()
        .map(|(i, r)| (r.frame, i))
        .collect();
    // Pool grid every 0.5 m over the reference points' extent.
    let (mut lo, mut hi) = (
        Vector2::new(f64::MAX, f64::MAX),
        Vector2::new(f64::MIN, f64::MIN),
    );
    for p in &calib.points {
        lo = lo.inf(&Vector2::new(p.world_m[0], p.world_m[1]));
        hi = hi.sup(&Vector2::new(p.world_m[0], p.world_m[1]));
    }
    let (lo, hi) = (
        (lo / 0.5).map(f64::floor) * 0.5,
        (hi / 0.5).map(f64::ceil) * 0.5,
    );
    let mut path_px: Vec<Vector2<f64>> = Vec::new();
    let mut decoded = 0usize;
    let result = (|| -> Result<(), VisionError> {
        while let Some(f) = source.next_frame().map_err(|_| {
            VisionError::Other(format!(
                "{}: decode failed in the overlay pass",
                input.display()
            ))
        })? {
            let mut canvas = Canvas::from_frame(&f.image);
            let mut x = lo.x;
            while x <= hi.x + 1e-9 {
                let a = calib.pixel_from_pool(Vector2::new(x, lo.y));
                let b = calib.pixel_from_pool(Vector2::new(x, hi.y));
                canvas
                    .polyline(&[a, b], false, [200.0, 160.0, 60.0], 1)
                    .map_err(cv_err)?;
                x += 0.5;
            }
            let mut y = lo.y;
            while y <= hi.y + 1e-9 {
                let a = calib.pixel_from_pool(Vector2::new(lo.x, y));
                let b = calib.pixel_from_pool(Vector2::new(hi.x, y));
                canvas
                    .polyline(&[a, b], false, [200.0, 160.0, 60.0], 1)
                    .map_err(cv_err)?;
                y += 0.5;
            }
            let row_index = det.decoded_numbers.get(decoded).copied();
            decoded += 1;
            if let Some(&ri) = row_index.and_then(|fr| by_frame.get(&fr)) {
                let row = &track.rows[ri];
                let obs = det.frames.iter().find(|o| o.frame == row.frame);
                if let (Some(ci), Some(o)) = (row.chosen, obs) {
                    canvas
                        .polyline(&o.candidates[ci].contour_px, true, [0.0, 220.0, 0.0], 1)
                        .map_err(cv_err)?;
                }
                if let Some(p) = row.pose {
                    let c = Vector2::new(p[0], p[1]);
                    let cp = calib.pixel_from_pool(c);
                    let tip = calib.pixel_from_pool(c + 0.2 * Vector2::new(p[2].cos(), p[2].sin()));
                    path_px.push(cp);
                    canvas
                        .polyline(&path_px, false, [0.0, 200.0, 255.0], 1)
                        .map_err(cv_err)?;
                    canvas.disc(cp, 3.0, [0.0, 0.0, 255.0]).map_err(cv_err)?;
                    canvas
                        .arrow(cp, tip, [0.0, 0.0, 255.0], 2)
                        .map_err(cv_err)?;
                }
                let label = format!(
                    "frame {} t={:.2}s {}",
                    row.frame,
                    row.t,
                    row.status.as_str()
                );
                canvas
                    .text(Vector2::new(8.0, 18.0), &label, [255.0, 255.0, 255.0])
                    .map_err(cv_err)?;
            }
            out.write(&canvas.mat).map_err(cv_err)?;
        }
        Ok(())
    })();
    let fin = out.finish().map_err(cv_err);
    if let Err(e) = result.and(fin) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    commit(&tmp, path)?;
    Ok(())
}
