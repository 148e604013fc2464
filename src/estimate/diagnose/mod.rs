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

use super::fit::FitResult;
use super::metrics::human_length;
use super::model::{Model, Param};
use super::run::Run;
use super::silhouette::{silhouette_fit, SilhouetteFit};
use super::EstimateError;
use crate::dynamics::effects::catalog::{EffectDef, CATALOG};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::Instant;

mod crossval;
mod pairs;
mod refit;
mod screen;
pub mod stages;
mod step;
mod verdict;

use crossval::{cross_validate, distinct_runs};
use pairs::{clearly_better, search_pairs, Pair};
pub use pairs::{pair_name, PAIR_POOL};
use refit::{delta_bic, effect_params, fit_candidate, fit_candidate_to, param_values, Precision};
use screen::{screen, Screen};
use step::{polish, referee, refit_candidates, screened, witnesses, StepContext};
pub use verdict::residual_shape;
use verdict::{conclusion, describe, tie_note};

/// Evaluation budget of each fit in a diagnosis. A candidate whose optimum sits on a bound
/// (its off value, usually) is held there by the minimiser's active set (`estimate::lm`);
/// the sin transform it replaced approached such an optimum ever more slowly, and this
/// budget stopped it, by then with its ΔBIC known to well under 1.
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

impl Step {
    /// A step that adopted nothing: no candidate was decisive.
    fn nothing_decisive(
        from: Vec<String>,
        candidates: Vec<CandidateScore>,
        [residual_tests_before, residual_tests_after]: [Vec<super::resid::ResidualTests>; 2],
    ) -> Step {
        Step {
            from,
            effect: None,
            with: Vec::new(),
            params: ParamValues::new(),
            delta_bic: None,
            cv_position_rmse_m: None,
            candidates,
            note: "no candidate is decisive".into(),
            residual_tests_before,
            residual_tests_after,
        }
    }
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
    /// Wall time of each stage \[s\]: the body and joints stages (`body_stage`,
    /// `joints_stage`), then the physics search's baseline fit, screening, refits,
    /// cross-validation, pairs, polish (summed over its steps) and the stages' error ladder.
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
    let t0 = Instant::now();
    let body = stages::body_stage(runs);
    let body_s = t0.elapsed().as_secs_f64();
    let mut staged: Vec<Run> = runs.to_vec();
    if let Some(b) = body.as_ref().filter(|b| b.adopted) {
        for r in &mut staged {
            b.apply(r);
        }
    }
    let t0 = Instant::now();
    let joints = super::joints::joint_stage(&staged);
    let joints_s = t0.elapsed().as_secs_f64();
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
            if !r.model.effects.iter().any(|x| x.def.name == e.def.name) {
                r.model.effects.push(e.clone());
            }
        }
    }
    let mut not_searched: Vec<&'static str> = Vec::new();
    if joints.is_some() {
        not_searched.extend(SERVO_EFFECTS);
    }
    let mut d = search(&staged, baseline_params, opts, &not_searched)?;
    d.timing_s.insert("body_stage", body_s);
    d.timing_s.insert("joints_stage", joints_s);
    // The error ladder through the stages: the model file as it is, then with what each
    // measuring stage changed, then the physics' rungs (the search's baseline is the staged
    // model).
    let body_changed = body.as_ref().is_some_and(|b| b.adopted);
    let joints_changed =
        joints.as_ref().is_some_and(|j| j.adopted.is_some()) || !replayed.is_empty();
    if body_changed || joints_changed {
        let n_eff = d.baseline.n_eff;
        let rung = |label: &str, rs: &[Run]| -> Option<Rung> {
            let models: Vec<Model> = rs.iter().map(Run::model).collect();
            // Counted in the search baseline's effective residuals, as its own ΔBICs.
            let s = fit_candidate(rs, &models, baseline_params, vec![], None, n_eff).ok()?;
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

/// The tracking noise floor over the runs \[m\]: the RMS of each run's.
fn noise_floor_of(runs: &[Run]) -> f64 {
    rms(&runs
        .iter()
        .map(super::metrics::noise_floor)
        .collect::<Vec<_>>())
}

/// At least two runs (the referee leaves one out) and at least one step.
fn check_request(runs: &[Run], opts: &Options) -> Result<(), EstimateError> {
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
    Ok(())
}

/// The forward selection's state: the model as adopted so far, its fit, and what the
/// diagnosis has said and found.
struct State {
    models: Vec<Model>,
    params: Vec<Param>,
    selected: Vec<String>,
    current: Scored,
    current_silhouette: Option<SilhouetteFit>,
    ladder: Vec<Rung>,
    steps: Vec<Step>,
    verdict: Vec<String>,
}

impl State {
    /// The runs' own models fitted with the baseline's parameters; the verdict starts with
    /// `notes`.
    fn baseline(
        runs: &[Run],
        baseline_params: &[Param],
        notes: Vec<String>,
    ) -> Result<State, EstimateError> {
        let models: Vec<Model> = runs.iter().map(Run::model).collect();
        let params = baseline_params.to_vec();
        // No model is extended yet, so no effective count to converge in: the fixed
        // relative tolerance (`fit::SELECT_TOL`).
        let current = fit_candidate(runs, &models, &params, vec![], None, f64::NAN)?;
        let ladder = vec![Rung {
            model: "baseline".to_string(),
            run_position_rmse_m: current.run_rmse_m.clone(),
            position_rmse_m: current.total_rmse(),
            cv_position_rmse_m: None,
        }];
        Ok(State {
            models,
            params,
            selected: Vec::new(),
            current,
            current_silhouette: None,
            ladder,
            steps: Vec::new(),
            verdict: notes,
        })
    }

    /// The silhouette the video measures against the baseline fit's: every fitted candidate
    /// must agree with it at least as well as the model it extends (`silhouette` module); a
    /// mismatch already in the baseline goes into the verdict. The baseline's, for the JSON.
    fn measure_silhouette(&mut self, runs: &[Run], base_fit: &FitResult) -> Option<SilhouetteFit> {
        self.current_silhouette = silhouette_fit(runs, &base_fit.models, &base_fit.nuisance);
        if let Some(m) = self
            .current_silhouette
            .as_ref()
            .and_then(super::silhouette::mismatch)
        {
            self.verdict.push(m);
        }
        self.current_silhouette.clone()
    }

    /// The library's effects the model lacks, less those an earlier stage measured.
    fn candidates(&self, not_searched: &[&'static str]) -> Vec<&'static EffectDef> {
        let present: Vec<&str> = self.models[0].effects.iter().map(|e| e.def.name).collect();
        CATALOG
            .iter()
            .filter(|d| !present.contains(&d.name) && !not_searched.contains(&d.name))
            .collect()
    }

    /// Adopt the pair `p` (found together, beating `best`, the best single effect), its
    /// fit polished to `fit`'s tolerance; the step recorded with `cands` and the pairs tried.
    /// False when the pair has no fit to adopt.
    #[allow(clippy::too_many_arguments)]
    fn adopt_pair(
        &mut self,
        runs: &[Run],
        p: Pair,
        best: &CandidateScore,
        mut cands: Vec<CandidateScore>,
        pair_cands: Vec<CandidateScore>,
        from: Vec<String>,
        residual_tests_before: Vec<super::resid::ResidualTests>,
    ) -> bool {
        let [a, b] = p.effects;
        let mut s = p.score;
        let mut ps = self.params.clone();
        ps.extend(effect_params(a));
        ps.extend(effect_params(b));
        // Polish to `fit`'s tolerance, as for a single effect.
        if let Some(f) = s.scored.fit.as_ref() {
            if let Ok(q) = fit_candidate_to(
                runs,
                &f.models,
                &ps,
                s.scored.effects.clone(),
                Some(f.nuisance.clone()),
                Precision::Polish,
            ) {
                take_polished(&mut s, q, &self.current);
            }
        }
        let Some(fitted) = s.scored.fit.clone() else {
            return false;
        };
        let before = self.current.total_rmse();
        let cv_before = self.current.cv_rmse();
        let residual_tests_after = tests_of(runs, Some(&fitted));
        self.models = fitted.models.clone();
        self.current_silhouette = silhouette_fit(runs, &fitted.models, &fitted.nuisance)
            .or(self.current_silhouette.take());
        self.params = ps;
        self.selected
            .extend([a.name.to_string(), b.name.to_string()]);
        self.current = s.scored.clone();
        self.ladder.push(Rung {
            model: format!("+ {} + {}", a.name, b.name),
            run_position_rmse_m: self.current.run_rmse_m.clone(),
            position_rmse_m: self.current.total_rmse(),
            cv_position_rmse_m: self.current.cv_rmse(),
        });
        let note = format!(
            "{} and {} found together: jointly ΔBIC {:.1}, against {:.1} for the best single effect ({}, which the other biased)",
            a.name, b.name, s.delta_bic, best.delta_bic, best.effect
        );
        self.verdict.push(format!(
            "{} + {} (found together): {}; {}; {}",
            a.name,
            b.name,
            describe(&fitted, a.name),
            describe(&fitted, b.name),
            adoption_numbers(&s, runs.len(), (before, cv_before), &self.current),
        ));
        cands.extend(pair_cands);
        self.steps.push(Step {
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
        true
    }

    /// Adopt the single candidate `best` (polished); the step recorded with `cands`, the pairs
    /// tried and the tie `note`. False when it has no fit to adopt.
    #[allow(clippy::too_many_arguments)]
    fn adopt(
        &mut self,
        runs: &[Run],
        best: CandidateScore,
        mut cands: Vec<CandidateScore>,
        pair_cands: Vec<CandidateScore>,
        from: Vec<String>,
        note: String,
        residual_tests: [Vec<super::resid::ResidualTests>; 2],
    ) -> bool {
        let [residual_tests_before, residual_tests_after] = residual_tests;
        let Some(fitted) = best.scored.fit.clone() else {
            return false;
        };
        let before = self.current.total_rmse();
        let cv_before = self.current.cv_rmse();
        self.models = fitted.models.clone();
        self.current_silhouette = silhouette_fit(runs, &fitted.models, &fitted.nuisance)
            .or(self.current_silhouette.take());
        if let Some(d) = CATALOG.iter().find(|d| d.name == best.effect) {
            self.params.extend(effect_params(d));
        }
        self.selected.push(best.effect.clone());
        self.current = best.scored.clone();
        self.ladder.push(Rung {
            model: format!("+ {}", best.effect),
            run_position_rmse_m: self.current.run_rmse_m.clone(),
            position_rmse_m: self.current.total_rmse(),
            cv_position_rmse_m: self.current.cv_rmse(),
        });
        self.verdict.push(format!(
            "{}: {}; {}",
            best.effect,
            describe(&fitted, &best.effect),
            adoption_numbers(&best, runs.len(), (before, cv_before), &self.current),
        ));
        cands.extend(pair_cands);
        self.steps.push(Step {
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
        true
    }
}

/// One step's candidates from their screens: the best refitted (with the witnesses that may
/// contradict them), the referee's leave-one-run-out cross-validation of the best and a
/// runner-up that might tie, and — unless the winner is clearly better — pairs of effects
/// hidden together. Returns the candidates best first, the pair found and the pairs tried.
fn step_candidates(
    ctx: &StepContext,
    screens: &[Option<Screen>],
    clock: &mut impl FnMut(&'static str, Instant),
) -> (Vec<CandidateScore>, Option<Pair>, Vec<CandidateScore>) {
    let mut cands = screened(ctx, screens);
    let t0 = Instant::now();
    refit_candidates(ctx, &mut cands);
    witnesses(ctx, &mut cands);
    clock("refits", t0);
    let t0 = Instant::now();
    referee(ctx, &mut cands);
    clock("cross_validation", t0);
    let t0 = Instant::now();
    let (pair, pair_cands) = if clearly_better(&cands, ctx.runs.len()) {
        (None, Vec::new())
    } else {
        search_pairs(ctx, &cands)
    };
    clock("pairs", t0);
    (cands, pair, pair_cands)
}

/// The effect search on the path (forward selection over the library, every effect not in
/// the runs' models and not in `not_searched`).
fn search(
    runs: &[Run],
    baseline_params: &[Param],
    opts: &Options,
    not_searched: &[&'static str],
) -> Result<Diagnosis, EstimateError> {
    check_request(runs, opts)?;
    let (unique, notes) = distinct_runs(runs)?;
    let runs: &[Run] = &unique;
    for r in runs {
        r.check_comparable()?;
    }
    let mut timing: std::collections::BTreeMap<&'static str, f64> = Default::default();
    let mut clock = |stage: &'static str, t0: Instant| {
        *timing.entry(stage).or_insert(0.0) += t0.elapsed().as_secs_f64();
    };
    let n_base = baseline_params.len();
    let floor = noise_floor_of(runs);
    let t0 = Instant::now();
    let mut st = State::baseline(runs, baseline_params, notes)?;
    clock("baseline_fit", t0);
    let t0 = Instant::now();
    let base_fit = st.current.fit.clone().ok_or(EstimateError::BaselineFit)?;
    st.current.cv_run_rmse_m = Some(cross_validate(runs, &base_fit, &st.params)?);
    clock("cross_validation", t0);
    let baseline = st.current.clone();
    st.ladder[0].cv_position_rmse_m = st.current.cv_rmse();
    let baseline_silhouette = st.measure_silhouette(runs, &base_fit);
    while st.selected.len() < opts.max_steps {
        let defs = st.candidates(not_searched);
        if defs.is_empty() {
            break;
        }
        let Some(cur_fit) = st.current.fit.clone() else {
            break;
        };
        // Screen every candidate.
        let t0 = Instant::now();
        let screens: Vec<Option<Screen>> =
            defs.par_iter().map(|d| screen(runs, &cur_fit, d)).collect();
        clock("screening", t0);
        let cv_now = st.current.cv_run_rmse_m.clone().unwrap_or_default();
        let ctx = StepContext {
            runs,
            models: &st.models,
            params: &st.params,
            selected: &st.selected,
            current: &st.current,
            cur_fit: &cur_fit,
            defs: &defs,
            silhouette: st.current_silhouette.as_ref(),
            cv_now: &cv_now,
            n_base,
            opts,
            earlier: st.steps.last().map_or(&[], |s| &s.candidates[..]),
        };
        let (mut cands, pair, pair_cands) = step_candidates(&ctx, &screens, &mut clock);
        let from = st.selected.clone();
        let Some(best) = cands.first().cloned() else {
            break;
        };
        let residual_tests_before = tests_of(runs, st.current.fit.as_ref());
        if let Some(p) = pair {
            let t0 = Instant::now();
            let adopted = st.adopt_pair(
                runs,
                p,
                &best,
                cands,
                pair_cands,
                from,
                residual_tests_before,
            );
            clock("polish", t0);
            if adopted {
                continue;
            }
            break;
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
            st.steps.push(Step::nothing_decisive(
                from,
                cands,
                [residual_tests_before, residual_tests_after],
            ));
            break;
        }
        let note = tie_note(&best, &cands, runs).unwrap_or_default();
        if !note.is_empty() {
            st.verdict.push(note.clone());
        }
        // Polish the adopted model to `fit`'s tolerance (selection stops earlier).
        let t0 = Instant::now();
        let (best, replaced) = polish(&ctx, best, floor);
        if replaced {
            cands[0] = best.clone();
        }
        clock("polish", t0);
        if !st.adopt(
            runs,
            best,
            cands,
            pair_cands,
            from,
            note,
            [residual_tests_before, residual_tests_after],
        ) {
            break;
        }
    }
    let (lines, unexplained) =
        conclusion(runs, &baseline, &st.current, floor, st.selected.is_empty());
    st.verdict.extend(lines);
    Ok(Diagnosis {
        baseline,
        steps: st.steps,
        selected: st.selected,
        verdict: st.verdict,
        ladder: st.ladder,
        timing_s: timing,
        noise_floor_m: floor,
        unexplained,
        silhouette: baseline_silhouette,
        stages: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::refit::{worse_than_nested, NESTED_SLACK};
    use super::verdict::at_bound;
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
