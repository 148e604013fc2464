//! The `compare` and `fit` jobs: load runs, fit, measure, write CSV/JSON/report/overlay.

use crate::dynamics::effects::catalog::CATALOG;
use crate::estimate::fit::{fit, FitResult, FitSetup, Loss};
use crate::estimate::metrics::{compare_run, failures, Comparison, RunMetrics};
use crate::estimate::model::{Model, Param, PARAMS};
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

/// `fit`: the physical parameters over the training runs; then, with them fixed, each test
/// run's nuisance parameters and error.
pub struct FitOutcome {
    pub result: FitResult,
    pub train: Vec<Comparison>,
    pub test: Vec<Comparison>,
    pub json: serde_json::Value,
}

pub fn parse_params(names: &[String]) -> anyhow::Result<Vec<Param>> {
    names
        .iter()
        .map(|n| {
            Param::parse(n).ok_or_else(|| {
                let mut known: Vec<String> = PARAMS.iter().map(|p| p.name.to_string()).collect();
                for d in CATALOG {
                    known.extend(d.params.iter().map(|p| format!("{}.{}", d.name, p.name)));
                }
                anyhow::anyhow!("unknown parameter `{n}`; known: {}", known.join(", "))
            })
        })
        .collect()
}

pub fn fit_runs(
    train: &[Run],
    test: &[Run],
    params: Vec<Param>,
    init: &[(String, f64)],
    loss: Loss,
    report: Option<&Path>,
) -> anyhow::Result<FitOutcome> {
    for r in train.iter().chain(test) {
        r.check_comparable()?;
    }
    if params.is_empty() {
        anyhow::bail!("name at least one --param to fit");
    }
    if let Loss::Huber(c) = loss {
        if !(c.is_finite() && c > 0.0) {
            return Err(anyhow::anyhow!(
                "the Huber scale must be a finite length > 0 m, got {c}"
            ));
        }
    }
    for (i, p) in params.iter().enumerate() {
        if params[..i].iter().any(|q| q.name() == p.name()) {
            return Err(anyhow::anyhow!(
                "--param {} is given twice: name each parameter once",
                p.name()
            ));
        }
    }
    for (n, v) in init {
        let Some(p) = params.iter().find(|p| p.name() == *n) else {
            return Err(anyhow::anyhow!(
                "--init {n}={v}: `{n}` is not fitted; add --param {n} or drop the --init"
            ));
        };
        if !v.is_finite() || *v < p.lo() || *v > p.hi() {
            return Err(anyhow::anyhow!(
                "--init {n}={v}: the initial value must be a finite number in [{}, {}] {}",
                p.lo(),
                p.hi(),
                p.unit()
            ));
        }
    }
    let models: Vec<Model> = train.iter().map(|r| r.model()).collect();
    let initial: Vec<f64> = params
        .iter()
        .map(|d| {
            init.iter()
                .find(|(n, _)| *n == d.name())
                .map(|(_, v)| *v)
                .unwrap_or_else(|| d.start(&models[0]))
        })
        .collect();
    let setup = FitSetup {
        params: params.clone(),
        initial,
        loss,
        ..FitSetup::new(train, models)
    };
    let result = fit(&setup)?;
    let train_c: Vec<Comparison> = train
        .iter()
        .enumerate()
        .map(|(i, r)| compare_run(r, &result.models[i], &result.nuisance[i]))
        .collect::<Result<_, _>>()?;
    // Test runs: physical parameters fixed at the estimates, nuisance fitted.
    let mut test_c = Vec::new();
    for r in test {
        let mut m = r.model();
        for e in &result.estimates {
            if let Some(d) = Param::parse(&e.name) {
                d.set(&mut m, e.value);
            }
        }
        let s = FitSetup {
            loss,
            ..FitSetup::new(std::slice::from_ref(r), vec![m.clone()])
        };
        let f = fit(&s)?;
        test_c.push(compare_run(r, &m, &f.nuisance[0])?);
    }
    let mut params_json = serde_json::Map::new();
    for e in &result.estimates {
        params_json.insert(
            e.name.clone(),
            json!({
                "value": e.value,
                "stderr": e.stderr,
                "ci95": e.ci95,
                "ci95_method": e.ci95_method,
                "stderr_autocorrelation": e.stderr_local,
                "unit": e.unit,
                "at_bound": e.at_bound
            }),
        );
    }
    let corr = result.correlation.as_ref().map(|c| {
        (0..c.nrows())
            .map(|i| (0..c.ncols()).map(|j| c[(i, j)]).collect::<Vec<_>>())
            .collect::<Vec<_>>()
    });
    let tm: Vec<RunMetrics> = train_c.iter().map(|c| c.metrics.clone()).collect();
    let xm: Vec<RunMetrics> = test_c.iter().map(|c| c.metrics.clone()).collect();
    let all: Vec<RunMetrics> = tm.iter().chain(&xm).cloned().collect();
    let json = json!({
        "params": params_json,
        "correlation": {"names": result.estimates.iter().map(|e| e.name.clone()).collect::<Vec<_>>(), "matrix": corr},
        "warnings": result.warnings,
        "runs": tm,
        "test_runs": xm,
        "failures": failures(&all, FAILURE_FACTOR),
        "residuals": {"n": result.n, "n_eff": result.n_eff, "rss": result.rss},
        "loss": format!("{loss:?}"),
    });
    if let Some(dir) = report {
        std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
        let mut page = Page::new("eeltrack fit");
        page.heading("Parameters");
        let rows: Vec<Vec<String>> = result
            .estimates
            .iter()
            .map(|e| {
                let text = crate::estimate::figures::param_text(&e.name, e.value, e.ci95, &e.unit);
                let value = text
                    .strip_prefix(&format!("{} = ", e.name))
                    .or_else(|| text.strip_prefix(&format!("{} ", e.name)))
                    .unwrap_or(&text)
                    .to_string();
                vec![
                    e.name.clone(),
                    value,
                    e.stderr
                        .map(|s| crate::estimate::figures::significant(s, 2))
                        .unwrap_or_else(|| "n/a".into()),
                    e.ci95_method
                        .map(|m| m.describe().to_string())
                        .unwrap_or_else(|| "n/a".into()),
                ]
            })
            .collect();
        page.table(
            &[
                "parameter",
                "value [95 % interval] unit",
                "std. error",
                "interval by",
            ],
            &rows,
        );
        for w in &result.warnings {
            page.warning(w);
        }
        page.para(&format!(
            "{} residuals ({} effective after the autocorrelation-time correction), RSS {:.4e}.",
            result.n, result.n_eff as usize, result.rss
        ));
        report_runs(&mut page, dir, &train_c)?;
        if !test_c.is_empty() {
            page.heading("Test runs (parameters fixed at the training estimates)");
            report_runs(&mut page, dir, &test_c)?;
        }
        page.write(dir, &json).map_err(anyhow::Error::from)?;
    }
    Ok(FitOutcome {
        result,
        train: train_c,
        test: test_c,
        json,
    })
}

pub use crate::jobs::overlay::ghost_overlay;

/// Default residual CSV of a track: `<stem>.residuals.csv` beside it.
pub fn default_residuals(track: &Path) -> PathBuf {
    let dir = track.parent().unwrap_or(Path::new("."));
    crate::names::residuals_in(dir, track)
}

/// The diagnosis report in `dir` (see [`crate::report::diagnosis::write_report`]).
pub fn diagnosis_report(
    runs: &[Run],
    d: &crate::estimate::diagnose::Diagnosis,
    json: &serde_json::Value,
    dir: &Path,
) -> anyhow::Result<()> {
    Ok(crate::report::diagnosis::write_report(runs, d, json, dir)?)
}
