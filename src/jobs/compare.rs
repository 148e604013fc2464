//! The `compare` job: a track against its run's simulation (nuisance parameters only), its
//! residuals CSV, JSON, report and ghost overlay; and `process`'s comparison of a fresh track.

use crate::estimate::fit::{fit, FitSetup};
use crate::estimate::metrics::{compare_run, failures, Comparison};
use crate::estimate::run::Run;
use crate::output::atomic_write;
use crate::report::html::Page;
use serde_json::json;
use std::path::{Path, PathBuf};

pub use crate::estimate::metrics::FAILURE_FACTOR;
use crate::report::tables::report_runs;
pub use crate::report::tables::{joint_lines, metrics_text};

/// Write the residual series: `t,along,cross,heading` (s, m, m, rad).
pub fn write_residuals(path: &Path, c: &Comparison) -> anyhow::Result<()> {
    atomic_write(path, |w| -> Result<(), csv::Error> {
        let mut wr = csv::Writer::from_writer(w);
        wr.write_record(["t", "along", "cross", "heading"])?;
        for r in &c.residuals {
            wr.write_record([
                format!("{:.6}", r.t),
                format!("{:.6}", r.along_m),
                format!("{:.6}", r.cross_m),
                format!("{:.6}", r.heading_rad),
            ])?;
        }
        wr.flush()?;
        Ok(())
    })
    .map_err(anyhow::Error::from)
}

/// `compare`: nuisance-only fit of one run, then its metrics.
pub struct CompareOutcome {
    pub comparison: Comparison,
    pub json: serde_json::Value,
}

pub fn compare(
    run: &Run,
    residuals_csv: &Path,
    report: Option<&Path>,
) -> anyhow::Result<CompareOutcome> {
    run.check_comparable()?;
    let model = run.model();
    let setup = FitSetup::new(std::slice::from_ref(run), vec![model.clone()]);
    let f = fit(&setup)?;
    let c = compare_run(run, &f.models[0], &f.nuisance[0])?;
    write_residuals(residuals_csv, &c)?;
    let ms = vec![c.metrics.clone()];
    let json = json!({
        "runs": ms,
        "failures": failures(&ms, FAILURE_FACTOR),
        "joint_findings": ms.iter().flat_map(|m| m.joints.as_ref().map(|j| crate::estimate::metrics::joint_findings(&m.name, j)).unwrap_or_default()).collect::<Vec<_>>(),
        "model": run.model_label,
        "run_file": run.run_file,
        "residuals_csv": residuals_csv,
    });
    if let Some(dir) = report {
        std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
        let mut page = Page::new(&format!("eeltrack compare: {}", run.name));
        page.para(&format!(
            "Model {} against the track {}; gait `{}` from {}. Nuisance parameters fitted: time offset {:.3} s, initial pose ({:.4} m, {:.4} m, {:.4} rad).",
            run.model_label,
            run.track.path.display(),
            run.gait_name,
            run.run_file.display(),
            f.nuisance[0].time_offset_s,
            f.nuisance[0].initial_pose[0],
            f.nuisance[0].initial_pose[1],
            f.nuisance[0].initial_pose[2]
        ));
        report_runs(&mut page, dir, std::slice::from_ref(&c))?;
        page.write(dir, &json).map_err(anyhow::Error::from)?;
    }
    Ok(CompareOutcome {
        comparison: c,
        json,
    })
}

pub use crate::jobs::overlay::ghost_overlay;

/// Default residual CSV of a track: `<stem>.residuals.csv` beside it.
pub fn default_residuals(track: &Path) -> PathBuf {
    let dir = track.parent().unwrap_or(Path::new("."));
    crate::names::residuals_in(dir, track)
}

/// `eeltrack compare`'s configuration.
#[derive(Debug, Clone)]
pub struct CompareJob {
    /// Track CSV written by `process`.
    pub track: PathBuf,
    /// Run description (default: found beside the track).
    pub run: Option<PathBuf>,
    /// Model TOML overriding the run description's.
    pub model: Option<PathBuf>,
    /// Effects added to the model (`--effect`).
    pub effects: Vec<crate::dynamics::effects::catalog::EffectInstance>,
    pub json: Option<PathBuf>,
    pub report: Option<PathBuf>,
    /// Residual CSV; `None`: `<stem>.residuals.csv` beside the track.
    pub residuals: Option<PathBuf>,
    /// Ghost overlay video.
    pub overlay: Option<PathBuf>,
}

