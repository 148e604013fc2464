//! The pair search: two effects hidden together must be found together. Greedy forward
//! selection adds the best single effect; when a wrong base model biases that one (a current
//! fitted to make up for the water's drag law as well), the step's winner is not clearly
//! better than the rest, and the right pair can beat it by far. So, unless the step's winner
//! is clearly better (decisive, improving every held-out run, ahead of the runner-up by the
//! decisive margin), the best [`PAIR_POOL`] plausible candidates are fitted two at a time, jointly
//! with everything adopted so far, and the best pair is adopted when it beats the best single
//! candidate by the decisive margin and passes every test a single one must pass (ΔBIC,
//! intervals off the off values, no estimate at a bound, joints not contradicted,
//! cross-validation).

use super::crossval::cross_validate;
use super::refit::{delta_bic, effect_params, fit_candidate, param_values, with_defaults};
use super::step::StepContext;
use super::verdict::{at_bound, excludes_off, joints_contradict};
use super::{rms, CandidateMethod, CandidateScore, CV_GAIN, DECISIVE_BIC};
use crate::dynamics::effects::catalog::{EffectDef, CATALOG};
use crate::estimate::silhouette::{contradicts as silhouette_contradicts, silhouette_fit};
use rayon::prelude::*;

/// Candidates (the best plausible of a step) that enter the pair search.
pub const PAIR_POOL: usize = 4;

