//! The ellipsoid fluid model of a general-purpose rigid-body engine (MuJoCo's "ellipsoid"
//! fluid shape, `doc/computation/fluid.rst` of google-deepmind/mujoco; Andersen, Pesavento &
//! Wang, J. Fluid Mech. 541, 2005, generalised to 3-D), reduced to the plane: each link is the
//! ellipsoid of semi-axes r = (r_x, r_y, r_z) = (d, w/2, h/2) (half-length along its axis,
//! half-width across, half-height), moving with relative velocity v = (u_x, u_y) in its own
//! frame and turning at ω about the vertical. PHYSICS.md §4 names drag, added mass and lift as
//! what the paper's drag-only law lacks; this is one standard form of all three together:
//! - drag along the relative velocity, F_D = −ρ [C_blunt A_v + C_slender (A_max − A_v)] |v| v,
//!   with A_v = π √((r_y⁴r_z⁴u_x² + r_z⁴r_x⁴u_y²)/(r_y²r_z²u_x² + r_z²r_x²u_y²)) the area
//!   the ellipsoid projects across the flow and A_max = π r_max r_mid. Unlike the paper's law
//!   (normal only) and `tangential_drag` (a separate axial term), the axial and normal parts
//!   share one |v|: an ellipsoid 2.5 times longer than wide meets axial flow with 40 % of its
//!   side area;
//! - angular drag about the vertical, τ_D = −ρ [C_angular I_z + C_slender (I_max − I_z)] |ω| ω,
//!   I_i = (8π/15) r_i max(r_j, r_k)⁴;
//! - Kutta lift, F_K = C_kutta ρ A_v (v̂·n̂)(n̂ × v) × v, n = (r_y r_z/r_x u_x, r_z r_x/r_y u_y):
//!   perpendicular to v (it does no work), it turns part of the normal force into thrust;
//! - Magnus lift, F_M = C_magnus ρ V ω × v (V the link's volume), also perpendicular to v;
//! - added mass from potential flow (Lamb §114, Tuckerman 1925): m_i = ρV κ_i/(2 − κ_i) along
//!   the axis and the normal, I_z = (ρV/5)(r_x²−r_y²)²(κ_y−κ_x)/(2(r_x²−r_y²) + (r_x²+r_y²)(κ_x−κ_y)),
//!   κ_i = ∫₀^∞ r_x r_y r_z / √((r_i²+λ)³(r_j²+λ)(r_k²+λ)) dλ; into the link's mass matrix
//!   exactly, with the reactive velocity terms of `added_mass::reactive_wrench` (scaled by `added`).
//!
//! Off (every coefficient 0) it adds nothing; on, it stands beside the paper's normal drag
//! (μ_w, which a fit then drives towards 0 when this law describes the water better).
//! The engine's viscous (Stokes) term, −6πβr̄v, is left out: for water (β ≈ 10⁻⁶ m²/s) it is
//! five orders below the drag at the robot's speeds.

use super::added_mass::reactive_wrench;
use super::spec::{opt, p, Contribution, EffectDef};
use super::{gauss_legendre, Effect, FluidEnv, Wrench};
use crate::dynamics::body::Body;
use crate::dynamics::kinematics::LinkState;
use nalgebra::Vector2;
use std::f64::consts::PI;
use std::sync::OnceLock;

/// The library entry. `diagnose` estimates the blunt drag and the Kutta lift (the two that set
/// the balance of thrust and drag); the rest stay at the engine's defaults.
pub const DEF: EffectDef = EffectDef {
    name: "ellipsoid_fluid",
    description: "ellipsoid links' fluid forces: drag along the relative velocity with the projected area, angular drag, Kutta and Magnus lift, potential-flow added mass",
    source: "MuJoCo's ellipsoid fluid model (doc/computation/fluid.rst); Andersen, Pesavento & Wang, JFM 541 (2005); Lamb, Hydrodynamics §114",
    params: &[
        p("C_blunt", "-", 0.0, 10.0, 0.0, 0.5),
        p("C_kutta", "-", 0.0, 10.0, 0.0, 1.0),
        opt("C_slender", "-", 0.0, 10.0, 0.0, 0.25),
        opt("C_angular", "-", 0.0, 10.0, 0.0, 1.5),
        opt("C_magnus", "-", 0.0, 10.0, 0.0, 1.0),
        opt("added", "-", 0.0, 5.0, 0.0, 1.0),
    ],
    build: |v| {
        Contribution::Force(Box::new(EllipsoidFluid {
            c_blunt: v[0],
            c_kutta: v[1],
            c_slender: v[2],
            c_angular: v[3],
            c_magnus: v[4],
            added: v[5],
            masses: OnceLock::new(),
            shapes: OnceLock::new(),
        }))
    },
};

