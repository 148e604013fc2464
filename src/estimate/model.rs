//! The model side of a comparison: named physical parameters that a fit may estimate, the
//! per-run nuisance parameters (gait phase and initial pose), and the prediction of what the
//! camera would have measured.

use crate::dynamics::body::Body;
use crate::dynamics::effects::catalog::{self, EffectDef};
use crate::dynamics::gait::Gait;
use crate::dynamics::{simulate_planned, DynError, Method, Plan, Start};

pub use crate::dynamics::model::Model;

/// A parameter a fit can estimate: of the body, or of an effect (`effect.PARAM`).
#[derive(Debug, Clone, Copy)]
pub enum Param {
    Body(&'static BodyParam),
    Effect(&'static EffectDef, usize),
}

impl Param {
    /// A parameter of a servo effect (`servo_lag`, `servo_limit`).
    pub fn is_servo(&self) -> bool {
        matches!(self, Param::Effect(d, _) if d.name.starts_with("servo_"))
    }
    /// `mu_w`, `drag_factor`, or `EFFECT.PARAM` such as `current.V_x`.
    pub fn parse(name: &str) -> Option<Param> {
        if let Some(b) = PARAMS.iter().find(|p| p.name == name) {
            return Some(Param::Body(b));
        }
        let (e, p) = name.split_once('.')?;
        let def = catalog::find(e)?;
        let i = def.params.iter().position(|q| q.name == p)?;
        Some(Param::Effect(def, i))
    }
    pub fn name(&self) -> String {
        match self {
            Param::Body(b) => b.name.into(),
            Param::Effect(d, i) => format!("{}.{}", d.name, d.params[*i].name),
        }
    }
    pub fn unit(&self) -> &'static str {
        match self {
            Param::Body(b) => b.unit,
            Param::Effect(d, i) => d.params[*i].unit,
        }
    }
    pub fn lo(&self) -> f64 {
        match self {
            Param::Body(b) => b.lo,
            Param::Effect(d, i) => d.params[*i].lo,
        }
    }
    pub fn hi(&self) -> f64 {
        match self {
            Param::Body(b) => b.hi,
            Param::Effect(d, i) => d.params[*i].hi,
        }
    }
    /// The value that turns an effect off (None for body parameters).
    pub fn off(&self) -> Option<f64> {
        match self {
            Param::Body(_) => None,
            Param::Effect(d, i) => Some(d.params[*i].off),
        }
    }
    /// The parameter's value in `m`; an effect the model lacks is at its off value (the same
    /// model as with the effect switched off, which is what [`Param::set`] inserts).
    pub fn get(&self, m: &Model) -> f64 {
        self.value_or(m, |d, i| d.params[i].off)
    }
    /// Where a fit of the parameter starts in `m`: its value, or the effect's default when the
    /// model lacks it (the off value may sit on a bound, where a bounded search cannot move).
    pub fn start(&self, m: &Model) -> f64 {
        self.value_or(m, |d, i| d.params[i].default)
    }
    fn value_or(&self, m: &Model, absent: impl Fn(&EffectDef, usize) -> f64) -> f64 {
        match self {
            Param::Body(b) => (b.get)(m),
            Param::Effect(d, i) => m
                .effects
                .iter()
                .find(|e| e.def.name == d.name)
                .map(|e| e.values[*i])
                .unwrap_or_else(|| absent(d, *i)),
        }
    }
    pub fn set(&self, m: &mut Model, v: f64) {
        match self {
            Param::Body(b) => (b.set)(m, v),
            Param::Effect(d, i) => m.effect_mut(d).values[*i] = v,
        }
    }
}

/// A physical parameter of the body a fit can estimate. Values are SI.
#[derive(Debug)]
pub struct BodyParam {
    pub name: &'static str,
    pub unit: &'static str,
    /// Bounds of the search (the fit warns when an estimate sits on one).
    pub lo: f64,
    pub hi: f64,
    pub description: &'static str,
    pub get: fn(&Model) -> f64,
    pub set: fn(&mut Model, f64),
}

/// Every parameter `--param` accepts.
pub static PARAMS: &[BodyParam] = &[
    BodyParam {
        name: "mu_w",
        unit: "kg/m",
        lo: 1e-3,
        hi: 1e3,
        description: "normal quadratic drag coefficient μ_w = ρAC/2 of a reference-size link (paper eq. 1)",
        get: |m| m.body.fluid.mu_w,
        set: |m, v| m.body.fluid.mu_w = v,
    },
    BodyParam {
        name: "drag_factor",
        unit: "-",
        lo: 1e-2,
        hi: 1e2,
        description: "multiplier on every link's normal drag (enters only through μ_w × factor: not separable from mu_w)",
        get: |m| m.body.links[m.body.middle()].drag_factor,
        set: |m, v| m.body.links.iter_mut().for_each(|l| l.drag_factor = v),
    },
];

/// Per-run nuisance parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Nuisance {
    /// Gait time at the track's t = 0 \[s\] (the phase the video started at).
    pub time_offset_s: f64,
    /// Observed pose at t = 0: centroid \[m\] and heading \[rad\].
    pub initial_pose: [f64; 3],
}

