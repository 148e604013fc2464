//! The commands behind the command line: each `run_*` turns its arguments into a job of the
//! library (`hiargs`), runs it and prints what the user reads. Shared by both executables
//! (`main.rs`, `eeltrack-vision`); each calls only the commands it links.

use crate::cli::{
    BatchArgs, CalibrateArgs, CompareArgs, DiagnoseArgs, FitArgs, ProcessArgs, RenderArgs,
    SimulateArgs,
};
use crate::progress::{frames_bar, BatchProgress};
use anyhow::{bail, Context, Result};
use eeltrack::jobs::{batch, calibrate, compare, diagnose, fit, process, render, simulate};

fn eprint_lines(lines: &[String]) {
    for l in lines {
        eprintln!("{l}");
    }
}

fn print_lines(lines: &[String]) {
    for l in lines {
        println!("{l}");
    }
}

pub fn run_process(a: ProcessArgs) -> Result<()> {
    let job = a.request()?.job()?;
    let total = eeltrack::vision::pipeline::probe(&job.input).map_or(0, |i| i.frame_count);
    let pb = frames_bar(total as u64, "tracking");
    let done = process::process(&job, &|n| pb.inc(n as u64))?;
    pb.finish_and_clear();
    eprint_lines(&done.messages(&job.input));
    if done.sidecar.counts["ok"] == 0 {
        bail!(
            "{}: {} (the track {} is written, every row without a fix)",
            job.input.display(),
            done.sidecar.nothing_tracked(),
            job.output.display()
        );
    }
    println!("{}", job.output.display());
    // With a run description, compare with the simulation of its gait. Tracking has
    // succeeded and its outputs are written: a comparison that cannot run is a warning.
    if let Some(run_file) = &job.run {
        match compare::compare_fresh_track(&job.output, run_file) {
            Ok(lines) => eprint_lines(&lines),
            Err(e) => eprintln!("eeltrack: warning: the track is written, but the comparison with {} was not made: {e:#}", run_file.path.display()),
        }
    }
    Ok(())
}

pub fn run_compare(a: CompareArgs) -> Result<()> {
    let done = compare::run_compare(&a.job()?)?;
    if let Some(note) = &done.clipped {
        eprintln!("{note}");
    }
    let ms = std::slice::from_ref(&done.comparison.metrics);
    print!("{}", compare::metrics_text(ms));
    for f in eeltrack::estimate::metrics::failures(ms, compare::FAILURE_FACTOR) {
        println!("FAILS: {f}");
    }
    Ok(())
}

pub fn run_batch(a: BatchArgs) -> Result<()> {
    batch::check_report_dir(a.report.as_deref())?;
    let (s, out, specs) = if a.merge.is_empty() {
        let job = a.job()?;
        let hooks = BatchProgress::new(job.selected());
        let s = batch::run_batch(&job, &hooks)?;
        hooks.done();
        (s, job.out, job.specs)
    } else {
        let out = a
            .out
            .clone()
            .context("--merge needs --out DIR for the joined summary")?;
        std::fs::create_dir_all(&out)
            .with_context(|| format!("{}: cannot create", out.display()))?;
        let s = batch::merge_into(&a.merge, &out)?;
        (s, out, batch::RunSpecs::default())
    };
    let html = match &a.report {
        Some(r) => Some(batch::report(r, &s, &specs)?),
        None => None,
    };
    if a.merge.is_empty() {
        eprintln!(
            "batch: {} videos, {} ok, {} failed, {} recomputed; {}",
            s.videos.len(),
            s.succeeded,
            s.failed,
            s.recomputed,
            out.join("summary.csv").display()
        );
    }
    println!("{}", out.join("summary.json").display());
    if let Some(v) = s.verdict_line() {
        println!("verdict: {v}");
    }
    if let Some(r) = html {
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
    match diagnose::run_diagnose(&a.job()?)? {
        diagnose::Diagnosed::SelfTest(st) => {
            print_lines(&eeltrack::estimate::selftest::describe(&st));
        }
        diagnose::Diagnosed::Diagnosis { runs, diagnosis } => {
            print_lines(&diagnose::describe(&diagnosis, runs));
        }
    }
    Ok(())
}

pub fn run_fit(a: FitArgs) -> Result<()> {
    let out = fit::run_fit(&a.job()?)?;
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
    print!("{}", compare::metrics_text(&ms));
    if !out.test.is_empty() {
        println!("test runs:");
        let ts: Vec<_> = out.test.iter().map(|c| c.metrics.clone()).collect();
        print!("{}", compare::metrics_text(&ts));
    }
    Ok(())
}

pub fn run_simulate(a: SimulateArgs) -> Result<()> {
    let job = a.job()?;
    let done = simulate::run_simulate(&job)?;
    let res = &done.result;
    let (first, last) = (&res.samples[0], &res.samples[res.samples.len() - 1]);
    eprintln!(
        "{} samples; displacement ({:.4}, {:.4}) m, turn {:.4} rad; {} steps, {} rejected, {} evaluations; drag {:?}",
        res.samples.len(),
        last.obs[0] - first.obs[0],
        last.obs[1] - first.obs[1],
        last.obs[2] - first.obs[2],
        res.stats.steps,
        res.stats.rejected,
        res.stats.rhs_evals,
        done.body.fluid.drag
    );
    println!("{}", job.output.display());
    Ok(())
}

pub fn run_render(a: RenderArgs) -> Result<()> {
    let r = render::run_render(&a.job()?)?;
    let lost = if r.lost_slots.is_empty() {
        String::new()
    } else {
        format!(
            " ({} capture slots, {} missing from the file: slots {:?})",
            r.slots,
            r.lost_slots.len(),
            r.lost_slots
        )
    };
    eprintln!(
        "{} frames{lost}; ground truth {}, calibration {}",
        r.slots - r.lost_slots.len(),
        r.truth.display(),
        r.calib.display()
    );
    println!("{}", r.output.display());
    Ok(())
}

pub fn run_calibrate(a: CalibrateArgs) -> Result<()> {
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
    let done = calibrate::calibrate(&a.job())?;
    print_lines(&done.table_lines());
    for w in &done.warnings {
        eprintln!("eeltrack: warning: {w}");
    }
    print_lines(&done.summary_lines());
    Ok(())
}
