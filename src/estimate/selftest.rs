//! `eeltrack diagnose --self-test`: could diagnose find each effect in *these* experiments?
//!
//! The known-truth check of the SciML missing-physics tutorials, on the user's own gaits: fit
//! the baseline to the user's runs (μ_w, phase and pose per run), then, for every effect of
//! the library in turn (and once for none), simulate each run with the fitted baseline plus
//! the effect at its default value (a small, plausible amount: 1 cm/s of current, 45°/s servos,
//! ends 50 % longer, …; `--inject NAME:P=V` sets another), at the run's own frame times, add Gaussian noise at the level measured
//! on the run's track (position from second differences, heading likewise), and diagnose the
//! synthetic runs with the baseline. A trial recovers its effect when diagnose selects it; it
//! raises a false alarm when diagnose selects an effect that was not injected.
//!
//! The trials also count how often the recovered estimates' 95 % intervals hold the injected
//! values (`interval_coverage`): with the fitted baseline as truth the model is right, so
//! this checks the intervals' noise part; `estimate::coverage` checks them under a wrong model.
//!
//! What it cannot tell: tracking errors that are not white noise (a bias common to all runs,
//! errors that follow the body's shape) are not simulated, so the rates are an upper bound on
//! what real data allow.

use super::diagnose::{diagnose_with, Options};
use super::fit::{fit, FitSetup, Loss, SELECT_TOL};
use super::metrics::noise_floor;
use super::model::{Model, Param};
use super::run::Run;
use crate::dynamics::effects::catalog::{EffectDef, CATALOG};
use crate::estimate::EstimateError;
use crate::geometry::unwrap_near;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::Serialize;

/// One injection and what diagnose made of it. JSON keys are an interface.
#[derive(Debug, Clone, Serialize)]
pub struct Trial {
    /// The injected effect (None: the null trial, nothing injected).
    pub injected: Option<String>,
    /// The injected parameter values.
    pub truth: serde_json::Map<String, serde_json::Value>,
    /// What diagnose selected, in order.
    pub selected: Vec<String>,
    pub recovered: bool,
    /// Selected effects that were not injected.
    pub false_alarms: Vec<String>,
    /// The injected effect's estimates, when recovered: value and relative error.
    pub estimates: serde_json::Map<String, serde_json::Value>,
    /// The first step's best candidate and its adjusted ΔBIC.
    pub best: Option<String>,
    pub best_delta_bic: Option<f64>,
    /// Position RMSE of the baseline and of the diagnosed model \[m\].
    pub baseline_position_rmse_m: Option<f64>,
    pub final_position_rmse_m: Option<f64>,
    /// The first step's candidates: name, method, ΔBIC, decisive.
    pub candidates: Vec<(String, String, f64, bool)>,
    pub seed: u64,
    /// Why the trial could not be run, when it could not.
    pub error: Option<String>,
}

/// The self-test. JSON keys are an interface.
#[derive(Debug, Clone, Serialize)]
pub struct SelfTest {
    /// Noise per run, as measured on its track and injected: position σ per axis \[m\] and
    /// heading σ \[rad\].
    pub noise: Vec<(String, f64, f64)>,
    pub trials: Vec<Trial>,
    /// Trials with an injected effect that diagnose selected, over trials with one.
    pub recovery_rate: f64,
    /// Trials in which diagnose selected an effect that was not injected, over all trials.
    pub false_alarm_rate: f64,
    /// Of the recovered effects' estimates with an interval, those whose 95 % interval holds
    /// the injected value (None when there were none).
    pub interval_coverage: Option<f64>,
    /// How many estimates `interval_coverage` counts.
    pub intervals: usize,
}

/// Heading noise σ \[rad\] from second differences of consecutive ok frames (as
/// [`noise_floor`] does for position).
fn heading_noise(run: &Run) -> f64 {
    let ok: Vec<_> = run.track.ok().collect();
    let mut d: Vec<f64> = ok
        .windows(3)
        .filter(|w| w[1].frame == w[0].frame + 1 && w[2].frame == w[1].frame + 1)
        .map(|w| {
            let a = w[0].pose[2];
            let b = unwrap_near(w[1].pose[2], a, std::f64::consts::TAU);
            let c = unwrap_near(w[2].pose[2], b, std::f64::consts::TAU);
            c - 2.0 * b + a
        })
        .collect();
    super::metrics::second_difference_sigma(&mut d)
}

