//! `eeltrack diagnose`: which physical effect is missing from the model?
//!
//! Every candidate effect of the library is nested in the baseline (its parameters have an off
//! value), so the search is forward selection in a model space (PEtab Select's idea):
//! 1. fit the baseline (μ_w shared, phase and pose per run) jointly over all runs;
//! 2. for every candidate, fit its parameters together with the baseline's over all runs and
//!    score it by ΔBIC — naive (n residuals) and adjusted (n_eff = n/τ, τ the residuals'
//!    integrated autocorrelation time) — then, for the two best-ranked, by leave-one-run-out
//!    cross-validation (fit on the other runs, predict the held-out one with only its phase and
//!    pose fitted) and whether a 95 % interval excludes the off value;
//! 3. a candidate is decisive when its adjusted ΔBIC < −10, it improves the cross-validated
//!    error, and an interval excludes its off value; it is added and the search goes on;
//! 4. the verdict says what was found, in numbers, or that nothing is decisive.
//!
//! Candidates within 2 of each other in ΔBIC are reported as not told apart, with the gait
//! whose predictions differ most between their fitted models. Every fit after the baseline
//! starts from the previous fit's phases and poses (warm start).

use super::fit::{fit, FitResult, FitSetup, Loss};
use super::metrics::{compare_run, human_length};
use super::model::{Model, Nuisance, Param};
use super::run::Run;
use crate::dynamics::effects::catalog::{EffectDef, CATALOG};
use crate::dynamics::gait::{Gait, GaitKind, Wave};
use crate::dynamics::{simulate, SimConfig, Start};
use rayon::prelude::*;
use serde::Serialize;

/// ΔBIC below this is decisive ("very strong" evidence, Kass & Raftery 1995).
pub const DECISIVE_BIC: f64 = -10.0;

/// A fitted model version and how well it does.
#[derive(Debug, Clone, Serialize)]
pub struct Scored {
    /// Effects beyond the baseline, in order of addition.
    pub effects: Vec<String>,
    /// Every fitted physical parameter: value, standard error, 95 % interval.
    pub params: serde_json::Map<String, serde_json::Value>,
    pub rss: f64,
    pub n: usize,
    pub n_eff: f64,
    /// Number of fitted parameters (physical and nuisance).
    pub k: usize,
    /// Per-run position RMSE of the joint fit [m].
    pub run_rmse_m: Vec<f64>,
    /// Leave-one-run-out position RMSE per held-out run [m], when computed.
    pub cv_run_rmse_m: Option<Vec<f64>>,
    #[serde(skip)]
    pub fit: Option<FitResult>,
}

