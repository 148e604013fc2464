//! The commands behind the command line: each `run_*` turns its parsed arguments into a job of
//! the library, runs it and prints what the user reads. Shared by both executables (`main.rs`,
//! `eeltrack-vision`); each calls only the commands it links.

use crate::cli::{
    BatchArgs, CalibrateArgs, CompareArgs, DiagnoseArgs, FitArgs, ProcessArgs, RenderArgs,
    SimulateArgs,
};
use anyhow::{bail, Context, Result};
use eeltrack::dynamics::effects::catalog::EffectInstance;
use eeltrack::dynamics::effects::EffectSet;
use eeltrack::dynamics::gait::{Gait, SpecSource};
use eeltrack::dynamics::{simulate, Body, Method, SimConfig, Start};
use eeltrack::estimate::fit::Loss;
use eeltrack::estimate::run::{locate_run, Run};
use eeltrack::jobs::compare as cmpcmd;
use eeltrack::jobs::process::{process, ProcessConfigFile, ProcessJob};
use eeltrack::vision::calib::Calibration;
use eeltrack::vision::render::{frames_from_simulation, render, Scene};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

fn progress_bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames, {per_sec}, ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

/// The shipped sample: `videos/pool_run.avi` with `calib/pool_run.calib.toml`.
fn sample_paths() -> (PathBuf, PathBuf) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    (
        root.join("videos/pool_run.avi"),
        root.join("calib/pool_run.calib.toml"),
    )
}

pub fn run_process(a: ProcessArgs) -> Result<()> {
    let (input, default_calib) = match &a.input {
        Some(p) => (p.clone(), None),
        None => {
            let (v, c) = sample_paths();
            (v, Some(c))
        }
    };
    if !input.exists() {
        bail!(
            "{}: no such file or folder; check the path",
            input.display()
        );
    }
    let mut file_cfg = match &a.config {
        Some(p) => ProcessConfigFile::load(p)?,
        None => ProcessConfigFile::default(),
    };
    a.apply(&mut file_cfg);
    // With a run description, the gait says which way the robot swims (unless --travel did).
    let run_file = locate_run(&input, a.run.as_deref()).ok();
    if a.travel.is_none() {
        if let Some(g) = run_file
            .as_deref()
            .and_then(eeltrack::estimate::run::gait_name_of)
        {
            file_cfg.track.travel = eeltrack::estimate::run::expected_travel(&g);
        }
    }
    let explicit = a.calib.clone().or(default_calib);
    let calib = Calibration::locate(&input, explicit.as_deref())?;
    let output = a
        .output
        .clone()
        .unwrap_or_else(|| ProcessJob::default_output(&input));
    let job = ProcessJob {
        input: input.clone(),
        calib,
        output,
        overlay: a.overlay.clone(),
        edges: file_cfg.edges,
        track: file_cfg.track,
        fps: a.fps,
        run: run_file.clone(),
    };
    let total = eeltrack::vision::pipeline::probe(&input)
        .map(|i| i.frame_count)
        .unwrap_or(0);
    let pb = progress_bar(total as u64, "tracking");
    let done = process(&job, &|n| pb.inc(n as u64))?;
    pb.finish_and_clear();
    let s = &done.sidecar;
    eprintln!(
        "{}: {} frames: {} ok, {} interpolated, {} rejected, {} missing ({} dropped); heading flips resolved: {}",
        input.display(),
        s.input.frames,
        s.counts["ok"],
        s.counts["interpolated"],
        s.counts["rejected"],
        s.counts["missing"],
        s.dropped_frames.len(),
        s.flips_resolved
    );
    eprintln!(
        "calibration {}: reprojection RMS {:.3} px, {:.2} mm",
        done.calibration.path.display(),
        done.calibration.reprojection_rms_px,
        done.calibration.reprojection_rms_mm
    );
    if !done.calibration.outliers.is_empty() {
        eprintln!(
            "eeltrack: warning: {}: RANSAC left out the reference points {} (they disagree with the others' homography); check their pixels and world positions",
            done.calibration.path.display(),
            done.calibration.outliers.join(", ")
        );
    }
    for g in &s.repaired_gaps {
        eprintln!(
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
        );
    }
    for r in &s.repeated_frames {
        eprintln!(
            "clock: frame {} repeats the previous frame (the motion stands still for one frame): left out",
            r.frame
        );
    }
    if let Some(h) = s
        .head_tail
        .as_ref()
        .filter(|h| h.method == "commanded phase")
    {
        if !h.ambiguous {
            eprintln!(
                "head/tail: {} by the joint angles against the commands (lag {:+.0} ms, within ±{:.2} s)",
                if h.flipped { "turned" } else { "kept as tracked" },
                1e3 * h.lag_s.unwrap_or(0.0),
                h.max_offset_s.unwrap_or(0.0)
            );
        }
    }
    if let Some(w) = s.head_tail.as_ref().and_then(|h| h.warning(&input)) {
        eprintln!("eeltrack: warning: {w}");
    }
    if s.counts["ok"] == 0 {
        bail!(
            "{}: {} (the track {} is written, every row without a fix)",
            input.display(),
            s.nothing_tracked(),
            job.output.display()
        );
    }
    println!("{}", job.output.display());
    // With a run description, compare with the simulation of its gait. Tracking has
    // succeeded and its outputs are written: a comparison that cannot run is a warning.
    if let Some(run_file) = run_file {
        if let Err(e) = process_compare(&job.output, &run_file) {
            eprintln!("eeltrack: warning: the track is written, but the comparison with {} was not made: {e:#}", run_file.display());
        }
    }
    Ok(())
}