/// `run` with its ok poses replaced by `model`'s prediction plus noise, and its measured
/// silhouettes by the model's (the injected body's outline at its simulated posture).
fn synthetic(
    run: &Run,
    model: &Model,
    nuisance: &super::model::Nuisance,
    sigma: (f64, f64),
    seed: u64,
) -> Result<Run, EstimateError> {
    let times: Vec<f64> = run.track.ok().map(|f| f.t).collect();
    let (body, sim) = super::model::simulate_fitted(
        model,
        &run.gait,
        nuisance,
        &times,
        crate::dynamics::Plan::Adaptive,
    )
    .map_err(|source| EstimateError::Injected {
        run: run.name.clone(),
        source,
    })?;
    let pred: Vec<super::model::PosedJoints> =
        sim.samples.iter().map(|s| (s.obs, s.phi.clone())).collect();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let pos = Normal::new(0.0, sigma.0.max(1e-9))?;
    let head = Normal::new(0.0, sigma.1.max(1e-9))?;
    let mut out = run.clone();
    let mut k = 0;
    for f in out.track.fixes.iter_mut() {
        if f.status != crate::vision::track::Status::Ok {
            continue;
        }
        let p = pred[k].0;
        if f.silhouette.is_some() {
            let outline = crate::dynamics::observe::sample_outline(&body, &sim.samples[k]);
            f.silhouette =
                crate::geometry::polygon_moments(&outline).map(|m| super::run::Silhouette::of(&m));
        }
        f.pose = [
            p[0] + pos.sample(&mut rng),
            p[1] + pos.sample(&mut rng),
            p[2] + head.sample(&mut rng),
        ];
        k += 1;
    }
    // The body as the video would measure the simulated one: its links' lengths, with the
    // user's measurement's interval widths around them (the self-test takes the body stage
    // at its word; `vision::link_lengths`' own tests check that reading).
    if let Some(m) = run.body_measured.as_ref() {
        let mut sim_m = m.clone();
        for (k, l) in body.links.iter().enumerate().take(m.link_lengths_m.len()) {
            let [lo, hi] = m.link_lengths_ci95[k];
            let half = 0.5 * (hi - lo);
            let v = 2.0 * l.half_length;
            sim_m.link_lengths_m[k] = v;
            sim_m.link_lengths_ci95[k] = [v - half, v + half];
        }
        sim_m.posture_refit = !sim_m.differing_links().is_empty();
        out.body_measured = Some(sim_m);
    }
    // Joint angles likewise: the model's (a servo model's actual ones) plus each joint's
    // measured noise.
    if let Some(post) = out.posture.as_mut() {
        for (i, phi) in post.fixes.iter_mut() {
            let model_phi = &pred[*i].1;
            for (j, v) in phi.iter_mut().enumerate() {
                let n = Normal::new(0.0, post.sigma_rad[j].max(1e-9))?;
                *v = model_phi[j] + n.sample(&mut rng);
            }
        }
    }
    // Interpolated rows keep the measured poses: diagnose uses only ok rows.
    Ok(out)
}

