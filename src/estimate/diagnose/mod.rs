//! `eeltrack diagnose`: which physical effect is missing from the model?
//!
//! Every candidate effect of the library is nested in the baseline (its parameters have an off
//! value), so the search is forward selection in a model space (PEtab Select's idea):
//! 1. fit the baseline (μ_w shared, phase and pose per run) jointly over all runs;
//! 2. screen every candidate by a score (Lagrange-multiplier) test at the current optimum: one
//!    simulation per run and parameter gives its Jacobian columns (a secant from the off value
//!    to a probe value, so that a limit that does nothing at its off value still shows), and
//!    the least-squares step over those columns together with the current model's gives the
//!    residual the candidate would remove (statsmodels' `score_test`, FROLS' error-reduction
//!    ratio); then fit the best-screened candidates' parameters together with the baseline's
//!    over all runs (all of them with `refit = usize::MAX`) and score them by ΔBIC — naive (n
//!    residuals) and adjusted (n_eff = n/τ, τ the residuals' integrated autocorrelation time);
//!    the best fitted candidate (and a runner-up within 2) is refereed by leave-one-run-out
//!    cross-validation (fit on the other runs, predict the held-out one with only its phase and
//!    pose fitted) and by whether a 95 % interval excludes the off value;
//! 3. a candidate is decisive when its adjusted ΔBIC < −10, it improves the cross-validated
//!    error, and an interval excludes its off value; it is added and the search goes on;
//! 4. the verdict says what was found, in numbers, or that nothing is decisive.
//!
//! Candidates within 2 of each other in ΔBIC are reported as not told apart, with the gait
//! whose predictions differ most between their fitted models. Every fit after the baseline
//! starts from the previous fit's phases and poses (warm start).

use super::fit::{fit, run_residuals, FitResult, FitSetup, Loss};
use super::metrics::{compare_run, human_length};
use super::model::{Model, Nuisance, Param};
use super::run::Run;
use super::silhouette::{contradicts as silhouette_contradicts, silhouette_fit, SilhouetteFit};
use super::EstimateError;
use crate::dynamics::effects::catalog::{EffectDef, CATALOG};
use crate::dynamics::gait::{Gait, GaitKind, Wave};
use crate::dynamics::{simulate, SimConfig, Start};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::Instant;

mod crossval;
mod pairs;
mod refit;
mod screen;
pub mod stages;
mod verdict;

use crossval::*;
use pairs::*;
pub use pairs::{pair_name, PAIR_POOL};
use refit::*;
use screen::*;
pub use verdict::residual_shape;
use verdict::*;

/// Evaluation budget of each fit in a diagnosis: a candidate whose optimum sits on a bound
/// (its off value, usually) is approached ever more slowly by the bounded search transform;
/// by then its ΔBIC is known to well under 1.
pub const SELECT_EVALUATIONS: usize = 120;

/// Refits beyond the first round of a step (see the refit loop).
pub const EXTRA_REFITS: usize = 3;

/// A candidate is refitted when its score test's ΔBIC is below this (a quarter of the
/// decisive margin: fits have improved on the screen by up to ~2× in every test).
pub const REFIT_BIC: f64 = DECISIVE_BIC / 4.0;

/// ΔBIC below this is decisive ("very strong" evidence, Kass & Raftery 1995).
pub const DECISIVE_BIC: f64 = -10.0;

/// The referee's margin: a decisive candidate lowers the cross-validated position error by at
/// least this share. A tie (1.4 mm → 1.4 mm) is no evidence: an effect that only absorbs a
/// misfit from outside the library (a calibration 3 % off "found" as longer end links) fits
/// the training runs better and predicts the held-out ones no better.
pub const CV_GAIN: f64 = 0.1;

/// How the search goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// At most this many effects are added.
    pub max_steps: usize,
    /// Candidates fitted in full at each step, the best-screened first (`usize::MAX`: every
    /// candidate). The others keep their score-test estimates.
    pub refit: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            max_steps: 3,
            refit: 2,
        }
    }
}

/// A fitted model version and how well it does.
#[derive(Debug, Clone, Serialize)]
pub struct Scored {
    /// Effects beyond the baseline, in order of addition.
    pub effects: Vec<String>,
    /// Every fitted physical parameter: value, standard error, 95 % interval.
    pub params: ParamValues,
    pub rss: f64,
    pub n: usize,
    pub n_eff: f64,
    /// Number of fitted parameters (physical and nuisance).
    pub k: usize,
    /// Per-run position RMSE of the joint fit \[m\].
    pub run_rmse_m: Vec<f64>,
    /// Leave-one-run-out position RMSE per held-out run \[m\], when computed.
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
}

/// One parameter's estimate as a diagnosis reports it. JSON keys are an interface (fields in
/// the keys' alphabetical order, as the JSON has always listed them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamValue {
    /// 95 % interval, when estimable.
    pub ci95: Option<[f64; 2]>,
    /// How `ci95` was obtained (`between_runs`, `time_blocks`, `autocorrelation`,
    /// `linearised` for a screen's first-order figure).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ci95_method: Option<crate::estimate::intervals::IntervalMethod>,
    pub stderr: Option<f64>,
    pub unit: String,
    pub value: f64,
}

