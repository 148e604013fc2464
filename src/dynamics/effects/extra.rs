//! The further effects of PHYSICS.md §4 that are forces: a water current, tangential drag,
//! fluid torque, and a linear drag term. Each is off (gives back the paper's model) at zero.

use super::{Effect, FluidEnv, Wrench};
use crate::dynamics::body::Body;
use crate::dynamics::kinematics::LinkState;
use nalgebra::Vector2;

/// Uniform water current V_c (paper §5: filtration currents). It is no force of its own: every
/// fluid force then uses the relative velocity v − V_c.
#[derive(Debug, Clone)]
pub struct Current {
    pub v: Vector2<f64>,
}

impl Effect for Current {
    fn modify_fluid(&self, env: &mut FluidEnv) {
        env.current += self.v;
    }
    fn add_wrenches(&self, _: &Body, _: &FluidEnv, _: &[LinkState], _: &mut [Wrench]) {}
}

/// Quadratic drag along each link (Kelasidi et al. 2014: c_t = ½ρπC_f(a+b)l, tens of times
/// smaller than the normal drag): F∥ = −c_t u|u|, u the link's relative axial speed [c_t in kg/m
/// per link].
#[derive(Debug, Clone)]
pub struct TangentialDrag {
    pub c_t: f64,
}

impl Effect for TangentialDrag {
    fn add_wrenches(&self, _: &Body, env: &FluidEnv, links: &[LinkState], out: &mut [Wrench]) {
        for (s, w) in links.iter().zip(out.iter_mut()) {
            let u = (s.vel - env.current).dot(&s.axis);
            w.force -= self.c_t * u * u.abs() * s.axis;
        }
    }
}

/// Fluid torque on each link, −Λ₂ ω − Λ₃ ω|ω| (Kelasidi et al. 2014) [Λ₂ in N m s, Λ₃ in N m s²].
#[derive(Debug, Clone)]
pub struct FluidTorque {
    pub lambda2: f64,
    pub lambda3: f64,
}

impl Effect for FluidTorque {
    fn add_wrenches(&self, _: &Body, _: &FluidEnv, links: &[LinkState], out: &mut [Wrench]) {
        for (s, w) in links.iter().zip(out.iter_mut()) {
            w.torque -= self.lambda2 * s.omega + self.lambda3 * s.omega * s.omega.abs();
        }
    }
}

/// A linear (viscous) drag term on each link, normal and tangential, beside the quadratic law:
/// F = −μ_n v⊥ n − μ_t v∥ e [kg/s]. The paper notes its linear law also models soft-ground
/// friction; in water it stands for the viscous part at low Reynolds number.
#[derive(Debug, Clone)]
pub struct LinearDrag {
    pub mu_n: f64,
    pub mu_t: f64,
}

impl Effect for LinearDrag {
    fn add_wrenches(&self, _: &Body, env: &FluidEnv, links: &[LinkState], out: &mut [Wrench]) {
        for (s, w) in links.iter().zip(out.iter_mut()) {
            let v = s.vel - env.current;
            w.force -=
                self.mu_n * v.dot(&s.normal) * s.normal + self.mu_t * v.dot(&s.axis) * s.axis;
        }
    }
}
