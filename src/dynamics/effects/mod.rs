//! Physical effects: everything that adds a wrench to the links (or mass to their mass matrix).
//!
//! Like MuJoCo's `mj_passive`, each effect writes its own contribution and the integrator only
//! sees the sum, so new physics plugs in here without touching the equations of motion or the
//! integrator. Effects are stateless force laws of the current link states; anything with
//! memory lives in the integrator's state.

mod added_mass;
pub mod catalog;
mod drag;
pub mod ellipsoid;
pub mod extra;
pub mod spec;
pub mod wake;

pub use added_mass::AddedMass;
pub use drag::{gauss_legendre, linear_mu, PerpendicularDrag};

use super::body::Body;
use super::kinematics::LinkState;
use nalgebra::Vector2;

/// A planar wrench on a link, world frame, about the link's centre.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Wrench {
    /// Force \[N\].
    pub force: Vector2<f64>,
    /// Torque about the link centre, counter-clockwise [N m].
    pub torque: f64,
}

/// The fluid around the body, as the effects see it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FluidEnv {
    /// Uniform water velocity V_c [m/s]; fluid forces use the relative velocity v − V_c.
    pub current: Vector2<f64>,
}

/// One physical effect (its name, parameters and description are its library entry,
/// [`spec::EffectDef`]).
pub trait Effect: Send + Sync + std::fmt::Debug {
    /// Adjust the fluid environment seen by every effect (a current sets V_c). Default: nothing.
    fn modify_fluid(&self, _env: &mut FluidEnv) {}
    /// Added mass of link `k` in its own frame: (along the axis, along the normal, rotation)
    /// [kg, kg, kg m²], added to the link's mass matrix exactly. Default: none.
    fn added_mass(&self, _body: &Body, _k: usize) -> [f64; 3] {
        [0.0; 3]
    }
    /// Whether the law is the same in any rotated and shifted frame: it uses only the links'
    /// states relative to each other and to the water. Return false for a force tied to the
    /// pool (a wall, a slope, a fixed direction other than the water's velocity): fits then
    /// differentiate the initial pose numerically. Default: true.
    fn frame_invariant(&self) -> bool {
        true
    }
    /// Add this effect's wrench on every link to `out` (same length as `links`).
    fn add_wrenches(&self, body: &Body, env: &FluidEnv, links: &[LinkState], out: &mut [Wrench]);
}

/// Joints that follow their commands at most at `rate` [rad/s] (`f64::INFINITY`: no limit),
/// through a first-order lag of time constant `tau` \[s\] when `tau` > 0. With `tau` = 0 it is
/// a pure slew-rate limiter: an unsaturated joint follows its command exactly, and after
/// saturating it closes the gap at the limit, then within [`SLEW_PULL_BACK_S`]. Either way the
/// servo with its limit removed (rate → ∞, tau → 0) is the model without it, continuously. The
/// actual angles are solved apart from the body ([`crate::dynamics::servo`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoLimit {
    pub rate: f64,
    pub tau: f64,
}

/// Time constant with which a pure slew-rate limiter closes what is left of the gap to its
/// command after saturating \[s\] (it keeps the joint's acceleration finite).
pub const SLEW_PULL_BACK_S: f64 = 0.005;

/// The effects of a simulation, summed.
#[derive(Debug, Default)]
pub struct EffectSet {
    pub effects: Vec<Box<dyn Effect>>,
    /// A limit on the joints' speed, when the servos have one.
    pub servo: Option<ServoLimit>,
}

impl EffectSet {
    /// The paper's model: perpendicular quadratic drag as the body's fluid section says.
    pub fn baseline(body: &Body) -> EffectSet {
        EffectSet {
            effects: vec![Box::new(PerpendicularDrag::from_body(body))],
            servo: None,
        }
    }
    /// No forces at all (the conservation tests).
    pub fn none() -> EffectSet {
        EffectSet::default()
    }
    pub fn push(&mut self, e: Box<dyn Effect>) {
        self.effects.push(e);
    }
    pub fn fluid_env(&self) -> FluidEnv {
        let mut env = FluidEnv::default();
        for e in &self.effects {
            e.modify_fluid(&mut env);
        }
        env
    }
    /// Sum of the added masses of every effect for link k (body frame).
    pub fn added_mass(&self, body: &Body, k: usize) -> [f64; 3] {
        let mut a = [0.0; 3];
        for e in &self.effects {
            let b = e.added_mass(body, k);
            for i in 0..3 {
                a[i] += b[i];
            }
        }
        a
    }
    /// Total wrench on every link.
    pub fn wrenches(&self, body: &Body, env: &FluidEnv, links: &[LinkState], out: &mut [Wrench]) {
        out.iter_mut().for_each(|w| *w = Wrench::default());
        for e in &self.effects {
            e.add_wrenches(body, env, links, out);
        }
    }
}
