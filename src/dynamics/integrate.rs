//! Time integration: fixed-step classical RK4 and adaptive Dormand–Prince 5(4) with its
//! 4th-order dense output (Hairer, Nørsett & Wanner, "Solving ODEs I", DOPRI5), both sampling
//! the solution at requested output times.

use super::error::DynError;

/// A first-order system y' = f(t, y).
pub trait System {
    fn dim(&self) -> usize;
    fn rhs(&mut self, t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), DynError>;
    /// The first time after `t` where the right-hand side is not smooth (it stays continuous):
    /// DOPRI5 ends a step there. An error estimate built on a smooth right-hand side says
    /// little about a step that straddles such a point (the steps then follow where the
    /// points fall, not the tolerance, and the solution's error changes by jumps as the
    /// points move with a parameter).
    fn next_break(&self, _t: f64) -> Option<f64> {
        None
    }
}

/// Which integrator, with its settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Method {
    /// Classical RK4 with fixed step `dt` \[s\] (output times must be multiples of it for exact
    /// sampling; otherwise the last step before a sample is shortened to land on it).
    Rk4 { dt: f64 },
    /// Dormand–Prince 5(4), error per step ≤ atol + rtol·|y| (RMS norm).
    Dopri5 { rtol: f64, atol: f64, max_step: f64 },
}

impl Default for Method {
    fn default() -> Self {
        Method::Dopri5 {
            rtol: 1e-8,
            atol: 1e-10,
            max_step: 0.1,
        }
    }
}

/// Statistics of one integration.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    pub steps: usize,
    pub rejected: usize,
    pub rhs_evals: usize,
}

/// The accepted step sizes of an adaptive integration, to take again without error control.
///
/// Finite differences of a simulation with respect to a parameter are smooth only when the
/// perturbed run takes the same steps as the base run (an adaptive controller that picks other
/// steps adds noise of the order of its tolerance, divided by the perturbation): the base run
/// records its steps, the perturbed runs replay them ("internal numerical differentiation",
/// Bock 1981).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepPlan {
    pub steps: Vec<f64>,
}

