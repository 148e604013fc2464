//! What a candidate's numbers mean: estimates at a bound, intervals that exclude the off
//! value, joints that contradict a slew limit, the gait that separates two models, the
//! residual's shape, and the sentences of the verdict.

use super::refit::searched;
use super::{CandidateScore, Scored, Unexplained, UNEXPLAINED_FLOOR_RATIO, UNEXPLAINED_MIN_SHARE};
use crate::dynamics::effects::catalog::EffectDef;
use crate::dynamics::gait::{Gait, GaitKind, Wave};
use crate::dynamics::{simulate, SimConfig, Start};
use crate::estimate::fit::FitResult;
use crate::estimate::metrics::{compare_run, human_length};
use crate::estimate::model::Model;
use crate::estimate::run::Run;

/// For runs with measured joint angles: the fitted model's peak joint rates against the
/// measured ones; a sentence when on most joints (over all runs) the model's are under
/// [`metrics::RATE_LIMITED`] of the measured and below them by more than three times the
/// measured rate's noise (the measured peak is a noisy 95th percentile; the model's is not).
pub(super) fn joints_contradict(runs: &[Run], f: &FitResult) -> Option<String> {
    let mut ratios = Vec::new();
    let mut slower = 0usize;
    for (r, run) in runs.iter().enumerate() {
        let (Some(m), Some(n)) = (f.models.get(r), f.nuisance.get(r)) else {
            continue;
        };
        if let Ok(Some((joints, _))) = crate::estimate::metrics::joint_following(run, m, n) {
            for j in joints.iter().filter(|j| j.peak_rate_measured_rad_s > 1e-3) {
                ratios.push(j.peak_rate_model_rad_s / j.peak_rate_measured_rad_s);
                if j.peak_rate_model_rad_s
                    < crate::estimate::metrics::RATE_LIMITED * j.peak_rate_measured_rad_s
                    && j.peak_rate_model_rad_s
                        < j.peak_rate_measured_rad_s - 3.0 * j.rate_noise_rad_s
                {
                    slower += 1;
                }
            }
        }
    }
    if ratios.is_empty() {
        return None;
    }
    ratios.sort_by(f64::total_cmp);
    let med = ratios[ratios.len() / 2];
    (2 * slower > ratios.len()).then(|| {
        format!(
            "the model's joints reach {:.0} % of the measured joints' peak rate",
            100.0 * med
        )
    })
}