/// The planar ellipsoid fluid model on every link.
#[derive(Debug)]
pub struct EllipsoidFluid {
    /// Blunt drag coefficient [-] (on the projected area).
    pub c_blunt: f64,
    /// Kutta lift coefficient [-].
    pub c_kutta: f64,
    /// Slender drag coefficient [-] (on the area the projection lacks of the largest).
    pub c_slender: f64,
    /// Angular drag coefficient [-].
    pub c_angular: f64,
    /// Magnus lift coefficient [-].
    pub c_magnus: f64,
    /// Multiplier on the potential-flow added mass [-] (1: the ellipsoid's).
    pub added: f64,
    /// Each link's body-frame added mass, computed once per body (the κ integrals).
    masses: OnceLock<Vec<[f64; 3]>>,
    /// Each link's [`Shape`], computed once per body.
    shapes: OnceLock<Vec<Shape>>,
}

/// What the wrench of a link needs of its semi-axes r and of the coefficients that do not
/// multiply a velocity-dependent area, computed once per link rather than at every
/// right-hand side (practice run p1 with its measured joints: 5.2 ms a simulation with them
/// recomputed, 3.6 ms without; measured 2026-12-24).
#[derive(Debug, Clone, Copy)]
struct Shape {
    /// (r_y r_z)², (r_z r_x)²: A_v = π √((q_x² u_x² + q_y² u_y²)/(q_x u_x² + q_y u_y²)).
    q: [f64; 2],
    /// A_max = π r_max r_mid \[m²\].
    a_max: f64,
    /// The link's volume V \[m³\].
    vol: f64,
    /// n = (r_y r_z/r_x u_x, r_z r_x/r_y u_y): these two factors.
    n: [f64; 2],
    /// C_angular I_z + C_slender (I_max − I_z) \[m⁵\].
    angular: f64,
}

/// Semi-axes (along the axis, across, vertical) of link `k` \[m\].
pub fn semi_axes(body: &Body, k: usize) -> [f64; 3] {
    let l = &body.links[k];
    [l.half_length, 0.5 * l.width, 0.5 * l.height]
}

/// κ_i = ∫₀^∞ r_i r_j r_k / √((r_i²+λ)³(r_j²+λ)(r_k²+λ)) dλ (dimensionless; κ_x+κ_y+κ_z = 2).
/// Mapped to t ∈ [0, 1) by λ = s·t/(1−t)², s = r_x r_y + r_y r_z + r_z r_x, and integrated
/// by composite Gauss–Legendre (the integrand decays as λ^−5/2, so the mapped one is smooth).
pub fn kappa(r: [f64; 3], i: usize) -> f64 {
    let (j, k) = ((i + 1) % 3, (i + 2) % 3);
    let s = r[0] * r[1] + r[1] * r[2] + r[0] * r[2];
    let f = |lam: f64| {
        r[0] * r[1] * r[2]
            / ((r[i] * r[i] + lam).powi(3) * (r[j] * r[j] + lam) * (r[k] * r[k] + lam)).sqrt()
    };
    static NODES: OnceLock<(Vec<f64>, Vec<f64>)> = OnceLock::new();
    let (x, w) = NODES.get_or_init(|| gauss_legendre(16));
    let panels = 32;
    let mut sum = 0.0;
    for q in 0..panels {
        let (a, b) = (q as f64 / panels as f64, (q + 1) as f64 / panels as f64);
        for (xi, wi) in x.iter().zip(w) {
            let t = 0.5 * (a + b) + 0.5 * (b - a) * xi;
            let lam = s * t / ((1.0 - t) * (1.0 - t));
            let dlam = s * (1.0 + t) / (1.0 - t).powi(3);
            sum += wi * 0.5 * (b - a) * f(lam) * dlam;
        }
    }
    sum
}

