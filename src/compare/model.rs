//! The model side of a comparison: named physical parameters that a fit may estimate, the
//! per-run nuisance parameters (gait phase and initial pose), and the prediction of what the
//! camera would have measured.

use crate::dynamics::body::Body;
use crate::dynamics::effects::EffectSet;
use crate::dynamics::gait::Gait;
use crate::dynamics::{simulate_at, DynError, Method, Start};

/// A model: the body and the effects on it.
#[derive(Debug, Clone)]
pub struct Model {
    pub body: Body,
}

impl Model {
    pub fn effects(&self) -> EffectSet {
        EffectSet::baseline(&self.body)
    }
}

/// A physical parameter a fit can estimate. Values are SI.
#[derive(Debug)]
pub struct ParamDef {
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
pub static PARAMS: &[ParamDef] = &[
    ParamDef {
        name: "mu_w",
        unit: "kg/m",
        lo: 1e-3,
        hi: 1e3,
        description: "normal quadratic drag coefficient μ_w = ρAC/2 of a reference-size link (paper eq. 1)",
        get: |m| m.body.fluid.mu_w,
        set: |m, v| m.body.fluid.mu_w = v,
    },
    ParamDef {
        name: "drag_factor",
        unit: "-",
        lo: 1e-2,
        hi: 1e2,
        description: "multiplier on every link's normal drag (enters only through μ_w × factor: not separable from mu_w)",
        get: |m| m.body.links[m.body.middle()].drag_factor,
        set: |m, v| m.body.links.iter_mut().for_each(|l| l.drag_factor = v),
    },
];

pub fn param(name: &str) -> Option<&'static ParamDef> {
    PARAMS.iter().find(|p| p.name == name)
}

/// Per-run nuisance parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Nuisance {
    /// Gait time at the track's t = 0 [s] (the phase the video started at).
    pub time_offset_s: f64,
    /// Observed pose at t = 0: centroid [m] and heading [rad].
    pub initial_pose: [f64; 3],
}

/// Integrator settings for fitting (tight enough for finite-difference Jacobians).
pub const FIT_METHOD: Method = Method::Dopri5 {
    rtol: 1e-9,
    atol: 1e-11,
    max_step: 0.1,
};

/// The observed pose (silhouette centroid, heading) the model predicts at `times` [s].
pub fn predict(
    model: &Model,
    gait: &Gait,
    nuisance: &Nuisance,
    times: &[f64],
) -> Result<Vec<[f64; 3]>, DynError> {
    let shifted = gait.shifted(nuisance.time_offset_s);
    let res = simulate_at(
        &model.body,
        &model.effects(),
        &shifted,
        FIT_METHOD,
        Start::Observed(nuisance.initial_pose),
        times,
    )?;
    Ok(res.samples.iter().map(|s| s.obs).collect())
}