/// One injection (`def`, None: nothing) with noise realisation `seed`: the truth simulated
/// from the fitted baseline, diagnosed from the user's own model.
#[allow(clippy::too_many_arguments)]
fn run_trial(
    runs: &[Run],
    base: &super::fit::FitResult,
    noise: &[(String, f64, f64)],
    baseline_params: &[Param],
    opts: &Options,
    amounts: &[crate::dynamics::effects::catalog::EffectInstance],
    def: Option<&'static EffectDef>,
    seed: u64,
    j: usize,
) -> Trial {
    let mut truth = serde_json::Map::new();
    let truth_models: Vec<Model> = base
        .models
        .iter()
        .map(|m| {
            let mut m = m.clone();
            if let Some(d) = def {
                let given = amounts.iter().find(|e| e.def.name == d.name);
                for (i, spec) in d.params.iter().enumerate() {
                    let v = given.map(|e| e.values[i]).unwrap_or(spec.default);
                    Param::Effect(d, i).set(&mut m, v);
                    truth.insert(format!("{}.{}", d.name, spec.name), serde_json::json!(v));
                }
            }
            m
        })
        .collect();
    let mut trial = Trial {
        injected: def.map(|d| d.name.to_string()),
        truth,
        selected: vec![],
        recovered: false,
        false_alarms: vec![],
        estimates: Default::default(),
        best: None,
        baseline_position_rmse_m: None,
        final_position_rmse_m: None,
        best_delta_bic: None,
        candidates: vec![],
        seed,
        error: None,
    };
    let synth: Result<Vec<Run>, EstimateError> = runs
        .iter()
        .enumerate()
        .map(|(r, run)| {
            let mut s = synthetic(
                run,
                &truth_models[r],
                &base.nuisance[r],
                (noise[r].1, noise[r].2),
                1000 * seed + 17 * j as u64 + r as u64,
            )?;
            // Diagnose starts from the user's own model, not the truth.
            s.model.effects = run.model.effects.clone();
            Ok(s)
        })
        .collect();
    let d = synth.and_then(|s| diagnose_with(&s, baseline_params, opts));
    match d {
        Err(e) => trial.error = Some(e.to_string()),
        Ok(d) => {
            trial.selected = d.selected.clone();
            trial.baseline_position_rmse_m = d.ladder.first().map(|l| l.position_rmse_m);
            trial.final_position_rmse_m = d.ladder.last().map(|l| l.position_rmse_m);
            let first = d.steps.first();
            trial.best = first
                .and_then(|s| s.candidates.first())
                .map(|c| c.effect.clone());
            trial.best_delta_bic = first
                .and_then(|s| s.candidates.first())
                .map(|c| c.delta_bic);
            trial.candidates = first
                .map(|s| {
                    s.candidates
                        .iter()
                        .map(|c| {
                            (
                                c.effect.clone(),
                                c.method.to_string(),
                                c.delta_bic,
                                c.decisive,
                            )
                        })
                        .collect()
                })
                .unwrap_or_default();
            let name = def.map(|d| d.name);
            // Found by any stage: the body and the joints are measured, the rest
            // searched on the path.
            let found = d.effects_found();
            trial.recovered = name.is_some_and(|n| found.iter().any(|s| s == n));
            trial.false_alarms = found
                .iter()
                .filter(|s| Some(s.as_str()) != name)
                .cloned()
                .collect();
            if let (Some(n), true) = (name, trial.recovered) {
                if let Some(params) = d.estimates_of(n) {
                    for (k, t) in &trial.truth {
                        let (Some(p), Some(t)) = (params.get(k), t.as_f64()) else {
                            continue;
                        };
                        let v = p.value;
                        trial.estimates.insert(
                            k.clone(),
                            serde_json::json!({
                                "value": v,
                                "relative_error": if t != 0.0 { Some((v - t) / t.abs()) } else { None },
                                "ci95": p.ci95,
                                "ci95_method": p.ci95_method,
                                "covered": p.ci95.map(|[lo, hi]| lo <= t && t <= hi),
                            }),
                        );
                    }
                }
            }
        }
    }
    trial
}

