//! Refits: a candidate's parameters fitted jointly with the baseline's over every run
//! (warm-started), its ΔBIC, its estimates and their correlations with the baseline.

use super::crossval::run_rmses;
use super::{ParamValue, ParamValues, Scored, SELECT_EVALUATIONS};
use crate::dynamics::effects::catalog::EffectDef;
use crate::estimate::fit::{fit, run_residuals, select_tol, FitResult, FitSetup, Loss};
use crate::estimate::model::{Model, Nuisance, Param};
use crate::estimate::run::Run;
use crate::estimate::EstimateError;
use rayon::prelude::*;
use std::collections::BTreeMap;

pub(super) fn param_values(f: &FitResult) -> ParamValues {
    f.estimates
        .iter()
        .map(|e| {
            let v = ParamValue {
                ci95: e.ci95,
                ci95_method: e.ci95_method,
                stderr: e.stderr,
                unit: e.unit.clone(),
                value: e.value,
            };
            (e.name.clone(), v)
        })
        .collect()
}

/// How closely a diagnosis fit is converged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Precision {
    /// For model selection, its ΔBICs counted in this many effective residuals (the model
    /// being extended's): to [`select_tol`] of it, within [`SELECT_EVALUATIONS`]. `NaN`
    /// where no model is extended yet (the baseline itself).
    Select(f64),
    /// To `fit`'s own tolerance and budget: for the model a step adopts.
    Polish,
}

/// Fit `params` over `runs` with `models` (warm-started at `start`) for model selection
/// against a model of `n_eff` effective residuals ([`Precision::Select`]); per-run RMSE
/// of the fit.
pub(super) fn fit_candidate(
    runs: &[Run],
    models: &[Model],
    params: &[Param],
    effects: Vec<String>,
    start: Option<Vec<Nuisance>>,
    n_eff: f64,
) -> Result<Scored, EstimateError> {
    fit_candidate_to(
        runs,
        models,
        params,
        effects,
        start,
        Precision::Select(n_eff),
    )
}

/// [`fit_candidate`] to the given `precision`.
pub(super) fn fit_candidate_to(
    runs: &[Run],
    models: &[Model],
    params: &[Param],
    effects: Vec<String>,
    start: Option<Vec<Nuisance>>,
    precision: Precision,
) -> Result<Scored, EstimateError> {
    let initial: Vec<f64> = params.iter().map(|p| p.start(&models[0])).collect();
    let (tol, max_evaluations) = match precision {
        Precision::Select(n_eff) => (select_tol(n_eff), SELECT_EVALUATIONS),
        Precision::Polish => (
            crate::estimate::fit::FIT_TOL,
            crate::estimate::fit::FIT_EVALUATIONS,
        ),
    };
    let setup = FitSetup {
        params: params.to_vec(),
        initial,
        loss: Loss::Squared,
        runs,
        models: models.to_vec(),
        start,
        tol,
        max_evaluations,
        uncertainties: true,
    };
    let f = fit(&setup)?;
    let run_rmse_m = run_rmses(runs, &f);
    Ok(Scored {
        effects,
        params: param_values(&f),
        rss: f.rss,
        n: f.n,
        n_eff: f.n_eff,
        k: params.len() + 4 * runs.len(),
        run_rmse_m,
        cv_run_rmse_m: None,
        fit: Some(f),
    })
}

/// How far above the model it extends a refit may end and still count as a fit: the
/// candidate's model holds that model (at its off value), so its best fit is never worse;
/// ending above by more than integrator and tolerance noise means the search settled in a
/// valley of its own.
pub const NESTED_SLACK: f64 = 1e-3;

/// Why a refit `s` of `effect` is no fit of it: its residual sum of squares ends above that
/// of the model it extends (`current_rss`) by more than [`NESTED_SLACK`] — a local minimum
/// (on a hidden slew limit, `servo_lag` ended at τ = 0.63 s with μ_w 6.2, 4.6× the
/// baseline's residual: ΔBIC +3269 reported as if the lag had been fitted).
pub(super) fn worse_than_nested(current_rss: f64, s: &Scored, effect: &str) -> Option<String> {
    (s.rss > current_rss * (1.0 + NESTED_SLACK)).then(|| {
        let at: Vec<String> = s
            .params
            .iter()
            .map(|(k, v)| format!("{k} = {:.4} {}", v.value, v.unit))
            .collect();
        format!(
            "the refit ended at {:.2}× the residual of the model without {effect} ({}): a local minimum, not the effect's best fit, which is at most that model's",
            s.rss / current_rss,
            at.join(", ")
        )
    })
}

/// ΔBIC of `b` against `a` with `n` residuals: n ln(RSS_b/RSS_a) + Δk ln n.
pub(super) fn delta_bic(a: &Scored, b: &Scored, n: f64) -> f64 {
    n * (b.rss / a.rss).ln() + (b.k as f64 - a.k as f64) * n.ln()
}

/// The parameters of `def` that diagnose searches: all but the effect's options (the
/// servo's first-order lag, which a fit trades against the slew rate and μ_w; linear drag's
/// tangential part; the ellipse's own added inertia C_M, under 2 % of a REEL link's added
/// inertia). The options stay at their defaults; `fit --param` takes them when wanted.
pub(super) fn searched(def: &'static EffectDef) -> Vec<usize> {
    (0..def.params.len())
        .filter(|&i| def.params[i].search)
        .collect()
}