/// Estimates by parameter name (`EFFECT.PARAM`, `mu_w`).
pub type ParamValues = BTreeMap<String, ParamValue>;

/// How a candidate's numbers were obtained. JSON: `fit`, `score`, `fit_failed`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CandidateMethod {
    /// Its parameters fitted with the baseline's.
    Fit,
    /// The score test's linearised step only: values and intervals are first-order estimates.
    Score,
    /// The full fit failed (`fit_error` says why); no values.
    FitFailed,
}

impl std::fmt::Display for CandidateMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            CandidateMethod::Fit => "fit",
            CandidateMethod::Score => "score",
            CandidateMethod::FitFailed => "fit_failed",
        })
    }
}

/// One step of the error ladder \[m\].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rung {
    /// The model version (`baseline`, `+ current`, …).
    pub model: String,
    pub run_position_rmse_m: Vec<f64>,
    pub position_rmse_m: f64,
    pub cv_position_rmse_m: Option<f64>,
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// One candidate at one step. JSON keys are an interface.
#[derive(Debug, Clone, Serialize)]
pub struct CandidateScore {
    pub effect: String,
    pub method: CandidateMethod,
    pub params: ParamValues,
    /// ΔBIC with the adjusted sample size (fitted, or the score test's when not fitted).
    pub delta_bic: f64,
    pub delta_bic_naive: f64,
    /// The score test's ΔBIC (adjusted), which ranked the candidates for refitting.
    pub score_delta_bic: f64,
    /// Share of the current model's residual sum of squares the candidate removes.
    pub explained: f64,
    /// Correlation of each of its parameters with each baseline parameter (fitted only).
    pub correlation_with_baseline: BTreeMap<String, BTreeMap<String, f64>>,
    pub cv_position_rmse_m: Option<f64>,
    /// Held-out runs whose error falls with the effect.
    pub cv_improved: Option<usize>,
    pub excludes_off: bool,
    /// The effect's estimates that sit at a bound of their range which is not the effect's
    /// off value (e.g. an asymmetric body's length factor at 0.3): the fit used the effect to
    /// absorb a misfit, not to measure it. Such a candidate is never decisive.
    pub at_bound: Vec<String>,
    /// Why the candidate's full fit failed (`method` is then `"fit_failed"`).
    pub fit_error: Option<String>,
    pub decisive: bool,
    /// Share of the current residual sum of squares that the effect at a plausible amount
    /// (its default) removes as it is, before any fit (the screen's probe) [-]. A threshold
    /// effect (a slew limit) has no slope at its off value, so the score test cannot see it;
    /// a probe that already fits better sends the candidate to a full fit.
    pub probe_explained: Option<f64>,
    /// Why the measured joint angles contradict the fitted model (its joints move clearly
    /// slower than the measured ones: a slew limit the joints do not show); such a candidate
    /// is never decisive.
    pub joints_contradict: Option<String>,
    /// The fitted model's silhouette (area, equivalent length) against the measured one
    /// (fitted candidates on tracks with those columns).
    pub silhouette: Option<SilhouetteFit>,
    /// Why the measured silhouette contradicts the fitted model (its area or equivalent length
    /// moves away from the measured by more than the tracker's accuracy, relative to the model
    /// it extends: a body-geometry effect that fits the path with a body the video does not
    /// show); such a candidate is never decisive.
    pub silhouette_contradicts: Option<String>,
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
    /// Effects added together with it (the pair search's second effect); absent when none.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub with: Vec<String>,
    pub params: ParamValues,
    pub delta_bic: Option<f64>,
    pub cv_position_rmse_m: Option<f64>,
    pub candidates: Vec<CandidateScore>,
    pub note: String,
    /// Residual tests of the model before this step, per run.
    pub residual_tests_before: Vec<super::resid::ResidualTests>,
    /// …and with the best candidate (fitted), per run.
    pub residual_tests_after: Vec<super::resid::ResidualTests>,
}

/// Residual tests of every run under a fit.
fn tests_of(runs: &[Run], f: Option<&FitResult>) -> Vec<super::resid::ResidualTests> {
    let Some(f) = f else {
        return Vec::new();
    };
    runs.par_iter()
        .enumerate()
        .filter_map(|(i, r)| super::resid::residual_tests(r, &f.models[i], &f.nuisance[i]))
        .collect()
}

