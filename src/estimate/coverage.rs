//! Do the 95 % intervals cover the truth? A calibration of the path fit's intervals on
//! simulated runs whose truth is known and whose model is deliberately wrong.
//!
//! Each trial simulates a set of runs with the *truth* model (by default the ellipsoid fluid
//! of `dynamics::effects::ellipsoid` in place of the paper's drag, so drag along the link's
//! axis, lift and added mass that the fitted model lacks) in a uniform current of random
//! speed and direction, from random poses and gait phases; adds tracking errors that are not
//! white (a bias wandering with a correlation time of about a second, a part following the
//! gait's period, white noise on top: what the tracker shows against rendered truth); fits the
//! *fitted* model (the paper's drag-only law, with μ_w and the current free) and asks whether
//! each parameter's 95 % interval holds the truth. Nothing here reads a file.

use super::fit::{fit, FitResult, FitSetup};
use super::model::{simulate_fitted, Model, Nuisance, Param};
use super::run::{MeasuredTrack, Run};
use super::EstimateError;
use crate::dynamics::effects::catalog::EffectInstance;
use crate::dynamics::gait::{Gait, GaitKind, Wave};
use crate::dynamics::{Body, Plan};
use crate::vision::track::Status;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::path::PathBuf;

/// Tracking errors of a simulated measurement: per axis, white noise, a bias following an
/// AR(1) process, and a component at the gait's frequency (the centroid error that follows
/// the body's shape); the heading likewise, scaled by [`TrackingErrors::heading_per_m`].
#[derive(Debug, Clone, Copy)]
pub struct TrackingErrors {
    /// White noise σ per axis \[m\].
    pub white_m: f64,
    /// Wandering bias σ per axis \[m\].
    pub bias_m: f64,
    /// Its correlation time \[s\].
    pub bias_time_s: f64,
    /// Amplitude of the part at the gait's frequency \[m\].
    pub periodic_m: f64,
    /// Heading error per metre of position error \[rad/m\].
    pub heading_per_m: f64,
}

impl Default for TrackingErrors {
    /// What the tracker shows on rendered footage: 0.3 mm of noise, a 1 mm bias wandering over
    /// a second, 0.5 mm following the gait, 0.3° of heading per millimetre.
    fn default() -> Self {
        TrackingErrors {
            white_m: 3e-4,
            bias_m: 1e-3,
            bias_time_s: 1.0,
            periodic_m: 5e-4,
            heading_per_m: 0.3f64.to_radians() / 1e-3,
        }
    }
}

/// What a calibration simulates and fits.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The truth, without its current (each trial adds one).
    pub truth: Model,
    /// The model fitted, without its current.
    pub fitted: Model,
    /// Parameters fitted besides the current's `V_x`, `V_y` (e.g. `mu_w`).
    pub extra_params: Vec<Param>,
    /// The gaits of one trial's runs.
    pub gaits: Vec<GaitKind>,
    /// Each run's length \[s\] and frame rate \[Hz\].
    pub duration_s: f64,
    pub fps: f64,
    /// Current speed range \[m/s\] (direction uniform).
    pub current_m_s: [f64; 2],
    pub errors: TrackingErrors,
}

impl Scenario {
    /// The check: the ellipsoid fluid as truth (at its engine defaults, the paper's
    /// drag off), the paper's drag-only model fitted with μ_w free, a circular and a sideways
    /// run of 12 s at 15 frames/s per trial, currents of 5–15 mm/s.
    pub fn wrong_drag_law(body: Body) -> Scenario {
        let mut truth = Model::new(body.clone());
        truth.body.fluid.mu_w = 1e-3;
        truth.effects.push(
            EffectInstance::parse("ellipsoid_fluid:C_blunt=0.5,C_kutta=1.0")
                .expect("a catalog effect"),
        );
        Scenario {
            truth,
            fitted: Model::new(body),
            extra_params: vec![Param::parse("mu_w").expect("a body parameter")],
            gaits: vec![GaitKind::Circular, GaitKind::Sideways],
            duration_s: 12.0,
            fps: 15.0,
            current_m_s: [0.005, 0.015],
            errors: TrackingErrors::default(),
        }
    }
}

/// One trial: the truth, the runs it made and the fit.
#[derive(Debug, Clone)]
pub struct Trial {
    pub seed: u64,
    /// The current \[m/s\].
    pub truth: [f64; 2],
    pub runs: Vec<Run>,
    pub fit: FitResult,
}

/// The noise process of [`TrackingErrors`] at `times`, one axis.
fn axis_errors(e: &TrackingErrors, times: &[f64], period: f64, rng: &mut impl RngExt) -> Vec<f64> {
    let white = Normal::new(0.0, e.white_m.max(1e-12)).expect("σ > 0");
    let unit = Normal::new(0.0, 1.0).expect("σ = 1");
    let phase = rng.random_range(0.0..std::f64::consts::TAU);
    let mut bias = e.bias_m * unit.sample(rng);
    let mut prev = times.first().copied().unwrap_or(0.0);
    times
        .iter()
        .map(|&t| {
            let a = (-(t - prev).max(0.0) / e.bias_time_s.max(1e-6)).exp();
            bias = a * bias + (1.0 - a * a).sqrt() * e.bias_m * unit.sample(rng);
            prev = t;
            bias + e.periodic_m * (std::f64::consts::TAU * t / period + phase).sin()
                + white.sample(rng)
        })
        .collect()
}

