//! The file-name conventions every command shares: what sits beside a track or a video. Pure
//! functions of paths (nothing is read here); `jobs` applies them, the run loader looks for
//! the files they name.

use std::path::{Path, PathBuf};

/// The suffixes of the files beside a video or a track, `<stem><SUFFIX>`.
pub const TRACK_CSV: &str = ".track.csv";
pub const POSTURE_CSV: &str = ".posture.csv";
pub const RESIDUALS_CSV: &str = ".residuals.csv";
pub const COMPARE_JSON: &str = ".compare.json";
pub const RUN_TOML: &str = ".run.toml";
pub const CALIB_TOML: &str = ".calib.toml";
pub const CALIB_PNG: &str = ".calib.png";
pub const TRUTH_CSV: &str = ".truth.csv";
/// A batch's per-video stamp in its output folder.
pub const BATCH_JSON: &str = ".batch.json";

/// `<stem><suffix>` in `dir`.
pub fn beside(dir: &Path, stem: &str, suffix: &str) -> PathBuf {
    dir.join(format!("{stem}{suffix}"))
}

/// `pool_run.track.csv` → `pool_run`.
pub fn run_stem(track: &Path) -> String {
    let name = track
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    for suffix in [TRACK_CSV, ".csv", ".avi"] {
        if let Some(s) = name.strip_suffix(suffix) {
            return s.to_string();
        }
    }
    track
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or(name)
}

/// The posture CSV beside a track CSV: `x.track.csv` → `x.posture.csv` (another name
/// `y.csv` → `y.posture.csv`).
pub fn posture_beside_track(track: &Path) -> PathBuf {
    let name = track
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = name
        .strip_suffix(TRACK_CSV)
        .or_else(|| name.strip_suffix(".csv"))
        .unwrap_or(&name);
    track.with_file_name(format!("{stem}{POSTURE_CSV}"))
}

/// The tracker's JSON sidecar of a track CSV: `x.track.csv` → `x.track.json` (any `y.csv` →
/// `y.json`).
pub fn sidecar_of_track(track: &Path) -> PathBuf {
    track.with_extension("json")
}

/// The residual series of a comparison, `<stem>.residuals.csv`, in `dir`.
pub fn residuals_in(dir: &Path, track: &Path) -> PathBuf {
    beside(dir, &run_stem(track), RESIDUALS_CSV)
}

/// The figures `simulate --plot P` writes beside P: `path.png` → `path.heading.png`,
/// `path.joints.png` (the same extension).
pub fn plot_companions(plot: &Path) -> [PathBuf; 2] {
    let stem = plot.file_stem().unwrap_or_default().to_string_lossy();
    let ext = plot.extension().unwrap_or_default().to_string_lossy();
    ["heading", "joints"].map(|what| plot.with_file_name(format!("{stem}.{what}.{ext}")))
}