/// A pair fitted jointly, refereed.
pub(super) struct Pair {
    pub effects: [&'static EffectDef; 2],
    pub score: CandidateScore,
}

/// Whether the step's best single candidate is clearly better than the rest, or no plausible
/// candidate comes near the decisive margin: then no pair is searched.
pub(super) fn clearly_better(cands: &[CandidateScore], n_runs: usize) -> bool {
    let Some(best) = cands.first() else {
        return true;
    };
    let runner_up = cands
        .iter()
        .skip(1)
        .find(|c| plausible(c))
        .map(|c| c.delta_bic)
        .unwrap_or(f64::INFINITY);
    // Nothing near decisive at all: a pair would have to create its evidence from nothing
    // (and the search would cost a fit per pair at every last step).
    let hopeless = !cands
        .iter()
        .any(|c| plausible(c) && c.delta_bic < DECISIVE_BIC);
    hopeless
        || (best.decisive
            && best.cv_improved == Some(n_runs)
            && runner_up - best.delta_bic >= -DECISIVE_BIC)
}

/// A candidate that could be half of a pair: it lowers the BIC, its fit (if any) did not fail,
/// sits at no bound and is not contradicted by the joints or the silhouette.
fn plausible(c: &CandidateScore) -> bool {
    c.delta_bic.is_finite()
        && c.delta_bic < 0.0
        && c.method != CandidateMethod::FitFailed
        && c.at_bound.is_empty()
        && c.joints_contradict.is_none()
        && c.silhouette_contradicts.is_none()
}

/// Fit the pairs of the step's best plausible candidates and return the one to adopt, if any
/// (with every pair tried, for the report).
pub(super) fn search_pairs(
    ctx: &StepContext,
    cands: &[CandidateScore],
) -> (Option<Pair>, Vec<CandidateScore>) {
    let pool: Vec<&'static EffectDef> = cands
        .iter()
        .filter(|c| plausible(c))
        .filter_map(|c| CATALOG.iter().find(|d| d.name == c.effect))
        .take(PAIR_POOL)
        .collect();
    let mut jobs = Vec::new();
    for i in 0..pool.len() {
        for j in i + 1..pool.len() {
            jobs.push([pool[i], pool[j]]);
        }
    }
    let best_single = cands.iter().map(|c| c.delta_bic).fold(0.0_f64, f64::min);
    let mut tried: Vec<([&'static EffectDef; 2], CandidateScore)> = jobs
        .par_iter()
        .filter_map(|&[a, b]| {
            let ms = with_defaults(&with_defaults(ctx.models, a), b);
            let mut ps = ctx.params.to_vec();
            ps.extend(effect_params(a));
            ps.extend(effect_params(b));
            let mut names = ctx.selected.to_vec();
            names.extend([a.name.to_string(), b.name.to_string()]);
            let s = fit_candidate(
                ctx.runs,
                &ms,
                &ps,
                names,
                Some(ctx.cur_fit.nuisance.clone()),
                ctx.current.n_eff,
            )
            .ok()?;
            let f = s.fit.as_ref()?;
            let vals = |d: &'static EffectDef| -> Vec<(f64, Option<f64>)> {
                f.estimates
                    .iter()
                    .filter(|e| e.name.starts_with(&format!("{}.", d.name)))
                    .map(|e| (e.value, e.stderr_local))
                    .collect()
            };
            let (va, vb) = (vals(a), vals(b));
            let mut bounds = at_bound(a, &va);
            bounds.extend(at_bound(b, &vb));
            let silhouette = silhouette_fit(ctx.runs, &f.models, &f.nuisance);
            let silhouette_contradicts = silhouette
                .as_ref()
                .zip(ctx.silhouette)
                .and_then(|(x, y)| silhouette_contradicts(x, y));
            let score = CandidateScore {
                effect: pair_name(a, b),
                method: CandidateMethod::Fit,
                params: param_values(f),
                delta_bic: delta_bic(ctx.current, &s, ctx.current.n_eff),
                delta_bic_naive: delta_bic(ctx.current, &s, ctx.current.n as f64),
                score_delta_bic: f64::NAN,
                explained: 1.0 - s.rss / ctx.current.rss,
                correlation_with_baseline: Default::default(),
                cv_position_rmse_m: None,
                cv_improved: None,
                excludes_off: excludes_off(a, &va) && excludes_off(b, &vb),
                at_bound: bounds,
                fit_error: None,
                decisive: false,
                probe_explained: None,
                joints_contradict: joints_contradict(ctx.runs, f),
                silhouette,
                silhouette_contradicts,
                scored: s,
            };
            Some(([a, b], score))
        })
        .collect();
    tried.sort_by(|x, y| x.1.delta_bic.total_cmp(&y.1.delta_bic));
    let pair = tried
        .first_mut()
        .and_then(|(effects, best)| referee(ctx, *effects, best, best_single));
    (pair, tried.into_iter().map(|(_, c)| c).collect())
}

/// The referee of the best pair `best` (of `effects`): it must beat every single candidate
/// (`best_single`, the step's lowest ΔBIC) by the decisive margin and pass a single
/// candidate's tests, then cross-validation; the pair to adopt, if it does.
fn referee(
    ctx: &StepContext,
    effects: [&'static EffectDef; 2],
    best: &mut CandidateScore,
    best_single: f64,
) -> Option<Pair> {
    // Only a pair that beats every single candidate by the decisive margin is worth its
    // cross-validation.
    if !(best.delta_bic < best_single + DECISIVE_BIC
        && best.delta_bic < DECISIVE_BIC
        && best.excludes_off
        && best.at_bound.is_empty()
        && best.joints_contradict.is_none()
        && best.silhouette_contradicts.is_none())
    {
        return None;
    }
    let f = best.scored.fit.as_ref()?;
    let mut ps = ctx.params.to_vec();
    ps.extend(effect_params(effects[0]));
    ps.extend(effect_params(effects[1]));
    if let Ok(cv) = cross_validate(ctx.runs, f, &ps) {
        best.cv_improved = Some(cv.iter().zip(ctx.cv_now).filter(|(x, y)| x < y).count());
        best.cv_position_rmse_m = Some(rms(&cv));
        best.scored.cv_run_rmse_m = Some(cv);
    }
    best.decisive = best
        .cv_position_rmse_m
        .is_some_and(|v| v < (1.0 - CV_GAIN) * rms(ctx.cv_now));
    best.decisive.then(|| Pair {
        effects,
        score: best.clone(),
    })
}

/// How a pair is named among a step's candidates: `current + ellipsoid_fluid`.
pub fn pair_name(a: &EffectDef, b: &EffectDef) -> String {
    format!("{} + {}", a.name, b.name)
}