/// Potential-flow added mass of an ellipsoid of semi-axes `r` moving in its (x, y) plane:
/// (along x, along y, rotation about z) [kg, kg, kg m²].
pub fn potential_added_mass(r: [f64; 3], rho: f64) -> [f64; 3] {
    let vol = 4.0 / 3.0 * PI * r[0] * r[1] * r[2];
    let kap = [kappa(r, 0), kappa(r, 1), kappa(r, 2)];
    let m = |i: usize| rho * vol * kap[i] / (2.0 - kap[i]);
    let (a, b) = (r[0] * r[0], r[1] * r[1]);
    let den = 2.0 * (a - b) + (a + b) * (kap[0] - kap[1]);
    // An ellipsoid round in the plane moves no fluid by turning.
    let iz = if (a - b).abs() <= 1e-12 * (a + b) || den == 0.0 {
        0.0
    } else {
        rho * vol / 5.0 * (a - b).powi(2) * (kap[1] - kap[0]) / den
    };
    [m(0), m(1), iz]
}

/// [`potential_added_mass`], remembered for the last few shapes: every simulation builds its
/// effects anew, and a fit simulates the same links thousands of times (the κ quadratures
/// were 7 % of a fit's simulation time). The values are the function's, bit for bit.
fn remembered_added_mass(r: [f64; 3], rho: f64) -> [f64; 3] {
    type Memo = Vec<([u64; 4], [f64; 3])>;
    static MEMO: std::sync::Mutex<Memo> = std::sync::Mutex::new(Vec::new());
    const KEEP: usize = 64;
    let key = [
        r[0].to_bits(),
        r[1].to_bits(),
        r[2].to_bits(),
        rho.to_bits(),
    ];
    let known = MEMO
        .lock()
        .ok()
        .and_then(|m| m.iter().find(|(k, _)| *k == key).map(|(_, v)| *v));
    if let Some(v) = known {
        return v;
    }
    let v = potential_added_mass(r, rho);
    if let Ok(mut m) = MEMO.lock() {
        if m.len() >= KEEP {
            m.remove(0);
        }
        m.push((key, v));
    }
    v
}

impl EllipsoidFluid {
    fn masses(&self, body: &Body, k: usize) -> [f64; 3] {
        if self.added == 0.0 {
            return [0.0; 3];
        }
        self.masses
            .get_or_init(|| {
                (0..body.n_links())
                    .map(|k| {
                        remembered_added_mass(semi_axes(body, k), body.fluid.density)
                            .map(|m| self.added * m)
                    })
                    .collect()
            })
            .get(k)
            .copied()
            .unwrap_or([0.0; 3])
    }

    /// A link's [`Shape`] for semi-axes `r`.
    fn shape(&self, r: [f64; 3]) -> Shape {
        let [rx, ry, rz] = r;
        let mut sorted = r;
        sorted.sort_by(f64::total_cmp);
        let moment = |i: usize, j: usize, k: usize| 8.0 * PI / 15.0 * r[i] * r[j].max(r[k]).powi(4);
        let (ix, iy, iz) = (moment(0, 1, 2), moment(1, 0, 2), moment(2, 0, 1));
        let i_max = ix.max(iy).max(iz);
        Shape {
            q: [(ry * rz).powi(2), (rz * rx).powi(2)],
            a_max: PI * sorted[2] * sorted[1],
            vol: 4.0 / 3.0 * PI * rx * ry * rz,
            n: [ry * rz / rx, rz * rx / ry],
            angular: self.c_angular * iz + self.c_slender * (i_max - iz),
        }
    }

    /// The drag, lift and angular-drag wrench on a link of semi-axes `r`, in the link's frame:
    /// (force along the axis, force along the normal, torque), for relative velocity (u_x, u_y)
    /// and rate ω.
    pub fn local_wrench(&self, r: [f64; 3], rho: f64, ux: f64, uy: f64, omega: f64) -> [f64; 3] {
        self.wrench_of(&self.shape(r), rho, ux, uy, omega)
    }

    /// [`EllipsoidFluid::local_wrench`] of a link of shape `sh`.
    fn wrench_of(&self, sh: &Shape, rho: f64, ux: f64, uy: f64, omega: f64) -> [f64; 3] {
        let (ux2, uy2) = (ux * ux, uy * uy);
        // |v| without `hypot`'s care for overflow: a link's speed is metres per second.
        let speed = (ux2 + uy2).sqrt();
        let mut f = Vector2::zeros();
        if speed > 0.0 {
            let [qx, qy] = sh.q;
            let num = qx * qx * ux2 + qy * qy * uy2;
            let den = qx * ux2 + qy * uy2;
            let a_v = PI * (num / den).sqrt();
            let cd = self.c_blunt * a_v + self.c_slender * (sh.a_max - a_v);
            f -= rho * cd * speed * Vector2::new(ux, uy);
            let n = Vector2::new(sh.n[0] * ux, sh.n[1] * uy);
            let nn = n.norm();
            if nn > 0.0 {
                let nh = n / nn;
                // (n̂ × v) is vertical: c ẑ; (c ẑ) × v = c (−u_y, u_x).
                let c = nh.x * uy - nh.y * ux;
                let cos = nh.dot(&Vector2::new(ux, uy)) / speed;
                f += self.c_kutta * rho * a_v * cos * c * Vector2::new(-uy, ux);
            }
        }
        f += self.c_magnus * rho * sh.vol * omega * Vector2::new(-uy, ux);
        [f.x, f.y, -rho * sh.angular * omega.abs() * omega]
    }