impl Scored {
    pub fn total_rmse(&self) -> f64 {
        rms(&self.run_rmse_m)
    }
    pub fn cv_rmse(&self) -> Option<f64> {
        self.cv_run_rmse_m.as_deref().map(rms)
    }
    fn nuisance(&self) -> Option<Vec<Nuisance>> {
        self.fit.as_ref().map(|f| f.nuisance.clone())
    }
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// One candidate at one step. JSON keys are an interface.
#[derive(Debug, Clone, Serialize)]
pub struct CandidateScore {
    pub effect: String,
    pub params: serde_json::Map<String, serde_json::Value>,
    pub delta_bic: f64,
    pub delta_bic_naive: f64,
    pub cv_position_rmse_m: Option<f64>,
    /// Held-out runs whose error falls with the effect.
    pub cv_improved: Option<usize>,
    pub excludes_off: bool,
    pub decisive: bool,
    #[serde(skip)]
    pub scored: Scored,
}

/// One step of the forward search. JSON keys are an interface.
#[derive(Debug, Clone, Serialize)]
pub struct Step {
    /// The model before this step (effects beyond the baseline).
    pub from: Vec<String>,
    /// The effect added at this step, if any.
    pub effect: Option<String>,
    pub params: serde_json::Map<String, serde_json::Value>,
    pub delta_bic: Option<f64>,
    pub cv_position_rmse_m: Option<f64>,
    pub candidates: Vec<CandidateScore>,
    pub note: String,
}

/// The whole diagnosis.
#[derive(Debug, Clone, Serialize)]
pub struct Diagnosis {
    pub baseline: Scored,
    pub steps: Vec<Step>,
    pub selected: Vec<String>,
    pub verdict: Vec<String>,
    /// The error ladder: (model version, per-run RMSE, total RMSE, cross-validated RMSE) [m].
    pub ladder: Vec<(String, Vec<f64>, f64, Option<f64>)>,
}

fn param_json(f: &FitResult) -> serde_json::Map<String, serde_json::Value> {
    let mut m = serde_json::Map::new();
    for e in &f.estimates {
        m.insert(
            e.name.clone(),
            serde_json::json!({"value": e.value, "stderr": e.stderr, "ci95": e.ci95, "unit": e.unit}),
        );
    }
    m
}

/// Fit `params` over `runs` with `models` (warm-started at `start`); per-run RMSE of the fit.
fn score(
    runs: &[Run],
    models: &[Model],
    params: &[Param],
    effects: Vec<String>,
    start: Option<Vec<Nuisance>>,
) -> Result<Scored, String> {
    let initial: Vec<f64> = params.iter().map(|p| p.get(&models[0])).collect();
    let setup = FitSetup {
        params: params.to_vec(),
        initial,
        loss: Loss::Squared,
        runs,
        models: models.to_vec(),
        start,
    };
    let f = fit(&setup)?;
    let run_rmse_m = runs
        .iter()
        .enumerate()
        .map(|(i, r)| {
            compare_run(r, &f.models[i], &f.nuisance[i]).map(|c| c.metrics.position_rmse_m)
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Scored {
        effects,
        params: param_json(&f),
        rss: f.rss,
        n: f.n,
        n_eff: f.n_eff,
        k: params.len() + 4 * runs.len(),
        run_rmse_m,
        cv_run_rmse_m: None,
        fit: Some(f),
    })
}

/// Leave-one-run-out: for each run, fit on the others and predict it (phase and pose fitted).
fn cross_validate(
    runs: &[Run],
    models: &[Model],
    params: &[Param],
    start: &[Nuisance],
) -> Result<Vec<f64>, String> {
    (0..runs.len())
        .into_par_iter()
        .map(|h| {
            let keep = |i: &usize| *i != h;
            let train: Vec<Run> = (0..runs.len())
                .filter(keep)
                .map(|i| runs[i].clone())
                .collect();
            let tm: Vec<Model> = (0..runs.len())
                .filter(keep)
                .map(|i| models[i].clone())
                .collect();
            let ts: Vec<Nuisance> = (0..runs.len()).filter(keep).map(|i| start[i]).collect();
            let initial: Vec<f64> = params.iter().map(|p| p.get(&tm[0])).collect();
            let f = fit(&FitSetup {
                params: params.to_vec(),
                initial,
                loss: Loss::Squared,
                runs: &train,
                models: tm,
                start: Some(ts),
            })?;
            let mut m = models[h].clone();
            for (p, e) in params.iter().zip(&f.estimates) {
                p.set(&mut m, e.value);
            }
            let held = fit(&FitSetup {
                params: vec![],
                initial: vec![],
                loss: Loss::Squared,
                runs: std::slice::from_ref(&runs[h]),
                models: vec![m.clone()],
                start: Some(vec![start[h]]),
            })?;
            compare_run(&runs[h], &m, &held.nuisance[0]).map(|c| c.metrics.position_rmse_m)
        })
        .collect()
}

/// ΔBIC of `b` against `a` with `n` residuals: n ln(RSS_b/RSS_a) + Δk ln n.
fn delta_bic(a: &Scored, b: &Scored, n: f64) -> f64 {
    n * (b.rss / a.rss).ln() + (b.k as f64 - a.k as f64) * n.ln()
}

/// The models with `def` added at its default values (a small, plausible amount).
fn with_effect(models: &[Model], def: &'static EffectDef) -> Vec<Model> {
    models
        .iter()
        .map(|m| {
            let mut m = m.clone();
            for (i, spec) in def.params.iter().enumerate() {
                Param::Effect(def, i).set(&mut m, spec.default);
            }
            m
        })
        .collect()
}

fn effect_params(def: &'static EffectDef) -> Vec<Param> {
    (0..def.params.len())
        .map(|i| Param::Effect(def, i))
        .collect()
}

/// The gait whose 20 s predictions differ most between two fitted models (final position).
fn separating_gait(a: &Model, b: &Model, n_joints: usize) -> Option<(GaitKind, f64)> {
    GaitKind::ALL
        .iter()
        .filter_map(|&k| {
            let g = Gait::Wave(Wave::named(k, k.paper_params(), n_joints));
            let cfg = SimConfig {
                duration: 20.0,
                rate: 5.0,
                start: Start::Observed([0.0; 3]),
                ..Default::default()
            };
            let end = |m: &Model| {
                let (body, fx) = m.build();
                simulate(&body, &fx, &g, &cfg)
                    .ok()
                    .and_then(|r| r.samples.last().map(|s| s.obs))
            };
            let (pa, pb) = (end(a)?, end(b)?);
            Some((
                k,
                ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2)).sqrt(),
            ))
        })
        .max_by(|x, y| x.1.total_cmp(&y.1))
}

