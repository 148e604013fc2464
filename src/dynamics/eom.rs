//! Equations of motion (PHYSICS.md §2), two independent formulations.
//!
//! **Reduced** (used by the integrator): the shape is prescribed, so the unknowns are
//! g̈ = (ẍ, ÿ, θ̈). With link accelerations a_k = J_k g̈ + b_k, Newton–Euler on every link
//! projected on the three directions of g (the joint forces cancel) gives
//!
//!   (Σ_k J_kᵀ M_k J_k) g̈ = Σ_k J_kᵀ (W_k − M_k b_k),   J_k = [[1, 0, p_kx], [0, 1, p_ky], [0, 0, 1]]
//!
//! with p_k = (c_k − c_m)^⊥ and M_k the link's mass matrix plus its added mass (body frame,
//! rotated into the world).
//!
//! **Maximal** (for checking): every link's (c̈_k, α_k) is unknown, the 2(N−1) joint-point
//! constraints and N−1 prescribed joint accelerations are imposed with Lagrange multipliers, and
//! the KKT system is solved as a whole. It shares only the link velocities and wrenches with the
//! reduced form.

use super::body::Body;
use super::effects::{EffectSet, FluidEnv, Wrench};
use super::error::DynError;
use super::gait::{Gait, JointState};
use super::kinematics::{link_states, LinkState};
use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Vector2, Vector3};

/// World-frame mass matrix of one link: translational 2×2 block and rotational inertia.
#[derive(Debug, Clone, Copy)]
pub struct LinkMass {
    pub trans: Matrix2<f64>,
    pub rot: f64,
}

/// Mass matrix of link k at angle θ_k with body-frame added mass (a_t, a_n, a_r).
pub fn link_mass(body: &Body, k: usize, s: &LinkState, added: [f64; 3]) -> LinkMass {
    let m = body.links[k].mass;
    let e = s.axis;
    let n = s.normal;
    LinkMass {
        trans: Matrix2::identity() * m
            + e * e.transpose() * added[0]
            + n * n.transpose() * added[1],
        rot: body.links[k].inertia + added[2],
    }
}

/// a += J_kᵀ M_k J_k for the rigid-body Jacobian J_k of link state `s`.
fn add_projected_mass(a: &mut Matrix3<f64>, s: &LinkState, mk: &LinkMass) {
    let tp = mk.trans * s.lever;
    for i in 0..2 {
        for j in 0..2 {
            a[(i, j)] += mk.trans[(i, j)];
        }
        a[(i, 2)] += tp[i];
        a[(2, i)] += tp[i];
    }
    a[(2, 2)] += s.lever.dot(&tp) + mk.rot;
}

/// Everything needed to evaluate the right-hand side, with preallocated scratch space.
#[derive(Debug)]
pub struct Dynamics<'a> {
    pub body: &'a Body,
    pub effects: &'a EffectSet,
    pub gait: &'a Gait,
    env: FluidEnv,
    added: Vec<[f64; 3]>,
    pub links: Vec<LinkState>,
    pub wrenches: Vec<Wrench>,
    pub shape: JointState,
    /// The actual joint angles under that limit, solved apart from the body
    /// ([`super::servo`]).
    servo_track: Option<super::servo::ServoTrack>,
}

impl<'a> Dynamics<'a> {
    pub fn new(body: &'a Body, effects: &'a EffectSet, gait: &'a Gait) -> Result<Self, DynError> {
        if gait.n_joints() != body.n_joints() {
            return Err(DynError::Gait(format!(
                "the gait drives {} joints but the model `{}` has {} links ({} joints)",
                gait.n_joints(),
                body.name,
                body.n_links(),
                body.n_joints()
            )));
        }
        let n = body.n_links();
        Ok(Dynamics {
            body,
            effects,
            gait,
            env: effects.fluid_env(),
            added: (0..n).map(|k| effects.added_mass(body, k)).collect(),
            links: vec![LinkState::default(); n],
            wrenches: vec![Wrench::default(); n],
            shape: JointState::zeros(n - 1),
            servo_track: effects
                .servo
                .map(|sv| super::servo::ServoTrack::new(sv, gait, n - 1)),
        })
    }