/// The whole diagnosis.
#[derive(Debug, Clone, Serialize)]
pub struct Diagnosis {
    pub baseline: Scored,
    pub steps: Vec<Step>,
    pub selected: Vec<String>,
    pub verdict: Vec<String>,
    /// The error ladder, baseline first.
    pub ladder: Vec<Rung>,
    /// Wall time of each stage \[s\]: baseline fit, screening, refits, cross-validation.
    pub timing_s: std::collections::BTreeMap<&'static str, f64>,
    /// The tracking noise floor over the runs \[m\].
    pub noise_floor_m: f64,
    /// What the library leaves unexplained, when the final model's error is still more than
    /// [`UNEXPLAINED_FLOOR_RATIO`] times the noise floor and at least
    /// [`UNEXPLAINED_MIN_SHARE`] of the baseline's mean-square error.
    pub unexplained: Option<Unexplained>,
    /// The baseline's silhouette against the measured one, when the tracks carry it.
    pub silhouette: Option<SilhouetteFit>,
    /// The diagnosis by stages: the body and the joints as measured from the video, then
    /// the physics fitted on the path (whose steps are `steps`, its effects `selected`).
    pub stages: Vec<stages::Stage>,
}

impl Diagnosis {
    /// The body stage, when the runs carried a body measurement.
    pub fn body_stage(&self) -> Option<&stages::BodyStage> {
        self.stages.iter().find_map(|s| match s {
            stages::Stage::Body(b) => Some(b),
            _ => None,
        })
    }
    /// The joints stage, when the runs had postures.
    pub fn joint_stage(&self) -> Option<&super::joints::JointStage> {
        self.stages.iter().find_map(|s| match s {
            stages::Stage::Joints(j) => Some(j),
            _ => None,
        })
    }
    /// The physics stage.
    pub fn physics_stage(&self) -> Option<&stages::PhysicsStage> {
        self.stages.iter().find_map(|s| match s {
            stages::Stage::Physics(p) => Some(p),
            _ => None,
        })
    }
    /// Every effect the diagnosis names, by any stage: `asymmetric` when the body stage
    /// measured a body other than the model file's, the joints stage's servo effect, the
    /// physics' selected effects.
    pub fn effects_found(&self) -> Vec<String> {
        let mut out = Vec::new();
        for st in &self.stages {
            match st {
                stages::Stage::Body(b) if b.adopted => out.push(BODY_EFFECTS[0].to_string()),
                stages::Stage::Joints(j) => {
                    if let Some(e) = j.effect() {
                        out.push(e.def.name.to_string());
                    }
                }
                _ => {}
            }
        }
        for s in &self.selected {
            if !out.contains(s) {
                out.push(s.clone());
            }
        }
        out
    }

    /// The estimates of effect `name`'s parameters where its stage gave them: the joints
    /// stage's for its servo effect, else the physics step that adopted it.
    pub fn estimates_of(&self, name: &str) -> Option<ParamValues> {
        for st in &self.stages {
            if let stages::Stage::Joints(j) = st {
                if j.effect().is_some_and(|e| e.def.name == name) {
                    return j.adopted.as_ref().map(|a| a.params.clone());
                }
            }
        }
        self.steps
            .iter()
            .find(|s| s.effect.as_deref() == Some(name) || s.with.iter().any(|w| w == name))
            .map(|s| s.params.clone())
    }
}

/// The final model's error far above the tracking noise floor: physics the library lacks.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Unexplained {
    /// Share of the baseline's mean-square position error that remains [-].
    pub share: f64,
    /// The final model's position RMSE \[m\].
    pub position_rmse_m: f64,
    /// That RMSE over the tracking noise floor [-].
    pub floor_ratio: f64,
}

/// Above this many times the tracking noise floor, a final error is "not explained by the
/// library" (the floor is per-fix white noise; a model at 3× it leaves structure behind).
pub const UNEXPLAINED_FLOOR_RATIO: f64 = 3.0;

/// Below this share of the baseline's mean-square error, what is left above the floor is
/// called a small remainder, not missing physics (the floor underestimates tracking errors
/// that are correlated in time: 0.3 mm against 1.1 mm of true error on the practice runs).
pub const UNEXPLAINED_MIN_SHARE: f64 = 0.02;

/// Replace `c`'s fit by its polished fit `p` when that fits at least as well (keeping the
/// cross-validation, which the polish does not redo); its estimates, ΔBIC against `current`
/// and share explained follow. Whether it was taken.
fn take_polished(c: &mut CandidateScore, mut p: Scored, current: &Scored) -> bool {
    if p.rss > c.scored.rss {
        return false;
    }
    p.cv_run_rmse_m = c.scored.cv_run_rmse_m.clone();
    if let Some(pf) = p.fit.as_ref() {
        c.params = param_values(pf);
    }
    c.delta_bic = delta_bic(current, &p, current.n_eff);
    c.delta_bic_naive = delta_bic(current, &p, current.n as f64);
    c.explained = 1.0 - p.rss / current.rss;
    c.scored = p;
    true
}