fn describe(f: &FitResult, effect: &str) -> String {
    f.estimates
        .iter()
        .filter(|e| e.name.starts_with(&format!("{effect}.")))
        .map(|e| match e.stderr {
            Some(s) => format!("{} = {:.4} ± {:.4} {}", e.name, e.value, s, e.unit),
            None => format!("{} = {:.4} {}", e.name, e.value, e.unit),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Diagnose `runs` with `baseline_params` (e.g. μ_w) always fitted, over the effects of the
/// library not yet in the runs' models, for at most `max_steps` additions.
pub fn diagnose(
    runs: &[Run],
    baseline_params: &[Param],
    max_steps: usize,
) -> Result<Diagnosis, String> {
    if runs.len() < 2 {
        return Err(
            "diagnose needs at least two runs (it cross-validates by leaving one out)".into(),
        );
    }
    for r in runs {
        super::cmd::validate(r)?;
    }
    let mut models: Vec<Model> = runs.iter().map(Run::model).collect();
    let mut params = baseline_params.to_vec();
    let mut selected: Vec<String> = Vec::new();
    let mut current = score(runs, &models, &params, vec![], None)?;
    let warm = current.nuisance().unwrap_or_default();
    current.cv_run_rmse_m = Some(cross_validate(runs, &models, &params, &warm)?);
    let baseline = current.clone();
    let mut ladder = vec![(
        "baseline".to_string(),
        current.run_rmse_m.clone(),
        current.total_rmse(),
        current.cv_rmse(),
    )];
    let mut steps = Vec::new();
    let mut verdict = Vec::new();
    for _ in 0..max_steps {
        let present: Vec<&str> = models[0].effects.iter().map(|e| e.def.name).collect();
        let defs: Vec<&'static EffectDef> = CATALOG
            .iter()
            .filter(|d| !present.contains(&d.name))
            .collect();
        if defs.is_empty() {
            break;
        }
        let warm = current.nuisance().unwrap_or_default();
        let scored: Vec<(&'static EffectDef, Result<Scored, String>)> = defs
            .par_iter()
            .map(|d| {
                let ms = with_effect(&models, d);
                let mut ps = params.clone();
                ps.extend(effect_params(d));
                let mut names = selected.clone();
                names.push(d.name.to_string());
                (*d, score(runs, &ms, &ps, names, Some(warm.clone())))
            })
            .collect();
        let mut cands: Vec<CandidateScore> = scored
            .into_iter()
            .filter_map(|(d, s)| s.ok().map(|s| (d, s)))
            .filter_map(|(d, s)| {
                let f = s.fit.as_ref()?;
                let excludes_off = f
                    .estimates
                    .iter()
                    .filter(|e| e.name.starts_with(&format!("{}.", d.name)))
                    .zip(effect_params(d).iter().map(|p| p.off()))
                    .any(|(e, off)| match (e.ci95, off) {
                        (Some(ci), Some(o)) => o < ci[0] || o > ci[1],
                        _ => false,
                    });
                Some(CandidateScore {
                    effect: d.name.into(),
                    params: param_json(f),
                    delta_bic: delta_bic(&current, &s, current.n_eff),
                    delta_bic_naive: delta_bic(&current, &s, current.n as f64),
                    cv_position_rmse_m: None,
                    cv_improved: None,
                    excludes_off,
                    decisive: false,
                    scored: s,
                })
            })
            .collect();
        cands.sort_by(|a, b| a.delta_bic.total_cmp(&b.delta_bic));
        // The referee: leave-one-run-out for the two best-ranked.
        let cv_now = current.cv_run_rmse_m.clone().unwrap_or_default();
        for c in cands.iter_mut().take(2) {
            let Some(d) = CATALOG.iter().find(|d| d.name == c.effect) else {
                continue;
            };
            let Some(f) = c.scored.fit.as_ref() else {
                continue;
            };
            let mut ps = params.clone();
            ps.extend(effect_params(d));
            if let Ok(cv) = cross_validate(runs, &f.models, &ps, &f.nuisance) {
                c.cv_improved = Some(cv.iter().zip(&cv_now).filter(|(a, b)| a < b).count());
                c.cv_position_rmse_m = Some(rms(&cv));
                c.scored.cv_run_rmse_m = Some(cv);
            }
            c.decisive = c.delta_bic < DECISIVE_BIC
                && c.excludes_off
                && c.cv_position_rmse_m.is_some_and(|v| v < rms(&cv_now));
        }
        let from = selected.clone();
        let Some(best) = cands.first().cloned() else {
            break;
        };
        if !best.decisive {
            steps.push(Step {
                from,
                effect: None,
                params: serde_json::Map::new(),
                delta_bic: None,
                cv_position_rmse_m: None,
                candidates: cands,
                note: "no candidate is decisive".into(),
            });
            break;
        }
        let mut note = String::new();
        if let Some(second) = cands
            .get(1)
            .filter(|s| s.decisive && s.delta_bic - best.delta_bic < 2.0)
        {
            let (fa, fb) = (best.scored.fit.as_ref(), second.scored.fit.as_ref());
            let gait = fa.zip(fb).and_then(|(fa, fb)| {
                separating_gait(&fa.models[0], &fb.models[0], runs[0].body.n_joints())
            });
            note = format!(
                "{} and {} cannot be told apart (ΔBIC {:.1} vs {:.1}){}",
                best.effect,
                second.effect,
                best.delta_bic,
                second.delta_bic,
                gait.map(|(g, d)| format!(
                    "; a `{}` run would separate them (their predictions differ by {} after 20 s)",
                    g.name(),
                    human_length(d)
                ))
                .unwrap_or_default()
            );
            verdict.push(note.clone());
        }
        let Some(fitted) = best.scored.fit.clone() else {
            break;
        };
        let before = current.total_rmse();
        let cv_before = current.cv_rmse();
        models = fitted.models.clone();
        if let Some(d) = CATALOG.iter().find(|d| d.name == best.effect) {
            params.extend(effect_params(d));
        }
        selected.push(best.effect.clone());
        current = best.scored.clone();
        ladder.push((
            format!("+ {}", best.effect),
            current.run_rmse_m.clone(),
            current.total_rmse(),
            current.cv_rmse(),
        ));
        verdict.push(format!(
            "{}: {}; improves {} of {} held-out runs; ΔBIC {:.0} (naive {:.0}); position error {} → {} (cross-validated {} → {})",
            best.effect,
            describe(&fitted, &best.effect),
            best.cv_improved.unwrap_or(0),
            runs.len(),
            best.delta_bic,
            best.delta_bic_naive,
            human_length(before),
            human_length(current.total_rmse()),
            cv_before.map(human_length).unwrap_or_default(),
            current.cv_rmse().map(human_length).unwrap_or_default(),
        ));
        steps.push(Step {
            from,
            effect: Some(best.effect.clone()),
            params: best.params.clone(),
            delta_bic: Some(best.delta_bic),
            cv_position_rmse_m: best.cv_position_rmse_m,
            candidates: cands,
            note,
        });
    }
    if selected.is_empty() {
        verdict.push(format!(
            "no evidence of a missing effect among the candidates; the baseline's position error is {} (cross-validated {})",
            human_length(baseline.total_rmse()),
            baseline.cv_rmse().map(human_length).unwrap_or_default()
        ));
        if let Some(f) = baseline.fit.as_ref() {
            for (i, r) in runs.iter().enumerate() {
                if let Ok(c) = compare_run(r, &f.models[i], &f.nuisance[i]) {
                    verdict.push(format!(
                        "{}: residual shape {}",
                        r.name,
                        residual_shape(&c.residuals)
                    ));
                }
            }
        }
    }
    Ok(Diagnosis {
        baseline,
        steps,
        selected,
        verdict,
        ladder,
    })
}

/// The error ladder: each run's and the total position error against model version (PNG and
/// SVG in `dir`); returns the PNG.
pub fn ladder_figure(
    d: &Diagnosis,
    run_names: &[String],
    dir: &std::path::Path,
) -> Result<std::path::PathBuf, String> {
    use crate::plot::{Figure, Series};
    use plotters::style::RGBColor;
    let mut series = Vec::new();
    for (i, name) in run_names.iter().enumerate() {
        series.push(Series {
            label: name.clone(),
            points: d
                .ladder
                .iter()
                .enumerate()
                .map(|(v, l)| (v as f64, 1000.0 * l.1[i]))
                .collect(),
            color: crate::plot::colour(i),
            dashed: true,
        });
    }
    series.push(Series {
        label: "total".into(),
        points: d
            .ladder
            .iter()
            .enumerate()
            .map(|(v, l)| (v as f64, 1000.0 * l.2))
            .collect(),
        color: RGBColor(0, 0, 0),
        dashed: false,
    });
    if d.ladder.iter().all(|l| l.3.is_some()) {
        series.push(Series {
            label: "total, cross-validated".into(),
            points: d
                .ladder
                .iter()
                .enumerate()
                .map(|(v, l)| (v as f64, 1000.0 * l.3.unwrap_or(0.0)))
                .collect(),
            color: RGBColor(120, 120, 120),
            dashed: false,
        });
    }
    let versions: Vec<String> = d.ladder.iter().map(|l| l.0.clone()).collect();
    let fig = Figure {
        title: format!("Error ladder: {}", versions.join(" → ")),
        x_label: "model version (0 = baseline)".into(),
        y_label: "position RMSE [mm]".into(),
        series,
        equal_axes: false,
    };
    super::report::write_figure(dir, "error_ladder", &fig)
}

/// JSON of a diagnosis (keys: `steps[]` with `effect`, `params{NAME: {value, ci95}}`,
/// `delta_bic`, `cv_position_rmse_m`; `selected[]`; `verdict[]`; `ladder[]`; `baseline`).
pub fn to_json(d: &Diagnosis) -> serde_json::Value {
    let ladder: Vec<serde_json::Value> = d
        .ladder
        .iter()
        .map(|l| serde_json::json!({"model": l.0, "run_position_rmse_m": l.1, "position_rmse_m": l.2, "cv_position_rmse_m": l.3}))
        .collect();
    serde_json::json!({
        "baseline": d.baseline,
        "steps": d.steps,
        "selected": d.selected,
        "verdict": d.verdict,
        "ladder": ladder,
    })
}

/// The residual's shape in numbers: mean and linear drift of the along- and cross-track
/// residuals, and the share of their variance that a drift explains.
pub fn residual_shape(res: &[super::metrics::Residual]) -> String {
    let n = res.len().max(1) as f64;
    let fit = |f: &dyn Fn(&super::metrics::Residual) -> f64| {
        let tm = res.iter().map(|r| r.t).sum::<f64>() / n;
        let ym = res.iter().map(f).sum::<f64>() / n;
        let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
        for r in res {
            let (dt, dy) = (r.t - tm, f(r) - ym);
            sxy += dt * dy;
            sxx += dt * dt;
            syy += dy * dy;
        }
        let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
        let r2 = if syy > 0.0 {
            slope * slope * sxx / syy
        } else {
            0.0
        };
        (ym, slope, r2)
    };
    let (am, ad, ar) = fit(&|r| r.along_m);
    let (cm, cd, cr) = fit(&|r| r.cross_m);
    format!(
        "along-track mean {:+.2} mm, drift {:+.3} mm/s ({:.0} % of its variance); cross-track mean {:+.2} mm, drift {:+.3} mm/s ({:.0} %)",
        am * 1e3,
        ad * 1e3,
        ar * 100.0,
        cm * 1e3,
        cd * 1e3,
        cr * 100.0
    )
}
