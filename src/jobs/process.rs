//! `eeltrack process`: one video (or image folder) → `<stem>.track.csv` + `<stem>.track.json`,
//! and optionally the QA overlay video.
//!
//! Track CSV columns (one row per frame, none dropped):
//! `frame` (number), `t` \[s\], `x`, `y` [m, pool frame], `theta` [rad, towards the head,
//! unwrapped], `u`, `v` [px, the centroid in the image], `area` \[m²\], `status`
//! (`ok|missing|rejected|interpolated`), `axis_length` [m, the silhouette's equivalent length
//! along its principal axis, √(12 λ₁/A): a straight body's length, less when bent; measured
//! without the model, unlike the posture's `length`]. Fields without a trustworthy value are
//! empty.
//!
//! Posture CSV (`<stem>.posture.csv`, one row per frame, the same frames):
//! `frame`, `t` \[s\], `phi1`…`phi{N−1}` [rad, joint angles head to tail, φ_j = θ_{j+1} − θ_j
//! counter-clockwise seen from above, N the model's links], `length` [m, the silhouette along
//! the fitted chain], `area` \[m²\], `status` (`ok|missing|rejected|interpolated`: rejected also
//! when the chain does not explain the silhouette), `residual` [m, coverage-weighted RMS
//! distance of the silhouette to the chain].

use crate::output::{atomic_write_str, commit, sha256_file, temp_sibling};
use crate::vision::calib::Calibration;
use crate::vision::clock::{find_missing_slots, repaired_time, ClockRepair, ClockSettings, Sample};
use crate::vision::cv::{Canvas, EdgeParams, FrameSource, VideoOut};
use crate::vision::phase::{ClockPhase, Commanded};
use crate::vision::pipeline::{detect, BodyPrior, DetectConfig, Detections, VisionError};
pub use crate::vision::posture_csv::write_posture_csv;
use crate::vision::posture_track::{posture_rows, PostureRow};
pub use crate::vision::sidecar::{
    ambiguous_head_warning, HeadTail, InputInfo, Issue, Parameters, PostureInfo, Sidecar,
    AMBIGUOUS_HEAD,
};
use crate::vision::track::{track, Status, Track, TrackParams, Travel};
pub use crate::vision::track_csv::{write_track_csv, TRACK_HEADER};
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
        let text = std::fs::read_to_string(path).map_err(|e| VisionError::Config {
            path: path.to_path_buf(),
            message: format!("cannot read the config: {e}"),
        })?;
        Self::from_toml(&text, path)
    }

    /// Parse a config's text; `path` is only used in messages.
    pub fn from_toml(text: &str, path: &Path) -> Result<ProcessConfigFile, VisionError> {
        let bad = |message: String| VisionError::Config {
            path: path.to_path_buf(),
            message,
        };
        let c: ProcessConfigFile = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
        validate_params(&c.edges, &c.track, None).map_err(|e| bad(e.to_string()))?;
        Ok(c)
    }
}