    /// Update link states and wrenches for time t and g, ġ.
    pub fn evaluate(&mut self, t: f64, g: [f64; 3], dg: [f64; 3]) {
        self.gait.eval(t, &mut self.shape);
        link_states(self.body, g, dg, &self.shape, &mut self.links);
        self.effects
            .wrenches(self.body, &self.env, &self.links, &mut self.wrenches);
    }

    /// Length of the integrator state: g and ġ (a servo's joint angles are not state: they do
    /// not depend on the body's motion, [`super::servo`]).
    pub fn state_len(&self) -> usize {
        6
    }

    /// Initial state: pose g0, at rest (zero total momentum), joints at their commands.
    pub fn initial_state(&mut self, g0: [f64; 3]) -> Option<Vec<f64>> {
        let mut y = vec![0.0; self.state_len()];
        y[..3].copy_from_slice(&g0);
        self.evaluate_state(0.0, &y);
        let dg = self.zero_momentum_rate_here()?;
        y[3..6].copy_from_slice(&dg);
        Some(y)
    }

    /// Update link states and wrenches for time t and the integrator state `y`. Under a servo
    /// limit the shape is the actual one, from [`super::servo::ServoTrack`].
    pub fn evaluate_state(&mut self, t: f64, y: &[f64]) {
        let g = [y[0], y[1], y[2]];
        let dg = [y[3], y[4], y[5]];
        match self.servo_track.as_mut() {
            None => self.gait.eval(t, &mut self.shape),
            Some(track) => track.eval(self.gait, t, &mut self.shape),
        }
        link_states(self.body, g, dg, &self.shape, &mut self.links);
        self.effects
            .wrenches(self.body, &self.env, &self.links, &mut self.wrenches);
    }

    /// Update link states and wrenches for an explicitly given shape (bypassing the gait).
    pub fn evaluate_with_shape(&mut self, g: [f64; 3], dg: [f64; 3], shape: &JointState) {
        self.shape.clone_from(shape);
        link_states(self.body, g, dg, &self.shape, &mut self.links);
        self.effects
            .wrenches(self.body, &self.env, &self.links, &mut self.wrenches);
    }