    /// Each link's [`Shape`], computed at the first call for `body`.
    fn shapes(&self, body: &Body) -> &[Shape] {
        self.shapes.get_or_init(|| {
            (0..body.n_links())
                .map(|k| self.shape(semi_axes(body, k)))
                .collect()
        })
    }
}

impl Effect for EllipsoidFluid {
    fn added_mass(&self, body: &Body, k: usize) -> [f64; 3] {
        self.masses(body, k)
    }
    fn add_wrenches(&self, body: &Body, env: &FluidEnv, links: &[LinkState], out: &mut [Wrench]) {
        let rho = body.fluid.density;
        let shapes = self.shapes(body);
        for ((k, s), sh) in links.iter().enumerate().zip(shapes) {
            let vr = s.vel - env.current;
            let [fx, fy, tau] =
                self.wrench_of(sh, rho, vr.dot(&s.axis), vr.dot(&s.normal), s.omega);
            let reactive = reactive_wrench(self.masses(body, k), s, env);
            out[k].force += s.axis * fx + s.normal * fy + reactive.force;
            out[k].torque += tau + reactive.torque;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(blunt: f64, kutta: f64, slender: f64, angular: f64, magnus: f64) -> EllipsoidFluid {
        EllipsoidFluid {
            c_blunt: blunt,
            c_kutta: kutta,
            c_slender: slender,
            c_angular: angular,
            c_magnus: magnus,
            added: 0.0,
            masses: OnceLock::new(),
            shapes: OnceLock::new(),
        }
    }

    /// A sphere: κ = 2/3 on every axis, so its added mass is half the displaced fluid's
    /// (the classical result) and turning it moves no fluid.
    /// The remembered added mass is the computed one bit for bit, for each of several shapes
    /// asked in turn and again (a memo keyed wrongly would hand one shape's mass to another).
    #[test]
    fn the_remembered_added_mass_is_the_computed_one() {
        let shapes = [[0.05, 0.02, 0.03], [0.06, 0.02, 0.03], [0.05, 0.03, 0.02]];
        for _ in 0..2 {
            for r in shapes {
                for rho in [1000.0, 998.0] {
                    let a = remembered_added_mass(r, rho);
                    let b = potential_added_mass(r, rho);
                    assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits), "{r:?} {rho}");
                }
            }
        }
        assert_ne!(
            remembered_added_mass(shapes[0], 1000.0),
            remembered_added_mass(shapes[1], 1000.0)
        );
    }

    /// A body's wrenches (each link's shape computed once) equal the wrench of each link from
    /// its semi-axes, for a body whose links differ.
    #[test]
    fn the_body_s_wrenches_are_each_link_s_own() {
        let mut body = Body::reel2();
        body.links[0].half_length *= 1.4;
        body.links[4].width *= 0.7;
        let fx = model(0.7, 1.1, 0.3, 1.2, 0.4);
        let env = FluidEnv {
            current: Vector2::new(0.01, -0.005),
        };
        let links: Vec<LinkState> = (0..body.n_links())
            .map(|k| {
                let a = 0.3 * k as f64 - 0.5;
                LinkState {
                    vel: Vector2::new(0.05 + 0.01 * k as f64, -0.02),
                    axis: Vector2::new(a.cos(), a.sin()),
                    normal: Vector2::new(-a.sin(), a.cos()),
                    omega: 0.4 - 0.2 * k as f64,
                    ..LinkState::default()
                }
            })
            .collect();
        let mut out = vec![Wrench::default(); body.n_links()];
        fx.add_wrenches(&body, &env, &links, &mut out);
        for (k, s) in links.iter().enumerate() {
            let vr = s.vel - env.current;
            let [fa, fn_, tau] = fx.local_wrench(
                semi_axes(&body, k),
                body.fluid.density,
                vr.dot(&s.axis),
                vr.dot(&s.normal),
                s.omega,
            );
            let reactive = reactive_wrench(fx.masses(&body, k), s, &env);
            let f = s.axis * fa + s.normal * fn_ + reactive.force;
            assert!((out[k].force - f).norm() < 1e-15, "link {k}");
            assert!(
                (out[k].torque - tau - reactive.torque).abs() < 1e-15,
                "link {k}"
            );
        }
    }

