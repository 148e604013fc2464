//! The paper's fluid force (PHYSICS.md §3): drag perpendicular to each link,
//! F⊥ = −μ_w sgn(v⊥) (v⊥)², with no drag along the link.
//!
//! Three evaluations: lumped at the link centre (the paper), distributed along the link with
//! Gauss–Legendre quadrature (which also gives a torque, since v⊥ varies along a rotating
//! link), and the paper's linear approximation F = −μ v⊥ (eq. 2), where μ is the
//! least-squares fit of μ_w v|v| over [−v_max, v_max]: μ = ¾ μ_w v_max.

use super::{Effect, FluidEnv, Wrench};
use crate::dynamics::body::{Body, DragMode};
use crate::dynamics::kinematics::LinkState;

/// Normal drag on every link, with per-link coefficients taken from the body.
#[derive(Debug, Clone)]
pub struct PerpendicularDrag {
    pub mode: DragMode,
    /// Quadratic coefficient per link [kg/m].
    pub mu_w: Vec<f64>,
    /// Half-lengths \[m\] (for the quadrature).
    half_lengths: Vec<f64>,
    /// Linear coefficient per link [kg/s] (used by `DragMode::Linear`).
    pub mu_linear: Vec<f64>,
    nodes: Vec<f64>,
    weights: Vec<f64>,
}

impl PerpendicularDrag {
    pub fn from_body(body: &Body) -> PerpendicularDrag {
        let mu_w: Vec<f64> = (0..body.n_links()).map(|k| body.link_mu_w(k)).collect();
        let mu_linear = mu_w
            .iter()
            .map(|m| linear_mu(*m, body.fluid.linear_speed_range))
            .collect();
        let (nodes, weights) = gauss_legendre(body.fluid.quadrature_points);
        PerpendicularDrag {
            mode: body.fluid.drag,
            mu_w,
            half_lengths: body.links.iter().map(|l| l.half_length).collect(),
            mu_linear,
            nodes,
            weights,
        }
    }
}

/// Least-squares linear coefficient of the law μ_w v|v| over [−v_max, v_max]:
/// argmin_μ ∫ (μ_w v|v| − μ v)² dv = μ_w ∫|v|³ / ∫v² = ¾ μ_w v_max.
pub fn linear_mu(mu_w: f64, v_max: f64) -> f64 {
    0.75 * mu_w * v_max
}

impl Effect for PerpendicularDrag {
    fn add_wrenches(&self, _body: &Body, env: &FluidEnv, links: &[LinkState], out: &mut [Wrench]) {
        for (k, s) in links.iter().enumerate() {
            let v_perp = (s.vel - env.current).dot(&s.normal);
            match self.mode {
                DragMode::Lumped => {
                    out[k].force -= self.mu_w[k] * v_perp * v_perp.abs() * s.normal;
                }
                DragMode::Linear => {
                    out[k].force -= self.mu_linear[k] * v_perp * s.normal;
                }
                DragMode::Distributed => {
                    // Force per unit length −(μ_w/2d) u|u| with u(s) = v⊥ + ω s, s ∈ [−d, d].
                    let d = self.half_lengths[k];
                    let per_length = self.mu_w[k] / (2.0 * d);
                    let (mut f, mut tau) = (0.0, 0.0);
                    for (xi, w) in self.nodes.iter().zip(&self.weights) {
                        let sp = d * xi;
                        let u = v_perp + s.omega * sp;
                        let df = -per_length * u * u.abs() * w * d;
                        f += df;
                        tau += sp * df;
                    }
                    out[k].force += f * s.normal;
                    out[k].torque += tau;
                }
            }
        }
    }
}