/// Every threshold of `process` finite and in range (bounds in `crate::limits`); the message
/// names the config key and its flag.
pub fn validate_params(
    e: &EdgeParams,
    t: &TrackParams,
    fps: Option<f64>,
) -> Result<(), VisionError> {
    use crate::limits::*;
    // (config key, flag, value, lower bound (None: strictly positive), upper bound).
    let ranges: [(&str, &str, f64, Option<f64>, f64); 16] = [
        (
            "[edges] background_half_window_s",
            "",
            e.background_half_window_s,
            Some(0.0),
            60.0,
        ),
        ("[edges] min_contrast", "", e.min_contrast, Some(0.0), 255.0),
        ("[edges] marker_mask_m", "", e.marker_mask_m, Some(0.0), 1.0),
        (
            "[edges] blur_sigma",
            "--blur-sigma",
            e.blur_sigma,
            Some(0.0),
            MAX_BLUR_SIGMA_PX,
        ),
        (
            "[edges] canny_low",
            "--canny-low",
            e.canny_low,
            Some(0.0),
            MAX_CANNY,
        ),
        (
            "[edges] canny_high",
            "--canny-high",
            e.canny_high,
            Some(0.0),
            MAX_CANNY,
        ),
        (
            "[edges] close_px",
            "--close-px",
            e.close_px as f64,
            Some(0.0),
            MAX_CLOSE_PX as f64,
        ),
        ("[edges] min_area_px", "", e.min_area_px, Some(0.0), 1e7),
        (
            "[track] area_tolerance",
            "",
            t.area_tolerance,
            Some(0.0),
            100.0,
        ),
        (
            "[track] min_elongation",
            "--min-elongation",
            t.min_elongation,
            Some(1.0),
            MAX_ELONGATION,
        ),
        ("[track] gate_margin", "", t.gate_margin, Some(0.0), 100.0),
        (
            "[track] max_gap",
            "--max-gap",
            t.max_gap as f64,
            Some(0.0),
            MAX_GAP_FRAMES as f64,
        ),
        (
            "[track] initial_heading",
            "--initial-heading",
            t.initial_heading.unwrap_or(0.0),
            Some(-MAX_HEADING_RAD),
            MAX_HEADING_RAD,
        ),
        (
            "[track] min_area_m2",
            "--min-area",
            t.min_area_m2,
            None,
            MAX_AREA_M2,
        ),
        (
            "[track] max_area_m2",
            "--max-area",
            t.max_area_m2,
            None,
            MAX_AREA_M2,
        ),
        (
            "[track] max_speed",
            "--max-speed",
            t.max_speed,
            None,
            MAX_GATE_SPEED_M_S,
        ),
    ];
    for (key, flag, v, lo, hi) in ranges {
        let what = if flag.is_empty() {
            key.to_string()
        } else {
            format!("{key} ({flag})")
        };
        match lo {
            Some(lo) => in_range(&what, v, lo, hi)?,
            None => positive(&what, v, hi)?,
        };
    }
    positive("[track] max_turn_rate", t.max_turn_rate, 1e4)?;
    if let Some(b) = t.body_area_m2 {
        positive("[track] body_area_m2", b, MAX_AREA_M2)?;
    }
    if e.canny_low > e.canny_high {
        return Err(VisionError::Settings(format!(
            "the Canny thresholds are reversed: low {} > high {} (--canny-low/--canny-high or [edges] canny_low/canny_high)",
            e.canny_low, e.canny_high
        )));
    }
    if t.min_area_m2 > t.max_area_m2 {
        return Err(VisionError::Settings(format!(
            "the area bounds are reversed: min {} m² > max {} m² (--min-area/--max-area or [track] min_area_m2/max_area_m2)",
            t.min_area_m2, t.max_area_m2
        )));
    }
    if let Some(f) = fps {
        in_range("frame rate --fps [Hz]", f, MIN_FPS, MAX_FPS)?;
    }
    Ok(())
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
    /// The run description, when the video has one, read once with its model: its body sizes
    /// the detector and the gates, its commands' phase is the clock's evidence, and (with no
    /// travel direction known) its simulation tells head from tail.
    pub run: Option<crate::estimate::run::RunSpec>,
}

impl ProcessJob {
    /// Default output: `<stem>.track.csv` beside the input.
    pub fn default_output(input: &Path) -> PathBuf {
        let stem = input
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "track".into());
        let dir = input.parent().unwrap_or(Path::new("."));
        crate::names::beside(dir, &stem, crate::names::TRACK_CSV)
    }
    /// The JSON sidecar of an output CSV: `x.track.csv` → `x.track.json`.
    pub fn sidecar(output: &Path) -> PathBuf {
        crate::names::sidecar_of_track(output)
    }
    /// The posture CSV beside a track CSV: `x.track.csv` → `x.posture.csv` (another name
    /// `y.csv` → `y.posture.csv`).
    pub fn posture_output(output: &Path) -> PathBuf {
        crate::names::posture_beside_track(output)
    }
}

/// `process` as the command line asks for it, before the files it implies are located.
#[derive(Debug, Clone)]
pub struct ProcessRequest {
    /// The video (or folder of numbered images).
    pub input: PathBuf,
    /// Thresholds: the `--config` file (or the defaults) with the flags applied.
    pub config: ProcessConfigFile,
    /// `--travel` was given: the run description's gait does not decide it.
    pub travel_given: bool,
    /// Run description (default: found beside the video).
    pub run: Option<PathBuf>,
    /// Calibration (default: found beside the video).
    pub calib: Option<PathBuf>,
    /// Track CSV (default `<stem>.track.csv` beside the video).
    pub output: Option<PathBuf>,
    pub overlay: Option<PathBuf>,
    pub fps: Option<f64>,
}

/// The shipped sample: `videos/pool_run.avi` with `calib/pool_run.calib.toml`.
pub fn sample() -> (PathBuf, PathBuf) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    (
        root.join("videos/pool_run.avi"),
        root.join("calib/pool_run.calib.toml"),
    )
}