/// Integrator settings for fitting. Finite-difference Jacobians replay the base run's steps
/// (see `StepPlan`), so they stay smooth at a tolerance that keeps the integration error
/// (at most about 12 µm over 20 s, tested below) far below any tracker's noise; 10⁻⁷ took
/// 60 % more right-hand sides for an error no fit can see.
pub const FIT_METHOD: Method = Method::Dopri5 {
    rtol: 1e-6,
    atol: 1e-8,
    max_step: 0.1,
};

/// Integrator settings for a model whose servos have a finite rate limit: where a joint
/// saturates its acceleration jumps, and the instant moves with the parameters, so a replayed
/// step plan would straddle the jump differently in a perturbed run (a finite difference
/// with noise in it); these runs are adaptive, at a tolerance tight enough for finite
/// differences instead.
pub const SERVO_FIT_METHOD: Method = Method::Dopri5 {
    rtol: 1e-9,
    atol: 1e-11,
    max_step: 0.1,
};

/// The integrator of a fitted model and whether its steps may be replayed: [`FIT_METHOD`] and
/// yes, or [`SERVO_FIT_METHOD`] and no for a servo with a finite rate limit whose parameters
/// are fitted (a lag alone is smooth: `dynamics::servo` keeps it out of the integrator's
/// state). With the servo held fixed (`servo_fixed`), its saturations' acceleration jumps
/// move only with a run's time offset, by far less than the steps the adaptive controller
/// shrank around them when the plan was recorded: the plan replays.
pub fn method_for(effects: &crate::dynamics::EffectSet, servo_fixed: bool) -> (Method, bool) {
    match effects.servo {
        Some(s) if s.rate.is_finite() && !servo_fixed => (SERVO_FIT_METHOD, false),
        _ => (FIT_METHOD, true),
    }
}

/// The observed pose (silhouette centroid, heading) the model predicts at `times` \[s\].
pub fn predict(
    model: &Model,
    gait: &Gait,
    nuisance: &Nuisance,
    times: &[f64],
) -> Result<Vec<[f64; 3]>, DynError> {
    predict_planned(model, gait, nuisance, times, Plan::Adaptive)
}

/// [`predict`] with the model's joint angles at each time.
pub fn predict_joints(
    model: &Model,
    gait: &Gait,
    nuisance: &Nuisance,
    times: &[f64],
) -> Result<Vec<PosedJoints>, DynError> {
    predict_with_joints(model, gait, nuisance, times, Plan::Adaptive)
}

/// [`predict`], recording or replaying the integrator's steps.
pub fn predict_planned(
    model: &Model,
    gait: &Gait,
    nuisance: &Nuisance,
    times: &[f64],
    plan: Plan,
) -> Result<Vec<[f64; 3]>, DynError> {
    Ok(predict_with_joints(model, gait, nuisance, times, plan)?
        .into_iter()
        .map(|s| s.0)
        .collect())
}