/// Gauss–Legendre nodes and weights on [−1, 1] (Newton iteration on P_n).
pub fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut x = vec![0.0; n];
    let mut w = vec![0.0; n];
    for i in 0..n {
        let mut z = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            // P_n(z) and its derivative by the three-term recurrence.
            let (mut p0, mut p1) = (1.0, z);
            if n == 1 {
                p1 = z;
                p0 = 1.0;
            } else {
                for j in 2..=n {
                    let p2 = ((2 * j - 1) as f64 * z * p1 - (j - 1) as f64 * p0) / j as f64;
                    p0 = p1;
                    p1 = p2;
                }
            }
            dp = n as f64 * (z * p1 - p0) / (z * z - 1.0);
            let dz = p1 / dp;
            z -= dz;
            if dz.abs() < 1e-15 {
                break;
            }
        }
        x[i] = z;
        w[i] = 2.0 / ((1.0 - z * z) * dp * dp);
    }
    (x, w)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        for n in 1..=10 {
            let (x, w) = gauss_legendre(n);
            for p in 0..(2 * n) {
                let q: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(p as i32)).sum();
                let exact = if p % 2 == 1 {
                    0.0
                } else {
                    2.0 / (p as f64 + 1.0)
                };
                assert!((q - exact).abs() < 1e-13, "n={n} p={p}: {q} vs {exact}");
            }
        }
    }

    /// Distributed drag of link 0 for normal speed `a` and rate `omega` with `n` points.
    fn distributed(a: f64, omega: f64, n: usize) -> (Wrench, f64, f64) {
        let mut body = Body::reel2();
        body.fluid.drag = DragMode::Distributed;
        body.fluid.quadrature_points = n;
        let drag = PerpendicularDrag::from_body(&body);
        let s = LinkState {
            vel: Vector2::new(0.0, a),
            omega,
            normal: Vector2::new(0.0, 1.0),
            axis: Vector2::new(1.0, 0.0),
            ..Default::default()
        };
        let mut out = vec![Wrench::default(); 1];
        drag.add_wrenches(&body, &FluidEnv::default(), &[s], &mut out);
        (out[0], drag.mu_w[0], body.links[0].half_length)
    }

    /// Independent check of the distributed drag: the closed forms ∫u|u| du = u²|u|/3 and
    /// ∫u²|u| du = u³|u|/4 give the exact force and torque for u = a + ωs. Without a sign
    /// change along the link the integrand is a polynomial and Gauss–Legendre is exact; with
    /// one it is only C¹ and the quadrature converges algebraically.
    #[test]
    fn distributed_drag_matches_closed_form() {
        let exact = |a: f64, omega: f64, mu: f64, d: f64| {
            let f1 = |u: f64| u * u * u.abs() / 3.0;
            let f2 = |u: f64| u * u * u * u.abs() / 4.0;
            let (u0, u1) = (a - omega * d, a + omega * d);
            let force = -(mu / (2.0 * d)) * (f1(u1) - f1(u0)) / omega;
            let torque =
                -(mu / (2.0 * d)) * ((f2(u1) - f2(u0)) - a * (f1(u1) - f1(u0))) / (omega * omega);
            (force, torque)
        };
        for (a, omega) in [(0.2, 0.9), (-0.1, -2.0), (-0.2, 0.5)] {
            let (w, mu, d) = distributed(a, omega, 2);
            let (f, t) = exact(a, omega, mu, d);
            assert!((w.force.y - f).abs() < 1e-12 * f.abs(), "{a},{omega}");
            assert!((w.torque - t).abs() < 1e-12 * t.abs(), "{a},{omega}");
        }
        for (a, omega) in [(0.03, 0.9), (0.01, -2.0), (0.0, 1.3)] {
            let mut last = f64::INFINITY;
            for n in [4, 8, 16, 32] {
                let (w, mu, d) = distributed(a, omega, n);
                let (f, t) = exact(a, omega, mu, d);
                let scale = mu * (a.abs() + omega.abs() * d).powi(2);
                let err = ((w.force.y - f).abs() + (w.torque - t).abs() / d) / scale;
                assert!(
                    err < 0.7 * last || err < 1e-12,
                    "{a},{omega},{n}: {err} after {last}"
                );
                last = err;
            }
            assert!(last < 1e-4, "{a},{omega}: {last}");
        }
    }

    #[test]
    fn linear_mu_is_the_least_squares_fit() {
        // Discrete least squares on a fine grid approaches ¾ μ_w v_max.
        let (mu_w, vmax) = (2.5, 0.1);
        let (mut num, mut den) = (0.0, 0.0);
        for i in -5000..=5000 {
            let v = vmax * i as f64 / 5000.0;
            num += mu_w * v * v.abs() * v;
            den += v * v;
        }
        assert!((num / den - linear_mu(mu_w, vmax)).abs() < 1e-4);
    }
}