impl ProcessRequest {
    /// Locate the run description and the calibration, default the output, and (with a run
    /// description and no `--travel`) take the travel direction from its gait.
    pub fn job(self) -> anyhow::Result<ProcessJob> {
        if !self.input.exists() {
            anyhow::bail!(
                "{}: no such file or folder; check the path",
                self.input.display()
            );
        }
        let mut cfg = self.config;
        let run = match crate::estimate::run::locate_run(&self.input, self.run.as_deref()) {
            Ok(p) => Some(crate::estimate::run::RunSpec::load(&p, None)?),
            Err(_) => None,
        };
        if !self.travel_given {
            if let Some(r) = &run {
                cfg.track.travel = r.expected_travel();
            }
        }
        let calib = Calibration::locate(&self.input, self.calib.as_deref())?;
        let output = self
            .output
            .unwrap_or_else(|| ProcessJob::default_output(&self.input));
        Ok(ProcessJob {
            input: self.input,
            calib,
            output,
            overlay: self.overlay,
            edges: cfg.edges,
            track: cfg.track,
            fps: self.fps,
            run,
        })
    }
}

impl Processed {
    /// What the terminal shows of a finished `process` of `input`: the frame counts, the
    /// calibration, the clock's repairs, the head/tail decision and warnings.
    pub fn messages(&self, input: &Path) -> Vec<String> {
        let s = &self.sidecar;
        let mut out = vec![
            format!(
                "{}: {} frames: {} ok, {} interpolated, {} rejected, {} missing ({} dropped); heading flips resolved: {}",
                input.display(),
                s.input.frames,
                s.counts["ok"],
                s.counts["interpolated"],
                s.counts["rejected"],
                s.counts["missing"],
                s.dropped_frames.len(),
                s.flips_resolved
            ),
            format!(
                "calibration {}: reprojection RMS {:.3} px, {:.2} mm",
                self.calibration.path.display(),
                self.calibration.reprojection_rms_px,
                self.calibration.reprojection_rms_mm
            ),
        ];
        if !self.calibration.outliers.is_empty() {
            out.push(format!(
                "eeltrack: warning: {}: RANSAC left out the reference points {} (they disagree with the others' homography); check their pixels and world positions",
                self.calibration.path.display(),
                self.calibration.outliers.join(", ")
            ));
        }
        for g in &s.repaired_gaps {
            out.push(format!(
                "clock: {} capture slot{} missing before frame {} (the container does not show it; {}): every later frame's t moved by {:.3} s",
                g.slots_missed,
                if g.slots_missed == 1 { "" } else { "s" },
                g.frame,
                match (g.evidence.method, g.evidence.phase_slots) {
                    ("commanded phase", Some(p)) => format!(
                        "across untracked frames the joints' lag behind the commands steps by {p:.2} slots"
                    ),
                    (_, Some(p)) => format!("the motion does, and the commands' phase says {p:.2} slots"),
                    (_, None) => "the motion does".to_string(),
                },
                g.slots_missed as f64 / s.input.fps,
            ));
        }
        for r in &s.repeated_frames {
            out.push(format!(
                "clock: frame {} repeats the previous frame (the motion stands still for one frame): left out",
                r.frame
            ));
        }
        if let Some(h) = s
            .head_tail
            .as_ref()
            .filter(|h| h.method == "commanded phase" && !h.ambiguous)
        {
            out.push(format!(
                "head/tail: {} by the joint angles against the commands (lag {:+.0} ms, within ±{:.2} s)",
                if h.flipped { "turned" } else { "kept as tracked" },
                1e3 * h.lag_s.unwrap_or(0.0),
                h.max_offset_s.unwrap_or(0.0)
            ));
        }
        if let Some(w) = s.head_tail.as_ref().and_then(|h| h.warning(input)) {
            out.push(format!("eeltrack: warning: {w}"));
        }
        out
    }
}