    #[test]
    fn sphere_added_mass_is_half_the_displaced_fluid() {
        let r = 0.03;
        for i in 0..3 {
            assert!(
                (kappa([r; 3], i) - 2.0 / 3.0).abs() < 1e-9,
                "{}",
                kappa([r; 3], i)
            );
        }
        let m = potential_added_mass([r; 3], 1000.0);
        let half = 0.5 * 1000.0 * 4.0 / 3.0 * PI * r * r * r;
        assert!((m[0] - half).abs() < 1e-9 * half && (m[1] - half).abs() < 1e-9 * half);
        assert_eq!(m[2], 0.0);
    }

    /// A prolate spheroid against Lamb's closed forms (§115): with eccentricity e,
    /// α₀ = 2(1−e²)/e³ (½ ln((1+e)/(1−e)) − e) along the axis, β₀ = 1/e² − (1−e²)/(2e³) ln((1+e)/(1−e))
    /// across; and κ_x + κ_y + κ_z = 2 for a general ellipsoid.
    #[test]
    fn kappa_matches_the_prolate_spheroid_and_sums_to_two() {
        let (a, b): (f64, f64) = (0.05, 0.02);
        let e: f64 = (1.0 - b * b / (a * a)).sqrt();
        let l = ((1.0 + e) / (1.0 - e)).ln();
        let alpha = 2.0 * (1.0 - e * e) / e.powi(3) * (0.5 * l - e);
        let beta = 1.0 / (e * e) - (1.0 - e * e) / (2.0 * e.powi(3)) * l;
        assert!(
            (kappa([a, b, b], 0) - alpha).abs() < 1e-8,
            "{} vs {alpha}",
            kappa([a, b, b], 0)
        );
        assert!((kappa([a, b, b], 1) - beta).abs() < 1e-8);
        let r = [0.05, 0.02, 0.03];
        let sum: f64 = (0..3).map(|i| kappa(r, i)).sum();
        assert!((sum - 2.0).abs() < 1e-8, "{sum}");
    }

    /// Drag dissipates (its power on the relative motion is never positive); both lifts are
    /// perpendicular to the relative velocity and do no work on it.
    #[test]
    fn drag_dissipates_and_lift_does_no_work() {
        let r = [0.05, 0.02, 0.03];
        let drag = model(0.5, 0.0, 0.25, 1.5, 0.0);
        let lift = model(0.0, 1.0, 0.0, 0.0, 1.0);
        for i in 0..200 {
            let a = i as f64 * 0.37;
            let (ux, uy, om) = (0.1 * a.cos(), 0.07 * (1.3 * a).sin(), 2.0 * (0.7 * a).sin());
            let [fx, fy, t] = drag.local_wrench(r, 1000.0, ux, uy, om);
            assert!(fx * ux + fy * uy <= 0.0 && t * om <= 0.0, "{ux} {uy} {om}");
            let [lx, ly, lt] = lift.local_wrench(r, 1000.0, ux, uy, om);
            let scale = (lx.hypot(ly) * ux.hypot(uy)).max(1e-300);
            assert!((lx * ux + ly * uy).abs() <= 1e-12 * scale && lt == 0.0);
        }
    }

    /// Blunt drag in the two principal directions: axial flow meets the ellipse π r_y r_z,
    /// lateral flow π r_x r_z; a lift needs an angle of attack (none along a principal axis).
    #[test]
    fn principal_directions_meet_their_cross_sections() {
        let r = [0.05, 0.02, 0.03];
        let m = model(1.0, 1.0, 0.0, 0.0, 0.0);
        let [fx, fy, _] = m.local_wrench(r, 1000.0, 0.1, 0.0, 0.0);
        assert!((fx + 1000.0 * PI * 0.02 * 0.03 * 0.01).abs() < 1e-12 && fy == 0.0);
        let [fx, fy, _] = m.local_wrench(r, 1000.0, 0.0, -0.1, 0.0);
        assert!((fy - 1000.0 * PI * 0.05 * 0.03 * 0.01).abs() < 1e-12 && fx.abs() < 1e-15);
    }
}
