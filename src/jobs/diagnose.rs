//! The `diagnose` job: which effects the model lacks, by stage (body, joints, environment
//! and fluid), over several runs; its JSON, report and the terminal's table. Or, with a
//! self-test, how often the diagnosis recovers effects injected into simulations of the runs.

use crate::dynamics::effects::catalog::EffectInstance;
use crate::estimate::diagnose::{diagnose_with, Diagnosis, Options};
use crate::estimate::model::Param;
use crate::estimate::run::Run;
use crate::estimate::selftest::{self_test, SelfTest};
use std::path::PathBuf;

/// `eeltrack diagnose`'s configuration.
#[derive(Debug, Clone)]
pub struct DiagnoseJob {
    /// Track CSVs (each with its run description), at least two.
    pub runs: Vec<PathBuf>,
    /// Model TOML for every run, overriding the run descriptions'.
    pub model: Option<PathBuf>,
    /// Baseline parameters always fitted.
    pub params: Vec<Param>,
    pub options: Options,
    pub json: Option<PathBuf>,
    pub report: Option<PathBuf>,
    /// Instead of diagnosing: the self-test.
    pub self_test: Option<SelfTestJob>,
}

/// `--self-test`: noise realisations per effect, and amounts other than the defaults.
#[derive(Debug, Clone)]
pub struct SelfTestJob {
    pub repeats: usize,
    pub inject: Vec<EffectInstance>,
}

/// What a finished `diagnose` hands back.
pub enum Diagnosed {
    Diagnosis {
        runs: usize,
        diagnosis: Box<Diagnosis>,
    },
    SelfTest(SelfTest),
}

/// Run a [`DiagnoseJob`]: load the runs, check the outputs, diagnose (or self-test), write the
/// JSON and the report.
pub fn run_diagnose(job: &DiagnoseJob) -> anyhow::Result<Diagnosed> {
    let runs: Vec<Run> = job
        .runs
        .iter()
        .map(|p| Run::load(p, None, job.model.as_deref()))
        .collect::<Result<_, _>>()?;
    super::check_outputs(
        &[(job.json.as_deref(), "--json")],
        &super::run_inputs(&runs),
    )?;
    if let Some(st) = &job.self_test {
        let st = self_test(&runs, &job.params, &job.options, st.repeats, &st.inject)?;
        if let Some(j) = &job.json {
            crate::output::atomic_write_str(j, &serde_json::to_string_pretty(&st)?)?;
        }
        return Ok(Diagnosed::SelfTest(st));
    }
    let d = diagnose_with(&runs, &job.params, &job.options)?;
    let json = crate::report::diagnosis::to_json(&d);
    if let Some(j) = &job.json {
        crate::output::atomic_write_str(j, &serde_json::to_string_pretty(&json)?)?;
    }
    if let Some(dir) = &job.report {
        crate::report::diagnosis::write_report(&runs, &d, &json, dir)?;
    }
    Ok(Diagnosed::Diagnosis {
        runs: runs.len(),
        diagnosis: Box::new(d),
    })
}

/// The terminal's account of a diagnosis over `n_runs` runs: each physics step's candidates
/// (ΔBIC, share of the misfit explained, cross-validation) and residual tests, then the
/// verdict by stage.
pub fn describe(d: &Diagnosis, n_runs: usize) -> Vec<String> {
    let mut out = Vec::new();
    for s in &d.steps {
        out.push(format!(
            "physics step, starting from the model file{}{}:",
            if s.from.is_empty() { "" } else { " + " },
            s.from.join(" + ")
        ));
        for c in &s.candidates {
            out.push(format!(
                "  {:<16} {:<5} ΔBIC {:>9.1} (naive {:>9.1})  explains {:>5.1} %  CV RMSE {:>10}  improves {:>5}  local interval excludes the effect's absence: {}{}",
                c.effect,
                c.method,
                c.delta_bic,
                c.delta_bic_naive,
                100.0 * c.explained,
                c.cv_position_rmse_m.map(crate::estimate::metrics::human_length).unwrap_or_else(|| "—".into()),
                c.cv_improved.map(|n| format!("{n}/{n_runs}")).unwrap_or_else(|| "—".into()),
                if c.excludes_off { "yes" } else { "no" },
                if c.decisive { "  DECISIVE" } else { "" }
            ));
            if !c.at_bound.is_empty() {
                out.push(format!(
                    "      absorbs misfit; implausible value: {} at the bound of its range",
                    c.at_bound.join(", ")
                ));
            }
            if let Some(e) = &c.fit_error {
                out.push(format!("      fit failed: {e}"));
            }
            if let Some(j) = &c.joints_contradict {
                out.push(format!(
                    "      contradicted by the measured joint angles: {j}"
                ));
            }
            if let Some(j) = &c.silhouette_contradicts {
                out.push(format!(
                    "      contradicted by the measured silhouette: {j}"
                ));
            }
        }
        for (when, tests) in [
            ("before", &s.residual_tests_before),
            ("after", &s.residual_tests_after),
        ] {
            for t in tests.iter() {
                out.push(format!(
                    "  residuals {when}, {}: {}",
                    t.run,
                    crate::estimate::resid::describe(t)
                ));
            }
        }
    }
    out.extend(d.verdict.iter().cloned());
    out
}