/// What a finished `process` hands back.
#[derive(Debug, Clone)]
pub struct Processed {
    pub track: Track,
    pub postures: Vec<PostureRow>,
    pub detections: Detections,
    pub calibration: Calibration,
    pub sidecar: Sidecar,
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
    // Never write over an input: every output (track, its sidecar, the posture, the overlay)
    // must name another file than the video, its calibration and its run description, and
    // replace nothing but a regular file.
    let (sidecar, posture) = (
        ProcessJob::sidecar(&job.output),
        ProcessJob::posture_output(&job.output),
    );
    let mut outputs = vec![
        (job.output.as_path(), "output (-o)"),
        (sidecar.as_path(), "output (-o; its sidecar .json)"),
        (posture.as_path(), "output (-o; its .posture.csv)"),
    ];
    if let Some(o) = &job.overlay {
        outputs.push((o.as_path(), "--overlay"));
    }
    let run_files: Vec<PathBuf> = job
        .run
        .iter()
        .flat_map(|r| std::iter::once(r.path.clone()).chain(r.named_files()))
        .collect();
    let inputs: Vec<&Path> = [job.input.as_path(), job.calib.as_path()]
        .into_iter()
        .chain(run_files.iter().map(PathBuf::as_path))
        .collect();
    crate::output::check_outputs(&outputs, &inputs)
        .map_err(|e| VisionError::Other(e.to_string()))?;
    validate_params(&job.edges, &job.track, job.fps)?;
    if let Some(o) = &job.overlay {
        crate::output::check_video_output(o, "--overlay")
            .map_err(|e| VisionError::Other(e.to_string()))?;
    }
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
    let mut calibration = Calibration::load(&job.calib)?;
    if job.edges.refine_markers {
        if let Ok(Some(gray)) = crate::vision::cv::first_gray_frame(&job.input) {
            calibration = calibration.with_refined_markers(&gray);
        }
    }
    let body = match &job.run {
        Some(r) => r.model.body.clone(),
        None => crate::dynamics::Body::reel2(),
    };
    let prior = BodyPrior::of(&body);
    check_scale(&calibration, prior.length_m)?;
    let mut track_params = job.track;
    if track_params.body_area_m2.is_none() {
        track_params.body_area_m2 = Some(prior.area_m2);
    }
    let cfg = DetectConfig {
        edges: job.edges,
        fps: job.fps,
        keep_contours: job.overlay.is_some(),
        workers,
        min_area_m2: job.track.min_area_m2,
        max_area_m2: job.track.max_area_m2,
        min_elongation: job.track.min_elongation,
        body: prior.clone(),
    };
    // The input's hash (provenance) is computed while the video is decoded.
    let (detections, sha) = std::thread::scope(|scope| {
        let hasher = scope.spawn(|| sha256_file(&job.input));
        let det = detect(&job.input, &calibration, &cfg, progress);
        (det, hasher.join())
    });
    let mut detections = detections?;
    let mut track = track(&detections.frames, &track_params);
    // The clock first: every later stage reads t.
    let commands = job.run.as_ref().and_then(commands_of_run);
    let clock = repair_clock(&mut detections, &track, prior.width_m, commands.as_ref());
    if clock != ClockRepair::default() {
        track = crate::vision::track::track(&detections.frames, &track_params);
    }
    let head_tail = match (&job.run, track_params.travel, track_params.initial_heading) {
        (Some(run), Travel::Unknown, None) => {
            let choice = head_tail_from_dynamics(
                &track,
                &job.output,
                run,
                commands.as_ref(),
                &|t: &Track| posture_rows(&detections.frames, t, prior.width_m),
            );
            if let Ok(c) = &choice {
                match c.travel {
                    Some(travel) => {
                        track_params.travel = travel;
                        track = crate::vision::track::track(&detections.frames, &track_params);
                    }
                    None if c.flipped => flip_track(&mut track),
                    None => {}
                }
            }
            Some(choice.unwrap_or_else(|e| HeadTail {
                method: "none",
                travel: None,
                flipped: false,
                ambiguous: false,
                lag_s: None,
                max_offset_s: None,
                detail: format!("could not simulate the run ({e}); continuity only"),
            }))
        }
        _ => None,
    };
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
    // The body as the video measures it (head and tail decided); the posture re-fitted
    // with the measured lengths where the model file's lie outside their intervals.
    let body_measured = if job.edges.posture {
        crate::vision::link_lengths::measure(&detections.frames, &track, &prior.link_lengths_m)
    } else {
        None
    };
    if let Some(m) = body_measured.as_ref().filter(|m| m.posture_refit) {
        crate::vision::link_lengths::refit_postures(
            &mut detections.frames,
            &track,
            &m.link_lengths_m,
        );
    }
    let postures = posture_rows(&detections.frames, &track, prior.width_m);
    let n_joints = prior.link_lengths_m.len().saturating_sub(1);
    let mut posture_counts = BTreeMap::new();
    for s in ["ok", "missing", "rejected", "interpolated"] {
        posture_counts.insert(s, 0);
    }
    for r in &postures {
        *posture_counts.entry(r.status.as_str()).or_insert(0) += 1;
    }
    let mut residuals: Vec<f64> = postures
        .iter()
        .filter(|r| r.status == Status::Ok)
        .filter_map(|r| r.residual)
        .collect();
    residuals.sort_by(f64::total_cmp);
    let posture_info = PostureInfo {
        output: ProcessJob::posture_output(&job.output),
        method: if job.edges.detector == crate::vision::cv::DetectorKind::Edges
            || !job.edges.posture
        {
            "none"
        } else {
            "chain fit to the coverage"
        },
        link_lengths_m: match body_measured.as_ref().filter(|m| m.posture_refit) {
            Some(m) => m.link_lengths_m.clone(),
            None => prior.link_lengths_m.clone(),
        },
        max_outside_share: crate::vision::posture_track::MAX_OUTSIDE_SHARE,
        max_rms_widths: crate::vision::posture_track::MAX_RMS_WIDTHS,
        counts: posture_counts,
        median_residual_m: residuals.get(residuals.len() / 2).copied(),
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
            track: track_params,
            body: prior,
            fps_override: job.fps,
        },
        counts,
        dropped_frames: detections.dropped.iter().map(|d| d.0).collect(),
        repaired_gaps: clock.gaps,
        repeated_frames: clock.repeats,
        flips_resolved: track.flips_resolved,
        head_tail,
        issues,
        output: job.output.clone(),
        posture: posture_info,
        body: body_measured,
    };
    if let Some(ov) = &job.overlay {
        write_overlay(&job.input, ov, &detections, &track, &postures, &calibration)?;
    }
    let json =
        serde_json::to_string_pretty(&sidecar).map_err(|e| VisionError::Other(e.to_string()))?;
    // The three files at once: each is written to a temporary, flushed to the disk and
    // renamed (`atomic_write`), and their flushes wait on the disk, not the processor. Errors
    // in the order track, posture, sidecar, as when they were written one after another.
    let (wrote_track, wrote_posture, wrote_sidecar) = std::thread::scope(|scope| {
        let posture =
            scope.spawn(|| write_posture_csv(&sidecar.posture.output, &postures, n_joints));
        let side = scope.spawn(|| atomic_write_str(&ProcessJob::sidecar(&job.output), &json));
        let track = write_track_csv(&job.output, &track, &calibration);
        (track, posture.join(), side.join())
    });
    let joined = |r: std::thread::Result<Result<(), crate::output::WriteError>>, path: PathBuf| {
        r.unwrap_or_else(|_| {
            Err(crate::output::WriteError {
                path,
                message: "its writer stopped unexpectedly; run again".into(),
            })
        })
    };
    wrote_track?;
    joined(wrote_posture, sidecar.posture.output.clone())?;
    joined(wrote_sidecar, ProcessJob::sidecar(&job.output))?;
    Ok(Processed {
        track,
        postures,
        detections,
        calibration,
        sidecar,
    })
}

