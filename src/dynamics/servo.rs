//! The servos' response to their commands, solved apart from the body (`../shared/PHYSICS.md`
//! §4, servo speed limit). A position servo turns the commanded angle c(t) into the actual one
//! φ(t) through a rate limit and, optionally, a first-order lag τ ([`ServoLimit`]):
//!
//!   φ̇ = clamp((c − φ)/τ, −rate, rate)            (τ > 0: a lag, rate-limited)
//!   φ̇ = clamp(ċ + (c − φ)/τ_s, −rate, rate)      (τ = 0: a pure slew-rate limiter)
//!
//! with τ_s = [`SLEW_PULL_BACK_S`]. The shape is prescribed (the servos impose their angle
//! whatever the water does), so this ODE does not involve the body's state: it is integrated
//! on its own, per joint, on a fixed grid of 0.625 ms from the servo's steady error for the
//! gait at t = 0 (the body starts with the gait's shape rate too) — classical RK4, or for
//! a lag shorter than four grid steps the lag's exact step for a command linear over the step
//! with the increment clamped to ±rate·h (stable however short the lag: τ → 0 gives φ → c;
//! read as the lag's steady error τċ − τ²c̈ itself while the rate limit does not bind and
//! the grid is on that error: after a saturation the joint first closes its gap at the limit) —
//! and the body's integrator reads the servo's error e = c − φ between grid points from the
//! cubic Hermite interpolant of e and ė, and φ̇, φ̈ from the servo's law there (φ̈ = 0 while
//! saturated, so the rate never exceeds the limit). The body's equations are then free of a
//! stiff lag in the integrator's state, and a lag's are as smooth as without a servo (their
//! steps can be replayed for finite differences); where a rate limit saturates, φ̈ jumps.
//!
//! Invariant: the grid only grows (times are asked in any order: an adaptive integrator's
//! rejected steps go back); the values at a grid point never change once computed, so a
//! simulation is a deterministic function of its parameters; with the limit removed
//! (rate → ∞, τ → 0) the actual angles tend to the commands continuously.

use super::effects::{ServoLimit, SLEW_PULL_BACK_S};
use super::gait::{Gait, JointState};

/// The grid step \[s\], the same for every servo so that a finite difference in τ or the rate
/// sees the response change, not the grid.
pub const GRID_STEP_S: f64 = 0.005 / 8.0;

/// The actual joint angles under a servo limit, computed as far as they were asked. The grid
/// holds the servo's error e = c − φ (the command minus the actual angle) and ė: small and
/// smooth (about τċ for a lag, exactly 0 while a slew limiter does not bind), so what the
/// interpolation misses of it is small against τ, and the law's division by τ does not turn
/// it into a ripple the body's integrator would have to resolve.
#[derive(Debug, Clone)]
pub struct ServoTrack {
    limit: ServoLimit,
    h: f64,
    n: usize,
    /// e at the grid times k·h, joints of one time together \[rad\].
    e: Vec<f64>,
    /// ė there \[rad/s\].
    de: Vec<f64>,
    /// The command at the last grid time (the next step's start), at a step's middle, and at
    /// an asked time.
    cmd: JointState,
    mid: JointState,
    at: JointState,
    /// Scratch for one step (no allocation per grid step): the start, the stage, the RK4
    /// slopes k1…k4.
    work: [Vec<f64>; 6],
}

/// The servo's law for one joint: the command `c` (angle, rate, acceleration) and the error
/// e = c − φ give (φ̇, φ̈) \[rad/s, rad/s²\], with `de` the error's rate ė = ċ − φ̇ when `de`
/// is to be computed from φ̇ (None) or given.
fn law(limit: &ServoLimit, c: [f64; 3], e: f64, de: Option<f64>) -> (f64, f64) {
    let u = if limit.tau > 0.0 {
        e / limit.tau
    } else {
        c[1] + e / SLEW_PULL_BACK_S
    };
    if u.abs() > limit.rate {
        return (limit.rate * u.signum(), 0.0);
    }
    let de = de.unwrap_or(c[1] - u);
    let du = if limit.tau > 0.0 {
        de / limit.tau
    } else {
        c[2] + de / SLEW_PULL_BACK_S
    };
    (u, du)
}