pub(super) fn effect_params(def: &'static EffectDef) -> Vec<Param> {
    searched(def)
        .into_iter()
        .map(|i| Param::Effect(def, i))
        .collect()
}

/// `models` with `def` at its defaults (a plausible amount of it): where a refit starts. The
/// screen's linearised estimates are no safer guide: its columns were probed one at a time,
/// and for a nonlinear effect (a slew limit against a lag) their combination can start the fit
/// in the wrong valley.
pub(super) fn with_defaults(models: &[Model], def: &'static EffectDef) -> Vec<Model> {
    models
        .iter()
        .map(|m| {
            let mut m = m.clone();
            for (j, spec) in def.params.iter().enumerate() {
                Param::Effect(def, j).set(&mut m, spec.default);
            }
            m
        })
        .collect()
}

/// A second start for a refit of `def`, besides the effect at its defaults on `models` (as
/// adopted so far): the best-fitting, with the current fit's phases and poses `nuisance` (one
/// simulation per run each), of the defaults, three amounts stepping from them towards the
/// effect's off value (×1.5, ×2, ×3 for a parameter whose off value is its upper bound — a
/// slew rate —, else ½, ¼, ⅛ of the way from off) and the screen's first-order estimates
/// `screen` (on the current fit's models, around which they were linearised), among those
/// that change the prediction at all (an amount that does nothing — a slew limit above every
/// rate the gait asks — fits as well as the current model but gives a fit no slope to
/// follow). None when the defaults fit best. The caller fits from both and keeps the better:
/// on the bench (no limit in the data) a slew limit at its default binds so hard that the fit
/// from there settles in a valley of its own, its time offsets bent to it, ΔBIC +40 000 where
/// one just binding ends at no limit (+8, the penalty); on a hidden 45 °/s limit the fit from
/// the defaults finds it and the other drifts off to no limit.
pub(super) fn refit_start(
    runs: &[Run],
    models: &[Model],
    current: &[Model],
    nuisance: &[Nuisance],
    current_rss: f64,
    def: &'static EffectDef,
    screen: &[f64],
) -> Option<Vec<Model>> {
    let idx = searched(def);
    let toward_off = |j: usize, level: usize| {
        let q = &def.params[j];
        let v = if q.off >= q.hi {
            q.default * [1.5, 2.0, 3.0][level]
        } else {
            q.off + (q.default - q.off) * [0.5, 0.25, 0.125][level]
        };
        v.clamp(q.lo, q.hi)
    };
    let mut starts: Vec<(&[Model], Vec<f64>)> =
        vec![(models, idx.iter().map(|&j| def.params[j].default).collect())];
    for level in 0..3 {
        starts.push((models, idx.iter().map(|&j| toward_off(j, level)).collect()));
    }
    if screen.len() == idx.len() && screen.iter().all(|v| v.is_finite()) {
        let v = idx
            .iter()
            .zip(screen)
            .map(|(&j, v)| v.clamp(def.params[j].lo, def.params[j].hi))
            .collect();
        starts.push((current, v));
    }
    let build = |base: &[Model], vals: &[f64]| -> Vec<Model> {
        with_defaults(base, def)
            .into_iter()
            .map(|mut m| {
                for (&j, v) in idx.iter().zip(vals) {
                    Param::Effect(def, j).set(&mut m, *v);
                }
                m
            })
            .collect()
    };
    let rss = |ms: &[Model]| -> f64 {
        runs.par_iter()
            .zip(ms)
            .zip(nuisance)
            .map(|((r, m), n)| {
                run_residuals(m, r, n).map_or(f64::INFINITY, |v| v.iter().map(|x| x * x).sum())
            })
            .sum()
    };
    let tried: Vec<(Vec<Model>, f64)> = starts
        .iter()
        .map(|(base, vals)| {
            let ms = build(base, vals);
            let r = rss(&ms);
            (ms, r)
        })
        .collect();
    tried
        .into_iter()
        .enumerate()
        .filter(|(_, t)| (t.1 - current_rss).abs() > 1e-9 * current_rss)
        .min_by(|a, b| a.1 .1.total_cmp(&b.1 .1))
        .filter(|(k, _)| *k > 0)
        .map(|(_, t)| t.0)
}

/// Correlations of the candidate's parameters with the baseline's, from a fit.
pub(super) fn baseline_correlations(
    f: &FitResult,
    n_base: usize,
    effect: &str,
) -> BTreeMap<String, BTreeMap<String, f64>> {
    let mut m = BTreeMap::new();
    let Some(c) = f.correlation.as_ref() else {
        return m;
    };
    for (i, e) in f.estimates.iter().enumerate() {
        if !e.name.starts_with(&format!("{effect}.")) {
            continue;
        }
        let row = f.estimates.iter().enumerate().take(n_base);
        let row = row.map(|(j, b)| (b.name.clone(), c[(i, j)])).collect();
        m.insert(e.name.clone(), row);
    }
    m
}
