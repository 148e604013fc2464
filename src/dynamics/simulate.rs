//! A whole simulation: initial state, integration, and the sampled output (observed silhouette
//! pose, middle-link pose, joint angles).

use super::body::Body;
use super::effects::EffectSet;
use super::eom::Dynamics;
use super::error::DynError;
use super::gait::Gait;
use super::integrate::{integrate_planned, Method, Plan, Stats, System};

use super::observe::observe;

impl System for Dynamics<'_> {
    fn dim(&self) -> usize {
        self.state_len()
    }
    fn next_break(&self, t: f64) -> Option<f64> {
        self.gait.next_break(t)
    }
    fn rhs(&mut self, t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), DynError> {
        self.evaluate_state(t, y);
        let acc = self
            .reduced_accel()
            .filter(|a| a.iter().all(|v| v.is_finite()));
        match acc {
            Some(a) => {
                dy[..3].copy_from_slice(&y[3..6]);
                dy[3] = a.x;
                dy[4] = a.y;
                dy[5] = a.z;
                Ok(())
            }
            None => {
                let (link, quantity) = self
                    .non_finite_link()
                    .unwrap_or((self.body.middle() + 1, "acceleration"));
                Err(DynError::NonFinite {
                    time: t,
                    link,
                    quantity,
                })
            }
        }
    }
}

/// Where the simulation starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Start {
    /// The middle link's pose g(0) = (x, y, θ).
    Middle([f64; 3]),
    /// The observed silhouette pose (centroid, axis towards the head) at t = 0: the middle
    /// link is placed so that the simulated camera would see exactly this.
    Observed([f64; 3]),
}

/// Settings of one simulation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// Simulated time \[s\].
    pub duration: f64,
    /// Output samples per second \[Hz\].
    pub rate: f64,
    pub method: Method,
    pub start: Start,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            duration: 20.0,
            rate: 100.0,
            method: Method::default(),
            start: Start::Middle([0.0; 3]),
        }
    }
}

/// One output sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Time \[s\].
    pub t: f64,
    /// Observed pose: silhouette centroid \[m\] and axis towards the head \[rad\].
    pub obs: [f64; 3],
    /// Middle link pose g [m, m, rad].
    pub mid: [f64; 3],
    /// Middle link velocity ġ [m/s, m/s, rad/s].
    pub mid_rate: [f64; 3],
    /// Joint angles φ_1..φ_{N−1} \[rad\].
    pub phi: Vec<f64>,
}

/// The result of a simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct SimResult {
    pub samples: Vec<Sample>,
    pub stats: Stats,
}

/// The output times 0, 1/rate, … up to and including `duration` (within rounding).
pub fn sample_times(duration: f64, rate: f64) -> Vec<f64> {
    let n = (duration * rate + 1e-9).floor() as usize;
    (0..=n).map(|i| i as f64 / rate).collect()
}

/// Rigid transform composition a ∘ b of planar poses.
fn compose(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    let (s, c) = a[2].sin_cos();
    [
        a[0] + c * b[0] - s * b[1],
        a[1] + s * b[0] + c * b[1],
        a[2] + b[2],
    ]
}

fn inverse(a: [f64; 3]) -> [f64; 3] {
    let (s, c) = a[2].sin_cos();
    [-(c * a[0] + s * a[1]), s * a[0] - c * a[1], -a[2]]
}

/// Simulate `gait` on `body` under `effects`. The body starts at rest in still water: with the
/// zero total momentum that its initial shape rate allows.
pub fn simulate(
    body: &Body,
    effects: &EffectSet,
    gait: &Gait,
    cfg: &SimConfig,
) -> Result<SimResult, DynError> {
    if !(cfg.duration > 0.0 && cfg.duration.is_finite()) {
        return Err(DynError::Gait(format!(
            "duration must be > 0 s, got {}",
            cfg.duration
        )));
    }
    if !(cfg.rate > 0.0 && cfg.rate.is_finite()) {
        return Err(DynError::Gait(format!(
            "rate must be > 0 Hz, got {}",
            cfg.rate
        )));
    }
    use crate::limits::{MAX_DURATION_S, MAX_RATE_HZ, MAX_SAMPLES};
    if cfg.duration > MAX_DURATION_S {
        return Err(DynError::Limit(format!(
            "duration {} s is longer than the {MAX_DURATION_S} s one simulation may run",
            cfg.duration
        )));
    }
    if cfg.rate > MAX_RATE_HZ {
        return Err(DynError::Limit(format!(
            "rate {} Hz is above the {MAX_RATE_HZ} Hz a simulation may sample",
            cfg.rate
        )));
    }
    if cfg.duration * cfg.rate > MAX_SAMPLES as f64 {
        return Err(DynError::Limit(format!(
            "{} s at {} Hz is {:.0} samples, more than the {MAX_SAMPLES} one simulation may write; lower the rate or the duration",
            cfg.duration,
            cfg.rate,
            cfg.duration * cfg.rate
        )));
    }
    let times = sample_times(cfg.duration, cfg.rate);
    simulate_at(body, effects, gait, cfg.method, cfg.start, &times)
}

/// Simulate and sample at the given times (ascending, ≥ 0; simulation time 0 is the start).
pub fn simulate_at(
    body: &Body,
    effects: &EffectSet,
    gait: &Gait,
    method: Method,
    start: Start,
    times: &[f64],
) -> Result<SimResult, DynError> {
    simulate_planned(body, effects, gait, method, start, times, Plan::Adaptive)
}

