//! The `fit` job: physical parameters over training runs (nuisance parameters per run), each
//! test run's error with them fixed; its JSON and report.

use crate::dynamics::effects::catalog::{EffectInstance, CATALOG};
use crate::estimate::fit::{fit, FitResult, FitSetup, Loss};
use crate::estimate::metrics::FAILURE_FACTOR;
use crate::estimate::metrics::{compare_run, failures, Comparison, RunMetrics};
use crate::estimate::model::{Model, Param, PARAMS};
use crate::estimate::run::Run;
use crate::report::html::Page;
use crate::report::tables::report_runs;
use serde_json::json;
use std::path::{Path, PathBuf};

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

/// `eeltrack fit`'s configuration.
#[derive(Debug, Clone)]
pub struct FitJob {
    /// Track CSVs fitted (each with its run description).
    pub train: Vec<PathBuf>,
    /// Track CSVs not fitted: their error with the estimates fixed.
    pub test: Vec<PathBuf>,
    /// Model TOML for every run, overriding the run descriptions'.
    pub model: Option<PathBuf>,
    /// Effects added to every run's model (`--effect`).
    pub effects: Vec<EffectInstance>,
    pub params: Vec<Param>,
    /// Initial values (`--init NAME=VALUE`).
    pub init: Vec<(String, f64)>,
    pub loss: Loss,
    pub json: Option<PathBuf>,
    pub report: Option<PathBuf>,
}

/// Run a [`FitJob`]: load the runs, refuse a run given twice (or trained and tested), check
/// the outputs, fit, write the JSON.
pub fn run_fit(job: &FitJob) -> anyhow::Result<FitOutcome> {
    let load = |p: &PathBuf| -> anyhow::Result<Run> {
        let mut r = Run::load(p, None, job.model.as_deref())?;
        super::add_effects(&mut r.model.effects, &job.effects)?;
        Ok(r)
    };
    let train: Vec<Run> = job.train.iter().map(load).collect::<Result<_, _>>()?;
    let test: Vec<Run> = job.test.iter().map(load).collect::<Result<_, _>>()?;
    if train.is_empty() {
        anyhow::bail!("no training runs: give track CSVs (positional or --train)");
    }
    // One measurement given twice would count as two experiments (every interval narrower by
    // √2), and a test run that is also trained on reports a training error as a test error.
    for (i, r) in train.iter().enumerate() {
        if let Some(o) = train[..i]
            .iter()
            .find(|o| o.track.same_measurement(&r.track))
        {
            anyhow::bail!(
                "{} and {} are the same track (equal within a tenth of the tracking noise floor): a run given twice counts as two experiments; give it once",
                o.track.path.display(),
                r.track.path.display()
            );
        }
        if let Some(t) = test.iter().find(|t| t.track.same_measurement(&r.track)) {
            anyhow::bail!(
                "{} is a training run and {} a test run, but they are the same track: a test run must not be trained on",
                r.track.path.display(),
                t.track.path.display()
            );
        }
    }
    let mut inputs = super::run_inputs(&train);
    inputs.extend(super::run_inputs(&test));
    super::check_outputs(&[(job.json.as_deref(), "--json")], &inputs)?;
    let out = fit_runs(
        &train,
        &test,
        job.params.clone(),
        &job.init,
        job.loss,
        job.report.as_deref(),
    )?;
    if let Some(j) = &job.json {
        crate::output::atomic_write_str(j, &serde_json::to_string_pretty(&out.json)?)?;
    }
    Ok(out)
}

/// The fit of `params` over `train`, then each of `test` with the estimates fixed; the JSON
/// and, with `report`, the report folder.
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
    let json = fit_json(&result, &train_c, &test_c, loss);
    if let Some(dir) = report {
        fit_report(dir, &result, &train_c, &test_c, &json)?;
    }
    Ok(FitOutcome {
        result,
        train: train_c,
        test: test_c,
        json,
    })
}

/// The fit's JSON: `params{NAME: {value, stderr, ci95, …}}`, `correlation`, `warnings`,
/// `runs[]`, `test_runs[]`, `failures`, `residuals`, `loss`.
fn fit_json(
    result: &FitResult,
    train_c: &[Comparison],
    test_c: &[Comparison],
    loss: Loss,
) -> serde_json::Value {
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
    json!({
        "params": params_json,
        "correlation": {"names": result.estimates.iter().map(|e| e.name.clone()).collect::<Vec<_>>(), "matrix": corr},
        "warnings": result.warnings,
        "runs": tm,
        "test_runs": xm,
        "failures": failures(&all, FAILURE_FACTOR),
        "residuals": {"n": result.n, "n_eff": result.n_eff, "rss": result.rss},
        "loss": format!("{loss:?}"),
    })
}

/// The fit's report: parameters, warnings, residual counts, every run's figures.
fn fit_report(
    dir: &Path,
    result: &FitResult,
    train_c: &[Comparison],
    test_c: &[Comparison],
    json: &serde_json::Value,
) -> anyhow::Result<()> {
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
    report_runs(&mut page, dir, train_c)?;
    if !test_c.is_empty() {
        page.heading("Test runs (parameters fixed at the training estimates)");
        report_runs(&mut page, dir, test_c)?;
    }
    page.write(dir, json).map_err(anyhow::Error::from)?;
    Ok(())
}