/// The numbers of an adopted candidate `c`: "explains 56 % of the residual; improves 1 of 2
/// held-out runs; ΔBIC -46 (naive -2007); position error 3.3 cm → 2.2 cm (cross-validated
/// 14.5 cm → 7.8 cm)", from the error (and cross-validated error) `before` to `after`'s.
fn adoption_numbers(
    c: &CandidateScore,
    n_runs: usize,
    before: (f64, Option<f64>),
    after: &Scored,
) -> String {
    format!(
        "explains {:.0} % of the residual; improves {} of {} held-out runs; ΔBIC {:.0} (naive {:.0}); position error {} → {} (cross-validated {} → {})",
        100.0 * c.explained,
        c.cv_improved.unwrap_or(0),
        n_runs,
        c.delta_bic,
        c.delta_bic_naive,
        human_length(before.0),
        human_length(after.total_rmse()),
        before.1.map(human_length).unwrap_or_default(),
        after.cv_rmse().map(human_length).unwrap_or_default(),
    )
}

/// Diagnose `runs` with `baseline_params` (e.g. μ_w) always fitted, over the effects of the
/// library not yet in the runs' models, for at most `max_steps` additions (default options
/// otherwise).
pub fn diagnose(
    runs: &[Run],
    baseline_params: &[Param],
    max_steps: usize,
) -> Result<Diagnosis, EstimateError> {
    diagnose_with(
        runs,
        baseline_params,
        &Options {
            max_steps,
            ..Options::default()
        },
    )
}

/// Effects that change the body: the body stage folds a model file's into the measured body.
/// They stay searchable on the path after it — an asymmetric body's head mass and drag are
/// physics the video does not show — and a length factor that moves the silhouette away from
/// the measured one is refereed by the silhouette (`silhouette_contradicts`).
pub(crate) const BODY_EFFECTS: &[&str] = &["asymmetric"];
/// Effects the joints stage measures, not searched on the path after it.
const SERVO_EFFECTS: &[&str] = &["servo_lag", "servo_limit"];

/// [`diagnose`] with every option: the body and the joints measured from the video first
/// (when the runs have postures), then the physics searched with them held fixed.
pub fn diagnose_with(
    runs: &[Run],
    baseline_params: &[Param],
    opts: &Options,
) -> Result<Diagnosis, EstimateError> {
    let body = stages::body_stage(runs);
    let mut staged: Vec<Run> = runs.to_vec();
    if let Some(b) = body.as_ref().filter(|b| b.adopted) {
        for r in &mut staged {
            b.apply(r);
        }
    }
    let joints = super::joints::joint_stage(&staged);
    // Joints that do what no servo model of the library does: the physics stage replays the
    // measured joint angles instead of the commands, so that the path's search is not asked
    // to make up for them.
    let mut replayed = Vec::new();
    if joints
        .as_ref()
        .is_some_and(|j| !j.not_in_library.is_empty())
    {
        for r in &mut staged {
            let Some(path) = r.posture.as_ref().map(|p| p.path.clone()) else {
                continue;
            };
            if !r.measured_joints && r.replay_measured_joints(&path).is_ok() {
                replayed.push(r.name.clone());
            }
        }
    }
    if let Some(e) = joints.as_ref().and_then(|j| j.effect()) {
        for r in &mut staged {
            if !r.effects.iter().any(|x| x.def.name == e.def.name) {
                r.effects.push(e.clone());
            }
        }
    }
    let mut not_searched: Vec<&'static str> = Vec::new();
    if joints.is_some() {
        not_searched.extend(SERVO_EFFECTS);
    }
    let mut d = search(&staged, baseline_params, opts, &not_searched)?;
    // The error ladder through the stages: the model file as it is, then with what each
    // measuring stage changed, then the physics' rungs (the search's baseline is the staged
    // model).
    let body_changed = body.as_ref().is_some_and(|b| b.adopted);
    let joints_changed =
        joints.as_ref().is_some_and(|j| j.adopted.is_some()) || !replayed.is_empty();
    if body_changed || joints_changed {
        let rung = |label: &str, rs: &[Run]| -> Option<Rung> {
            let models: Vec<Model> = rs.iter().map(Run::model).collect();
            let s = fit_candidate(rs, &models, baseline_params, vec![], None).ok()?;
            Some(Rung {
                model: label.to_string(),
                run_position_rmse_m: s.run_rmse_m.clone(),
                position_rmse_m: s.total_rmse(),
                cv_position_rmse_m: None,
            })
        };
        let t0 = Instant::now();
        let mut pre: Vec<Rung> = Vec::new();
        pre.extend(rung("model file", runs));
        if body_changed && joints_changed {
            let mut body_only: Vec<Run> = runs.to_vec();
            if let Some(b) = &body {
                for r in &mut body_only {
                    b.apply(r);
                }
            }
            pre.extend(rung("+ measured body", &body_only));
        }
        if let Some(first) = d.ladder.first_mut() {
            first.model = match (body_changed, joints_changed) {
                (true, false) => "+ measured body".into(),
                (false, true) => "+ measured joints".into(),
                _ => "+ measured body and joints".into(),
            };
        }
        pre.append(&mut d.ladder);
        d.ladder = pre;
        *d.timing_s.entry("stage_ladder").or_insert(0.0) += t0.elapsed().as_secs_f64();
    }
    let last = d.steps.iter().rev().find(|s| s.effect.is_some());
    let params = last.map(|s| s.params.clone()).unwrap_or_default();
    let finding = match last {
        None => d
            .verdict
            .iter()
            .find(|v| !v.starts_with('`'))
            .cloned()
            .unwrap_or_else(|| "no effect of the library is decisive".into()),
        Some(_) => format!(
            "{} adopted; the final model: {}; position error {} → {}",
            d.selected.join(", "),
            params
                .iter()
                .map(|(k, p)| super::figures::param_text(k, p.value, p.ci95, &p.unit))
                .collect::<Vec<_>>()
                .join(", "),
            human_length(d.baseline.total_rmse()),
            human_length(d.ladder.last().map_or(0.0, |r| r.position_rmse_m)),
        ),
    };
    let physics = stages::PhysicsStage {
        joints_replayed: replayed,
        not_searched: not_searched.iter().map(|s| s.to_string()).collect(),
        selected: d.selected.clone(),
        params,
        finding,
    };
    let mut all = Vec::new();
    all.extend(body.map(stages::Stage::Body));
    all.extend(joints.map(stages::Stage::Joints));
    all.push(stages::Stage::Physics(physics));
    let mut verdict: Vec<String> = all.iter().map(stages::Stage::line).collect();
    verdict.append(&mut d.verdict);
    d.verdict = verdict;
    d.stages = all;
    Ok(d)
}