impl ServoTrack {
    /// The servos of `n_joints` joints at t = 0 as if they had been following the gait (as the
    /// body starts with the gait's shape rate): a lag's error at its steady value for the
    /// command's local rate and acceleration, e = τċ − τ²c̈ (clamped to what the rate limit
    /// allows), a slew limiter's 0 — so that a short lag does not start with an impulse that
    /// a lag of 0 does not have.
    pub fn new(limit: ServoLimit, gait: &Gait, n_joints: usize) -> ServoTrack {
        let mut cmd = JointState::zeros(n_joints);
        gait.eval(0.0, &mut cmd);
        let tau = limit.tau.max(0.0);
        let e: Vec<f64> = (0..n_joints)
            .map(|j| {
                let e = tau * cmd.dphi[j] - tau * tau * cmd.ddphi[j];
                // φ̇ = e/τ may not exceed the rate.
                e.clamp(-limit.rate * tau, limit.rate * tau)
            })
            .collect();
        let mut de = vec![0.0; n_joints];
        rates(&limit, &cmd, &e, &mut de);
        ServoTrack {
            limit,
            h: GRID_STEP_S,
            n: n_joints,
            e,
            de,
            cmd,
            mid: JointState::zeros(n_joints),
            at: JointState::zeros(n_joints),
            work: std::array::from_fn(|_| vec![0.0; n_joints]),
        }
    }

    fn points(&self) -> usize {
        self.e.len() / self.n
    }

    /// Whether the lag is so short that the grid steps by the lag's exact solution (RK4 would
    /// be unstable): under four grid steps.
    fn short_lag(&self) -> bool {
        self.limit.tau > 0.0 && self.limit.tau < 4.0 * self.h
    }

