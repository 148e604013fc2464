//! Refits: a candidate's parameters fitted jointly with the baseline's over every run
//! (warm-started), its ΔBIC, its estimates and their correlations with the baseline.

#[allow(unused_imports)]
use super::*;

pub(super) fn param_values(f: &FitResult) -> ParamValues {
    f.estimates
        .iter()
        .map(|e| {
            let v = ParamValue {
                ci95: e.ci95,
                stderr: e.stderr,
                unit: e.unit.clone(),
                value: e.value,
            };
            (e.name.clone(), v)
        })
        .collect()
}

/// Fit `params` over `runs` with `models` (warm-started at `start`); per-run RMSE of the fit.
pub(super) fn fit_candidate(
    runs: &[Run],
    models: &[Model],
    params: &[Param],
    effects: Vec<String>,
    start: Option<Vec<Nuisance>>,
) -> Result<Scored, EstimateError> {
    fit_candidate_to(runs, models, params, effects, start, false)
}

/// [`fit_candidate`]; `polish`: to `fit`'s own tolerance and budget (for the model a step adopts).
pub(super) fn fit_candidate_to(
    runs: &[Run],
    models: &[Model],
    params: &[Param],
    effects: Vec<String>,
    start: Option<Vec<Nuisance>>,
    polish: bool,
) -> Result<Scored, EstimateError> {
    let initial: Vec<f64> = params.iter().map(|p| p.start(&models[0])).collect();
    let setup = FitSetup {
        params: params.to_vec(),
        initial,
        loss: Loss::Squared,
        runs,
        models: models.to_vec(),
        start,
        tol: if polish {
            crate::estimate::fit::FIT_TOL
        } else {
            crate::estimate::fit::SELECT_TOL
        },
        max_evaluations: if polish {
            crate::estimate::fit::FIT_EVALUATIONS
        } else {
            SELECT_EVALUATIONS
        },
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