/// An observed pose [m, m, rad] with the joint angles at that instant \[rad\].
pub type PosedJoints = ([f64; 3], Vec<f64>);

/// [`predict_planned`] with the model's joint angles at each time (the commanded ones, or a
/// servo model's actual ones) \[rad\].
pub fn predict_with_joints(
    model: &Model,
    gait: &Gait,
    nuisance: &Nuisance,
    times: &[f64],
    plan: Plan,
) -> Result<Vec<PosedJoints>, DynError> {
    let (_, res) = simulate_fitted(model, gait, nuisance, times, plan)?;
    Ok(res.samples.into_iter().map(|s| (s.obs, s.phi)).collect())
}

/// The fitted model's simulation at `times` \[s\]: the gait shifted by the nuisance's time
/// offset, started at its observed initial pose, with [`method_for`]'s integrator (a model
/// with a rate-limited servo always adaptive); with the body it simulated. Every prediction
/// and picture of a fitted model goes through here.
pub fn simulate_fitted(
    model: &Model,
    gait: &Gait,
    nuisance: &Nuisance,
    times: &[f64],
    plan: Plan,
) -> Result<(Body, crate::dynamics::SimResult), DynError> {
    let shifted = gait.shifted(nuisance.time_offset_s);
    let (body, effects) = model.build();
    let (method, replay) = method_for(&effects, model.servo_fixed);
    let plan = if replay { plan } else { Plan::Adaptive };
    let res = simulate_planned(
        &body,
        &effects,
        &shifted,
        method,
        Start::Observed(nuisance.initial_pose),
        times,
        plan,
    )?;
    Ok((body, res))
}