/// What a finished `compare` hands back: the comparison and the note on what was clipped.
pub struct Compared {
    pub comparison: Comparison,
    pub clipped: Option<String>,
}

/// Run a [`CompareJob`]: load the run, check the outputs (the overlay's also against the video
/// and calibration it reads), compare, write the residuals, JSON, report and overlay.
pub fn run_compare(job: &CompareJob) -> anyhow::Result<Compared> {
    let mut run = Run::load(&job.track, job.run.as_deref(), job.model.as_deref())?;
    super::add_effects(&mut run.model.effects, &job.effects)?;
    let residuals = job
        .residuals
        .clone()
        .unwrap_or_else(|| default_residuals(&job.track));
    let mut inputs = super::run_inputs(std::slice::from_ref(&run));
    if let Some(o) = &job.overlay {
        crate::output::check_video_output(o, "--overlay")?;
    }
    if let (Some(_), Some((video, calib))) = (&job.overlay, &run.video) {
        inputs.extend([video.as_path(), calib.as_path()]);
    }
    super::check_outputs(
        &[
            (Some(residuals.as_path()), "--residuals"),
            (job.json.as_deref(), "--json"),
            (job.overlay.as_deref(), "--overlay"),
        ],
        &inputs,
    )?;
    let out = compare(&run, &residuals, job.report.as_deref())?;
    if let Some(j) = &job.json {
        crate::output::atomic_write_str(j, &serde_json::to_string_pretty(&out.json)?)?;
    }
    if let Some(ov) = &job.overlay {
        let model = run.model();
        let n = crate::estimate::model::Nuisance {
            time_offset_s: out.comparison.metrics.time_offset_s,
            initial_pose: out.comparison.metrics.initial_pose,
        };
        ghost_overlay(&run, &model, &n, ov)?;
    }
    Ok(Compared {
        comparison: out.comparison,
        clipped: clipped_note(&run),
    })
}

/// How much of the track lies past the end of the commands (not compared): a note for a frame
/// or two, a warning when it is a noticeable share of the run; `None` when nothing is.
pub fn clipped_note(run: &Run) -> Option<String> {
    if run.clipped_s <= 0.0 {
        return None;
    }
    let span = run.track.fixes.last().map_or(0.0, |f| f.t) + run.clipped_s;
    let what = if run.clipped_s > 0.1 * span.max(1e-9) {
        "warning"
    } else {
        "note"
    };
    Some(format!(
        "{what}: the last {:.2} s of the {:.2} s track lie past the end of the commands ({}) and were not compared",
        run.clipped_s,
        span,
        run.run_file.display()
    ))
}

/// `process`'s comparison of the track it has just written with its run's simulation: the
/// residuals, `<stem>.compare.json` and the path figure beside the track. The track is read
/// back from its CSV, so that this comparison is exactly the one `compare` makes later.
/// Returns the lines to show.
pub fn compare_fresh_track(
    track: &Path,
    spec: &crate::estimate::run::RunSpec,
) -> anyhow::Result<Vec<String>> {
    let run = Run::load_with(track, spec)?;
    let residuals = default_residuals(track);
    let out = compare(&run, &residuals, None)?;
    let json_path = track.with_file_name(format!(
        "{}{}",
        crate::estimate::run::run_stem(track),
        crate::names::COMPARE_JSON
    ));
    crate::output::atomic_write_str(&json_path, &serde_json::to_string_pretty(&out.json)?)?;
    let figs = crate::report::html::run_figures(&out.comparison);
    let dir = track.parent().unwrap_or(Path::new("."));
    let png = crate::report::html::write_figure(dir, &figs[0].0, &figs[0].1)?;
    let mut lines: Vec<String> = metrics_text(std::slice::from_ref(&out.comparison.metrics))
        .lines()
        .map(str::to_string)
        .collect();
    lines.extend(clipped_note(&run));
    lines.push(format!(
        "compared with {} ({}): {}, {}",
        spec.path.display(),
        run.gait_name,
        json_path.display(),
        png.display()
    ));
    Ok(lines)
}