/// Run the self-test on `runs` with `baseline_params` fitted, diagnose's `opts`, and
/// `repeats` noise realisations of every injection. `amounts` sets the injected values of
/// the effects it names (the others are injected at their defaults).
pub fn self_test(
    runs: &[Run],
    baseline_params: &[Param],
    opts: &Options,
    repeats: usize,
    amounts: &[crate::dynamics::effects::catalog::EffectInstance],
) -> Result<SelfTest, EstimateError> {
    if runs.len() < 2 {
        return Err(EstimateError::TooFewRuns(
            "the self-test needs at least two runs (diagnose cross-validates)".into(),
        ));
    }
    for r in runs {
        r.check_comparable()?;
    }
    let models: Vec<Model> = runs.iter().map(Run::model).collect();
    let base = fit(&FitSetup {
        params: baseline_params.to_vec(),
        initial: baseline_params
            .iter()
            .map(|p| p.start(&models[0]))
            .collect(),
        loss: Loss::Squared,
        runs,
        models,
        start: None,
        tol: SELECT_TOL,
        max_evaluations: super::diagnose::SELECT_EVALUATIONS,
        uncertainties: false,
    })?;
    let noise: Vec<(String, f64, f64)> = runs
        .iter()
        .map(|r| {
            (
                r.name.clone(),
                noise_floor(r) / std::f64::consts::SQRT_2,
                heading_noise(r),
            )
        })
        .collect();
    let present: Vec<&str> = runs[0].model.effects.iter().map(|e| e.def.name).collect();
    let mut injections: Vec<Option<&'static EffectDef>> = vec![None];
    injections.extend(
        CATALOG
            .iter()
            .filter(|d| !present.contains(&d.name))
            .map(Some),
    );
    let jobs: Vec<(Option<&'static EffectDef>, u64)> = injections
        .iter()
        .flat_map(|d| (0..repeats.max(1) as u64).map(move |s| (*d, s + 1)))
        .collect();
    let trials: Vec<Trial> = jobs
        .par_iter()
        .enumerate()
        .map(|(j, (def, seed))| {
            run_trial(
                runs,
                &base,
                &noise,
                baseline_params,
                opts,
                amounts,
                *def,
                *seed,
                j,
            )
        })
        .collect();
    // An errored trial is a miss: a diagnosis that fails finds nothing (it is not left out,
    // which would flatter the recovery rate). It counts in the false-alarm rate's trials too,
    // without an alarm: it named nothing.
    let with: Vec<&Trial> = trials.iter().filter(|t| t.injected.is_some()).collect();
    let covered: Vec<bool> = trials
        .iter()
        .flat_map(|t| t.estimates.values())
        .filter_map(|e| e["covered"].as_bool())
        .collect();
    Ok(SelfTest {
        interval_coverage: (!covered.is_empty())
            .then(|| covered.iter().filter(|c| **c).count() as f64 / covered.len() as f64),
        intervals: covered.len(),
        noise,
        recovery_rate: with
            .iter()
            .filter(|t| t.recovered && t.error.is_none())
            .count() as f64
            / with.len().max(1) as f64,
        false_alarm_rate: trials
            .iter()
            .filter(|t| t.error.is_none() && !t.false_alarms.is_empty())
            .count() as f64
            / trials.len().max(1) as f64,
        trials,
    })
}

/// The self-test as lines of text: one per trial, then the two rates.
pub fn describe(s: &SelfTest) -> Vec<String> {
    let mut out = Vec::new();
    for (run, p, h) in &s.noise {
        out.push(format!(
            "{run}: injected noise σ = {:.2} mm per axis, {:.3}° heading",
            p * 1e3,
            h.to_degrees()
        ));
    }
    for t in &s.trials {
        let what = t.injected.as_deref().unwrap_or("nothing");
        let line = match &t.error {
            Some(e) => format!("inject {what}: could not run: {e}"),
            None => {
                let est = t
                    .estimates
                    .iter()
                    .map(|(k, v)| {
                        format!(
                            "{k} = {:.4} ({:+.0} %)",
                            v["value"].as_f64().unwrap_or(f64::NAN),
                            100.0 * v["relative_error"].as_f64().unwrap_or(f64::NAN)
                        )
                    })
                    .collect::<Vec<_>>()
                    .join(", ");
                format!(
                    "inject {what}: selected [{}]{}{}{}",
                    t.selected.join(", "),
                    match (&t.injected, t.recovered) {
                        (Some(_), true) => " — recovered",
                        (Some(_), false) => " — missed",
                        (None, _) => "",
                    },
                    if t.false_alarms.is_empty() {
                        String::new()
                    } else {
                        format!("; false alarm: {}", t.false_alarms.join(", "))
                    },
                    if est.is_empty() {
                        String::new()
                    } else {
                        format!("; {est}")
                    }
                )
            }
        };
        out.push(line);
    }
    out.push(format!(
        "recovered {:.0} % of the injected effects; false alarms in {:.0} % of the trials",
        100.0 * s.recovery_rate,
        100.0 * s.false_alarm_rate
    ));
    if let Some(c) = s.interval_coverage {
        out.push(format!(
            "the 95 % intervals of the recovered effects' estimates hold the injected value in {:.0} % of {} (a model that is right but for the effect: the intervals' noise part)",
            100.0 * c,
            s.intervals
        ));
    }
    out
}