/// [`simulate_at`], recording or replaying the integrator's steps (see [`super::StepPlan`]).
pub fn simulate_planned(
    body: &Body,
    effects: &EffectSet,
    gait: &Gait,
    method: Method,
    start: Start,
    times: &[f64],
    plan: Plan,
) -> Result<SimResult, DynError> {
    if times.iter().any(|t| !t.is_finite() || *t < 0.0) || times.windows(2).any(|w| w[1] < w[0]) {
        return Err(DynError::Gait(
            "sample times must be finite, ≥ 0 s and ascending".into(),
        ));
    }
    check_request(body, gait, method, start, times)?;
    let mut dynamics = Dynamics::new(body, effects, gait)?;
    let g0 = match start {
        Start::Middle(g) => g,
        Start::Observed(target) => {
            // Observed pose of the body with g = identity, then g = target ∘ local⁻¹.
            dynamics.evaluate(0.0, [0.0; 3], [0.0; 3]);
            let (local, _) = observe(body, &dynamics.links, None).ok_or(DynError::NonFinite {
                time: 0.0,
                link: body.middle() + 1,
                quantity: "shape (the gait's joint angles at t = 0)",
            })?;
            compose(target, inverse(local))
        }
    };
    let y0 = dynamics.initial_state(g0).ok_or(DynError::NonFinite {
        time: 0.0,
        link: body.middle() + 1,
        quantity: "mass matrix",
    })?;
    let mut raw: Vec<(f64, Vec<f64>)> = Vec::with_capacity(times.len());
    let stats = integrate_planned(&mut dynamics, 0.0, &y0, times, method, plan, |t, y| {
        raw.push((t, y.to_vec()));
    })?;
    // Observation at the samples (outside the integrator: cheap, and only where asked).
    let mut samples = Vec::with_capacity(raw.len());
    let mut prev = None;
    for (t, y) in raw {
        if y.iter().any(|v| !v.is_finite()) {
            return Err(DynError::NonFinite {
                time: t,
                link: body.middle() + 1,
                quantity: "state",
            });
        }
        dynamics.evaluate_state(t, &y);
        let (obs, _) =
            observe(body, &dynamics.links, prev.or(Some(y[2]))).ok_or(DynError::NonFinite {
                time: t,
                link: body.middle() + 1,
                quantity: "silhouette",
            })?;
        prev = Some(obs[2]);
        samples.push(Sample {
            t,
            obs,
            mid: [y[0], y[1], y[2]],
            mid_rate: [y[3], y[4], y[5]],
            phi: dynamics.shape.phi.clone(),
        });
    }
    Ok(SimResult { samples, stats })
}

/// Everything a simulation is asked, checked before any allocation or step: the body's size,
/// the gait's values, the integrator's settings and step count, the start pose and the
/// sample times (bounds in `crate::limits`).
fn check_request(
    body: &Body,
    gait: &Gait,
    method: Method,
    start: Start,
    times: &[f64],
) -> Result<(), DynError> {
    use crate::limits::{
        positive, MAX_DURATION_S, MAX_LINKS, MAX_POSITION_M, MAX_SAMPLES, MAX_STEPS, MIN_DT_S,
    };
    let lim = DynError::Limit;
    if body.n_links() > MAX_LINKS {
        return Err(lim(format!(
            "{} links: a body may have at most {MAX_LINKS}",
            body.n_links()
        )));
    }
    if times.len() > MAX_SAMPLES + 1 {
        return Err(lim(format!(
            "{} sample times: one simulation may write at most {MAX_SAMPLES}",
            times.len()
        )));
    }
    let end = times.last().copied().unwrap_or(0.0);
    if end > MAX_DURATION_S {
        return Err(lim(format!(
            "the simulation would run to {end} s, longer than the {MAX_DURATION_S} s one simulation may run"
        )));
    }
    gait.validate()?;
    let pose = match start {
        Start::Middle(g) | Start::Observed(g) => g,
    };
    for (v, name) in pose.iter().zip(["x0", "y0", "theta0"]) {
        if !v.is_finite() || v.abs() > MAX_POSITION_M {
            return Err(lim(format!(
                "start pose {name} = {v}: must be a finite number within ±{MAX_POSITION_M}"
            )));
        }
    }
    match method {
        Method::Rk4 { dt } => {
            positive("rk4 step dt [s]", dt, 1.0)?;
            if dt < MIN_DT_S {
                return Err(lim(format!(
                    "rk4 step dt = {dt} s is below the smallest allowed, {MIN_DT_S} s"
                )));
            }
            if end / dt > MAX_STEPS as f64 {
                return Err(lim(format!(
                    "rk4 with dt = {dt} s over {end} s takes {:.0} steps, more than the {MAX_STEPS} one simulation may take; use a larger --dt or dopri5",
                    end / dt
                )));
            }
        }
        Method::Dopri5 {
            rtol,
            atol,
            max_step,
        } => {
            if !(rtol.is_finite() && (1e-14..1.0).contains(&rtol)) {
                return Err(lim(format!(
                    "dopri5 relative tolerance rtol = {rtol}: must lie in [1e-14, 1)"
                )));
            }
            positive("dopri5 absolute tolerance atol", atol, 1.0)?;
            positive("dopri5 largest step [s]", max_step, MAX_DURATION_S)?;
        }
    }
    Ok(())
}
