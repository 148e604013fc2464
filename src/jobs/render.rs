//! `eeltrack render`: a simulation of a [`SimSetup`] drawn as a pool video, with its ground
//! truth and calibration beside it.

use super::simulate::SimSetup;
use crate::dynamics::simulate;
use crate::vision::render::{frames_from_simulation, render, Realism, Scene};
use std::path::{Path, PathBuf};

/// `eeltrack render`'s configuration.
#[derive(Debug, Clone)]
pub struct RenderJob {
    pub setup: SimSetup,
    /// The video: `.avi` (Motion-JPEG) or `.mp4` (MPEG-4 Part 2).
    pub output: PathBuf,
    /// Ground-truth CSV; `None`: `<stem>.truth.csv` beside the video.
    pub truth: Option<PathBuf>,
    /// Calibration TOML; `None`: `<stem>.calib.toml` beside the video.
    pub calib: Option<PathBuf>,
    /// Frames with a glare blob, frames the camera drops (repeats), capture slots it misses.
    pub glare: usize,
    pub drop: usize,
    pub lose: usize,
    /// Sensor noise σ [gray levels].
    pub noise: f64,
    /// JPEG quality (0–100).
    pub quality: i32,
    pub seed: u64,
    /// Real pool footage's conditions ([`Realism::pool`]).
    pub realistic: bool,
}

/// What a finished render hands back.
pub struct Rendered {
    /// Capture slots simulated (frames written: this less `lost_slots`).
    pub slots: usize,
    pub lost_slots: Vec<usize>,
    pub output: PathBuf,
    pub truth: PathBuf,
    pub calib: PathBuf,
}

impl RenderJob {
    /// The truth and calibration files the job writes.
    pub fn companions(&self) -> (PathBuf, PathBuf) {
        let stem = self
            .output
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "render".into());
        let dir = self
            .output
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
        (
            self.truth
                .clone()
                .unwrap_or_else(|| crate::names::beside(&dir, &stem, crate::names::TRUTH_CSV)),
            self.calib
                .clone()
                .unwrap_or_else(|| crate::names::beside(&dir, &stem, crate::names::CALIB_TOML)),
        )
    }
}

/// Run a [`RenderJob`]: check the outputs, simulate (starting in the pool's middle unless told
/// otherwise), refuse a robot that leaves the pool, render.
pub fn run_render(job: &RenderJob) -> anyhow::Result<Rendered> {
    let ext = job
        .output
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if ext != "avi" && ext != "mp4" {
        anyhow::bail!(
            "{}: render writes a Motion-JPEG AVI or an MPEG-4 MP4; give an output ending in .avi or .mp4",
            job.output.display()
        );
    }
    let (truth, calib) = job.companions();
    super::check_outputs(
        &[
            (Some(&job.output), "-o"),
            (Some(&truth), "--truth"),
            (Some(&calib), "--calib"),
        ],
        &job.setup.inputs(),
    )?;
    let mut scene = Scene {
        noise_sigma: job.noise,
        seed: job.seed,
        quality: job.quality,
        realism: if job.realistic {
            Realism::pool()
        } else {
            Realism::default()
        },
        ..Scene::default()
    };
    // The robot starts in the pool's middle unless told otherwise (the pool's corner, the
    // simulation's origin, would put half of it on the deck).
    let [l, w] = scene.pool_m;
    let p = job.setup.prepare(scene.fps, [0.5 * l, 0.5 * w])?;
    let res = simulate(&p.body, &p.effects, &p.gait, &p.config)?;
    let frames = frames_from_simulation(&p.body, &res);
    let n = frames.len();
    // A video in which the robot is not in the pool cannot be tracked: refuse it before
    // rendering, saying when and where it leaves.
    let outside: Vec<(f64, f64, f64)> = frames
        .iter()
        .filter_map(|(t, links)| {
            links
                .iter()
                .find(|s| !(0.0..=l).contains(&s.pos.x) || !(0.0..=w).contains(&s.pos.y))
                .map(|s| (*t, s.pos.x, s.pos.y))
        })
        .collect();
    if let Some(&(t, x, y)) = outside.first() {
        anyhow::bail!(
            "the robot is (partly) outside the {l} m × {w} m pool in {} of {n} frames, first at t = {t:.2} s with a link at ({x:.2}, {y:.2}) m: nothing could be tracked there; start it inside with --x0, --y0 (the pool's centre is {:.1}, {:.1}), turn it with --theta0, or shorten --duration",
            outside.len(),
            0.5 * l,
            0.5 * w
        );
    }
    let spread = |k: usize, salt: usize| -> Vec<usize> {
        (0..k.min(n))
            .map(|i| ((i * 2 + 1) * n / (2 * k.max(1)) + salt) % n.max(1))
            .collect()
    };
    scene.glare_frames = spread(job.glare, 3);
    scene.dropped_frames = spread(job.drop, 7).into_iter().filter(|&f| f > 0).collect();
    scene.lost_slots = spread(job.lose, 11)
        .into_iter()
        .filter(|&f| f > 0 && !scene.dropped_frames.contains(&f))
        .collect();
    render(&scene, &p.body, &frames, &job.output, &truth, &calib)?;
    Ok(Rendered {
        slots: n,
        lost_slots: scene.lost_slots,
        output: job.output.clone(),
        truth,
        calib,
    })
}