    /// One step from the last grid point.
    fn advance(&mut self, gait: &Gait) {
        let n = self.n;
        let k = self.points() - 1;
        let (t, h) = (k as f64 * self.h, self.h);
        let [mut y0, mut y, mut k1, mut k2, mut k3, mut k4] = std::mem::take(&mut self.work);
        y0.copy_from_slice(&self.e[k * n..]);
        if self.short_lag() {
            // ė + e/τ = ċ with ċ linear over the step: exact; then the rate limit on φ's
            // increment.
            let tau = self.limit.tau;
            // The command at the step's start, kept in `mid` (unused by this branch).
            std::mem::swap(&mut self.cmd, &mut self.mid);
            let c0 = &self.mid;
            gait.eval(t + h, &mut self.cmd);
            let x = (-h / tau).exp();
            let max = self.limit.rate * h;
            for j in 0..n {
                let (g0, g1) = (c0.dphi[j], (self.cmd.dphi[j] - c0.dphi[j]) / h);
                let e =
                    tau * (g0 + g1 * h) - tau * tau * g1 + (y0[j] - tau * g0 + tau * tau * g1) * x;
                let dphi = (self.cmd.phi[j] - e) - (c0.phi[j] - y0[j]);
                y[j] = self.cmd.phi[j] - (c0.phi[j] - y0[j]) - dphi.clamp(-max, max);
            }
        } else {
            k1.copy_from_slice(&self.de[k * n..]);
            gait.eval(t + 0.5 * h, &mut self.mid);
            for j in 0..n {
                y[j] = y0[j] + 0.5 * h * k1[j];
            }
            rates(&self.limit, &self.mid, &y, &mut k2);
            for j in 0..n {
                y[j] = y0[j] + 0.5 * h * k2[j];
            }
            rates(&self.limit, &self.mid, &y, &mut k3);
            gait.eval(t + h, &mut self.cmd);
            for j in 0..n {
                y[j] = y0[j] + h * k3[j];
            }
            rates(&self.limit, &self.cmd, &y, &mut k4);
            for j in 0..n {
                y[j] = y0[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
            }
        }
        // The new point's ė (k1 is free again).
        rates(&self.limit, &self.cmd, &y, &mut k1);
        self.e.extend_from_slice(&y);
        self.de.extend_from_slice(&k1);
        self.work = [y0, y, k1, k2, k3, k4];
    }

    /// The actual joint state at `t` ≥ 0 \[s\] into `shape`.
    pub fn eval(&mut self, gait: &Gait, t: f64, shape: &mut JointState) {
        let t = t.max(0.0);
        let k = (t / self.h).floor() as usize;
        while self.points() < k + 2 {
            self.advance(gait);
        }
        let (n, h) = (self.n, self.h);
        let s = (t - k as f64 * h) / h;
        // Cubic Hermite basis on [0, 1] and its derivative in s.
        let b = [
            (1.0 + 2.0 * s) * (1.0 - s) * (1.0 - s),
            s * (1.0 - s) * (1.0 - s),
            s * s * (3.0 - 2.0 * s),
            s * s * (s - 1.0),
        ];
        let db = [
            6.0 * s * s - 6.0 * s,
            3.0 * s * s - 4.0 * s + 1.0,
            -6.0 * s * s + 6.0 * s,
            3.0 * s * s - 2.0 * s,
        ];
        // A short lag's command jerk c⃛, by a central difference of c̈ over a quarter step.
        let jerk: Option<Vec<f64>> = self.short_lag().then(|| {
            let d = 0.25 * h;
            gait.eval(t + d, &mut self.at);
            let up = self.at.ddphi.clone();
            gait.eval((t - d).max(0.0), &mut self.at);
            let span = t + d - (t - d).max(0.0);
            up.iter()
                .zip(&self.at.ddphi)
                .map(|(a, b)| (a - b) / span)
                .collect()
        });
        gait.eval(t, &mut self.at);
        for j in 0..n {
            let v = [
                self.e[k * n + j],
                h * self.de[k * n + j],
                self.e[(k + 1) * n + j],
                h * self.de[(k + 1) * n + j],
            ];
            let dot = |w: &[f64; 4]| w.iter().zip(&v).map(|(a, b)| a * b).sum::<f64>();
            let c = [self.at.phi[j], self.at.dphi[j], self.at.ddphi[j]];
            let e = dot(&b);
            if let Some(jerk) = jerk.as_ref() {
                // A lag under four grid steps, started at its steady error, stays on it to
                // O(τ³ c⃛) (under 0.1 µrad): φ = c − τċ + τ²c̈, its rate and acceleration
                // the exact derivatives but for τ²c⁗ — without the grid's ripple, while the
                // rate is within the limit and the grid is on that steady error (to 10⁻³ of
                // the error at the limit, τ·rate): after a saturation the joint closes its
                // gap at the limit first, and is read from the grid until it has.
                let tau = self.limit.tau;
                let dphi = c[1] - tau * c[2] + tau * tau * jerk[j];
                let steady = tau * c[1] - tau * tau * c[2];
                if dphi.abs() <= self.limit.rate
                    && (e - steady).abs() <= 1e-3 * tau * self.limit.rate
                {
                    shape.phi[j] = c[0] - tau * c[1] + tau * tau * c[2];
                    shape.dphi[j] = dphi;
                    shape.ddphi[j] = c[2] - tau * jerk[j];
                    continue;
                }
            }
            shape.phi[j] = c[0] - e;
            // Rates from the servo's law at the interpolated error (never above the limit),
            // with ė from the interpolant.
            let (dphi, ddphi) = law(&self.limit, c, e, Some(dot(&db) / h));
            shape.dphi[j] = dphi;
            shape.ddphi[j] = ddphi;
        }
    }
}

/// ė = ċ − φ̇ per joint for the command `cmd` and the errors `e`.
fn rates(limit: &ServoLimit, cmd: &JointState, e: &[f64], out: &mut [f64]) {
    for (j, (o, e)) in out.iter_mut().zip(e).enumerate() {
        let c = [cmd.phi[j], cmd.dphi[j], cmd.ddphi[j]];
        *o = c[1] - law(limit, c, *e, None).0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::gait::{GaitKind, Wave};

    fn forward() -> Gait {
        Gait::Wave(Wave::named(
            GaitKind::Forward,
            GaitKind::Forward.paper_params(),
            4,
        ))
    }

    /// The actual angles at `times` (asked in order).
    fn angles(limit: ServoLimit, times: impl Iterator<Item = f64>) -> Vec<JointState> {
        let g = forward();
        let mut track = ServoTrack::new(limit, &g, 4);
        times
            .map(|t| {
                let mut s = JointState::zeros(4);
                track.eval(&g, t, &mut s);
                s
            })
            .collect()
    }

    /// A pure lag (no saturation) on c = A sin(ωt + δ), started at its steady error for the
    /// local rate and acceleration: the exact response is the steady sinusoid plus what is left
    /// of the start-up transient, decaying as e^{−t/τ}; for a long lag (RK4) and a
    /// short one (the exact step), and the interpolated rate is the derivative of the angle.
    #[test]
    fn a_pure_lag_matches_its_closed_form() {
        let g = forward();
        let p = GaitKind::Forward.paper_params();
        let mut c = JointState::zeros(4);
        g.eval(0.0, &mut c);
        let deltas: Vec<f64> = (0..4)
            .map(|j| (c.phi[j] / p.amplitude).atan2(c.dphi[j] / (p.amplitude * p.omega)))
            .collect();
        for (tau, tol) in [(0.05, 1e-7), (0.0015, 1e-6), (1e-5, 1e-6)] {
            let exact = |t: f64, delta: f64| {
                let (a, w) = (p.amplitude, p.omega);
                let q = 1.0 + (w * tau).powi(2);
                let steady =
                    |t: f64| a / q * ((w * t + delta).sin() - w * tau * (w * t + delta).cos());
                // φ(0) = c − (τċ − τ²c̈) at t = 0.
                let (sd, cd) = delta.sin_cos();
                let phi0 = a * sd - tau * a * w * cd - tau * tau * a * w * w * sd;
                let c0 = phi0 - steady(0.0);
                steady(t) + c0 * (-t / tau).exp()
            };
            let limit = ServoLimit {
                rate: f64::INFINITY,
                tau,
            };
            let times: Vec<f64> = (0..3000).map(|k| k as f64 * 0.00517).collect();
            let got = angles(limit, times.iter().copied());
            let mut worst: f64 = 0.0;
            for (t, s) in times.iter().zip(&got) {
                for (j, d) in deltas.iter().enumerate() {
                    worst = worst.max((s.phi[j] - exact(*t, *d)).abs());
                }
            }
            assert!(worst < tol, "τ = {tau} s: worst {worst} rad");
            // φ̇ against a central difference of φ.
            let e = 1e-6;
            let at = |t: f64| angles(limit, [t - e, t, t + e].into_iter());
            let s = at(7.3);
            let fd = (s[2].phi[0] - s[0].phi[0]) / (2.0 * e);
            assert!(
                (fd - s[1].dphi[0]).abs() < 1e-4,
                "τ = {tau}: {fd} vs {}",
                s[1].dphi[0]
            );
        }
    }

    /// The limit removed, the model without it: a rate limit far above what the gait asks
    /// follows the commands exactly (no lag), and a lag tending to 0 tends to them.
    #[test]
    fn without_its_limit_a_servo_follows_its_commands() {
        let g = forward();
        let times: Vec<f64> = (0..2000).map(|k| k as f64 * 0.0101).collect();
        let worst = |limit: ServoLimit| {
            let got = angles(limit, times.iter().copied());
            let mut c = JointState::zeros(4);
            times
                .iter()
                .zip(&got)
                .flat_map(|(t, s)| {
                    g.eval(*t, &mut c);
                    s.phi
                        .iter()
                        .zip(&c.phi)
                        .map(|(a, b)| (a - b).abs())
                        .collect::<Vec<_>>()
                })
                .fold(0.0, f64::max)
        };
        let fast = worst(ServoLimit {
            rate: 999.0,
            tau: 0.0,
        });
        assert!(fast < 1e-9, "{fast}");
        let (a, b) = (
            worst(ServoLimit {
                rate: f64::INFINITY,
                tau: 1e-3,
            }),
            worst(ServoLimit {
                rate: f64::INFINITY,
                tau: 1e-5,
            }),
        );
        // The lag's error is about A ω τ.
        assert!(a < 2e-3 && b < 2e-5 && b < a / 50.0, "{a} → {b}");
    }

    /// A lag read from its steady error (under four grid steps) and one integrated on the
    /// grid agree where the two meet.
    #[test]
    fn a_lag_is_continuous_across_its_two_readings() {
        let times: Vec<f64> = (0..500).map(|k| 0.5 + k as f64 * 0.0137).collect();
        let at = |tau: f64| {
            angles(
                ServoLimit {
                    rate: f64::INFINITY,
                    tau,
                },
                times.iter().copied(),
            )
        };
        let edge = 4.0 * GRID_STEP_S;
        let (a, b) = (at(edge * (1.0 - 1e-9)), at(edge));
        let worst = a
            .iter()
            .zip(&b)
            .flat_map(|(x, y)| x.phi.iter().zip(&y.phi).map(|(p, q)| (p - q).abs()))
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "{worst}");
    }

    /// With the slew limit binding: |φ̇| never above the rate, and the result converges to a
    /// fine reference, to under 10 µrad at the default grid (measured 3.1 → 2.4 µrad from
    /// 1.25 to 0.625 ms: the clamp's kinks, not RK4's order, set the error; 0.0001°, far under
    /// any posture's noise).
    #[test]
    fn a_slew_limit_holds_and_converges() {
        let g = forward();
        let limit = ServoLimit {
            rate: 1.0,
            tau: 0.0,
        };
        let overshoot = std::cell::Cell::new(0.0f64);
        let run = |h: f64| {
            let mut t = ServoTrack::new(limit, &g, 4);
            t.h = h;
            let mut s = JointState::zeros(4);
            overshoot.set(0.0);
            (0..2000)
                .map(|k| {
                    t.eval(&g, k as f64 * 0.003, &mut s);
                    let o = s.dphi.iter().fold(0.0f64, |m, d| m.max(d.abs() - 1.0));
                    overshoot.set(overshoot.get().max(o));
                    s.phi.clone()
                })
                .collect::<Vec<_>>()
        };
        let reference = run(0.005 / 256.0);
        let err = |h: f64| {
            run(h)
                .iter()
                .zip(&reference)
                .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
                .fold(0.0, f64::max)
        };
        let (e1, e2) = (err(2.0 * GRID_STEP_S), err(GRID_STEP_S));
        assert!(overshoot.get() <= 1e-12, "{}", overshoot.get());
        assert!(e2 < e1, "{e1} → {e2}");
        assert!(e2 < 1e-5, "{e2}");
    }

    /// A lag under a binding rate limit tends to the pure slew limiter as τ → 0, through the
    /// long lag's grid and the short lag's exact step alike: after saturating, a short lag
    /// closes its gap at the limit, as the limiter does, and does not snap back to its command.
    #[test]
    fn a_short_lag_under_a_binding_limit_tends_to_the_slew_limiter() {
        let rate = 0.785;
        let times: Vec<f64> = (0..4000).map(|k| k as f64 * 0.00493).collect();
        let limiter = angles(ServoLimit { rate, tau: 0.0 }, times.iter().copied());
        let gap = |tau: f64| {
            angles(ServoLimit { rate, tau }, times.iter().copied())
                .iter()
                .zip(&limiter)
                .flat_map(|(a, b)| a.phi.iter().zip(&b.phi).map(|(x, y)| (x - y).abs()))
                .fold(0.0, f64::max)
        };
        // Both laws saturate: the gait asks more than the limit, by far.
        let saturated = limiter
            .iter()
            .filter(|s| s.dphi.iter().any(|d| (d.abs() - rate).abs() < 1e-12))
            .count();
        assert!(saturated > 400, "{saturated}");
        // The difference is the lag's steady error τċ and the limiter's pull-back (5 ms) after
        // a saturation: O((τ + 5 ms)·|ċ|), a few mrad, never the saturation's gap (0.1 rad).
        let gaps: Vec<(f64, f64)> = [0.02, 0.004, 0.002, 0.0005, 1e-5]
            .iter()
            .map(|&t| (t, gap(t)))
            .collect();
        for &(tau, g) in &gaps {
            assert!(
                g < 3.0 * (tau + SLEW_PULL_BACK_S) * rate,
                "τ = {tau}: gap {g} rad ({gaps:?})"
            );
        }
    }

    /// Asked in any order, the same values (the grid only grows).
    #[test]
    fn values_do_not_depend_on_the_order_of_the_questions() {
        let g = forward();
        let limit = ServoLimit {
            rate: 0.8,
            tau: 0.01,
        };
        let mut s = JointState::zeros(4);
        let mut a = ServoTrack::new(limit, &g, 4);
        a.eval(&g, 3.0, &mut s);
        a.eval(&g, 1.234, &mut s);
        let late = s.clone();
        let mut b = ServoTrack::new(limit, &g, 4);
        b.eval(&g, 1.234, &mut s);
        assert_eq!(late, s);
    }
}