/// The simulated body's outline polygon \[m\] at each of `times` \[s\] (for figures: the
/// paper draws the robot every second along its path).
pub fn predict_outlines(
    model: &Model,
    gait: &Gait,
    nuisance: &Nuisance,
    times: &[f64],
) -> Result<Vec<Vec<[f64; 2]>>, DynError> {
    let (body, res) = simulate_fitted(model, gait, nuisance, times, Plan::Adaptive)?;
    Ok(res
        .samples
        .iter()
        .map(|s| {
            crate::dynamics::observe::sample_outline(&body, s)
                .iter()
                .map(|p| [p.x, p.y])
                .collect()
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::effects::catalog::{build, EffectInstance};
    use crate::dynamics::simulate::sample_times;
    use crate::dynamics::{simulate_at, Body, EffectSet, Gait, GaitKind, SimResult, Start, Wave};

    /// The integrator tests' model (REEL II in the ellipsoid fluid with a current), their
    /// output times (20 s at 30 Hz) and the reference method: [`FIT_METHOD`] 10⁴ times
    /// tighter.
    fn ellipsoid_fluid_with_current() -> (Body, EffectSet, Vec<f64>, Method) {
        let fx = [
            EffectInstance::parse("ellipsoid_fluid:C_blunt=0.8,C_kutta=1.2").unwrap(),
            EffectInstance::parse("current:V_x=0.01,V_y=-0.005").unwrap(),
        ];
        let (body, effects) = build(&Body::reel2(), &fx);
        let Method::Dopri5 { rtol, atol, .. } = FIT_METHOD else {
            panic!("FIT_METHOD is not adaptive")
        };
        let tight = Method::Dopri5 {
            rtol: rtol * 1e-4,
            atol: atol * 1e-4,
            max_step: 0.1,
        };
        (body, effects, sample_times(20.0, 30.0), tight)
    }

    /// The largest position \[m\] and heading \[rad\] difference between two simulations.
    fn largest_deviation(a: &SimResult, b: &SimResult) -> (f64, f64) {
        let (mut pos, mut head) = (0.0_f64, 0.0_f64);
        for (a, b) in a.samples.iter().zip(&b.samples) {
            pos = pos.max((a.obs[0] - b.obs[0]).hypot(a.obs[1] - b.obs[1]));
            head = head.max((a.obs[2] - b.obs[2]).abs());
        }
        (pos, head)
    }

    /// [`FIT_METHOD`]'s integration error over 20 s, against the same simulation at a
    /// tolerance 10⁴ times tighter, for three gaits in the ellipsoid fluid with a current:
    /// at most 20 µm and 10⁻⁴ rad, far below any tracker's noise (about 1 mm), so that the
    /// tolerance moves neither a fit nor its ΔBIC. (Measured: 1–12 µm at rtol 10⁻⁶, against
    /// 0.1–0.2 µm at 10⁻⁷ for 60 % more right-hand sides; beyond 10⁻⁵ the 0.1 s step cap
    /// binds and the error stays near 30–50 µm.)
    #[test]
    fn the_fit_integrator_s_error_is_far_below_tracking_noise() {
        let (body, effects, times, tight) = ellipsoid_fluid_with_current();
        for kind in [GaitKind::Forward, GaitKind::Circular, GaitKind::TurnInPlace] {
            let gait = Gait::Wave(Wave::named(kind, kind.paper_params(), 4));
            let start = Start::Observed([0.3, -0.2, 0.4]);
            let fit = simulate_at(&body, &effects, &gait, FIT_METHOD, start, &times).unwrap();
            let reference = simulate_at(&body, &effects, &gait, tight, start, &times).unwrap();
            let (pos, head) = largest_deviation(&fit, &reference);
            assert!(
                pos <= 20e-6 && head <= 1e-4,
                "{kind:?}: {pos:.2e} m, {head:.2e} rad"
            );
        }
    }

    /// A command log of a wave gait sampled at 100 Hz and replayed (from 1 s into the log,
    /// clear of its first row's end condition): its knots are no breaks (φ⃛ hardly jumps
    /// there, `BREAK_JUMP`), so [`FIT_METHOD`]'s steps cross them — under a third of the
    /// right-hand sides of steps ended at every knot — and the path stays within 50 µm
    /// (a twentieth of a tracker's 1 mm) and 10⁻⁴ rad over 20 s of the wave itself
    /// integrated 10⁴ times tighter. (Measured: 22 µm forward and 9 µm turning in place,
    /// in 2611 and 3067 right-hand sides, where ending a step at every knot took 12 007 for
    /// 8 nm.)
    #[test]
    fn a_dense_command_log_is_integrated_across_its_knots() {
        use crate::dynamics::gait::{JointState, Replay};
        let (body, effects, times, tight) = ellipsoid_fluid_with_current();
        for kind in [GaitKind::Forward, GaitKind::TurnInPlace] {
            let wave = Gait::Wave(Wave::named(kind, kind.paper_params(), 4));
            let rows: Vec<f64> = (0..=2200).map(|i| 0.01 * i as f64).collect();
            let mut js = JointState::zeros(4);
            let mut cols = vec![Vec::new(); 4];
            for &t in &rows {
                wave.eval(t - 1.0, &mut js);
                for (c, v) in cols.iter_mut().zip(&js.phi) {
                    c.push(*v);
                }
            }
            let log = Gait::Replay(
                Replay::from_samples(std::path::Path::new("log.csv"), rows, cols).unwrap(),
            )
            .shifted(1.0);
            let start = Start::Observed([0.3, -0.2, 0.4]);
            let replayed = simulate_at(&body, &effects, &log, FIT_METHOD, start, &times).unwrap();
            let reference = simulate_at(&body, &effects, &wave, tight, start, &times).unwrap();
            let (pos, head) = largest_deviation(&replayed, &reference);
            assert!(
                pos <= 50e-6 && head <= 1e-4,
                "{kind:?}: {pos:.2e} m, {head:.2e} rad"
            );
            let rhs = replayed.stats.rhs_evals;
            assert!(rhs < 2000 * 6 / 3, "{kind:?}: {rhs} right-hand sides");
        }
    }
}