/// The effect search on the path (forward selection over the library, every effect not in
/// the runs' models and not in `not_searched`).
fn search(
    runs: &[Run],
    baseline_params: &[Param],
    opts: &Options,
    not_searched: &[&'static str],
) -> Result<Diagnosis, EstimateError> {
    if runs.len() < 2 {
        return Err(EstimateError::TooFewRuns(
            "diagnose needs at least two runs (it cross-validates by leaving one out)".into(),
        ));
    }
    if opts.max_steps == 0 {
        return Err(EstimateError::NothingToSearch(
            "--max-steps 0 searches nothing, so it could not say whether an effect is missing: \
             give at least 1 (the default is 3)"
                .into(),
        ));
    }
    // The same data twice is not two experiments: it would let an effect "improve" a held-out
    // run that was also in the training set. Identical tracks (by content hash), or tracks
    // equal within a tenth of the tracking noise floor, count once.
    let mut notes = Vec::new();
    let mut unique: Vec<Run> = Vec::new();
    let mut hashes: Vec<u64> = Vec::new();
    for r in runs {
        let h = track_hash(r);
        let same = hashes.iter().position(|&u| u == h).or_else(|| {
            unique
                .iter()
                .position(|u| u.track.same_measurement(&r.track))
        });
        match same {
            Some(k) => notes.push(format!(
                "`{}` has the same track as `{}` (the same measurement twice, equal within a tenth of the tracking noise floor): counted once",
                r.name, unique[k].name
            )),
            None => {
                hashes.push(h);
                unique.push(r.clone());
            }
        }
    }
    if unique.len() < 2 {
        return Err(EstimateError::TooFewRuns(format!(
            "diagnose needs at least two different runs; {}",
            notes.join("; ")
        )));
    }
    let runs: &[Run] = &unique;
    for r in runs {
        r.check_comparable()?;
    }
    let mut timing: std::collections::BTreeMap<&'static str, f64> = Default::default();
    let mut clock = |stage: &'static str, t0: Instant| {
        *timing.entry(stage).or_insert(0.0) += t0.elapsed().as_secs_f64();
    };
    let n_base = baseline_params.len();
    // Tracking noise floor over the runs [m] (RMS of each run's).
    let floor = rms(&runs
        .iter()
        .map(super::metrics::noise_floor)
        .collect::<Vec<_>>());
    let mut models: Vec<Model> = runs.iter().map(Run::model).collect();
    let mut params = baseline_params.to_vec();
    let mut selected: Vec<String> = Vec::new();
    let t0 = Instant::now();
    let mut current = fit_candidate(runs, &models, &params, vec![], None)?;
    clock("baseline_fit", t0);
    let t0 = Instant::now();
    let base_fit = current.fit.clone().ok_or(EstimateError::BaselineFit)?;
    current.cv_run_rmse_m = Some(cross_validate(runs, &base_fit, &params)?);
    clock("cross_validation", t0);
    let baseline = current.clone();
    // The silhouette the video measures against the model's: every fitted candidate must
    // agree with it at least as well as the model it extends (`silhouette` module).
    let mut current_silhouette = silhouette_fit(runs, &base_fit.models, &base_fit.nuisance);
    let baseline_silhouette = current_silhouette.clone();
    if let Some(m) = current_silhouette
        .as_ref()
        .and_then(super::silhouette::mismatch)
    {
        notes.push(m);
    }
    let mut ladder = vec![Rung {
        model: "baseline".to_string(),
        run_position_rmse_m: current.run_rmse_m.clone(),
        position_rmse_m: current.total_rmse(),
        cv_position_rmse_m: current.cv_rmse(),
    }];
    let mut steps = Vec::new();
    let mut verdict = notes;
    while selected.len() < opts.max_steps {
        let present: Vec<&str> = models[0].effects.iter().map(|e| e.def.name).collect();
        let defs: Vec<&'static EffectDef> = CATALOG
            .iter()
            .filter(|d| !present.contains(&d.name) && !not_searched.contains(&d.name))
            .collect();
        if defs.is_empty() {
            break;
        }
        let Some(cur_fit) = current.fit.clone() else {
            break;
        };
        // Screen every candidate.
        let t0 = Instant::now();
        let screens: Vec<Option<Screen>> =
            defs.par_iter().map(|d| screen(runs, &cur_fit, d)).collect();
        clock("screening", t0);
        let bic_of = |rss_after: f64, k_extra: usize, n: f64| {
            n * (rss_after.max(1e-300) / current.rss).ln() + k_extra as f64 * n.ln()
        };
        let mut cands: Vec<CandidateScore> = defs
            .iter()
            .zip(&screens)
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
        // Refit the best-screened candidates; refit more while an unfitted one still
        // screens better than the best fitted one.
        let t0 = Instant::now();
        // First round: the candidates that could be decisive (a fit lowers the BIC further
        // than the first-order screen, but not by four times), at most `refit`, and the
        // best-screened one if it screens below 0 (every one with `refit` = all). Then, one
        // at a time and at most EXTRA_REFITS times, the best unfitted candidate screening
        // below 0 while it heads the ranking or no fitted candidate can be decisive: when
        // the current fit has bent its parameters to make up for the missing effect (μ_w
        // for a slew limit), the linearisation there can miss it altogether.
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
                .map(|(i, d, screen)| {
                    let (i, d) = (*i, *d);
                    // Physical values from the model as adopted so far (the user's at the
                    // first step), not the current fit's: that fit bent them to make up for
                    // the missing effect, and a candidate started there can settle in the
                    // valley where the two trade off (μ_w twice its value with a slew limit).
                    // The effect at its defaults, and at the best-fitting of a few other
                    // amounts when that is not the defaults (`refit_start`): the better fit
                    // is kept. Phases and poses start warm; the polish tries a fresh grid too.
                    let alt = refit_start(
                        runs,
                        &models,
                        &cur_fit.models,
                        &cur_fit.nuisance,
                        current.rss,
                        d,
                        screen,
                    );
                    let mut ps = params.clone();
                    ps.extend(effect_params(d));
                    let mut names = selected.clone();
                    names.push(d.name.to_string());
                    let from = |ms: &[Model]| {
                        fit_candidate(runs, ms, &ps, names.clone(), Some(cur_fit.nuisance.clone()))
                    };
                    let (a, b) = rayon::join(
                        || from(&with_defaults(&models, d)),
                        || alt.as_deref().map(from),
                    );
                    let best = match (a, b) {
                        (Ok(a), Some(Ok(b))) if b.rss < a.rss => Ok(b),
                        (Err(_), Some(Ok(b))) => Ok(b),
                        (a, _) => a,
                    };
                    (i, best)
                })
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
                            c.correlation_with_baseline =
                                baseline_correlations(f, n_base, &c.effect);
                        }
                        c.delta_bic = delta_bic(&current, &s, current.n_eff);
                        c.delta_bic_naive = delta_bic(&current, &s, current.n as f64);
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
        clock("refits", t0);
        // The referee: leave-one-run-out for the best fitted candidate, and for a runner-up
        // that might tie with it.
        let t0 = Instant::now();
        let cv_now = current.cv_run_rmse_m.clone().unwrap_or_default();
        let best_bic = cands.first().map(|c| c.delta_bic).unwrap_or(f64::INFINITY);
        for (rank, c) in cands.iter_mut().take(2).enumerate() {
            // Only a candidate that can still be decisive is worth a cross-validation.
            if c.method != CandidateMethod::Fit
                || c.delta_bic >= DECISIVE_BIC
                || (rank == 1 && c.delta_bic - best_bic >= 2.0)
            {
                continue;
            }
            let Some(d) = CATALOG.iter().find(|d| d.name == c.effect) else {
                continue;
            };
            let Some(f) = c.scored.fit.as_ref() else {
                continue;
            };
            let mut ps = params.clone();
            ps.extend(effect_params(d));
            if let Ok(cv) = cross_validate(runs, f, &ps) {
                c.cv_improved = Some(cv.iter().zip(&cv_now).filter(|(a, b)| a < b).count());
                c.cv_position_rmse_m = Some(rms(&cv));
                c.scored.cv_run_rmse_m = Some(cv);
            }
            c.decisive = c.delta_bic < DECISIVE_BIC
                && c.excludes_off
                && c.at_bound.is_empty()
                && c.joints_contradict.is_none()
                && c.silhouette_contradicts.is_none()
                && c.cv_position_rmse_m
                    .is_some_and(|v| v < (1.0 - CV_GAIN) * rms(&cv_now));
        }
        clock("cross_validation", t0);
        // Two effects hidden together: unless the winner is clearly better, try pairs.
        let t0 = Instant::now();
        let (pair, pair_cands) = if clearly_better(&cands, runs.len()) {
            (None, Vec::new())
        } else {
            search_pairs(
                &PairContext {
                    runs,
                    models: &models,
                    params: &params,
                    selected: &selected,
                    current: &current,
                    cur_fit: &cur_fit,
                    cv_now: &cv_now,
                    silhouette: current_silhouette.as_ref(),
                },
                &cands,
            )
        };
        clock("pairs", t0);
        let from = selected.clone();
        let Some(best) = cands.first().cloned() else {
            break;
        };
        let residual_tests_before = tests_of(runs, current.fit.as_ref());
        if let Some(p) = pair {
            let [a, b] = p.effects;
            let mut s = p.score;
            let mut ps = params.clone();
            ps.extend(effect_params(a));
            ps.extend(effect_params(b));
            // Polish to `fit`'s tolerance, as for a single effect.
            let t0 = Instant::now();
            if let Some(f) = s.scored.fit.as_ref() {
                if let Ok(q) = fit_candidate_to(
                    runs,
                    &f.models,
                    &ps,
                    s.scored.effects.clone(),
                    Some(f.nuisance.clone()),
                    true,
                ) {
                    take_polished(&mut s, q, &current);
                }
            }
            clock("polish", t0);
            let Some(fitted) = s.scored.fit.clone() else {
                break;
            };
            let before = current.total_rmse();
            let cv_before = current.cv_rmse();
            let residual_tests_after = tests_of(runs, Some(&fitted));
            models = fitted.models.clone();
            current_silhouette =
                silhouette_fit(runs, &fitted.models, &fitted.nuisance).or(current_silhouette);
            params = ps;
            selected.extend([a.name.to_string(), b.name.to_string()]);
            current = s.scored.clone();
            ladder.push(Rung {
                model: format!("+ {} + {}", a.name, b.name),
                run_position_rmse_m: current.run_rmse_m.clone(),
                position_rmse_m: current.total_rmse(),
                cv_position_rmse_m: current.cv_rmse(),
            });
            let note = format!(
                "{} and {} found together: jointly ΔBIC {:.1}, against {:.1} for the best single effect ({}, which the other biased)",
                a.name, b.name, s.delta_bic, best.delta_bic, best.effect
            );
            verdict.push(format!(
                "{} + {} (found together): {}; {}; {}",
                a.name,
                b.name,
                describe(&fitted, a.name),
                describe(&fitted, b.name),
                adoption_numbers(&s, runs.len(), (before, cv_before), &current),
            ));
            cands.extend(pair_cands);
            steps.push(Step {
                from,
                effect: Some(a.name.to_string()),
                with: vec![b.name.to_string()],
                params: s.params.clone(),
                delta_bic: Some(s.delta_bic),
                cv_position_rmse_m: s.cv_position_rmse_m,
                candidates: cands,
                note,
                residual_tests_before,
                residual_tests_after,
            });
            continue;
        }
        let residual_tests_after = tests_of(
            runs,
            best.scored
                .fit
                .as_ref()
                .filter(|_| best.method == CandidateMethod::Fit),
        );
        if !best.decisive {
            cands.extend(pair_cands);
            steps.push(Step {
                from,
                effect: None,
                with: Vec::new(),
                params: ParamValues::new(),
                delta_bic: None,
                cv_position_rmse_m: None,
                candidates: cands,
                note: "no candidate is decisive".into(),
                residual_tests_before,
                residual_tests_after,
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
        // Polish the adopted model to `fit`'s tolerance (selection stops earlier).
        let mut best = best;
        let t0 = Instant::now();
        if let (Some(f), Some(d)) = (
            best.scored.fit.clone(),
            CATALOG.iter().find(|d| d.name == best.effect),
        ) {
            let mut ps = params.clone();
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
                starts.push((with_defaults(&models, d), None));
            }
            let tries: Vec<Result<Scored, EstimateError>> = starts
                .into_par_iter()
                .map(|(ms, start)| {
                    fit_candidate_to(runs, &ms, &ps, best.scored.effects.clone(), start, false)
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
                        true,
                    );
                    Some(p.unwrap_or(t))
                });
            if let Some(p) = polished {
                if take_polished(&mut best, p, &current) {
                    if let Some(pf) = best.scored.fit.as_ref() {
                        best.correlation_with_baseline =
                            baseline_correlations(pf, n_base, &best.effect);
                    }
                    cands[0] = best.clone();
                }
            }
        }
        clock("polish", t0);
        let Some(fitted) = best.scored.fit.clone() else {
            break;
        };
        let before = current.total_rmse();
        let cv_before = current.cv_rmse();
        models = fitted.models.clone();
        current_silhouette =
            silhouette_fit(runs, &fitted.models, &fitted.nuisance).or(current_silhouette);
        if let Some(d) = CATALOG.iter().find(|d| d.name == best.effect) {
            params.extend(effect_params(d));
        }
        selected.push(best.effect.clone());
        current = best.scored.clone();
        ladder.push(Rung {
            model: format!("+ {}", best.effect),
            run_position_rmse_m: current.run_rmse_m.clone(),
            position_rmse_m: current.total_rmse(),
            cv_position_rmse_m: current.cv_rmse(),
        });
        verdict.push(format!(
            "{}: {}; {}",
            best.effect,
            describe(&fitted, &best.effect),
            adoption_numbers(&best, runs.len(), (before, cv_before), &current),
        ));
        cands.extend(pair_cands);
        steps.push(Step {
            from,
            effect: Some(best.effect.clone()),
            with: Vec::new(),
            params: best.params.clone(),
            delta_bic: Some(best.delta_bic),
            cv_position_rmse_m: best.cv_position_rmse_m,
            candidates: cands,
            note,
            residual_tests_before,
            residual_tests_after,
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
        verdict.push(format!(
            "not explained by the library: {:.0} % of the baseline's mean-square position error remains ({} = {:.0}× the tracking noise floor of {}); the runs hold physics that none of the candidates{} describes",
            100.0 * u.share,
            human_length(u.position_rmse_m),
            u.floor_ratio,
            human_length(floor),
            if selected.is_empty() { "" } else { " added so far" },
        ));
    } else if above_floor {
        verdict.push(format!(
            "a small remainder: {} ({:.1} % of the baseline's mean-square position error) is {:.0}× the tracking noise floor of {}, which is estimated from second differences and does not see tracking errors that are correlated in time; tracking bias or an effect too small to matter here",
            human_length(final_rmse),
            100.0 * share,
            final_rmse / floor,
            human_length(floor),
        ));
    }
    Ok(Diagnosis {
        baseline,
        steps,
        selected,
        verdict,
        ladder,
        timing_s: timing,
        noise_floor_m: floor,
        unexplained,
        silhouette: baseline_silhouette,
        stages: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::effects::catalog::find;

    #[test]
    fn a_refit_ending_above_the_model_it_extends_is_no_fit() {
        let scored = |rss: f64| Scored {
            effects: vec!["servo_lag".into()],
            params: [(
                "servo_lag.tau".to_string(),
                ParamValue {
                    ci95: None,
                    ci95_method: None,
                    stderr: None,
                    unit: "s".into(),
                    value: 0.63,
                },
            )]
            .into_iter()
            .collect(),
            rss,
            n: 100,
            n_eff: 50.0,
            k: 5,
            run_rmse_m: vec![0.01],
            cv_run_rmse_m: None,
            fit: None,
        };
        let why = worse_than_nested(0.89, &scored(4.09), "servo_lag").unwrap();
        assert!(
            why.contains("4.60×") && why.contains("servo_lag.tau = 0.6300 s"),
            "{why}"
        );
        // Equal to it (the effect fitted to off) or below: a fit.
        assert!(worse_than_nested(0.89, &scored(0.89), "servo_lag").is_none());
        assert!(worse_than_nested(
            0.89,
            &scored(0.89 * (1.0 + 0.5 * NESTED_SLACK)),
            "servo_lag"
        )
        .is_none());
        assert!(worse_than_nested(0.89, &scored(0.5), "servo_lag").is_none());
    }

    #[test]
    fn estimates_at_a_bound_other_than_off_are_flagged() {
        let asym = find("asymmetric").unwrap();
        // The first version's verdict on the current runs: every factor at its lower bound.
        let flagged = at_bound(
            asym,
            &[
                (0.325, Some(0.19)),
                (0.708, Some(0.66)),
                (0.396, Some(0.35)),
            ],
        );
        assert_eq!(flagged.len(), 3, "{flagged:?}");
        // A body the data hold away from the bounds.
        assert!(at_bound(
            asym,
            &[(1.5, Some(0.05)), (1.4, Some(0.1)), (1.6, Some(0.1))]
        )
        .is_empty());
        // At the off value is "no effect", not an implausible amount.
        let ct = find("tangential_drag").unwrap();
        assert!(at_bound(ct, &[(0.0, Some(0.01))]).is_empty());
        let servo = find("servo_limit").unwrap();
        assert!(at_bound(servo, &[(999.0, Some(5.0))]).is_empty());
        assert_eq!(at_bound(servo, &[(0.051, Some(0.01))]).len(), 1);
        // A slew rate of 45 °/s is well inside 0.05–1000 rad/s (on a logarithmic scale).
        assert!(at_bound(servo, &[(0.785, Some(0.05))]).is_empty());
        // A current at the range's edge.
        let cur = find("current").unwrap();
        assert_eq!(
            at_bound(cur, &[(0.499, Some(0.001)), (0.0, Some(0.001))]).len(),
            1
        );
    }
}
