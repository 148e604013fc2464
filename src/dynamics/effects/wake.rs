//! Wake (reactive) thrust at the trailing edge — the worked example of ARCHITECTURE.md's "Add
//! your own effect": this file and one line in `catalog::CATALOG` are all it takes.
//!
//! Lighthill's elongated-body theory (J. Fluid Mech. 44, 1970; Proc. R. Soc. B 179, 1971): the
//! fluid's momentum shed into the wake at the trailing edge pushes the body forward with
//! ½ m_a w², where w is the tail tip's lateral velocity relative to the water and m_a the added
//! mass per unit length of the tail section (ρπ(h/2)² for a section of height h). Applied here
//! instantaneously, along the tail link's axis towards the head, at the tail tip; the force is
//! along the link's axis, so it has no torque about the link's centre.

use super::spec::{p, Contribution, EffectDef};
use super::{Effect, FluidEnv, Wrench};
use crate::dynamics::body::Body;
use crate::dynamics::kinematics::LinkState;

/// The library entry: name, description, source, parameters (unit, bounds, off, default).
pub const DEF: EffectDef = EffectDef {
    name: "wake_thrust",
    description:
        "reactive thrust ½ m_a w² at the tail tip, w its lateral velocity relative to the water",
    source: "Lighthill, Proc. R. Soc. B 179 (1971), elongated-body theory",
    params: &[p("m_a", "kg/m", 0.0, 50.0, 0.0, 1.0)],
    build: |v| Contribution::Force(Box::new(WakeThrust { m_a: v[0] })),
};

/// Thrust at the tail tip.
#[derive(Debug, Clone)]
pub struct WakeThrust {
    /// Added mass per unit length of the tail section [kg/m].
    pub m_a: f64,
}

impl Effect for WakeThrust {
    fn add_wrenches(&self, body: &Body, env: &FluidEnv, links: &[LinkState], out: &mut [Wrench]) {
        let (Some(tail), Some(w_out), Some(link)) =
            (links.last(), out.last_mut(), body.links.last())
        else {
            return;
        };
        // Tail tip: half a link behind the centre, r = −l·e; its velocity v + ω × r.
        let tip_vel = tail.vel - tail.omega * link.half_length * tail.normal;
        let w = (tip_vel - env.current).dot(&tail.normal);
        w_out.force += 0.5 * self.m_a * w * w * tail.axis;
    }
}