/// Refuse, before any work, outputs that would overwrite one of the job's inputs or another
/// of its outputs, or replace anything but a regular file. Each output comes with its flag.
fn check_outputs(outputs: &[(Option<&Path>, &str)], inputs: &[&Path]) -> Result<()> {
    let outs: Vec<(&Path, &str)> = outputs
        .iter()
        .filter_map(|(p, f)| p.map(|p| (p, *f)))
        .collect();
    eeltrack::output::check_outputs(&outs, inputs)?;
    Ok(())
}

/// `--effect` specs added to a model's effects; an effect named twice (two `--effect`s, or one
/// the model file has already) is refused.
fn add_effects(list: &mut Vec<EffectInstance>, specs: &[String]) -> Result<()> {
    for spec in specs {
        list.push(EffectInstance::parse(spec)?);
    }
    eeltrack::dynamics::effects::catalog::check_unique(list)?;
    Ok(())
}

/// The files every run of a job was read from.
fn run_inputs(runs: &[Run]) -> Vec<&Path> {
    runs.iter()
        .flat_map(|r| r.inputs.iter().map(PathBuf::as_path))
        .collect()
}

/// Say how much of the track lies past the end of the commands (not compared): a note for a
/// frame or two, a warning when it is a noticeable share of the run.
fn note_clipped(run: &Run) {
    if run.clipped_s <= 0.0 {
        return;
    }
    let span = run.track.fixes.last().map_or(0.0, |f| f.t) + run.clipped_s;
    let what = if run.clipped_s > 0.1 * span.max(1e-9) {
        "warning"
    } else {
        "note"
    };
    eprintln!(
        "{what}: the last {:.2} s of the {:.2} s track lie past the end of the commands ({}) and were not compared",
        run.clipped_s,
        span,
        run.run_file.display()
    );
}

/// `process`'s comparison of a fresh track with its run's simulation.
fn process_compare(track: &Path, run_file: &Path) -> Result<()> {
    let run = Run::load(track, Some(run_file), None)?;
    let residuals = cmpcmd::default_residuals(track);
    let out = cmpcmd::compare(&run, &residuals, None)?;
    let json_path = track.with_file_name(format!(
        "{}.compare.json",
        eeltrack::estimate::run::run_stem(track)
    ));
    eeltrack::output::atomic_write_str(&json_path, &serde_json::to_string_pretty(&out.json)?)?;
    let figs = eeltrack::report::html::run_figures(&out.comparison);
    let dir = track.parent().unwrap_or(Path::new("."));
    let png = eeltrack::report::html::write_figure(dir, &figs[0].0, &figs[0].1)?;
    eprint!(
        "{}",
        cmpcmd::metrics_text(std::slice::from_ref(&out.comparison.metrics))
    );
    note_clipped(&run);
    eprintln!(
        "compared with {} ({}): {}, {}",
        run_file.display(),
        run.gait_name,
        json_path.display(),
        png.display()
    );
    Ok(())
}

