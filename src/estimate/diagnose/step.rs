//! One step of the forward selection, stage by stage: every candidate screened at the
//! current fit, the promising ones refitted jointly, the witnesses (joints, silhouette) heard,
//! the referee (leave-one-run-out) consulted. `search` (in `mod.rs`) strings the steps
//! together, adds the pair search and adopts.

use super::crossval::cross_validate;
use super::refit::{
    baseline_correlations, delta_bic, effect_params, fit_candidate, fit_candidate_to, param_values,
    refit_start, searched, with_defaults, worse_than_nested, Precision,
};
use super::screen::Screen;
use super::verdict::{at_bound, excludes_off, joints_contradict};
use super::{
    rms, take_polished, CandidateMethod, CandidateScore, Options, ParamValue, ParamValues, Scored,
    CV_GAIN, DECISIVE_BIC, EXTRA_REFITS, REFIT_BIC,
};
use crate::dynamics::effects::catalog::{EffectDef, CATALOG};
use crate::estimate::fit::FitResult;
use crate::estimate::model::{Model, Nuisance, Param};
use crate::estimate::run::Run;
use crate::estimate::silhouette::{
    contradicts as silhouette_contradicts, silhouette_fit, SilhouetteFit,
};
use crate::estimate::EstimateError;
use rayon::prelude::*;

/// What one step reads: the runs, the model as adopted so far, and the current fit.
#[derive(Clone, Copy)]
pub(super) struct StepContext<'a> {
    pub runs: &'a [Run],
    pub models: &'a [Model],
    pub params: &'a [Param],
    pub selected: &'a [String],
    pub current: &'a Scored,
    pub cur_fit: &'a FitResult,
    pub defs: &'a [&'static EffectDef],
    /// The current model's silhouette against the measured one.
    pub silhouette: Option<&'a SilhouetteFit>,
    /// The current model's held-out errors (leave one run out).
    pub cv_now: &'a [f64],
    /// How many of `params` are the baseline's.
    pub n_base: usize,
    pub opts: &'a Options,
    /// The previous step's candidates, its pairs among them (a pair of the effect it adopted
    /// and another is this step's refit of that other, fitted already).
    pub earlier: &'a [CandidateScore],
}

/// Every candidate scored by its screen (first-order ΔBIC, share explained, linearised
/// estimates) at the current fit.
pub(super) fn screened(ctx: &StepContext, screens: &[Option<Screen>]) -> Vec<CandidateScore> {
    let (defs, current) = (ctx.defs, ctx.current);
    let bic_of = |rss_after: f64, k_extra: usize, n: f64| {
        n * (rss_after.max(1e-300) / current.rss).ln() + k_extra as f64 * n.ln()
    };
    let cands: Vec<CandidateScore> = defs
        .iter()
        .zip(screens)
        .map(|(d, sc)| {
            let probe_explained = sc
                .as_ref()
                .filter(|sc| sc.probe_rss.is_finite())
                .map(|sc| 1.0 - sc.probe_rss / current.rss);
            let (dbic, dbic_naive, explained, params, excl) = match sc {
                Some(sc) => {
                    let after = current.rss - sc.delta_rss;
                    let mut pj = ParamValues::new();
                    for (i, spec) in searched(d).into_iter().map(|j| &d.params[j]).enumerate() {
                        let (v, se) = (sc.values[i], sc.stderr[i]);
                        pj.insert(
                            format!("{}.{}", d.name, spec.name),
                            ParamValue {
                                ci95: se.map(|s| [v - 1.96 * s, v + 1.96 * s]),
                                ci95_method: se.map(|_| {
                                    crate::estimate::intervals::IntervalMethod::Linearised
                                }),
                                stderr: se,
                                unit: spec.unit.to_string(),
                                value: v,
                            },
                        );
                    }
                    let vals: Vec<(f64, Option<f64>)> = sc
                        .values
                        .iter()
                        .copied()
                        .zip(sc.stderr.iter().copied())
                        .collect();
                    (
                        bic_of(after, d.params.len(), current.n_eff),
                        bic_of(after, d.params.len(), current.n as f64),
                        sc.delta_rss / current.rss,
                        pj,
                        excludes_off(d, &vals),
                    )
                }
                None => (f64::INFINITY, f64::INFINITY, 0.0, Default::default(), false),
            };
            CandidateScore {
                effect: d.name.into(),
                method: CandidateMethod::Score,
                params,
                delta_bic: dbic,
                delta_bic_naive: dbic_naive,
                score_delta_bic: dbic,
                explained,
                correlation_with_baseline: Default::default(),
                cv_position_rmse_m: None,
                cv_improved: None,
                excludes_off: excl,
                at_bound: Vec::new(),
                fit_error: None,
                decisive: false,
                probe_explained,
                joints_contradict: None,
                silhouette: None,
                silhouette_contradicts: None,
                scored: current.clone(),
            }
        })
        .collect();
    cands
}