    fn masses(&self) -> impl Iterator<Item = LinkMass> + '_ {
        self.links
            .iter()
            .enumerate()
            .map(|(k, s)| link_mass(self.body, k, s, self.added[k]))
    }

    /// g̈ from the reduced equations (call `evaluate` first).
    pub fn reduced_accel(&self) -> Option<Vector3<f64>> {
        let mut a = Matrix3::zeros();
        let mut rhs = Vector3::zeros();
        for ((s, w), mk) in self.links.iter().zip(&self.wrenches).zip(self.masses()) {
            add_projected_mass(&mut a, s, &mk);
            let f = w.force - mk.trans * s.acc_bias;
            let tau = w.torque - mk.rot * s.alpha_bias;
            rhs.x += f.x;
            rhs.y += f.y;
            rhs.z += s.lever.dot(&f) + tau;
        }
        a.cholesky().map(|c| c.solve(&rhs))
    }

    /// g̈ from the maximal-coordinates KKT system (call `evaluate` first).
    pub fn maximal_accel(&self) -> Option<Vector3<f64>> {
        let n = self.body.n_links();
        let nc = 3 * (n - 1);
        let dim = 3 * n + nc;
        let mut kkt = DMatrix::<f64>::zeros(dim, dim);
        let mut rhs = DVector::<f64>::zeros(dim);
        for (k, (mk, w)) in self.masses().zip(&self.wrenches).enumerate() {
            let r = 3 * k;
            kkt.view_mut((r, r), (2, 2)).copy_from(&mk.trans);
            kkt[(r + 2, r + 2)] = mk.rot;
            rhs[r] = w.force.x;
            rhs[r + 1] = w.force.y;
            rhs[r + 2] = w.torque;
        }
        // Constraint rows C a = γ.
        let mut put = |row: usize, col: usize, v: f64| {
            kkt[(3 * n + row, col)] = v;
            kkt[(col, 3 * n + row)] = v;
        };
        for j in 0..n - 1 {
            let (s0, s1) = (&self.links[j], &self.links[j + 1]);
            let (d0, d1) = (
                self.body.links[j].half_length,
                self.body.links[j + 1].half_length,
            );
            // c_j − d_j e_j − c_{j+1} − d_{j+1} e_{j+1} = 0, differentiated twice:
            // c̈_j − d_j α_j e⊥_j − c̈_{j+1} − d_{j+1} α_{j+1} e⊥_{j+1}
            //   = −d_j ω_j² e_j − d_{j+1} ω_{j+1}² e_{j+1}.
            let gamma: Vector2<f64> =
                -d0 * s0.omega * s0.omega * s0.axis - d1 * s1.omega * s1.omega * s1.axis;
            for c in 0..2 {
                let row = 3 * j + c;
                put(row, 3 * j + c, 1.0);
                put(row, 3 * j + 2, -d0 * s0.normal[c]);
                put(row, 3 * (j + 1) + c, -1.0);
                put(row, 3 * (j + 1) + 2, -d1 * s1.normal[c]);
                rhs[3 * n + row] = gamma[c];
            }
            // α_{j+1} − α_j = φ̈_j.
            let row = 3 * j + 2;
            put(row, 3 * j + 2, -1.0);
            put(row, 3 * (j + 1) + 2, 1.0);
            rhs[3 * n + row] = self.shape.ddphi[j];
        }
        let sol = kkt.lu().solve(&rhs)?;
        let m = self.body.middle();
        Some(Vector3::new(sol[3 * m], sol[3 * m + 1], sol[3 * m + 2]))
    }

    /// ġ that gives the whole system (body plus added fluid mass) zero linear and angular
    /// momentum for the shape rate of the link states already evaluated with ġ = 0: the body
    /// "at rest" while its shape moves.
    fn zero_momentum_rate_here(&self) -> Option<[f64; 3]> {
        let mut a = Matrix3::zeros();
        let mut p = Vector3::zeros();
        for (s, mk) in self.links.iter().zip(self.masses()) {
            add_projected_mass(&mut a, s, &mk);
            let lin = mk.trans * s.vel_shape;
            p.x += lin.x;
            p.y += lin.y;
            p.z += s.lever.dot(&lin) + mk.rot * s.omega_shape;
        }
        let dg = a.cholesky()?.solve(&(-p));
        Some([dg.x, dg.y, dg.z])
    }

    /// Total linear momentum and angular momentum about the world origin of body plus added
    /// fluid mass [kg m/s, kg m²/s] (call `evaluate` first).
    pub fn momentum(&self) -> (Vector2<f64>, f64) {
        let mut lin = Vector2::zeros();
        let mut ang = 0.0;
        for (s, mk) in self.links.iter().zip(self.masses()) {
            let p = mk.trans * s.vel;
            lin += p;
            ang += s.pos.perp(&p) + mk.rot * s.omega;
        }
        (lin, ang)
    }

    /// Centre of mass of the body (without added mass) \[m\].
    pub fn centre_of_mass(&self) -> Vector2<f64> {
        let mut c = Vector2::zeros();
        for (k, s) in self.links.iter().enumerate() {
            c += s.pos * self.body.links[k].mass;
        }
        c / self.body.total_mass()
    }

    /// The first link with a non-finite state, for error messages (1-based).
    pub fn non_finite_link(&self) -> Option<(usize, &'static str)> {
        for (k, (s, w)) in self.links.iter().zip(&self.wrenches).enumerate() {
            if !(s.pos.x.is_finite() && s.pos.y.is_finite() && s.theta.is_finite()) {
                return Some((k + 1, "position"));
            }
            if !(s.vel.x.is_finite() && s.vel.y.is_finite() && s.omega.is_finite()) {
                return Some((k + 1, "velocity"));
            }
            if !(w.force.x.is_finite() && w.force.y.is_finite() && w.torque.is_finite()) {
                return Some((k + 1, "fluid force"));
            }
        }
        None
    }
}