pub fn run_compare(a: CompareArgs) -> Result<()> {
    let mut run = Run::load(&a.track, a.run.as_deref(), a.model.as_deref())?;
    add_effects(&mut run.effects, &a.effects.effect)?;
    let residuals = a
        .residuals
        .clone()
        .unwrap_or_else(|| cmpcmd::default_residuals(&a.track));
    let mut inputs = run_inputs(std::slice::from_ref(&run));
    if let Some(o) = &a.overlay {
        eeltrack::output::check_video_output(o, "--overlay")?;
    }
    if let (Some(_), Some((video, calib))) = (&a.overlay, &run.video) {
        inputs.extend([video.as_path(), calib.as_path()]);
    }
    check_outputs(
        &[
            (Some(residuals.as_path()), "--residuals"),
            (a.json.as_deref(), "--json"),
            (a.overlay.as_deref(), "--overlay"),
        ],
        &inputs,
    )?;
    let out = cmpcmd::compare(&run, &residuals, a.report.as_deref())?;
    note_clipped(&run);
    if let Some(j) = &a.json {
        eeltrack::output::atomic_write_str(j, &serde_json::to_string_pretty(&out.json)?)?;
    }
    if let Some(ov) = &a.overlay {
        let model = run.model();
        let n = eeltrack::estimate::model::Nuisance {
            time_offset_s: out.comparison.metrics.time_offset_s,
            initial_pose: out.comparison.metrics.initial_pose,
        };
        cmpcmd::ghost_overlay(&run, &model, &n, ov)?;
    }
    print!(
        "{}",
        cmpcmd::metrics_text(std::slice::from_ref(&out.comparison.metrics))
    );
    for f in eeltrack::estimate::metrics::failures(
        std::slice::from_ref(&out.comparison.metrics),
        cmpcmd::FAILURE_FACTOR,
    ) {
        println!("FAILS: {f}");
    }
    Ok(())
}

/// Progress of a batch: bars with ETA on a terminal, log lines otherwise.
struct BatchProgress {
    multi: indicatif::MultiProgress,
    overall: ProgressBar,
    terminal: bool,
}

impl eeltrack::jobs::batch::BatchHooks for BatchProgress {
    fn start(&self, video: &Path, frames: usize) -> Box<dyn Fn(usize) + Sync + Send> {
        if !self.terminal {
            eprintln!("batch: start {}", video.display());
            return Box::new(|_| {});
        }
        let pb = self.multi.insert_before(
            &self.overall,
            progress_bar(
                frames as u64,
                &video
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
            ),
        );
        Box::new(move |n| pb.inc(n as u64))
    }
    fn finish(&self, e: &eeltrack::jobs::batch::Entry) {
        self.overall.inc(1);
        let what = if e.status == eeltrack::jobs::batch::EntryStatus::Ok {
            if e.recomputed {
                "done"
            } else {
                "up to date"
            }
        } else {
            "FAILED"
        };
        let line = format!(
            "batch: {what} {}{}",
            e.video.display(),
            if e.reason.is_empty() {
                String::new()
            } else {
                format!(": {}", e.reason)
            }
        );
        if self.terminal {
            self.multi.println(line).ok();
        } else {
            eprintln!("{line}");
        }
    }
}