/// One run of a trial: the truth simulated at the frame times, tracking errors added.
fn simulate_run(
    s: &Scenario,
    truth: &Model,
    kind: GaitKind,
    name: &str,
    rng: &mut impl RngExt,
) -> Result<Run, EstimateError> {
    let body = &s.truth.body;
    let gait = Gait::Wave(Wave::named(kind, kind.paper_params(), body.n_joints()));
    let n = (s.duration_s * s.fps).round() as usize + 1;
    let times: Vec<f64> = (0..n).map(|k| k as f64 / s.fps).collect();
    let nuisance = Nuisance {
        time_offset_s: rng.random_range(0.0..gait.period()),
        initial_pose: [
            rng.random_range(1.0..2.0),
            rng.random_range(0.7..1.3),
            rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
        ],
    };
    let (_, sim) =
        simulate_fitted(truth, &gait, &nuisance, &times, Plan::Adaptive).map_err(|source| {
            EstimateError::Injected {
                run: name.into(),
                source,
            }
        })?;
    let period = gait.period();
    let ex = axis_errors(&s.errors, &times, period, rng);
    let ey = axis_errors(&s.errors, &times, period, rng);
    let eh = axis_errors(&s.errors, &times, period, rng);
    let fixes = sim
        .samples
        .iter()
        .enumerate()
        .map(|(k, smp)| super::run::Fix {
            frame: k,
            t: times[k],
            pose: [
                smp.obs[0] + ex[k],
                smp.obs[1] + ey[k],
                smp.obs[2] + s.errors.heading_per_m * eh[k],
            ],
            status: Status::Ok,
            silhouette: None,
        })
        .collect();
    Ok(Run {
        name: name.into(),
        track: MeasuredTrack {
            path: PathBuf::from(format!("{name}.track.csv")),
            fixes,
            rows: n,
        },
        run_file: PathBuf::from(format!("{name}.run.toml")),
        gait_name: kind.name().into(),
        gait,
        model: crate::dynamics::model::Model {
            servo_fixed: false,
            ..s.fitted.clone()
        },
        model_label: "simulated".into(),
        video: None,
        clipped_s: 0.0,
        posture: None,
        measured_joints: false,
        body_measured: None,
        inputs: vec![],
    })
}

/// Run trial `seed`: simulate, fit from the parameters' catalog starts (never the truth).
pub fn trial(s: &Scenario, seed: u64) -> Result<Trial, EstimateError> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let speed = rng.random_range(s.current_m_s[0]..=s.current_m_s[1]);
    let dir = rng.random_range(0.0..std::f64::consts::TAU);
    let v = [speed * dir.cos(), speed * dir.sin()];
    let mut truth = s.truth.clone();
    let vx = Param::parse("current.V_x").expect("a catalog parameter");
    let vy = Param::parse("current.V_y").expect("a catalog parameter");
    vx.set(&mut truth, v[0]);
    vy.set(&mut truth, v[1]);
    let runs: Vec<Run> = s
        .gaits
        .iter()
        .enumerate()
        .map(|(i, kind)| simulate_run(s, &truth, *kind, &format!("t{seed}r{i}"), &mut rng))
        .collect::<Result<_, _>>()?;
    let mut params = s.extra_params.clone();
    params.extend([vx, vy]);
    let models: Vec<Model> = runs.iter().map(|_| s.fitted.clone()).collect();
    let initial = params.iter().map(|p| p.start(&s.fitted)).collect();
    let fit = fit(&FitSetup {
        params,
        initial,
        ..FitSetup::new(&runs, models)
    })?;
    Ok(Trial {
        seed,
        truth: v,
        runs,
        fit,
    })
}

/// How often one parameter's interval held its truth.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ParamCoverage {
    pub name: String,
    /// Trials whose reported 95 % interval holds the truth, over the trials fitted.
    pub coverage: f64,
    /// The same for the autocorrelation interval alone (the white-noise figure the fit
    /// reported before the sandwich), for comparison.
    pub coverage_autocorrelation: f64,
    /// Median half-width of the reported interval, and median |estimate − truth| \[unit\].
    pub median_half_width: f64,
    pub median_error: f64,
    pub unit: String,
}

/// A calibration's outcome.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Coverage {
    /// Trials fitted, and trials whose simulation or fit failed (left out).
    pub trials: usize,
    pub failed: usize,
    pub params: Vec<ParamCoverage>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// `trials` trials of `s` (seeds `seed`, `seed + 1`, …, in parallel): the current's
/// components' coverage.
pub fn calibrate(s: &Scenario, trials: usize, seed: u64) -> Coverage {
    use rayon::prelude::*;
    let done: Vec<Trial> = (0..trials as u64)
        .into_par_iter()
        .filter_map(|i| trial(s, seed + i).ok())
        .collect();
    let params = ["current.V_x", "current.V_y"]
        .iter()
        .enumerate()
        .map(|(c, name)| {
            let mut inside = 0usize;
            let mut inside_local = 0usize;
            let (mut hw, mut err) = (Vec::new(), Vec::new());
            let mut unit = String::new();
            for t in &done {
                let Some(e) = t.fit.estimates.iter().find(|e| e.name == *name) else {
                    continue;
                };
                unit.clone_from(&e.unit);
                let truth = t.truth[c];
                if let Some([lo, hi]) = e.ci95 {
                    inside += (lo <= truth && truth <= hi) as usize;
                    hw.push(0.5 * (hi - lo));
                }
                if let Some(se) = e.stderr_local {
                    inside_local += ((e.value - truth).abs() <= 1.959_964 * se) as usize;
                }
                err.push((e.value - truth).abs());
            }
            let n = done.len().max(1) as f64;
            ParamCoverage {
                name: name.to_string(),
                coverage: inside as f64 / n,
                coverage_autocorrelation: inside_local as f64 / n,
                median_half_width: median(hw),
                median_error: median(err),
                unit,
            }
        })
        .collect();
    Coverage {
        trials: done.len(),
        failed: trials - done.len(),
        params,
    }
}