/// The gait whose 20 s predictions differ most between two fitted models (final position).
pub(super) fn separating_gait(a: &Model, b: &Model, n_joints: usize) -> Option<(GaitKind, f64)> {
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

pub(super) fn describe(f: &FitResult, effect: &str) -> String {
    f.estimates
        .iter()
        .filter(|e| e.name.starts_with(&format!("{effect}.")))
        .map(|e| crate::estimate::figures::param_text(&e.name, e.value, e.ci95, &e.unit))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Whether an interval of the candidate's parameters excludes its off value.
pub(super) fn excludes_off(def: &'static EffectDef, values: &[(f64, Option<f64>)]) -> bool {
    values
        .iter()
        .zip(searched(def).into_iter().map(|i| &def.params[i]))
        .any(|((v, se), spec)| se.is_some_and(|s| (v - spec.off).abs() > 1.96 * s))
}

/// The searched parameters of `def` whose estimate sits at a bound of its range that is not
/// the effect's off value (a parameter at its off value is the effect absent, not an
/// implausible amount). "At" a bound: within 2 % of the range (of its logarithm for a
/// positive range over more than a decade, such as a slew rate's 0.05–1000 rad/s), 10 % of the
/// bound, or one standard error — the data do not hold the estimate away from it.
pub(super) fn at_bound(def: &'static EffectDef, values: &[(f64, Option<f64>)]) -> Vec<String> {
    values
        .iter()
        .zip(searched(def).into_iter().map(|i| &def.params[i]))
        .filter(|((v, se), spec)| {
            let logarithmic = spec.lo > 0.0 && spec.hi > 10.0 * spec.lo;
            [spec.lo, spec.hi].iter().any(|&b| {
                if b == spec.off {
                    return false;
                }
                let near_in_range = if logarithmic {
                    *v > 0.0 && (v.ln() - b.ln()).abs() < 0.02 * (spec.hi / spec.lo).ln()
                } else {
                    (v - b).abs() < 0.02 * (spec.hi - spec.lo)
                };
                near_in_range || (v - b).abs() < (0.1 * b.abs()).max(se.unwrap_or(0.0))
            })
        })
        .map(|((v, _), spec)| format!("{}.{} = {v:.3}", def.name, spec.name))
        .collect()
}

/// The residual's shape in numbers: mean and linear drift of the along- and cross-track
/// residuals, and the share of their variance that a drift explains.
pub fn residual_shape(res: &[crate::estimate::metrics::Residual]) -> String {
    let n = res.len().max(1) as f64;
    let fit = |f: &dyn Fn(&crate::estimate::metrics::Residual) -> f64| {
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

/// The verdict's closing lines: with nothing adopted, each run's residual shape; then what the
/// final model leaves above the tracking noise floor (`floor` \[m\]) — physics the library
/// lacks when it is a large share of the baseline's error, a small remainder otherwise.
pub(super) fn conclusion(
    runs: &[Run],
    baseline: &Scored,
    current: &Scored,
    floor: f64,
    nothing_selected: bool,
) -> (Vec<String>, Option<Unexplained>) {
    let mut lines = Vec::new();
    if nothing_selected {
        lines.push(format!(
            "no evidence of a missing effect among the candidates; the baseline's position error is {} (cross-validated {})",
            human_length(baseline.total_rmse()),
            baseline.cv_rmse().map(human_length).unwrap_or_default()
        ));
        if let Some(f) = baseline.fit.as_ref() {
            for (i, r) in runs.iter().enumerate() {
                if let Ok(c) = compare_run(r, &f.models[i], &f.nuisance[i]) {
                    lines.push(format!(
                        "{}: residual shape {}",
                        r.name,
                        residual_shape(&c.residuals)
                    ));
                }
            }
        }
    }
    let final_rmse = current.total_rmse();
    let base = baseline.total_rmse();
    let share = if base > 0.0 {
        (final_rmse / base).powi(2).min(1.0)
    } else {
        1.0
    };
    let above_floor = floor > 0.0 && final_rmse > UNEXPLAINED_FLOOR_RATIO * floor;
    let unexplained = (above_floor && share >= UNEXPLAINED_MIN_SHARE).then(|| Unexplained {
        share,
        position_rmse_m: final_rmse,
        floor_ratio: final_rmse / floor,
    });
    if let Some(u) = &unexplained {
        lines.push(format!(
            "not explained by the library: {:.0} % of the baseline's mean-square position error remains ({} = {:.0}× the tracking noise floor of {}); the runs hold physics that none of the candidates{} describes",
            100.0 * u.share,
            human_length(u.position_rmse_m),
            u.floor_ratio,
            human_length(floor),
            if nothing_selected { "" } else { " added so far" },
        ));
    } else if above_floor {
        lines.push(format!(
            "a small remainder: {} ({:.1} % of the baseline's mean-square position error) is {:.0}× the tracking noise floor of {}, which is estimated from second differences and does not see tracking errors that are correlated in time; tracking bias or an effect too small to matter here",
            human_length(final_rmse),
            100.0 * share,
            final_rmse / floor,
            human_length(floor),
        ));
    }
    (lines, unexplained)
}

/// When the step's runner-up is decisive too and within 2 of the best's ΔBIC: the two cannot
/// be told apart, and the gait that would separate them.
pub(super) fn tie_note(
    best: &CandidateScore,
    cands: &[CandidateScore],
    runs: &[Run],
) -> Option<String> {
    if let Some(second) = cands
        .get(1)
        .filter(|s| s.decisive && s.delta_bic - best.delta_bic < 2.0)
    {
        let (fa, fb) = (best.scored.fit.as_ref(), second.scored.fit.as_ref());
        let gait = fa.zip(fb).and_then(|(fa, fb)| {
            separating_gait(&fa.models[0], &fb.models[0], runs[0].model.body.n_joints())
        });
        return Some(format!(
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
        ));
    }
    None
}