/// What an integration does with a [`StepPlan`].
#[derive(Debug)]
pub enum Plan<'a> {
    /// Adaptive steps, not kept.
    Adaptive,
    /// Adaptive steps, recorded here.
    Record(&'a mut StepPlan),
    /// Exactly these steps (DOPRI5 only; ignored by RK4).
    Replay(&'a StepPlan),
}

/// Integrate from (t0, y0) and call `sample(t, y)` at every time of `times` (ascending, ≥ t0).
pub fn integrate<S: System>(
    sys: &mut S,
    t0: f64,
    y0: &[f64],
    times: &[f64],
    method: Method,
    sample: impl FnMut(f64, &[f64]),
) -> Result<Stats, DynError> {
    integrate_planned(sys, t0, y0, times, method, Plan::Adaptive, sample)
}

/// [`integrate`], recording or replaying the adaptive steps.
pub fn integrate_planned<S: System>(
    sys: &mut S,
    t0: f64,
    y0: &[f64],
    times: &[f64],
    method: Method,
    plan: Plan,
    mut sample: impl FnMut(f64, &[f64]),
) -> Result<Stats, DynError> {
    match method {
        Method::Rk4 { dt } => rk4(sys, t0, y0, times, dt, &mut sample),
        Method::Dopri5 {
            rtol,
            atol,
            max_step,
        } => dopri5(sys, t0, y0, times, rtol, atol, max_step, plan, &mut sample),
    }
}

fn rk4<S: System>(
    sys: &mut S,
    t0: f64,
    y0: &[f64],
    times: &[f64],
    dt: f64,
    sample: &mut impl FnMut(f64, &[f64]),
) -> Result<Stats, DynError> {
    let n = sys.dim();
    let mut y = y0.to_vec();
    let (mut k1, mut k2, mut k3, mut k4, mut tmp) = (
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
    );
    let mut t = t0;
    let mut stats = Stats::default();
    for &target in times {
        while target - t > 1e-12 * dt.max(1.0) {
            // Steps of dt; the last one before the sample is shortened to land on it.
            let h = if target - t < dt * (1.0 + 1e-9) {
                target - t
            } else {
                dt
            };
            sys.rhs(t, &y, &mut k1)?;
            for i in 0..n {
                tmp[i] = y[i] + 0.5 * h * k1[i];
            }
            sys.rhs(t + 0.5 * h, &tmp, &mut k2)?;
            for i in 0..n {
                tmp[i] = y[i] + 0.5 * h * k2[i];
            }
            sys.rhs(t + 0.5 * h, &tmp, &mut k3)?;
            for i in 0..n {
                tmp[i] = y[i] + h * k3[i];
            }
            sys.rhs(t + h, &tmp, &mut k4)?;
            for i in 0..n {
                y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
            t += h;
            stats.steps += 1;
            if stats.steps > crate::limits::MAX_STEPS {
                return Err(DynError::StepBudget {
                    time: t,
                    limit: crate::limits::MAX_STEPS,
                });
            }
            stats.rhs_evals += 4;
        }
        sample(target, &y);
    }
    Ok(stats)
}

// Dormand–Prince 5(4) tableau.
const C2: f64 = 1.0 / 5.0;
const C3: f64 = 3.0 / 10.0;
const C4: f64 = 4.0 / 5.0;
const C5: f64 = 8.0 / 9.0;
const A21: f64 = 1.0 / 5.0;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
const A71: f64 = 35.0 / 384.0;
const A73: f64 = 500.0 / 1113.0;
const A74: f64 = 125.0 / 192.0;
const A75: f64 = -2187.0 / 6784.0;
const A76: f64 = 11.0 / 84.0;
// Error estimate: 5th-order minus embedded 4th-order weights.
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;
// Dense output.
const D1: f64 = -12715105075.0 / 11282082432.0;
const D3: f64 = 87487479700.0 / 32700410799.0;
const D4: f64 = -10690763975.0 / 1880347072.0;
const D5: f64 = 701980252875.0 / 199316789632.0;
const D6: f64 = -1453857185.0 / 822651844.0;
const D7: f64 = 69997945.0 / 29380423.0;

#[allow(clippy::too_many_arguments)]
fn dopri5<S: System>(
    sys: &mut S,
    t0: f64,
    y0: &[f64],
    times: &[f64],
    rtol: f64,
    atol: f64,
    max_step: f64,
    mut plan: Plan,
    sample: &mut impl FnMut(f64, &[f64]),
) -> Result<Stats, DynError> {
    let n = sys.dim();
    let mut stats = Stats::default();
    let mut replay = match &plan {
        Plan::Replay(p) => Some(p.steps.iter()),
        _ => None,
    };
    if let Plan::Record(p) = &mut plan {
        p.steps.clear();
    }
    let t_end = match times.last() {
        Some(&t) => t,
        None => return Ok(stats),
    };
    let mut y = y0.to_vec();
    let mut k = vec![vec![0.0; n]; 7];
    let mut tmp = vec![0.0; n];
    let mut y1 = vec![0.0; n];
    let mut err = vec![0.0; n];
    let mut r = vec![vec![0.0; n]; 5];
    let mut out = vec![0.0; n];
    let mut t = t0;
    let mut next = 0;
    while next < times.len() && times[next] <= t0 {
        sample(times[next], &y);
        next += 1;
    }
    sys.rhs(t, &y, &mut k[0])?;
    stats.rhs_evals += 1;
    // Initial step: a cautious guess from the scale of y and y' (Hairer's simple variant).
    let (mut d0, mut d1) = (0.0f64, 0.0f64);
    for i in 0..n {
        let sc = atol + rtol * y[i].abs();
        d0 += (y[i] / sc).powi(2);
        d1 += (k[0][i] / sc).powi(2);
    }
    let (d0, d1) = ((d0 / n as f64).sqrt(), (d1 / n as f64).sqrt());
    let mut h = if d0 < 1e-5 || d1 < 1e-5 {
        1e-6
    } else {
        0.01 * d0 / d1
    };
    h = h.min(max_step).min(t_end - t).max(1e-10);
    let mut reject_run = 0;
    // Replay: the plan's step ends (times), to which the breaks are added.
    let mut plan_end = t0;
    let mut in_plan = false;
    while t < t_end && next < times.len() {
        if stats.steps + stats.rejected > crate::limits::MAX_STEPS {
            return Err(DynError::StepBudget {
                time: t,
                limit: crate::limits::MAX_STEPS,
            });
        }
        if let Some(it) = replay.as_mut() {
            if !in_plan || plan_end <= t + 1e-12 * t.abs().max(1.0) {
                match it.next() {
                    Some(&hp) => {
                        plan_end += hp;
                        in_plan = true;
                    }
                    // The plan ran out (it came from a shorter run): adaptive from here.
                    None => replay = None,
                }
            }
            if replay.is_some() {
                h = plan_end - t;
            }
        }
        // The controller's step, kept when this one is shortened to end at a break.
        let h_free = h;
        if let Some(b) = sys.next_break(t) {
            if b > t && t + h > b {
                h = b - t;
            }
        }
        if t + h > t_end {
            h = t_end - t;
        }
        let stage = |tmp: &mut Vec<f64>, k: &Vec<Vec<f64>>, y: &[f64], coef: &[(usize, f64)]| {
            for i in 0..n {
                let mut s = 0.0;
                for &(j, a) in coef {
                    s += a * k[j][i];
                }
                tmp[i] = y[i] + h * s;
            }
        };
        stage(&mut tmp, &k, &y, &[(0, A21)]);
        let (head, tail) = k.split_at_mut(1);
        sys.rhs(t + C2 * h, &tmp, &mut tail[0])?;
        let _ = head;
        stage(&mut tmp, &k, &y, &[(0, A31), (1, A32)]);
        sys.rhs(t + C3 * h, &tmp, &mut k[2])?;
        stage(&mut tmp, &k, &y, &[(0, A41), (1, A42), (2, A43)]);
        sys.rhs(t + C4 * h, &tmp, &mut k[3])?;
        stage(&mut tmp, &k, &y, &[(0, A51), (1, A52), (2, A53), (3, A54)]);
        sys.rhs(t + C5 * h, &tmp, &mut k[4])?;
        stage(
            &mut tmp,
            &k,
            &y,
            &[(0, A61), (1, A62), (2, A63), (3, A64), (4, A65)],
        );
        sys.rhs(t + h, &tmp, &mut k[5])?;
        stage(
            &mut y1,
            &k,
            &y,
            &[(0, A71), (2, A73), (3, A74), (4, A75), (5, A76)],
        );
        sys.rhs(t + h, &y1, &mut k[6])?;
        stats.rhs_evals += 6;
        let mut e2 = 0.0;
        for i in 0..n {
            err[i] = h
                * (E1 * k[0][i]
                    + E3 * k[2][i]
                    + E4 * k[3][i]
                    + E5 * k[4][i]
                    + E6 * k[5][i]
                    + E7 * k[6][i]);
            let sc = atol + rtol * y[i].abs().max(y1[i].abs());
            e2 += (err[i] / sc).powi(2);
        }
        let mut e = (e2 / n as f64).sqrt();
        if replay.is_some() && e.is_finite() {
            e = 0.0_f64.max(e.min(1.0)); // the plan's step is taken whatever the estimate
        }
        if !e.is_finite() {
            h *= 0.25;
            reject_run += 1;
            stats.rejected += 1;
            if reject_run > 60 || h < 1e-14 {
                return Err(DynError::StepUnderflow {
                    time: t,
                    step: h,
                    rejections: reject_run,
                });
            }
            continue;
        }
        if e <= 1.0 {
            // Accepted: dense-output coefficients, then every sample inside (t, t+h].
            for i in 0..n {
                let ydiff = y1[i] - y[i];
                let bspl = h * k[0][i] - ydiff;
                r[0][i] = y[i];
                r[1][i] = ydiff;
                r[2][i] = bspl;
                r[3][i] = ydiff - h * k[6][i] - bspl;
                r[4][i] = h
                    * (D1 * k[0][i]
                        + D3 * k[2][i]
                        + D4 * k[3][i]
                        + D5 * k[4][i]
                        + D6 * k[5][i]
                        + D7 * k[6][i]);
            }
            if let Plan::Record(p) = &mut plan {
                p.steps.push(h);
            }
            let t_new = t + h;
            while next < times.len() && times[next] <= t_new + 1e-12 * t_new.abs().max(1.0) {
                let th = ((times[next] - t) / h).clamp(0.0, 1.0);
                let th1 = 1.0 - th;
                for i in 0..n {
                    out[i] =
                        r[0][i] + th * (r[1][i] + th1 * (r[2][i] + th * (r[3][i] + th1 * r[4][i])));
                }
                sample(times[next], &out);
                next += 1;
            }
            t = t_new;
            y.copy_from_slice(&y1);
            let (a, b) = k.split_at_mut(6);
            a[0].copy_from_slice(&b[0]); // FSAL
            stats.steps += 1;
            reject_run = 0;
            let fac = if e == 0.0 {
                5.0
            } else {
                (0.9 * e.powf(-0.2)).clamp(0.2, 5.0)
            };
            // A step shortened to a break says nothing against the controller's own.
            h = if h < h_free {
                (h * fac).max(h_free.min(h * 5.0))
            } else {
                h * fac
            }
            .min(max_step);
            if in_plan && plan_end > t + 1e-12 * t.abs().max(1.0) {
                // Still inside the plan's step (a break cut it): its remainder next.
                h = plan_end - t;
            }
        } else {
            stats.rejected += 1;
            reject_run += 1;
            h *= (0.9 * e.powf(-0.2)).clamp(0.2, 1.0);
            if reject_run > 60 || h < 1e-14 * t.abs().max(1.0) {
                return Err(DynError::StepUnderflow {
                    time: t,
                    step: h,
                    rejections: reject_run,
                });
            }
        }
    }
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Harmonic oscillator y'' = −y.
    struct Osc;
    impl System for Osc {
        fn dim(&self) -> usize {
            2
        }
        fn rhs(&mut self, _t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), DynError> {
            dy[0] = y[1];
            dy[1] = -y[0];
            Ok(())
        }
    }

    #[test]
    fn dopri5_dense_output_meets_tolerance() {
        let times: Vec<f64> = (0..=200).map(|i| i as f64 * 0.05).collect();
        let mut worst: f64 = 0.0;
        integrate(
            &mut Osc,
            0.0,
            &[1.0, 0.0],
            &times,
            Method::Dopri5 {
                rtol: 1e-9,
                atol: 1e-12,
                max_step: 1.0,
            },
            |t, y| worst = worst.max((y[0] - t.cos()).abs()),
        )
        .unwrap();
        assert!(worst < 1e-7, "{worst}");
    }

    /// y′ = |t − b| (a kink in the right-hand side's time derivative at b): y is piecewise
    /// quadratic, which DOPRI5 integrates exactly on either side, so every error comes from
    /// the step that straddles b.
    struct Kink {
        b: f64,
        report: bool,
    }
    impl System for Kink {
        fn dim(&self) -> usize {
            1
        }
        fn rhs(&mut self, t: f64, _y: &[f64], dy: &mut [f64]) -> Result<(), DynError> {
            dy[0] = (t - self.b).abs();
            Ok(())
        }
        fn next_break(&self, t: f64) -> Option<f64> {
            (self.report && t < self.b).then_some(self.b)
        }
    }

    fn kink_exact(b: f64, t: f64) -> f64 {
        let f = |x: f64| (x - b) * (x - b).abs() / 2.0;
        f(t) - f(0.0)
    }

    #[test]
    fn dopri5_ends_a_step_at_a_break_and_a_replay_keeps_the_moved_break() {
        let method = Method::Dopri5 {
            rtol: 1e-6,
            atol: 1e-9,
            max_step: 1.0,
        };
        let solve = |b: f64, report: bool, plan: Plan| {
            let mut y = f64::NAN;
            let stats = integrate_planned(
                &mut Kink { b, report },
                0.0,
                &[0.0],
                &[3.0],
                method,
                plan,
                |_, v| y = v[0],
            )
            .unwrap();
            ((y - kink_exact(b, 3.0)).abs(), stats)
        };
        let ends = |p: &StepPlan| {
            p.steps
                .iter()
                .scan(0.0, |t, h| {
                    *t += h;
                    Some(*t)
                })
                .collect::<Vec<f64>>()
        };
        // Not told: the step across the kink costs accuracy (what the first version did).
        let (blind, _) = solve(1.234567, false, Plan::Adaptive);
        assert!(blind > 1e-9, "{blind}");
        // Told: a step ends at b, and the result is exact to rounding.
        let mut plan = StepPlan::default();
        let (err, _) = solve(1.234567, true, Plan::Record(&mut plan));
        assert!(err < 1e-12, "{err}");
        assert!(ends(&plan).iter().any(|t| (t - 1.234567).abs() < 1e-12));
        // Replaying those steps on a system whose break moved: the replay cuts its step at
        // the new break as well, and stays exact (straddling it would cost as much as `blind`).
        {
            let mut y = f64::NAN;
            integrate_planned(
                &mut Kink {
                    b: 1.3,
                    report: true,
                },
                0.0,
                &[0.0],
                &[3.0],
                method,
                Plan::Replay(&plan),
                |_, v| y = v[0],
            )
            .unwrap();
            assert!((y - kink_exact(1.3, 3.0)).abs() < 1e-12, "{y}");
        }
    }

    #[test]
    fn rk4_is_fourth_order_on_the_oscillator() {
        let run = |dt: f64| {
            let mut v = 0.0;
            integrate(
                &mut Osc,
                0.0,
                &[1.0, 0.0],
                &[5.0],
                Method::Rk4 { dt },
                |_, y| v = (y[0] - 5f64.cos()).abs(),
            )
            .unwrap();
            v
        };
        let ratio = run(0.02) / run(0.01);
        assert!((ratio - 16.0).abs() < 1.0, "{ratio}");
    }
}