pub fn run_batch(a: BatchArgs) -> Result<()> {
    use std::io::IsTerminal;
    // The report is written after every video: a path it cannot be is refused first.
    if let Some(r) = a.report.as_deref().filter(|r| r.exists() && !r.is_dir()) {
        bail!(
            "--report {}: exists and is not a folder; the report is a folder (report.html and its figures): give a folder path",
            r.display()
        );
    }
    if !a.merge.is_empty() {
        let out = a
            .out
            .clone()
            .context("--merge needs --out DIR for the joined summary")?;
        std::fs::create_dir_all(&out)
            .with_context(|| format!("{}: cannot create", out.display()))?;
        let s = eeltrack::jobs::batch::merge_into(&a.merge, &out)?;
        let html = match &a.report {
            Some(r) => Some(eeltrack::jobs::batch::report(r, &s)?),
            None => None,
        };
        return finish_batch(&s, &out, html.as_deref());
    }
    let input = a.input.clone().context("give a folder or a manifest")?;
    if !input.exists() {
        bail!("{}: no such folder or manifest", input.display());
    }
    let videos = eeltrack::jobs::batch::discover(&input)?;
    let base = if input.is_dir() {
        input.clone()
    } else {
        input.parent().map(Path::to_path_buf).unwrap_or_default()
    };
    let out = a.out.clone().unwrap_or_else(|| base.join("eeltrack-batch"));
    let config = match &a.config {
        Some(p) => ProcessConfigFile::load(p)?,
        None => ProcessConfigFile::default(),
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let job = eeltrack::jobs::batch::BatchJob {
        videos,
        out: out.clone(),
        jobs: a.jobs.unwrap_or((cores / 2).max(1)),
        force: a.force,
        shard: a.shard,
        config,
    };
    let terminal = std::io::stderr().is_terminal();
    let multi = indicatif::MultiProgress::new();
    let total = job.shard.map_or(job.videos.len(), |s| {
        job.videos
            .iter()
            .enumerate()
            .filter(|(i, _)| i % s.count == s.index - 1)
            .count()
    });
    let overall = multi.add(ProgressBar::new(total as u64));
    overall.set_style(
        ProgressStyle::with_template("batch [{bar:40}] {pos}/{len} videos, ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    if !terminal {
        overall.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let hooks = BatchProgress {
        multi,
        overall,
        terminal,
    };
    let s = eeltrack::jobs::batch::run_batch(&job, &hooks)?;
    hooks.overall.finish_and_clear();
    let html = match &a.report {
        Some(r) => Some(eeltrack::jobs::batch::report(r, &s)?),
        None => None,
    };
    eprintln!(
        "batch: {} videos, {} ok, {} failed, {} recomputed; {}",
        s.videos.len(),
        s.succeeded,
        s.failed,
        s.recomputed,
        out.join("summary.csv").display()
    );
    finish_batch(&s, &out, html.as_deref())
}

/// Print where the summary is, then the diagnosis' verdict in one line and the report's path
/// (the last lines a user sees); fail when any video failed.
fn finish_batch(
    s: &eeltrack::jobs::batch::Summary,
    out: &Path,
    report: Option<&Path>,
) -> Result<()> {
    println!("{}", out.join("summary.json").display());
    if let Some(d) = &s.diagnosis {
        // One line: the adopted effects' sentences (each starts with its name), else the first.
        let adopted: Vec<&str> = d
            .verdict
            .iter()
            .filter(|v| d.selected.iter().any(|e| v.starts_with(&format!("{e}: "))))
            .map(String::as_str)
            .collect();
        let line = if adopted.is_empty() {
            d.verdict
                .first()
                .map(String::as_str)
                .unwrap_or("")
                .to_string()
        } else {
            adopted.join("; then ")
        };
        println!("verdict: {line}");
    }
    if let Some(r) = report {
        println!("report: {}", r.display());
    }
    if s.failed > 0 {
        bail!(
            "{} of {} videos failed (see {})",
            s.failed,
            s.videos.len(),
            out.join("summary.csv").display()
        );
    }
    Ok(())
}

pub fn run_diagnose(a: DiagnoseArgs) -> Result<()> {
    let names = if a.params.is_empty() {
        vec!["mu_w".to_string()]
    } else {
        a.params.clone()
    };
    let params = cmpcmd::parse_params(&names)?;
    let runs: Vec<Run> = a
        .runs
        .iter()
        .map(|p| Run::load(p, None, a.model.as_deref()))
        .collect::<Result<_, _>>()?;
    check_outputs(&[(a.json.as_deref(), "--json")], &run_inputs(&runs))?;
    let opts = eeltrack::estimate::diagnose::Options {
        max_steps: a.max_steps,
        refit: a.refit.0,
    };
    if a.self_test {
        let amounts = a
            .inject
            .iter()
            .map(|s| EffectInstance::parse(s).map_err(|e| anyhow::anyhow!("--inject `{s}`: {e}")))
            .collect::<Result<Vec<_>>>()?;
        let st =
            eeltrack::estimate::selftest::self_test(&runs, &params, &opts, a.repeats, &amounts)?;
        if let Some(j) = &a.json {
            eeltrack::output::atomic_write_str(j, &serde_json::to_string_pretty(&st)?)?;
        }
        for line in eeltrack::estimate::selftest::describe(&st) {
            println!("{line}");
        }
        return Ok(());
    }
    let d = eeltrack::estimate::diagnose::diagnose_with(&runs, &params, &opts)?;
    let json = eeltrack::report::diagnosis::to_json(&d);
    if let Some(j) = &a.json {
        eeltrack::output::atomic_write_str(j, &serde_json::to_string_pretty(&json)?)?;
    }
    if let Some(dir) = &a.report {
        cmpcmd::diagnosis_report(&runs, &d, &json, dir)?;
    }
    for s in &d.steps {
        println!(
            "physics step, starting from the model file{}{}:",
            if s.from.is_empty() { "" } else { " + " },
            s.from.join(" + ")
        );
        for c in &s.candidates {
            println!(
                "  {:<16} {:<5} ΔBIC {:>9.1} (naive {:>9.1})  explains {:>5.1} %  CV RMSE {:>10}  improves {:>5}  local interval excludes the effect's absence: {}{}",
                c.effect,
                c.method,
                c.delta_bic,
                c.delta_bic_naive,
                100.0 * c.explained,
                c.cv_position_rmse_m.map(eeltrack::estimate::metrics::human_length).unwrap_or_else(|| "—".into()),
                c.cv_improved.map(|n| format!("{n}/{}", runs.len())).unwrap_or_else(|| "—".into()),
                if c.excludes_off { "yes" } else { "no" },
                if c.decisive { "  DECISIVE" } else { "" }
            );
            if !c.at_bound.is_empty() {
                println!(
                    "      absorbs misfit; implausible value: {} at the bound of its range",
                    c.at_bound.join(", ")
                );
            }
            if let Some(e) = &c.fit_error {
                println!("      fit failed: {e}");
            }
            if let Some(j) = &c.joints_contradict {
                println!("      contradicted by the measured joint angles: {j}");
            }
            if let Some(j) = &c.silhouette_contradicts {
                println!("      contradicted by the measured silhouette: {j}");
            }
        }
        for (when, tests) in [
            ("before", &s.residual_tests_before),
            ("after", &s.residual_tests_after),
        ] {
            for t in tests.iter() {
                println!(
                    "  residuals {when}, {}: {}",
                    t.run,
                    eeltrack::estimate::resid::describe(t)
                );
            }
        }
    }
    for v in &d.verdict {
        println!("{v}");
    }
    Ok(())
}

pub fn run_fit(a: FitArgs) -> Result<()> {
    let params = cmpcmd::parse_params(&a.params)?;
    let mut init = Vec::new();
    for s in &a.init {
        let (n, v) = s
            .split_once('=')
            .with_context(|| format!("--init `{s}`: expected NAME=VALUE"))?;
        let v: f64 = v
            .trim()
            .parse()
            .with_context(|| format!("--init `{s}`: `{v}` is not a number"))?;
        init.push((n.trim().to_string(), v));
    }
    let load = |p: &PathBuf| -> Result<Run> {
        let mut r = Run::load(p, None, a.model.as_deref())?;
        add_effects(&mut r.effects, &a.effects.effect)?;
        Ok(r)
    };
    let train: Vec<Run> = a
        .runs
        .iter()
        .chain(&a.train)
        .map(load)
        .collect::<Result<_, _>>()?;
    let test: Vec<Run> = a.test.iter().map(load).collect::<Result<_, _>>()?;
    if train.is_empty() {
        bail!("no training runs: give track CSVs (positional or --train)");
    }
    // One measurement given twice would count as two experiments (every interval narrower by
    // √2), and a test run that is also trained on reports a training error as a test error.
    for (i, r) in train.iter().enumerate() {
        if let Some(o) = train[..i]
            .iter()
            .find(|o| o.track.same_measurement(&r.track))
        {
            bail!(
                "{} and {} are the same track (equal within a tenth of the tracking noise floor): a run given twice counts as two experiments; give it once",
                o.track.path.display(),
                r.track.path.display()
            );
        }
        if let Some(t) = test.iter().find(|t| t.track.same_measurement(&r.track)) {
            bail!(
                "{} is a training run and {} a test run, but they are the same track: a test run must not be trained on",
                r.track.path.display(),
                t.track.path.display()
            );
        }
    }
    let mut inputs = run_inputs(&train);
    inputs.extend(run_inputs(&test));
    check_outputs(&[(a.json.as_deref(), "--json")], &inputs)?;
    let loss = match a.loss {
        crate::cli::LossArg::Squared => Loss::Squared,
        crate::cli::LossArg::Huber => Loss::Huber(a.huber_scale),
    };
    let out = cmpcmd::fit_runs(&train, &test, params, &init, loss, a.report.as_deref())?;
    if let Some(j) = &a.json {
        eeltrack::output::atomic_write_str(j, &serde_json::to_string_pretty(&out.json)?)?;
    }
    for e in &out.result.estimates {
        let how = e
            .ci95_method
            .map(|m| format!(" (95 %: {})", m.describe()))
            .unwrap_or_default();
        println!(
            "{}{how}",
            eeltrack::estimate::figures::param_text(&e.name, e.value, e.ci95, &e.unit)
        );
    }
    for w in &out.result.warnings {
        eprintln!("WARNING: {w}");
    }
    let ms: Vec<_> = out.train.iter().map(|c| c.metrics.clone()).collect();
    print!("{}", cmpcmd::metrics_text(&ms));
    if !out.test.is_empty() {
        println!("test runs:");
        let ts: Vec<_> = out.test.iter().map(|c| c.metrics.clone()).collect();
        print!("{}", cmpcmd::metrics_text(&ts));
    }
    Ok(())
}

/// Build the gait from the CLI's options.
fn build_gait(a: &crate::cli::GaitArgs, body: &Body) -> Result<Gait> {
    let spec = a.spec();
    Ok(spec.build(Path::new(""), body.n_joints(), SpecSource::Flags)?)
}

/// The model file's `[[effect]]`s and the `--effect`s, applied to the body.
fn build_effects(
    a: &crate::cli::GaitArgs,
    body: &Body,
    from_file: Vec<EffectInstance>,
) -> Result<(Body, EffectSet)> {
    let mut list = from_file;
    add_effects(&mut list, &a.effects.effect)?;
    Ok(eeltrack::dynamics::effects::catalog::build(body, &list))
}

/// The model file (read once: body and effects) with `--drag` applied.
fn load_model(a: &crate::cli::GaitArgs) -> Result<(Body, Vec<EffectInstance>)> {
    let m = eeltrack::dynamics::model::ModelSpec::load(a.model.as_deref())?;
    let mut body = m.body;
    if let Some(d) = a.drag {
        body.fluid.drag = d.into();
    }
    Ok((body, m.effects))
}

/// A replayed command log says nothing past its end: a `--duration` beyond it would replay
/// the log from its start again (a periodic gait nobody commanded).
fn check_replay_duration(a: &crate::cli::GaitArgs, gait: &Gait) -> Result<()> {
    if let (Gait::Replay(r), Some(d)) = (gait, a.duration) {
        let len = gait.duration();
        if d > len + 1e-9 {
            bail!(
                "{}: the command log is {len:.3} s long; --duration {d} s would replay it from its start again past its end: give --duration {len:.3} or less, or leave it out (the log's length)",
                r.source().display()
            );
        }
    }
    Ok(())
}

fn sim_config(a: &crate::cli::GaitArgs, gait: &Gait, rate: f64) -> SimConfig {
    sim_config_at(a, gait, rate, [0.0, 0.0])
}

/// As [`sim_config`], starting at `default_xy` (m) where --x0 / --y0 are not given.
fn sim_config_at(
    a: &crate::cli::GaitArgs,
    gait: &Gait,
    rate: f64,
    default_xy: [f64; 2],
) -> SimConfig {
    let method = match a.method {
        crate::cli::MethodArg::Dopri5 => Method::Dopri5 {
            rtol: a.rtol,
            atol: a.atol,
            max_step: 0.1,
        },
        crate::cli::MethodArg::Rk4 => Method::Rk4 { dt: a.dt },
    };
    let pose = [
        a.x0.unwrap_or(default_xy[0]),
        a.y0.unwrap_or(default_xy[1]),
        a.theta0,
    ];
    SimConfig {
        duration: a.duration.unwrap_or_else(|| gait.duration()),
        rate,
        method,
        start: if a.start_middle {
            Start::Middle(pose)
        } else {
            Start::Observed(pose)
        },
    }
}

/// The files a simulation reads: the command log and the model file.
fn gait_inputs(a: &crate::cli::GaitArgs) -> Vec<&Path> {
    a.gait_csv
        .iter()
        .chain(&a.model)
        .map(PathBuf::as_path)
        .collect()
}

pub fn run_simulate(a: SimulateArgs) -> Result<()> {
    let companions: Vec<PathBuf> = a
        .plot
        .as_deref()
        .map(|p| eeltrack::names::plot_companions(p).to_vec())
        .unwrap_or_default();
    let mut outputs = vec![
        (Some(a.output.as_path()), "-o"),
        (a.plot.as_deref(), "--plot"),
    ];
    outputs.extend(companions.iter().map(|p| (Some(p.as_path()), "--plot")));
    check_outputs(&outputs, &gait_inputs(&a.gait))?;
    let (body, file_effects) = load_model(&a.gait)?;
    let gait = build_gait(&a.gait, &body)?;
    check_replay_duration(&a.gait, &gait)?;
    let cfg = sim_config(&a.gait, &gait, a.rate);
    let (body, effects) = build_effects(&a.gait, &body, file_effects)?;
    let res = simulate(&body, &effects, &gait, &cfg)?;
    let nj = body.n_joints();
    eeltrack::jobs::simulate::write_samples(&a.output, &res, nj)?;
    if let Some(plot) = &a.plot {
        let title = format!(
            "{} gait, {} s ({})",
            a.gait.gait.as_deref().unwrap_or("replay"),
            cfg.duration,
            body.name
        );
        eeltrack::jobs::simulate::write_path_figure(plot, &res, &body, title)?;
    }
    let last = res.samples.last().context("no samples")?;
    let first = &res.samples[0];
    eprintln!(
        "{} samples; displacement ({:.4}, {:.4}) m, turn {:.4} rad; {} steps, {} rejected, {} evaluations; drag {:?}",
        res.samples.len(),
        last.obs[0] - first.obs[0],
        last.obs[1] - first.obs[1],
        last.obs[2] - first.obs[2],
        res.stats.steps,
        res.stats.rejected,
        res.stats.rhs_evals,
        body.fluid.drag
    );
    println!("{}", a.output.display());
    Ok(())
}

pub fn run_render(a: RenderArgs) -> Result<()> {
    let ext = a
        .output
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if ext != "avi" && ext != "mp4" {
        bail!(
            "{}: render writes a Motion-JPEG AVI or an MPEG-4 MP4; give an output ending in .avi or .mp4",
            a.output.display()
        );
    }
    let stem = a
        .output
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "render".into());
    let dir = a.output.parent().map(Path::to_path_buf).unwrap_or_default();
    let truth = a
        .truth
        .clone()
        .unwrap_or_else(|| dir.join(format!("{stem}.truth.csv")));
    let calib = a
        .calib
        .clone()
        .unwrap_or_else(|| dir.join(format!("{stem}.calib.toml")));
    check_outputs(
        &[
            (Some(&a.output), "-o"),
            (Some(&truth), "--truth"),
            (Some(&calib), "--calib"),
        ],
        &gait_inputs(&a.gait),
    )?;
    let (body, file_effects) = load_model(&a.gait)?;
    let gait = build_gait(&a.gait, &body)?;
    let mut scene = Scene {
        noise_sigma: a.noise,
        seed: a.seed,
        quality: a.quality,
        realism: if a.realistic {
            eeltrack::vision::render::Realism::pool()
        } else {
            eeltrack::vision::render::Realism::default()
        },
        ..Scene::default()
    };
    check_replay_duration(&a.gait, &gait)?;
    // The robot starts in the pool's middle unless told otherwise (the pool's corner, the
    // simulation's origin, would put half of it on the deck).
    let [l, w] = scene.pool_m;
    let cfg = sim_config_at(&a.gait, &gait, scene.fps, [0.5 * l, 0.5 * w]);
    let (body, effects) = build_effects(&a.gait, &body, file_effects)?;
    let res = simulate(&body, &effects, &gait, &cfg)?;
    let frames = frames_from_simulation(&body, &res);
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
        bail!(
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
    scene.glare_frames = spread(a.glare, 3);
    scene.dropped_frames = spread(a.drop, 7).into_iter().filter(|&f| f > 0).collect();
    scene.lost_slots = spread(a.lose, 11)
        .into_iter()
        .filter(|&f| f > 0 && !scene.dropped_frames.contains(&f))
        .collect();
    render(&scene, &body, &frames, &a.output, &truth, &calib)?;
    eprintln!(
        "{} frames{}; ground truth {}, calibration {}",
        n - scene.lost_slots.len(),
        if scene.lost_slots.is_empty() {
            String::new()
        } else {
            format!(
                " ({n} capture slots, {} missing from the file: slots {:?})",
                scene.lost_slots.len(),
                scene.lost_slots
            )
        },
        truth.display(),
        calib.display()
    );
    println!("{}", a.output.display());
    Ok(())
}

pub fn run_calibrate(a: CalibrateArgs) -> Result<()> {
    use eeltrack::jobs::calibrate;
    if a.page {
        if !a.hints.is_empty() {
            bail!(
                "--hint and --page: the page is for clicking every marker; give one or the other"
            );
        }
        let out = a
            .output
            .clone()
            .unwrap_or_else(|| calibrate::default_page(&a.video));
        calibrate::page(&a.video, &a.layout, &out, a.force)?;
        println!(
            "wrote {}: open it in a browser, click the markers in the order it asks, and save the TOML it shows as {}",
            out.display(),
            calibrate::default_outputs(&a.video).0.display()
        );
        return Ok(());
    }
    let (default_calib, default_png) = calibrate::default_outputs(&a.video);
    let (output, picture) = match &a.output {
        Some(o) => (o.clone(), calibrate::picture_beside(o)),
        None => (default_calib, default_png),
    };
    let done = calibrate::calibrate(&calibrate::CalibrateJob {
        video: a.video.clone(),
        layout: a.layout.clone(),
        output,
        picture,
        hints: a.hints.clone(),
        force: a.force,
    })?;
    let c = &done.calibration;
    for m in &done.found {
        println!(
            "  {:<8} ({:8.2}, {:8.2}) px  world ({:.3}, {:.3}) m  off by {:.3} px, {:.2} mm  [{}]",
            m.name,
            m.pixel[0],
            m.pixel[1],
            m.world_m[0],
            m.world_m[1],
            m.error_px,
            m.error_mm,
            m.source
        );
    }
    for m in &done.missing {
        println!(
            "  {:<8} not found; the calibration puts it at ({:.1}, {:.1}) px{}",
            m.name,
            m.predicted_px[0],
            m.predicted_px[1],
            if m.in_view { "" } else { ", outside the image" }
        );
    }
    if let Some(n) = &done.symmetry_note {
        println!("note: {n}");
    }
    for w in &done.warnings {
        eprintln!("eeltrack: warning: {w}");
    }
    println!(
        "{} of {} markers; reprojection RMS {:.3} px, {:.2} mm; {} other dark blob(s) ignored; fits this good expected by chance: {:.1e}",
        done.found.len(),
        done.found.len() + done.missing.len(),
        c.reprojection_rms_px,
        c.reprojection_rms_mm,
        done.others.len(),
        done.chance_fits
    );
    println!("wrote {}", done.output.display());
    println!("check it: {}", done.picture.display());
    Ok(())
}