/// The region the robot can be in (the calibration's `[pool] outline`, or its reference points'
/// hull with a margin) must hold the robot and not be absurdly large for it: more than 1.5 body
/// lengths across, less than 2000. A calibration whose `units` disagree with its values
/// (metres declared as `cm`) otherwise sends the detector looking for a robot a hundred times
/// too large for minutes and ends in "no blob".
fn check_scale(calibration: &Calibration, body_length_m: f64) -> Result<(), VisionError> {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in &calibration.pool_outline_m {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    if !(span.is_finite() && body_length_m > 0.0) {
        return Ok(());
    }
    let ratio = span / body_length_m;
    let hint = if ratio < 1.5 {
        "smaller than the robot: are the `world` values in metres while `units` says \"cm\" or \"mm\"?"
    } else if ratio > 2000.0 {
        "far larger than any pool for this robot: are the `world` values in cm or mm while `units` says \"m\"?"
    } else {
        return Ok(());
    };
    Err(VisionError::Other(format!(
        "{}: the region the robot can be in ({}) spans {} m, {ratio:.3} × the robot's length of {body_length_m:.3} m — {hint} Fix `units` (or the values) and run again",
        calibration.path.display(),
        calibration.outline_source,
        crate::estimate::figures::significant(span, 3)
    )))
}

/// The QA overlay: every frame with the detected outline, centroid, heading arrow, the path so
/// far and the reprojected pool grid.
pub fn write_overlay(
    input: &Path,
    path: &Path,
    det: &Detections,
    track: &Track,
    postures: &[PostureRow],
    calib: &Calibration,
) -> Result<(), VisionError> {
    let cv_err = |source: crate::vision::cv::CvError| VisionError::Overlay {
        path: path.to_path_buf(),
        source,
    };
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
                // The fitted chain: links in orange, the head end marked.
                if let Some(chain) = postures.get(ri).and_then(|p| p.chain.as_ref()) {
                    let px: Vec<Vector2<f64>> =
                        chain.iter().map(|q| calib.pixel_from_pool(*q)).collect();
                    canvas
                        .polyline(&px, false, [0.0, 140.0, 255.0], 1)
                        .map_err(cv_err)?;
                    for (k, q) in px.iter().enumerate() {
                        let r = if k == 0 { 3.0 } else { 2.0 };
                        canvas.disc(*q, r, [0.0, 140.0, 255.0]).map_err(cv_err)?;
                    }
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
    let fin = out.finish().map_err(|e| cv_err(e.naming(path)));
    if let Err(e) = result.and(fin) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    commit(tmp, path)?;
    Ok(())
}

/// Turn every heading of a track by π (head ↔ tail).
fn flip_track(track: &mut Track) {
    for r in &mut track.rows {
        if let Some(p) = r.pose.as_mut() {
            p[2] += std::f64::consts::PI;
        }
    }
}

/// The track as the comparison reads it (ok and interpolated rows with a pose).
fn measured(track: &Track, path: &Path) -> crate::estimate::run::MeasuredTrack {
    crate::estimate::run::MeasuredTrack {
        path: path.to_path_buf(),
        fixes: track
            .rows
            .iter()
            .filter(|r| matches!(r.status, Status::Ok | Status::Interpolated))
            .filter_map(|r| {
                r.pose.map(|pose| crate::estimate::run::Fix {
                    frame: r.frame,
                    t: r.t,
                    pose,
                    status: r.status,
                    silhouette: match (r.status, r.area, r.axis_length) {
                        (Status::Ok, Some(area_m2), Some(axis_length_m)) => {
                            Some(crate::estimate::run::Silhouette {
                                area_m2,
                                axis_length_m,
                            })
                        }
                        _ => None,
                    },
                })
            })
            .collect(),
        rows: track.rows.len(),
    }
}

/// Relative difference of the two assignments' residuals below which head and tail cannot be
/// told apart by the motion.
pub const HEAD_TAIL_TIE: f64 = 1e-3;

/// Head or tail, decided by the dynamics. The simulated body is observed as the camera sees
/// it; the share of its path travelled along its own heading, s = Σ Δp·ĥ / Σ |Δp|, says how
/// it swims: |s| ≥ ½ is a direction of travel (forward and backward gaits, replays of them).
/// Otherwise (turning in place, swimming sideways) both assignments are compared with the
/// simulation (phase and initial pose fitted for each) and the one with the smaller residual
/// is kept. The residuals include the joint angles when the blobs have a posture (`posture_of`
/// orients it by a track's headings): a body that hardly travels fits its path equally well
/// either way round (a current, or any drift the model lacks, can decide it wrongly), but the
/// commanded wave runs from the head.
fn head_tail_from_dynamics(
    track: &Track,
    output: &Path,
    run_file: &crate::estimate::run::RunSpec,
    commands: Option<&Commands>,
    posture_of: &dyn Fn(&Track) -> Vec<crate::vision::posture_track::PostureRow>,
) -> anyhow::Result<HeadTail> {
    use crate::estimate::fit::{fit, FitSetup, Loss, FIT_EVALUATIONS, FIT_TOL};
    use crate::estimate::model::{predict, Nuisance};
    use crate::estimate::run::Run;
    let run = Run::with_spec(measured(track, output), run_file)?;
    let model = run.model();
    let times: Vec<f64> = run.track.fixes.iter().map(|f| f.t).collect();
    if times.len() < 3 {
        anyhow::bail!("too few fixes");
    }
    let sim = predict(
        &model,
        &run.gait,
        &Nuisance {
            time_offset_s: 0.0,
            initial_pose: [0.0, 0.0, 0.0],
        },
        &times,
    )?;
    let (mut along, mut total) = (0.0, 0.0);
    for w in sim.windows(2) {
        let d = Vector2::new(w[1][0] - w[0][0], w[1][1] - w[0][1]);
        let h = 0.5 * (w[0][2] + w[1][2]);
        along += d.dot(&Vector2::new(h.cos(), h.sin()));
        total += d.norm();
    }
    let share = if total > 0.0 { along / total } else { 0.0 };
    if share.abs() >= 0.5 {
        let travel = if share > 0.0 {
            Travel::HeadFirst
        } else {
            Travel::TailFirst
        };
        return Ok(HeadTail {
            method: "simulated travel",
            travel: Some(travel),
            flipped: false,
            ambiguous: false,
            lag_s: None,
            max_offset_s: None,
            detail: format!(
                "the simulated body travels {:.0} % of its path along its heading",
                100.0 * share
            ),
        });
    }
    let mut flipped = track.clone();
    flip_track(&mut flipped);
    if let Some(c) = commands {
        if let Some(choice) = head_tail_from_phase(track, &flipped, c, share, posture_of) {
            return Ok(choice);
        }
    }
    let cost = |r: &Run| -> anyhow::Result<f64> {
        let setup = FitSetup {
            params: vec![],
            initial: vec![],
            loss: Loss::Squared,
            runs: std::slice::from_ref(r),
            models: vec![r.model()],
            start: None,
            tol: FIT_TOL,
            max_evaluations: FIT_EVALUATIONS,
            uncertainties: false,
        };
        Ok(fit(&setup)?.rss)
    };
    let mut turned = run.clone();
    turned.track = measured(&flipped, output);
    let posture_path = ProcessJob::posture_output(output);
    let mut run = run;
    for (r, t) in [(&mut run, track), (&mut turned, &flipped)] {
        let rows = posture_of(t)
            .into_iter()
            .map(|p| {
                let phi = if p.status == Status::Ok { p.phi } else { None };
                (p.frame, p.t, phi)
            })
            .collect();
        r.attach_posture_rows(&posture_path, rows)?;
    }
    let (a, b) = (cost(&run)?, cost(&turned)?);
    // Within 0.1 %, the gait looks the same from either end (a two-wave gait's joint pattern
    // reversed is itself shifted in time): the motion cannot tell the head, so keep the track.
    let ambiguous = (a - b).abs() <= HEAD_TAIL_TIE * a.max(b);
    Ok(HeadTail {
        method: "comparison",
        travel: None,
        flipped: !ambiguous && b < a,
        ambiguous,
        lag_s: None,
        max_offset_s: None,
        detail: format!(
            "the simulated body travels {:.0} % of its path along its heading; residual sum of squares {a:.6} as tracked, {b:.6} turned by π (path and joint angles){}",
            100.0 * share,
            if ambiguous {
                "; within 0.1 % of each other: the gait looks the same from either end, so the motion cannot tell the head; kept as tracked (--initial-heading or --travel decide)"
            } else {
                ""
            }
        ),
    })
}

/// The run's commanded gait and how far its clock may be from the video's, for the clock's
/// phase evidence and the head.
pub struct Commands {
    pub gait: crate::dynamics::gait::Gait,
    /// The run description's `[sync] max_offset_s` \[s\].
    pub max_offset_s: f64,
}

/// The commands of a run description on its model's joints (`None` when they cannot be
/// read: the head/tail choice then says why).
fn commands_of_run(run: &crate::estimate::run::RunSpec) -> Option<Commands> {
    let (_, gait) = run.gait().ok()?;
    Some(Commands {
        gait,
        max_offset_s: run.file.sync.max_offset_s(),
    })
}

/// The clock repaired: capture slots missing from the container found from the tracked
/// motion (centroid, heading and, where the posture is ok, joint angles; the commands' phase
/// as evidence), and every frame's `t` set to its true slot; frames the motion shows to
/// repeat their predecessor made lost (dropped). Returns what it found.
fn repair_clock(
    det: &mut Detections,
    track: &Track,
    width_m: f64,
    commands: Option<&Commands>,
) -> ClockRepair {
    let postures = posture_rows(&det.frames, track, width_m);
    let nj = postures
        .iter()
        .find_map(|p| p.phi.as_ref().map(Vec::len))
        .unwrap_or(0);
    let samples: Vec<Sample> = track
        .rows
        .iter()
        .zip(&postures)
        .filter(|(r, _)| r.status == Status::Ok)
        .filter_map(|(r, p)| {
            let pose = r.pose?;
            let phi = p.phi.as_ref().filter(|_| p.status == Status::Ok);
            let mut values = vec![Some(pose[0]), Some(pose[1]), Some(pose[2])];
            values.extend((0..nj).map(|j| phi.and_then(|v| v.get(j).copied())));
            Some(Sample {
                frame: r.frame,
                values,
            })
        })
        .collect();
    let mut names: Vec<String> = ["x", "y", "theta"].map(String::from).to_vec();
    names.extend((1..=nj).map(|j| format!("phi{j}")));
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let settings = ClockSettings::default();
    let phase = commands
        .filter(|c| nj > 0 && c.gait.n_joints() == nj)
        .map(|c| ClockPhase {
            commanded: Commanded {
                gait: &c.gait,
                // The joints' lag (servo delay plus the clocks' offset) before and after a
                // gap, which differ by the slots missed.
                max_lag_s: c.max_offset_s + 0.25 + settings.max_run as f64 / det.fps,
            },
            joints: 3..3 + nj,
        });
    let repair = find_missing_slots(
        &samples,
        &names,
        det.fps,
        &settings,
        phase
            .as_ref()
            .map(|p| p as &dyn crate::vision::clock::PhaseLag),
    );
    if !repair.gaps.is_empty() {
        for f in &mut det.frames {
            f.t = repaired_time(&repair.gaps, f.frame, det.fps);
        }
    }
    for r in &repair.repeats {
        if let Some(f) = det.frames.iter_mut().find(|f| f.frame == r.frame) {
            f.lost = Some(MOTION_REPEAT.to_string());
            f.candidates.clear();
            det.dropped.push((r.frame, MOTION_REPEAT.to_string()));
        }
    }
    det.dropped.sort();
    repair
}

/// Why a frame the motion shows to be a repeat is not used.
const MOTION_REPEAT: &str =
    "dropped (repeats the previous frame: every moving coordinate stands still for one frame)";

/// Mean squares of the two readings' joint angles against the commands within this factor
/// of each other: the clock cannot tell the head from the tail.
pub const HEAD_TAIL_PHASE_RATIO: f64 = 2.0;

/// Head or tail from the commanded phase: the joint angles as tracked and turned by π
/// (φ'_j = −φ_{N−j}) against the commands at lags within the run's `[sync] max_offset_s`.
/// The turn-in-place wave read from the other end is the same wave shifted by a quarter
/// period, so within a bound shorter than that only the right reading fits. `None` without
/// enough joint angles (then the dynamics decide).
fn head_tail_from_phase(
    track: &Track,
    flipped: &Track,
    commands: &Commands,
    share: f64,
    posture_of: &dyn Fn(&Track) -> Vec<crate::vision::posture_track::PostureRow>,
) -> Option<HeadTail> {
    let read = |t: &Track| -> Vec<(f64, Vec<f64>)> {
        posture_of(t)
            .into_iter()
            .filter(|p| p.status == Status::Ok)
            .filter_map(|p| Some((p.t, p.phi?)))
            .filter(|(_, phi)| phi.len() == commands.gait.n_joints())
            .collect()
    };
    let (a, b) = (read(track), read(flipped));
    if a.len() < 10 || b.len() < 10 {
        return None;
    }
    let c = Commanded {
        gait: &commands.gait,
        max_lag_s: commands.max_offset_s,
    };
    let (fa, fb) = (c.best_lag(&a)?, c.best_lag(&b)?);
    let (lo, hi) = (fa.mse_rad2.min(fb.mse_rad2), fa.mse_rad2.max(fb.mse_rad2));
    let ambiguous = hi < HEAD_TAIL_PHASE_RATIO * lo;
    let flipped = !ambiguous && fb.mse_rad2 < fa.mse_rad2;
    let kept = if flipped { fb } else { fa };
    let deg = |m: f64| m.sqrt().to_degrees();
    Some(HeadTail {
        method: "commanded phase",
        travel: None,
        flipped,
        ambiguous,
        lag_s: Some(kept.lag_s),
        max_offset_s: Some(commands.max_offset_s),
        detail: format!(
            "the simulated body travels {:.0} % of its path along its heading; joint angles against the commands at the best lag within ±{:.3} s: {:.2}° RMS at {:+.0} ms as tracked, {:.2}° RMS at {:+.0} ms turned by π{}",
            100.0 * share,
            commands.max_offset_s,
            deg(fa.mse_rad2),
            1e3 * fa.lag_s,
            deg(fb.mse_rad2),
            1e3 * fb.lag_s,
            if ambiguous {
                format!(
                    "; within a factor {HEAD_TAIL_PHASE_RATIO} in mean square: the commands' clock cannot tell the head within that bound, so kept as tracked (a tighter [sync] max_offset_s, --initial-heading or --travel decide)"
                )
            } else if flipped {
                "; turned".to_string()
            } else {
                "; kept as tracked".to_string()
            }
        ),
    })
}