/// Refit the best-screened candidates jointly with the model so far; refit more while an
/// unfitted one still screens better than the best fitted one. First round: the candidates
/// that could be decisive (a fit lowers the BIC further than the first-order screen, but not
/// by four times), at most `refit`, and the best-screened one if it screens below 0 (every one
/// with `refit` = all). Then, one at a time and at most EXTRA_REFITS times, the best unfitted
/// candidate screening below 0 while it heads the ranking or no fitted candidate can be
/// decisive: when the current fit has bent its parameters to make up for the missing effect
/// (μ_w for a slew limit), the linearisation there can miss it altogether.
pub(super) fn refit_candidates(ctx: &StepContext, cands: &mut [CandidateScore]) {
    let StepContext {
        current,
        defs,
        n_base,
        opts,
        ..
    } = *ctx;
    let all = opts.refit == usize::MAX;
    let mut extra = EXTRA_REFITS;
    let mut first_round = true;
    loop {
        cands.sort_by(|a, b| a.delta_bic.total_cmp(&b.delta_bic));
        let best_fitted = cands
            .iter()
            .find(|c| c.method == CandidateMethod::Fit)
            .map(|c| c.delta_bic)
            .unwrap_or(f64::INFINITY);
        let unfitted = cands
            .iter()
            .enumerate()
            .filter(|(_, c)| c.method == CandidateMethod::Score && c.delta_bic.is_finite());
        let todo: Vec<usize> = if first_round {
            unfitted
                .filter(|(i, c)| {
                    all || c.delta_bic < REFIT_BIC
                        || (*i == 0 && c.delta_bic < 0.0)
                        || c.probe_explained.is_some_and(|p| p > 0.0)
                })
                .map(|(i, _)| i)
                .take(if all { usize::MAX } else { opts.refit.max(1) })
                .collect()
        } else {
            unfitted
                .take(1)
                .filter(|(_, c)| {
                    extra > 0
                        && c.delta_bic < 0.0
                        && (c.delta_bic < best_fitted || best_fitted >= DECISIVE_BIC)
                })
                .map(|(i, _)| i)
                .collect()
        };
        if todo.is_empty() {
            break;
        }
        if !first_round {
            extra -= 1;
        }
        first_round = false;
        let jobs: Vec<(usize, &'static EffectDef, Vec<f64>)> = todo
            .iter()
            .filter_map(|&i| {
                defs.iter().find(|d| d.name == cands[i].effect).map(|d| {
                    let screen: Vec<f64> = searched(d)
                        .iter()
                        .filter_map(|&j| {
                            let key = format!("{}.{}", d.name, d.params[j].name);
                            cands[i].params.get(&key).map(|p| p.value)
                        })
                        .collect();
                    (i, *d, screen)
                })
            })
            .collect();
        let fits: Vec<(usize, Result<Scored, EstimateError>)> = jobs
            .par_iter()
            .map(|(i, d, screen)| (*i, refit_one(ctx, d, screen)))
            .collect();
        for (i, res) in fits {
            // A refit that ends above the model it extends is reported as failed too.
            let res = res.map_err(|e| e.to_string()).and_then(|s| {
                match worse_than_nested(current.rss, &s, &cands[i].effect) {
                    Some(why) => Err(why),
                    None => Ok(s),
                }
            });
            let c = &mut cands[i];
            c.method = CandidateMethod::Fit;
            let Some(d) = defs.iter().find(|d| d.name == c.effect) else {
                continue;
            };
            match res {
                Ok(s) => {
                    if let Some(f) = s.fit.as_ref() {
                        let vals: Vec<(f64, Option<f64>)> = f
                            .estimates
                            .iter()
                            .filter(|e| e.name.starts_with(&format!("{}.", d.name)))
                            .map(|e| (e.value, e.stderr_local))
                            .collect();
                        c.excludes_off = excludes_off(d, &vals);
                        c.at_bound = at_bound(d, &vals);
                        c.params = param_values(f);
                        c.correlation_with_baseline = baseline_correlations(f, n_base, &c.effect);
                    }
                    c.delta_bic = delta_bic(current, &s, current.n_eff);
                    c.delta_bic_naive = delta_bic(current, &s, current.n as f64);
                    c.explained = 1.0 - s.rss / current.rss;
                    c.scored = s;
                }
                Err(e) => {
                    // Reported as failed: no first-order values passed off as a fit.
                    c.method = CandidateMethod::FitFailed;
                    c.fit_error = Some(e);
                    c.params = Default::default();
                    c.delta_bic = f64::INFINITY;
                    c.delta_bic_naive = f64::INFINITY;
                    c.explained = 0.0;
                }
            }
        }
    }
}

/// Sort by ΔBIC, then hear the witnesses: a fitted model whose joints move slower than the
/// measured ones has used the servo to absorb something else (a timing misfit); one whose
/// silhouette is further from the measured than the current model's has bent the body.
pub(super) fn witnesses(ctx: &StepContext, cands: &mut [CandidateScore]) {
    let runs = ctx.runs;
    let current_silhouette = ctx.silhouette;
    cands.sort_by(|a, b| a.delta_bic.total_cmp(&b.delta_bic));
    // The joints as a witness: a fitted model whose joints move slower than the measured
    // ones has used the servo to absorb something else (a timing misfit).
    for c in cands
        .iter_mut()
        .filter(|c| c.method == CandidateMethod::Fit)
    {
        if let Some(f) = c.scored.fit.as_ref() {
            c.joints_contradict = joints_contradict(runs, f);
            c.silhouette = silhouette_fit(runs, &f.models, &f.nuisance);
            c.silhouette_contradicts = c
                .silhouette
                .as_ref()
                .zip(current_silhouette.as_ref())
                .and_then(|(a, b)| silhouette_contradicts(a, b));
        }
    }
}

/// The referee: leave-one-run-out for the best fitted candidate, and for a runner-up that
/// might tie with it (against the current model's held-out errors); sets `decisive`.
pub(super) fn referee(ctx: &StepContext, cands: &mut [CandidateScore]) {
    let (runs, params, cv_now) = (ctx.runs, ctx.params, ctx.cv_now);
    let best_bic = cands.first().map(|c| c.delta_bic).unwrap_or(f64::INFINITY);
    for (rank, c) in cands.iter_mut().take(2).enumerate() {
        // Only a candidate that can still be decisive is worth a cross-validation: one whose
        // fit sits at a bound, whose interval includes the effect's absence or that the
        // joints or the silhouette contradict cannot be, whatever its held-out error (and
        // such fits are the slow ones to refit fold by fold: 36–135 evaluations against
        // 10–24 on the six practice runs).
        if c.method != CandidateMethod::Fit
            || c.delta_bic >= DECISIVE_BIC
            || (rank == 1 && c.delta_bic - best_bic >= 2.0)
            || !c.excludes_off
            || !c.at_bound.is_empty()
            || c.joints_contradict.is_some()
            || c.silhouette_contradicts.is_some()
        {
            continue;
        }
        let Some(d) = CATALOG.iter().find(|d| d.name == c.effect) else {
            continue;
        };
        let Some(f) = c.scored.fit.as_ref() else {
            continue;
        };
        let mut ps = params.to_vec();
        ps.extend(effect_params(d));
        if let Ok(cv) = cross_validate(runs, f, &ps) {
            c.cv_improved = Some(cv.iter().zip(cv_now).filter(|(a, b)| a < b).count());
            c.cv_position_rmse_m = Some(rms(&cv));
            c.scored.cv_run_rmse_m = Some(cv);
        }
        c.decisive = c.delta_bic < DECISIVE_BIC
            && c.excludes_off
            && c.at_bound.is_empty()
            && c.joints_contradict.is_none()
            && c.silhouette_contradicts.is_none()
            && c.cv_position_rmse_m
                .is_some_and(|v| v < (1.0 - CV_GAIN) * rms(cv_now));
    }
}

/// Polish the adopted candidate to `fit`'s tolerance (selection stops earlier), from up to
/// three starts; `floor`: the tracking noise floor \[m\]. The candidate, and whether the
/// polished fit replaced its selection fit.
pub(super) fn polish(
    ctx: &StepContext,
    best: CandidateScore,
    floor: f64,
) -> (CandidateScore, bool) {
    let StepContext {
        runs,
        models,
        params,
        current,
        cur_fit,
        n_base,
        ..
    } = *ctx;
    let mut best = best;
    let mut replaced = false;
    if let (Some(f), Some(d)) = (
        best.scored.fit.clone(),
        CATALOG.iter().find(|d| d.name == best.effect),
    ) {
        let mut ps = params.to_vec();
        ps.extend(effect_params(d));
        // Up to three starts, the best kept: the selection fit; the effect's defaults on the
        // current fit's own values; and on the adopted model's values with phases and
        // poses from a fresh grid search (the selection started from the previous model's
        // phases and poses, which compensated for the missing effect).
        // With several correlated parameters (the asymmetric body's three factors and
        // μ_w) a fit from the bent phases can settle in a valley the others do not share
        // (drag factor 1.05 instead of 1.5 in a self-test).
        // The other starts only when the fit leaves more than twice the tracking noise
        // floor: a fit at the floor has nothing left to find.
        let mut starts: Vec<(Vec<Model>, Option<Vec<Nuisance>>)> =
            vec![(f.models.clone(), Some(f.nuisance.clone()))];
        if best.scored.total_rmse() > 2.0 * floor {
            starts.push((
                with_defaults(&cur_fit.models, d),
                Some(cur_fit.nuisance.clone()),
            ));
            starts.push((with_defaults(models, d), None));
        }
        let tries: Vec<Result<Scored, EstimateError>> = starts
            .into_par_iter()
            .map(|(ms, start)| {
                fit_candidate_to(
                    runs,
                    &ms,
                    &ps,
                    best.scored.effects.clone(),
                    start,
                    Precision::Select(current.n_eff),
                )
            })
            .collect();
        // The best of them, then to `fit`'s tolerance from there.
        let polished = tries
            .into_iter()
            .filter_map(Result::ok)
            .min_by(|a, b| a.rss.total_cmp(&b.rss))
            .and_then(|t| {
                let f = t.fit.as_ref()?;
                let p = fit_candidate_to(
                    runs,
                    &f.models,
                    &ps,
                    t.effects.clone(),
                    Some(f.nuisance.clone()),
                    Precision::Polish,
                );
                Some(p.unwrap_or(t))
            });
        if let Some(p) = polished {
            if take_polished(&mut best, p, current) {
                if let Some(pf) = best.scored.fit.as_ref() {
                    best.correlation_with_baseline =
                        baseline_correlations(pf, n_base, &best.effect);
                }
                replaced = true;
            }
        }
    }
    (best, replaced)
}

/// One candidate `d` refitted jointly with the model so far (`screen`: its screened values).
fn refit_one(
    ctx: &StepContext,
    d: &'static EffectDef,
    screen: &[f64],
) -> Result<Scored, EstimateError> {
    let StepContext {
        runs,
        models,
        params,
        selected,
        current,
        cur_fit,
        ..
    } = *ctx;
    // Physical values from the model as adopted so far (the user's at the
    // first step), not the current fit's: that fit bent them to make up for
    // the missing effect, and a candidate started there can settle in the
    // valley where the two trade off (μ_w twice its value with a slew limit).
    // The effect at its defaults, and at the best-fitting of a few other
    // amounts when that is not the defaults (`refit_start`): the better fit
    // is kept. Phases and poses start warm; the polish tries a fresh grid too.
    let mut ps = params.to_vec();
    ps.extend(effect_params(d));
    let mut names = selected.to_vec();
    names.push(d.name.to_string());
    let from = |ms: &[Model]| {
        fit_candidate(
            runs,
            ms,
            &ps,
            names.clone(),
            Some(cur_fit.nuisance.clone()),
            current.n_eff,
        )
    };
    let defaults = with_defaults(models, d);
    // The same model, the same parameters free, fitted by the previous step's pair search
    // (from the model before that step, both effects at their defaults): its optimum is the
    // start, alone, and the refit from it is a Jacobian or two, where the two starts below
    // took 58 evaluations on the practice runs. Should that fit have settled in a valley of
    // its own (ending above the model it extends), the two starts are taken after all.
    if let Some((ms, nuisance)) = earlier_fit(ctx.earlier, &ps, &defaults) {
        match fit_candidate(
            runs,
            ms,
            &ps,
            names.clone(),
            Some(nuisance.to_vec()),
            current.n_eff,
        ) {
            Ok(s) if worse_than_nested(current.rss, &s, d.name).is_none() => return Ok(s),
            _ => {}
        }
    }
    let alt = refit_start(
        runs,
        models,
        &cur_fit.models,
        &cur_fit.nuisance,
        current.rss,
        d,
        screen,
    );
    let (a, b) = rayon::join(|| from(&defaults), || alt.as_deref().map(from));
    match (a, b) {
        (Ok(a), Some(Ok(b))) if b.rss < a.rss => Ok(b),
        (Err(_), Some(Ok(b))) => Ok(b),
        (a, _) => a,
    }
}

/// A fit among `earlier` (a previous step's candidates) of exactly the model a refit is
/// about to fit: the same parameters free, in order (`params`), and the same effects in each
/// run's model as `models` (the refit's start); its models and phases and poses.
fn earlier_fit<'e>(
    earlier: &'e [CandidateScore],
    params: &[Param],
    models: &[Model],
) -> Option<(&'e [Model], &'e [Nuisance])> {
    let effects = |m: &Model| m.effects.iter().map(|e| e.def.name).collect::<Vec<_>>();
    earlier.iter().find_map(|c| {
        let f = c
            .scored
            .fit
            .as_ref()
            .filter(|_| c.method == CandidateMethod::Fit)?;
        let same_params = f.estimates.len() == params.len()
            && f.estimates
                .iter()
                .zip(params)
                .all(|(e, p)| e.name == p.name());
        let same_effects = f.models.len() == models.len()
            && f.models
                .iter()
                .zip(models)
                .all(|(a, b)| effects(a) == effects(b));
        (same_params && same_effects).then_some((&f.models[..], &f.nuisance[..]))
    })
}
