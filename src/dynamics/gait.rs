//! Prescribed joint angles: the paper's travelling-wave family (eq. 7), its five named gaits,
//! and gaits replayed from a CSV of commanded angles.
//!
//! Every gait is a function t ↦ (φ, φ̇, φ̈) for the N−1 joints, head to tail. The five named
//! gaits are instances of the general family φ_i = ε sin(ωt + A(i) φ_s) + B(i) φ_offs
//! (PHYSICS.md §5, joints i = 1..N−1).

use super::error::DynError;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// The named gaits of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GaitKind {
    Forward,
    Backward,
    Circular,
    TurnInPlace,
    Sideways,
}

impl GaitKind {
    pub const ALL: [GaitKind; 5] = [
        GaitKind::Forward,
        GaitKind::Backward,
        GaitKind::Circular,
        GaitKind::TurnInPlace,
        GaitKind::Sideways,
    ];
    pub fn name(self) -> &'static str {
        match self {
            GaitKind::Forward => "forward",
            GaitKind::Backward => "backward",
            GaitKind::Circular => "circular",
            GaitKind::TurnInPlace => "turn_in_place",
            GaitKind::Sideways => "sideways",
        }
    }
    pub fn parse(s: &str) -> Result<GaitKind, DynError> {
        GaitKind::ALL
            .into_iter()
            .find(|g| g.name() == s)
            .ok_or_else(|| DynError::UnknownGait {
                name: s.to_string(),
                known: GaitKind::ALL.map(|g| g.name()).to_vec(),
            })
    }
    /// The paper's parameter values for this gait (§4): A = π/6, ω = π rad/s, φ_s = π/3 for the
    /// travelling waves and π/2 for the two-wave gaits, φ_offs = π/12; 20 s runs, circular 40 s.
    pub fn paper_params(self) -> WaveParams {
        let two_wave = matches!(self, GaitKind::TurnInPlace | GaitKind::Sideways);
        WaveParams {
            amplitude: PI / 6.0,
            omega: PI,
            phase: if two_wave { PI / 2.0 } else { PI / 3.0 },
            offset: match self {
                GaitKind::Forward | GaitKind::Backward => 0.0,
                _ => PI / 12.0,
            },
            duration: if self == GaitKind::Circular {
                40.0
            } else {
                20.0
            },
            time_offset: 0.0,
        }
    }
}

/// Parameters of a travelling-wave gait. Angles in rad, ω in rad/s, times in s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WaveParams {
    /// ε, the joint amplitude \[rad\].
    pub amplitude: f64,
    /// ω [rad/s].
    pub omega: f64,
    /// φ_s, the phase shift between neighbouring joints \[rad\].
    pub phase: f64,
    /// φ_offs, the steering offset \[rad\].
    pub offset: f64,
    /// Run length \[s\].
    pub duration: f64,
    /// Gait time at simulation time 0 \[s\]: φ(t) uses t + time_offset (a phase shift of the run).
    pub time_offset: f64,
}

/// A gait of the general family (7): per-joint coefficients A(i) and B(i).
#[derive(Debug, Clone, PartialEq)]
pub struct Wave {
    pub params: WaveParams,
    /// A(i) and B(i), head to tail.
    a: Vec<f64>,
    b: Vec<f64>,
    /// (sin, cos) of A(i)·φ_s for φ_s = `turn_phase`: `eval` takes ωt + A(i)φ_s by the
    /// angle-addition formula, one `sin_cos` a call instead of one a joint (the servo track's
    /// fine grid evaluates the gait some 3000 times a simulated second).
    turn: Vec<[f64; 2]>,
    turn_phase: f64,
}

impl Wave {
    /// The named gait on `n_joints` joints.
    pub fn named(kind: GaitKind, params: WaveParams, n_joints: usize) -> Wave {
        let h = n_joints as f64 / 2.0;
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for i in 1..=n_joints {
            let fi = i as f64;
            let first_half = fi <= h;
            // Two waves running outwards from the middle: phase −(h − i) on the head half,
            // −(i − 1 − h) on the tail half (PHYSICS.md §5).
            let outward = if first_half {
                -(h - fi)
            } else {
                -(fi - 1.0 - h)
            };
            let (ai, bi) = match kind {
                GaitKind::Forward => (-fi, 0.0),
                GaitKind::Backward => (fi, 0.0),
                GaitKind::Circular => (-fi, 1.0),
                GaitKind::TurnInPlace => (outward, if first_half { -1.0 } else { 1.0 }),
                GaitKind::Sideways => (outward, 1.0),
            };
            a.push(ai);
            b.push(bi);
        }
        let turn = a
            .iter()
            .map(|ai: &f64| {
                let (sn, cs) = (ai * params.phase).sin_cos();
                [sn, cs]
            })
            .collect();
        Wave {
            params,
            turn_phase: params.phase,
            a,
            b,
            turn,
        }
    }

    fn eval(&self, t: f64, out: &mut JointState) {
        let p = &self.params;
        let tt = t + p.time_offset;
        // `params` is public: a phase changed since `named` is taken joint by joint.
        let turned = p.phase.to_bits() == self.turn_phase.to_bits();
        let (s0, c0) = (p.omega * tt).sin_cos();
        for i in 0..self.a.len() {
            let (s, c) = if turned {
                let [sa, ca] = self.turn[i];
                (s0 * ca + c0 * sa, c0 * ca - s0 * sa)
            } else {
                (p.omega * tt + self.a[i] * p.phase).sin_cos()
            };
            out.phi[i] = p.amplitude * s + self.b[i] * p.offset;
            out.dphi[i] = p.amplitude * p.omega * c;
            out.ddphi[i] = -p.amplitude * p.omega * p.omega * s;
        }
    }
}

/// Joint angles and their first two time derivatives, head to tail [rad, rad/s, rad/s²].
#[derive(Debug, Clone, PartialEq)]
pub struct JointState {
    pub phi: Vec<f64>,
    pub dphi: Vec<f64>,
    pub ddphi: Vec<f64>,
}

impl JointState {
    pub fn zeros(n: usize) -> JointState {
        JointState {
            phi: vec![0.0; n],
            dphi: vec![0.0; n],
            ddphi: vec![0.0; n],
        }
    }
}

/// A gait: wave or replayed commands. Mirroring flips every angle's sign.
#[derive(Debug, Clone, PartialEq)]
pub enum Gait {
    Wave(Wave),
    Replay(Replay),
}

impl WaveParams {
    /// Every value finite and within what a swimming robot's gait can be (bounds in
    /// `crate::limits`); the message names the value as a run file's `[gait]` key.
    pub fn validate(&self) -> Result<(), DynError> {
        use crate::limits::*;
        let checks = [
            in_range(
                "amplitude [rad]",
                self.amplitude,
                -MAX_AMPLITUDE_RAD,
                MAX_AMPLITUDE_RAD,
            ),
            in_range(
                "omega [rad/s]",
                self.omega,
                -MAX_OMEGA_RAD_S,
                MAX_OMEGA_RAD_S,
            ),
            in_range(
                "phase [rad]",
                self.phase,
                -MAX_ANGLE_PARAM_RAD,
                MAX_ANGLE_PARAM_RAD,
            ),
            in_range(
                "offset [rad]",
                self.offset,
                -MAX_ANGLE_PARAM_RAD,
                MAX_ANGLE_PARAM_RAD,
            ),
            positive("duration [s]", self.duration, MAX_DURATION_S),
            in_range("time offset [s]", self.time_offset, -1e6, 1e6),
        ];
        for c in checks {
            c.map_err(DynError::GaitValue)?;
        }
        Ok(())
    }
}

impl Gait {
    /// The gait's values are within bounds (a replay is checked when it is read).
    pub fn validate(&self) -> Result<(), DynError> {
        match self {
            Gait::Wave(w) => w.params.validate(),
            Gait::Replay(_) => Ok(()),
        }
    }

    pub fn n_joints(&self) -> usize {
        match self {
            Gait::Wave(w) => w.a.len(),
            Gait::Replay(r) => r.splines.len(),
        }
    }
    pub fn duration(&self) -> f64 {
        match self {
            Gait::Wave(w) => w.params.duration,
            Gait::Replay(r) => r.t_end() - r.t0(),
        }
    }
    /// (φ, φ̇, φ̈) at time t.
    pub fn eval(&self, t: f64, out: &mut JointState) {
        match self {
            Gait::Wave(w) => w.eval(t, out),
            Gait::Replay(r) => r.eval(t, out),
        }
    }
    /// The first time after `t` \[s, simulation time\] where the commanded angles are not
    /// smooth (a replay's knot, where φ⃛ jumps, or the end of its stop beyond the log): the
    /// integrator ends a step there rather than straddling it. A wave gait has none.
    pub fn next_break(&self, t: f64) -> Option<f64> {
        match self {
            Gait::Wave(_) => None,
            Gait::Replay(r) => r.next_break(t),
        }
    }
    /// The mirror image φ → −φ.
    pub fn mirrored(&self) -> Gait {
        match self {
            Gait::Wave(w) => {
                let mut m = w.clone();
                m.params.amplitude = -m.params.amplitude;
                m.params.offset = -m.params.offset;
                Gait::Wave(m)
            }
            Gait::Replay(r) => Gait::Replay(Replay::new(
                r.splines.iter().map(|s| s.scaled(-1.0)).collect(),
                &r.source,
                r.time_offset,
            )),
        }
    }
    /// The same gait started `dt` seconds later in its own time (a phase shift of the run).
    pub fn shifted(&self, dt: f64) -> Gait {
        match self {
            Gait::Wave(w) => {
                let mut m = w.clone();
                m.params.time_offset += dt;
                Gait::Wave(m)
            }
            Gait::Replay(r) => {
                let mut m = r.clone();
                m.time_offset += dt;
                Gait::Replay(m)
            }
        }
    }
    /// The gait's period \[s\] (2π/ω; for a replay, its commands' dominant period, else its
    /// duration).
    pub fn period(&self) -> f64 {
        match self {
            Gait::Wave(w) if w.params.omega.abs() > 0.0 => {
                std::f64::consts::TAU / w.params.omega.abs()
            }
            Gait::Replay(r) => r.dominant_period().unwrap_or_else(|| self.duration()),
            _ => self.duration(),
        }
    }
}

/// Commanded joint angles replayed through natural cubic splines (C², so φ̈ is continuous).
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    splines: Vec<Spline>,
    source: PathBuf,
    /// Command time at simulation time 0, after the first row's time \[s\].
    time_offset: f64,
    /// The interior knots where φ⃛ jumps ([`significant_breaks`]), then the log's last
    /// time (command time, increasing).
    breaks: Vec<f64>,
}

/// A knot is a break of a replay when φ⃛ jumps there, on some joint, by more than this share
/// of that joint's RMS φ⃛ over the log. A log sampled from a smooth command jumps by about
/// 2π/(samples a period)·√2 of it (7 % for a 1.2 s period at 100 Hz): its knots are no
/// breaks, and the integrator's own error control takes steps across them (tested:
/// `a_dense_command_log_is_integrated_across_its_knots`); a corner of the command, or a
/// log of a few samples a period, is one.
pub const BREAK_JUMP: f64 = 0.25;

/// The interior knots of `splines` (which share their knots) where φ⃛ jumps by more than
/// [`BREAK_JUMP`] of its RMS on some joint, then the last knot.
fn significant_breaks(splines: &[Spline]) -> Vec<f64> {
    let Some(first) = splines.first() else {
        return Vec::new();
    };
    let knots = &first.t;
    let mut out = Vec::new();
    let rms: Vec<f64> = splines
        .iter()
        .map(|s| {
            let n = s.poly.len().max(1) as f64;
            (s.poly.iter().map(|c| (6.0 * c[3]).powi(2)).sum::<f64>() / n).sqrt()
        })
        .collect();
    for i in 1..knots.len().saturating_sub(1) {
        let jumps = splines.iter().zip(&rms).any(|(s, &r)| {
            s.poly.len() == knots.len() - 1
                && (6.0 * (s.poly[i][3] - s.poly[i - 1][3])).abs() > BREAK_JUMP * r
        });
        if jumps {
            out.push(knots[i]);
        }
    }
    out.extend(knots.last());
    out
}

impl Replay {
    fn new(splines: Vec<Spline>, source: &Path, time_offset: f64) -> Replay {
        Replay {
            breaks: significant_breaks(&splines),
            splines,
            source: source.to_path_buf(),
            time_offset,
        }
    }

    /// The command log this replay was read from.
    pub fn source(&self) -> &Path {
        &self.source
    }
    pub fn t0(&self) -> f64 {
        self.splines[0].t[0]
    }
    pub fn t_end(&self) -> f64 {
        *self.splines[0].t.last().unwrap_or(&0.0)
    }

    /// The commands' dominant period \[s\]: the mean interval between upward crossings of its
    /// mean by the first joint's command (a replayed wave gait repeats at 2π/ω, not at the
    /// log's length). `None` with fewer than two crossings.
    pub fn dominant_period(&self) -> Option<f64> {
        let s = &self.splines[0];
        let mean = s.y.iter().sum::<f64>() / s.y.len().max(1) as f64;
        let mut ups = Vec::new();
        for i in 1..s.y.len() {
            let (a, b) = (s.y[i - 1] - mean, s.y[i] - mean);
            if a < 0.0 && b >= 0.0 {
                ups.push(s.t[i - 1] + (s.t[i] - s.t[i - 1]) * (-a / (b - a)));
            }
        }
        (ups.len() >= 2).then(|| (ups[ups.len() - 1] - ups[0]) / (ups.len() - 1) as f64)
    }
    fn next_break(&self, t: f64) -> Option<f64> {
        let shift = self.t0() + self.time_offset;
        let x = t + shift;
        let knots = &self.splines.first()?.t;
        let (first, last) = (knots[0], *knots.last()?);
        // Breaks: the stop's start before the log, the knots where φ⃛ jumps, the stop's end
        // after it.
        let tol = 1e-9 * x.abs().max(1.0);
        let next = if x + tol < first - REPLAY_STOP_S {
            first - REPLAY_STOP_S
        } else if x + tol < first {
            first
        } else if x + tol < last {
            let i = self.breaks.partition_point(|&b| b <= x + tol);
            self.breaks.get(i).copied().unwrap_or(last)
        } else if x + tol < last + REPLAY_STOP_S {
            last + REPLAY_STOP_S
        } else {
            return None;
        };
        Some(next - shift)
    }
    fn eval(&self, t: f64, out: &mut JointState) {
        let t = t + self.t0() + self.time_offset;
        // Every joint's spline has the same knots (`from_samples`): one interval for all.
        let shared = self
            .splines
            .first()
            .filter(|s| s.inside(t))
            .map(|s| s.interval(t));
        for (i, s) in self.splines.iter().enumerate() {
            let (p, dp, ddp) = match shared {
                Some(k) if s.t.len() == self.splines[0].t.len() => s.on_poly(k, t),
                _ => s.eval(t),
            };
            out.phi[i] = p;
            out.dphi[i] = dp;
            out.ddphi[i] = ddp;
        }
    }

    /// A replay of sampled joint angles (`t` \[s\] strictly increasing, one column per joint
    /// \[rad\]); simulation time 0 is the first sample's time. `None` with fewer than two
    /// samples or times that do not increase.
    pub fn from_samples(source: &Path, t: Vec<f64>, cols: Vec<Vec<f64>>) -> Option<Replay> {
        if t.len() < 2
            || t.windows(2).any(|w| w[1] <= w[0])
            || cols.iter().any(|c| c.len() != t.len())
        {
            return None;
        }
        Some(Replay::new(
            cols.into_iter()
                .map(|y| Spline::natural(t.clone(), y))
                .collect(),
            source,
            0.0,
        ))
    }

    /// A replay of *measured* joint angles (`t` \[s\] increasing, one column per joint
    /// \[rad\], with the tracking's noise), for a gait of period `period` \[s\]: the
    /// dynamics use φ̈, which a spline through every noisy sample amplifies by 1/Δt² (at 30
    /// frames/s and 0.6° of noise, 2.6× a wave's own φ̈), and the integrator would
    /// end a step at every frame. Instead the angles are taken at knots [`MEASURED_KNOTS`]
    /// to a period apart (at least two and at most ten frame intervals), each value a local
    /// quadratic fit (tricube weights, half-width 1.5 knot intervals) of the samples around
    /// it, and the natural spline through those knots is replayed. A knot whose window
    /// holds fewer than four samples (inside a gap in the tracking) is left out; beyond the first
    /// and last knots the replay comes to rest as beyond a command log. Simulation time 0
    /// is sample time `origin`. `None` when fewer than two knots remain.
    pub fn from_measured(
        source: &Path,
        t: &[f64],
        cols: &[Vec<f64>],
        period: f64,
        origin: f64,
    ) -> Option<Replay> {
        let n = t.len();
        if n < 2 || t.windows(2).any(|w| w[1] <= w[0]) || cols.iter().any(|c| c.len() != n) {
            return None;
        }
        let mut dts: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        dts.sort_by(f64::total_cmp);
        let dt = dts[dts.len() / 2];
        let span = t[n - 1] - t[0];
        let spacing = if period.is_finite() && period > 0.0 {
            period / MEASURED_KNOTS
        } else {
            2.0 * dt
        }
        .clamp(2.0 * dt, 10.0 * dt);
        let intervals = ((span / spacing).round() as usize).max(1);
        let h = span / intervals as f64;
        let half = 1.5 * h;
        let mut knots = Vec::with_capacity(intervals + 1);
        let mut values: Vec<Vec<f64>> = vec![Vec::with_capacity(intervals + 1); cols.len()];
        let mut lo = 0;
        for j in 0..=intervals {
            let tau = if j == intervals {
                t[n - 1]
            } else {
                t[0] + j as f64 * h
            };
            while lo < n && t[lo] < tau - half {
                lo += 1;
            }
            let mut hi = lo;
            while hi < n && t[hi] <= tau + half {
                hi += 1;
            }
            // A knot at a gap's edge keeps its one-sided fit: on the test's noisy wave it
            // bridges the gap better (φ within 0.47° RMS) than leaving it out (1.0°).
            if hi - lo < 4 {
                continue;
            }
            // Weighted normal equations of a + b·d + c·d², d = (t − τ)/half.
            let mut a = nalgebra::Matrix3::<f64>::zeros();
            let mut rhs = vec![nalgebra::Vector3::<f64>::zeros(); cols.len()];
            for i in lo..hi {
                let d = (t[i] - tau) / half;
                let w = (1.0 - d.abs().powi(3)).max(0.0).powi(3);
                let v = nalgebra::Vector3::new(1.0, d, d * d);
                a += w * v * v.transpose();
                for (r, c) in rhs.iter_mut().zip(cols) {
                    *r += w * c[i] * v;
                }
            }
            let Some(chol) = a.cholesky() else {
                continue;
            };
            knots.push(tau);
            for (vals, r) in values.iter_mut().zip(&rhs) {
                vals.push(chol.solve(r)[0]);
            }
        }
        if knots.len() < 2 {
            return None;
        }
        let first = knots[0];
        Some(Replay::new(
            values
                .into_iter()
                .map(|y| Spline::natural(knots.clone(), y))
                .collect(),
            source,
            origin - first,
        ))
    }

    /// Read `t,phi1,...,phi{N-1}` (s, rad; head-to-tail joint order). Time must increase
    /// strictly; simulation time 0 is the first row's time.
    pub fn from_csv(path: &Path, n_joints: usize) -> Result<Replay, DynError> {
        let file = std::fs::File::open(path).map_err(|e| DynError::Io {
            path: path.to_path_buf(),
            source: e,
        })?;
        let mut rdr = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(file);
        let csv_err = |line: u64, message: String| DynError::Csv {
            path: path.to_path_buf(),
            line,
            message,
        };
        let headers = rdr
            .headers()
            .map_err(|e| csv_err(1, e.to_string()))?
            .clone();
        let want: Vec<String> = std::iter::once("t".to_string())
            .chain((1..=n_joints).map(|i| format!("phi{i}")))
            .collect();
        if headers.len() != want.len() || headers.iter().zip(&want).any(|(a, b)| a != b) {
            return Err(csv_err(
                1,
                format!(
                    "header must be `{}` for a {}-link model, got `{}`",
                    want.join(","),
                    n_joints + 1,
                    headers.iter().collect::<Vec<_>>().join(",")
                ),
            ));
        }
        let mut t = Vec::new();
        let mut cols = vec![Vec::new(); n_joints];
        for (row, rec) in rdr.records().enumerate() {
            let line = row as u64 + 2;
            let rec = rec.map_err(|e| csv_err(line, e.to_string()))?;
            if rec.len() != want.len() {
                return Err(csv_err(
                    line,
                    format!("{} columns, expected {}", rec.len(), want.len()),
                ));
            }
            let mut vals = Vec::with_capacity(rec.len());
            for (j, field) in rec.iter().enumerate() {
                let v: f64 = field.parse().map_err(|_| {
                    csv_err(
                        line,
                        format!("column `{}`: `{field}` is not a number", want[j]),
                    )
                })?;
                if !v.is_finite() {
                    return Err(csv_err(line, format!("column `{}` is not finite", want[j])));
                }
                if j > 0 && v.abs() > PI {
                    return Err(csv_err(
                        line,
                        format!(
                            "column `{}` = {v} is not a joint angle in [−π, π] rad",
                            want[j]
                        ),
                    ));
                }
                vals.push(v);
            }
            if let Some(&last) = t.last() {
                if vals[0] <= last {
                    return Err(csv_err(
                        line,
                        format!(
                            "time {} s does not increase (previous row {} s)",
                            vals[0], last
                        ),
                    ));
                }
            }
            if t.len() >= crate::limits::MAX_CSV_ROWS {
                return Err(csv_err(
                    line,
                    format!("more than {} rows", crate::limits::MAX_CSV_ROWS),
                ));
            }
            if vals[0] - t.first().copied().unwrap_or(vals[0]) > crate::limits::MAX_DURATION_S
                || vals[0].abs() > 1e6
            {
                return Err(csv_err(
                    line,
                    format!(
                        "time {} s: a command log may span at most {} s, with |t| ≤ 1e6 s",
                        vals[0],
                        crate::limits::MAX_DURATION_S
                    ),
                ));
            }
            t.push(vals[0]);
            for j in 0..n_joints {
                cols[j].push(vals[j + 1]);
            }
        }
        if t.len() < 2 {
            return Err(csv_err(1, "needs at least two rows of commands".into()));
        }
        Ok(Replay::new(
            cols.into_iter()
                .map(|y| Spline::natural(t.clone(), y))
                .collect(),
            path,
            0.0,
        ))
    }
}

/// Knots a gait period of a replay of measured joint angles ([`Replay::from_measured`]): a
/// natural spline on knots P/10 apart follows a wave's φ̈ within (2π/10)²/12 ≈ 3 %.
pub const MEASURED_KNOTS: f64 = 10.0;

/// How long a replayed command takes to come to rest beyond either end of its log \[s\].
pub const REPLAY_STOP_S: f64 = 0.1;

/// Natural cubic spline through (t_i, y_i); beyond either end brought to rest within
/// [`REPLAY_STOP_S`] and then held.
///
/// The stop keeps the replay C² at the log's ends as it is at every knot: the natural spline's
/// φ̈ is 0 there, and s ↦ v(1 − s/T)³(1 + 3s/T) takes φ̇ from the end's v to 0 with φ̈ = 0 at
/// both ends (travelling 0.4·v·T). A hold that stopped φ̇ at once would be a velocity jump
/// (an impulse on the body) at a time that moves with a run's fitted time offset: the
/// integrator's steps would straddle it differently at each trial, and the fit's cost would
/// jump where it must be smooth.
#[derive(Debug, Clone, PartialEq)]
struct Spline {
    t: Vec<f64>,
    y: Vec<f64>,
    /// Second derivatives at the knots.
    m: Vec<f64>,
    /// Interval i's cubic in powers of s = x − t\[i\]: y + b s + c s² + d s³ (the same cubic
    /// as [`Spline::on_interval`]'s, evaluated without a division).
    poly: Vec<[f64; 4]>,
}

impl Spline {
    fn natural(t: Vec<f64>, y: Vec<f64>) -> Spline {
        let n = t.len();
        let mut m = vec![0.0; n];
        if n > 2 {
            // Tridiagonal system for the interior second derivatives (Thomas algorithm).
            let mut c = vec![0.0; n];
            let mut d = vec![0.0; n];
            for i in 1..n - 1 {
                let h0 = t[i] - t[i - 1];
                let h1 = t[i + 1] - t[i];
                let rhs = 6.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0);
                let diag = 2.0 * (h0 + h1) - h0 * c[i - 1];
                c[i] = h1 / diag;
                d[i] = (rhs - h0 * d[i - 1]) / diag;
            }
            for i in (1..n - 1).rev() {
                m[i] = d[i] - c[i] * m[i + 1];
            }
        }
        let poly = (0..n.saturating_sub(1))
            .map(|i| {
                let h = t[i + 1] - t[i];
                [
                    y[i],
                    (y[i + 1] - y[i]) / h - h * (2.0 * m[i] + m[i + 1]) / 6.0,
                    0.5 * m[i],
                    (m[i + 1] - m[i]) / (6.0 * h),
                ]
            })
            .collect();
        Spline { t, y, m, poly }
    }
    fn scaled(&self, k: f64) -> Spline {
        Spline {
            t: self.t.clone(),
            y: self.y.iter().map(|v| v * k).collect(),
            m: self.m.iter().map(|v| v * k).collect(),
            poly: self.poly.iter().map(|c| c.map(|v| v * k)).collect(),
        }
    }
    /// Whether x lies strictly inside the knots, where [`Spline::on_poly`] applies.
    fn inside(&self, x: f64) -> bool {
        x > self.t[0] && x < self.t[self.t.len() - 1]
    }
    /// Interval i's cubic (from `poly`) at x, with its two derivatives.
    fn on_poly(&self, i: usize, x: f64) -> (f64, f64, f64) {
        let [a, b, c, d] = self.poly[i];
        let s = x - self.t[i];
        (
            a + s * (b + s * (c + s * d)),
            b + s * (2.0 * c + 3.0 * s * d),
            2.0 * c + 6.0 * s * d,
        )
    }
    /// The largest i ≤ n − 2 with t\[i\] ≤ x, for t\[0\] < x < t\[n − 1\]: guessed as if the
    /// samples were evenly spaced (a command log's are, nearly), then walked to — O(1) for
    /// a regular log where a bisection costs log₂ n unpredictable branches per joint and
    /// right-hand side (a fifth of a replay's simulation time).
    fn interval(&self, x: f64) -> usize {
        let n = self.t.len();
        let (t0, t1) = (self.t[0], self.t[n - 1]);
        let guess = ((x - t0) / (t1 - t0) * (n - 1) as f64).max(0.0) as usize;
        let mut i = guess.min(n - 2);
        while i > 0 && self.t[i] > x {
            i -= 1;
        }
        while i + 2 < n && self.t[i + 1] <= x {
            i += 1;
        }
        i
    }
    fn eval(&self, x: f64) -> (f64, f64, f64) {
        let n = self.t.len();
        if x <= self.t[0] || x >= self.t[n - 1] {
            // Beyond an end: from that end's angle and rate v, to rest.
            let (end, dir) = if x <= self.t[0] {
                (0, -1.0)
            } else {
                (n - 1, 1.0)
            };
            let te = self.t[end];
            // The end's angle and rate, from the spline's end interval.
            let (y, v) = if n >= 2 {
                let (y, v, _) = self.on_interval(if end == 0 { 0 } else { n - 2 }, te);
                (y, v)
            } else {
                (self.y[end], 0.0)
            };
            let tt = REPLAY_STOP_S;
            let s = (dir * (x - te)).clamp(0.0, tt);
            let u = s / tt;
            // u = s/T, s the distance beyond the end: dφ/dx = v·P′(u), d²φ/dx² = ±v·P″(u)/T
            // with P(u) = ∫₀ᵘ (1−σ)³(1+3σ) dσ = u − 2u³ + 2u⁴ − ⅗u⁵ (P(1) = 0.4).
            let rate = v * (1.0 - u).powi(3) * (1.0 + 3.0 * u);
            let acc = dir * v * (-12.0 * u * (1.0 - u).powi(2)) / tt;
            let p = u - 2.0 * u.powi(3) + 2.0 * u.powi(4) - 0.6 * u.powi(5);
            return (y + dir * v * tt * p, rate, acc);
        }
        self.on_interval(self.interval(x), x)
    }
    /// The cubic of interval i (between samples i and i + 1) at x, with its two derivatives.
    fn on_interval(&self, i: usize, x: f64) -> (f64, f64, f64) {
        let h = self.t[i + 1] - self.t[i];
        let a = (self.t[i + 1] - x) / h;
        let b = (x - self.t[i]) / h;
        let (m0, m1) = (self.m[i], self.m[i + 1]);
        let (y0, y1) = (self.y[i], self.y[i + 1]);
        let y = a * y0 + b * y1 + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * h * h / 6.0;
        let dy = (y1 - y0) / h + (-(3.0 * a * a - 1.0) * m0 + (3.0 * b * b - 1.0) * m1) * h / 6.0;
        let ddy = a * m0 + b * m1;
        (y, dy, ddy)
    }
}

/// Where a [`GaitSpec`] came from, so that its messages name the values as the user wrote
/// them: a run file's `[gait]` keys or the command line's flags.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpecSource {
    RunFile,
    Flags,
}

impl SpecSource {
    fn key(self, k: &str) -> String {
        match self {
            SpecSource::RunFile => format!("[gait] {k}"),
            SpecSource::Flags => format!("--{k}"),
        }
    }
}

/// A gait as a user describes it. A run file's `[gait]` table and the command line's gait
/// flags fill this one struct, and [`GaitSpec::build`] validates it once.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaitSpec {
    /// A [`GaitKind`] name or `replay`.
    pub name: String,
    /// Joint amplitude ε \[rad\].
    pub amplitude: Option<f64>,
    /// Angular frequency ω [rad/s].
    pub omega: Option<f64>,
    /// Phase shift between joints φ_s \[rad\].
    pub phase: Option<f64>,
    /// Steering offset φ_offs \[rad\].
    pub offset: Option<f64>,
    /// Duration of the run \[s\].
    pub duration: Option<f64>,
    /// Gait time at t = 0 \[s\] (the command line's `--time-offset`).
    #[serde(skip)]
    pub time_offset: Option<f64>,
    /// The command log of a replay (`t,phi1..phi{N-1}`), relative to the run file.
    pub commands: Option<PathBuf>,
    /// `"commanded"` (the default: the gait above) or `"measured"`: the simulation replays the
    /// joint angles measured in the video (the posture CSV beside the track), so that what
    /// remains is the fluid model's, not the servos'. Used by the run loader, not by `build`.
    pub joints: Option<String>,
}

/// A gait spec that does not describe a gait.
#[derive(Debug, thiserror::Error)]
pub enum GaitSpecError {
    #[error("{}", match .from { SpecSource::RunFile => format!("[gait] commands is only for name = \"replay\" (this gait is `{name}`): remove it, or set name = \"replay\""), SpecSource::Flags => format!("--gait-csv replays a command log; it does not go with --gait {name}") })]
    CommandsNotReplay { name: String, from: SpecSource },
    #[error("{key} does not apply to a replay (the command log gives every angle): remove it")]
    NotForReplay { key: String },
    #[error("{}", match .from { SpecSource::RunFile => "gait `replay` needs `commands = \"FILE.csv\"`".to_string(), SpecSource::Flags => format!("gait `replay` needs --gait-csv FILE (t,phi1..phi{n_joints} in s, rad)") })]
    ReplayNeedsCommands { n_joints: usize, from: SpecSource },
    #[error("{}", match .from { SpecSource::RunFile => format!("[gait] name: unknown gait `{name}`; expected {}, or replay", GaitKind::ALL.map(|g| g.name()).join(", ")), SpecSource::Flags => DynError::UnknownGait { name: name.clone(), known: GaitKind::ALL.map(|g| g.name()).to_vec() }.to_string() })]
    Unknown { name: String, from: SpecSource },
    #[error("[gait]: every value must be a finite number")]
    NotFinite,
    /// A value outside its range (the limit names the key).
    #[error(transparent)]
    Value(crate::limits::LimitError),
    /// The wave's values together (`WaveParams::validate`).
    #[error("{}{inner}", if *.from == SpecSource::RunFile { "[gait]: " } else { "" })]
    Invalid { inner: DynError, from: SpecSource },
    /// The command log could not be read.
    #[error(transparent)]
    Replay(DynError),
}

impl GaitSpec {
    /// The gait on `n_joints` joints; a replay's `commands` are relative to `base`.
    pub fn build(
        &self,
        base: &Path,
        n_joints: usize,
        src: SpecSource,
    ) -> Result<Gait, GaitSpecError> {
        if let Some(d) = self.duration {
            crate::limits::positive(&src.key("duration [s]"), d, crate::limits::MAX_DURATION_S)
                .map_err(GaitSpecError::Value)?;
        }
        let replay = self.name == "replay";
        if !replay && self.commands.is_some() {
            return Err(GaitSpecError::CommandsNotReplay {
                name: self.name.clone(),
                from: src,
            });
        }
        if replay {
            let given = [
                ("amplitude", self.amplitude),
                ("omega", self.omega),
                ("phase", self.phase),
                ("offset", self.offset),
            ];
            if let Some((k, _)) = given.iter().find(|(_, v)| v.is_some()) {
                return Err(GaitSpecError::NotForReplay { key: src.key(k) });
            }
            let Some(cmd) = &self.commands else {
                return Err(GaitSpecError::ReplayNeedsCommands {
                    n_joints,
                    from: src,
                });
            };
            let replay =
                Replay::from_csv(&base.join(cmd), n_joints).map_err(GaitSpecError::Replay)?;
            return Ok(Gait::Replay(replay));
        }
        let kind = GaitKind::parse(&self.name).map_err(|_| GaitSpecError::Unknown {
            name: self.name.clone(),
            from: src,
        })?;
        let mut p = kind.paper_params();
        for (v, slot) in [
            (self.amplitude, &mut p.amplitude),
            (self.omega, &mut p.omega),
            (self.phase, &mut p.phase),
            (self.offset, &mut p.offset),
            (self.duration, &mut p.duration),
            (self.time_offset, &mut p.time_offset),
        ] {
            if let Some(v) = v {
                if !v.is_finite() {
                    return Err(GaitSpecError::NotFinite);
                }
                *slot = v;
            }
        }
        p.validate()
            .map_err(|inner| GaitSpecError::Invalid { inner, from: src })?;
        Ok(Gait::Wave(Wave::named(kind, p, n_joints)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The wave by the angle-addition formula (`Wave::turn`) is the family's formula
    /// φ_i = ε sin(ω(t + t₀) + A(i)φ_s) + B(i)φ_offs with its two derivatives, taken joint by
    /// joint, to rounding, for every named gait, at times up to 10⁴ s, shifted and mirrored;
    /// and a phase changed after construction is honoured (not the remembered one).
    #[test]
    fn the_wave_by_angle_addition_is_the_family_s_formula() {
        let direct = |w: &Wave, t: f64| -> JointState {
            let p = &w.params;
            let mut js = JointState::zeros(w.a.len());
            for i in 0..w.a.len() {
                let (s, c) = (p.omega * (t + p.time_offset) + w.a[i] * p.phase).sin_cos();
                js.phi[i] = p.amplitude * s + w.b[i] * p.offset;
                js.dphi[i] = p.amplitude * p.omega * c;
                js.ddphi[i] = -p.amplitude * p.omega * p.omega * s;
            }
            js
        };
        let close = |a: &JointState, b: &JointState, scale: f64| {
            let all =
                |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(u, v)| (u - v).abs() <= 1e-12 * scale);
            all(&a.phi, &b.phi) && all(&a.dphi, &b.dphi) && all(&a.ddphi, &b.ddphi)
        };
        for kind in GaitKind::ALL {
            for n in [2, 4, 7] {
                let mut w = Wave::named(kind, kind.paper_params(), n);
                w.params.time_offset = 0.37;
                let scale = 1.0 + w.params.omega.powi(2);
                let mut js = JointState::zeros(n);
                for t in [0.0, 0.013, 1.7, 19.99, 333.3, 1e4] {
                    w.eval(t, &mut js);
                    assert!(close(&js, &direct(&w, t), scale), "{kind:?} n={n} t={t}");
                    for g in [
                        Gait::Wave(w.clone()).shifted(0.2),
                        Gait::Wave(w.clone()).mirrored(),
                    ] {
                        let Gait::Wave(v) = &g else { unreachable!() };
                        g.eval(t, &mut js);
                        assert!(close(&js, &direct(v, t), scale), "{kind:?} n={n} t={t}");
                    }
                }
                w.params.phase += 0.4;
                w.eval(2.5, &mut js);
                assert!(
                    close(&js, &direct(&w, 2.5), scale),
                    "{kind:?}: a changed phase"
                );
            }
        }
    }

    #[test]
    fn the_spline_interval_is_the_one_bisection_finds_on_uneven_samples() {
        // Uneven times (bunched at the start, a gap in the middle): the even-spacing guess is
        // far off, the walk must still land on the bracketing interval.
        let t: Vec<f64> = (0..40)
            .map(|i| {
                let x = i as f64;
                x * x * 0.01 + if i > 20 { 5.0 } else { 0.0 }
            })
            .collect();
        let s = Spline::natural(t.clone(), t.iter().map(|v| v.sin()).collect());
        let (lo, hi) = (t[0], t[t.len() - 1]);
        for k in 1..2000 {
            let x = lo + (hi - lo) * k as f64 / 2000.0;
            let bisect = t.partition_point(|v| *v <= x) - 1;
            assert_eq!(s.interval(x), bisect.min(t.len() - 2), "x = {x}");
        }
        // On a sample exactly: that sample's interval.
        for (i, &x) in t.iter().enumerate().skip(1).take(t.len() - 2) {
            assert_eq!(s.interval(x), i);
        }
    }

    /// Measured joint angles — a wave at 30 frames/s with 0.6° of Gaussian noise and a 0.4 s
    /// gap in the tracking — replayed from knots a tenth of a period apart
    /// (`Replay::from_measured`) follow the wave's φ̈ to a fraction of its amplitude, where
    /// the spline through every sample misses it by about the amplitude; φ stays within the
    /// noise, simulation time 0 is the origin given, and the breaks are the knots.
    #[test]
    fn a_replay_of_measured_angles_follows_the_wave_s_acceleration() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let (amp, period, fps) = (0.5, 1.2, 30.0);
        let w = std::f64::consts::TAU / period;
        let wave = |x: f64, j: usize| {
            let a = w * x - 0.8 * j as f64;
            (amp * a.sin(), amp * w * a.cos(), -amp * w * w * a.sin())
        };
        let noise = Normal::new(0.0, 0.6f64.to_radians()).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        // Track time of the samples: 0.5 s in, with no samples in [4.0, 4.4).
        let t: Vec<f64> = (0..300)
            .map(|i| 0.5 + i as f64 / fps)
            .filter(|x| !(4.0..4.4).contains(x))
            .collect();
        let cols: Vec<Vec<f64>> = (0..2)
            .map(|j| {
                t.iter()
                    .map(|&x| wave(x, j).0 + noise.sample(&mut rng))
                    .collect()
            })
            .collect();
        let smooth =
            Gait::Replay(Replay::from_measured(Path::new("x"), &t, &cols, period, 0.0).unwrap());
        let every =
            Gait::Replay(Replay::from_samples(Path::new("x"), t.clone(), cols.clone()).unwrap());
        // RMS errors of φ and φ̈ between 1 s and 10 s of track time (simulation time = track
        // time: origin 0), away from the ends' natural conditions.
        let errors = |g: &Gait, zero: f64| {
            let (mut e0, mut e2, mut k) = (0.0, 0.0, 0.0);
            let mut out = JointState::zeros(2);
            for i in 0..=900 {
                let x = 1.0 + 0.01 * i as f64;
                g.eval(x - zero, &mut out);
                for j in 0..2 {
                    let (p, _, ddp) = wave(x, j);
                    e0 += (out.phi[j] - p).powi(2);
                    e2 += (out.ddphi[j] - ddp).powi(2);
                    k += 1.0;
                }
            }
            ((e0 / k).sqrt(), (e2 / k).sqrt())
        };
        let (s0, s2) = errors(&smooth, 0.0);
        // Another origin: simulation time 0 at track time 0.5, the same replay.
        let later =
            Gait::Replay(Replay::from_measured(Path::new("x"), &t, &cols, period, 0.5).unwrap());
        let (l0, l2) = errors(&later, 0.5);
        assert!(
            (l0 - s0).abs() < 1e-12 && (l2 - s2).abs() < 1e-9,
            "{l0} {l2}"
        );
        // The interpolating replay's time 0 is its first sample.
        let (_, i2) = errors(&every, t[0]);
        let acc = amp * w * w;
        assert!(s0 < 0.6f64.to_radians(), "φ off by {s0} rad RMS");
        assert!(s2 < 0.15 * acc, "φ̈ off by {s2} rad/s² RMS of {acc}");
        assert!(
            i2 > 0.5 * acc,
            "the spline through every sample: φ̈ off by only {i2}"
        );
        // The breaks: knots about a tenth of a period apart.
        let mut breaks = Vec::new();
        let mut x = 0.0;
        while let Some(b) = smooth.next_break(x) {
            breaks.push(b);
            x = b;
        }
        let inner: Vec<f64> = breaks.windows(2).map(|b| b[1] - b[0]).collect();
        let typical = inner[inner.len() / 2];
        assert!(
            (typical - period / MEASURED_KNOTS).abs() < 0.2 * period / MEASURED_KNOTS,
            "knots {typical} s apart"
        );
        assert!(breaks.len() < 150, "{} breaks", breaks.len());
        // No knot in the gap's middle (where a window holds no sample), and the last knot
        // at the last sample.
        assert!(
            !breaks.iter().any(|b| (4.12..4.28).contains(b)),
            "a knot in the gap: {breaks:?}"
        );
        let last = *t.last().unwrap();
        assert!(breaks.iter().any(|b| (b - last).abs() < 1e-9), "{breaks:?}");
    }

    /// The replay's per-interval polynomials (no division, one interval for every joint) and
    /// the textbook form of the same natural spline from its knots' second derivatives: two
    /// formulations of one cubic, on uneven knots, at the knots and between them; and a
    /// mirrored replay evaluates to the negated angles.
    #[test]
    fn the_replay_polynomials_equal_the_spline_s_textbook_form() {
        let t: Vec<f64> = (0..30)
            .map(|i| 0.1 * i as f64 + 0.003 * (i * i) as f64)
            .collect();
        let cols: Vec<Vec<f64>> = (0..3)
            .map(|j| {
                t.iter()
                    .map(|x| (1.3 * x + j as f64).sin() + 0.2 * x)
                    .collect()
            })
            .collect();
        let r = Replay::from_samples(Path::new("x"), t.clone(), cols).unwrap();
        let g = Gait::Replay(r.clone());
        let m = g.mirrored();
        let (mut out, mut neg) = (JointState::zeros(3), JointState::zeros(3));
        let (lo, hi) = (t[0], t[t.len() - 1]);
        for k in 0..=997 {
            let x = lo + (hi - lo) * k as f64 / 997.0;
            g.eval(x - lo, &mut out);
            m.eval(x - lo, &mut neg);
            for (j, s) in r.splines.iter().enumerate() {
                let want = if x <= lo || x >= hi {
                    s.eval(x)
                } else {
                    s.on_interval(s.interval(x), x)
                };
                let got = (out.phi[j], out.dphi[j], out.ddphi[j]);
                for (a, b) in [(got.0, want.0), (got.1, want.1), (got.2, want.2)] {
                    assert!(
                        (a - b).abs() <= 1e-12 * (1.0 + b.abs()),
                        "x = {x}: {a} vs {b}"
                    );
                }
                assert!((neg.phi[j] + out.phi[j]).abs() < 1e-12);
            }
        }
        // At an interior knot both neighbouring cubics meet (C²): the polynomial of the
        // interval to the left, at its right end, equals the knot's value and derivatives.
        let s = &r.splines[1];
        for (i, &ti) in t.iter().enumerate().take(t.len() - 1).skip(1) {
            let left = s.on_poly(i - 1, ti);
            let right = s.on_poly(i, ti);
            assert!((left.0 - s.y[i]).abs() < 1e-12 && (right.0 - s.y[i]).abs() < 1e-15);
            assert!((left.1 - right.1).abs() < 1e-10 && (left.2 - right.2).abs() < 1e-9);
        }
    }

    #[test]
    fn forward_wave_travels_head_to_tail() {
        let w = Wave::named(GaitKind::Forward, GaitKind::Forward.paper_params(), 4);
        // joint i+1 lags joint i by φ_s
        assert_eq!(w.a, vec![-1.0, -2.0, -3.0, -4.0]);
        let t = Wave::named(
            GaitKind::TurnInPlace,
            GaitKind::TurnInPlace.paper_params(),
            4,
        );
        assert_eq!(t.a, vec![-1.0, 0.0, 0.0, -1.0]);
        assert_eq!(t.b, vec![-1.0, -1.0, 1.0, 1.0]);
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let g = Gait::Wave(Wave::named(
            GaitKind::Circular,
            GaitKind::Circular.paper_params(),
            4,
        ));
        let (mut a, mut b, mut c) = (
            JointState::zeros(4),
            JointState::zeros(4),
            JointState::zeros(4),
        );
        let (t, h) = (0.73, 1e-5);
        g.eval(t - h, &mut a);
        g.eval(t, &mut b);
        g.eval(t + h, &mut c);
        for i in 0..4 {
            assert!(((c.phi[i] - a.phi[i]) / (2.0 * h) - b.dphi[i]).abs() < 1e-7);
            assert!(((c.dphi[i] - a.dphi[i]) / (2.0 * h) - b.ddphi[i]).abs() < 1e-6);
        }
    }

    /// A replay's ends: value, rate and acceleration continuous where the log stops, at rest
    /// [`REPLAY_STOP_S`] later, and the distance of the stop the closed form's 0.4·v·T. A hold
    /// that stopped at once (φ̇ = 0 beyond the log, as the first version did) fails the rate's
    /// continuity by the full end rate.
    #[test]
    fn a_replay_comes_to_rest_smoothly_beyond_either_end_of_its_log() {
        let t: Vec<f64> = (0..=100).map(|i| i as f64 * 0.01).collect();
        let y: Vec<f64> = t.iter().map(|&x| 0.5 * (3.0 * x + 0.4).sin()).collect();
        let s = Spline::natural(t.clone(), y);
        let eps = 1e-9;
        for (te, dir) in [(t[0], -1.0), (t[100], 1.0)] {
            let inside = s.eval(te - dir * eps);
            let outside = s.eval(te + dir * eps);
            let v = inside.1;
            assert!(v.abs() > 0.3, "the test needs a moving end: φ̇ = {v}");
            assert!(
                (inside.0 - outside.0).abs() < 1e-8,
                "{inside:?} {outside:?}"
            );
            assert!(
                (inside.1 - outside.1).abs() < 1e-6,
                "{inside:?} {outside:?}"
            );
            assert!(
                (inside.2 - outside.2).abs() < 1e-5,
                "{inside:?} {outside:?}"
            );
            // At rest after the stop, having travelled 0.4·v·T on.
            let rest = s.eval(te + dir * (REPLAY_STOP_S + 1e-6));
            let later = s.eval(te + dir * 5.0);
            assert_eq!(rest, later);
            assert_eq!((rest.1, rest.2), (0.0, 0.0));
            let travelled = rest.0 - s.eval(te).0;
            assert!(
                (travelled - dir * 0.4 * v * REPLAY_STOP_S).abs() < 1e-12,
                "{travelled}"
            );
            // And the stop's own derivatives agree with its values' differences.
            let x = te + dir * 0.037;
            let h = 1e-6;
            let (a, b, c) = (s.eval(x - h), s.eval(x), s.eval(x + h));
            assert!(((c.0 - a.0) / (2.0 * h) - b.1).abs() < 1e-6);
            assert!(((c.1 - a.1) / (2.0 * h) - b.2).abs() < 1e-4);
        }
    }

    /// Which knots of a command log are breaks: none inside a smooth wave sampled at 100 Hz,
    /// where φ⃛ jumps by a few per cent of its RMS; the corners of a triangle wave of the
    /// same log, and most knots of a coarse log (six samples a period); mirrored, the same.
    #[test]
    fn a_replay_breaks_where_its_third_derivative_jumps() {
        let rows: Vec<f64> = (0..=1000).map(|i| 0.01 * i as f64).collect();
        let period = 1.2;
        let breaks = |g: &Gait| {
            let mut out = Vec::new();
            let mut x = 0.0;
            while let Some(b) = g.next_break(x) {
                out.push(b);
                x = b;
            }
            out
        };
        // A one-joint log of `f` sampled at `rows`.
        let log = |rows: &[f64], f: &dyn Fn(f64) -> f64| {
            let col = rows.iter().map(|&t| f(t)).collect();
            Gait::Replay(Replay::from_samples(Path::new("x"), rows.to_vec(), vec![col]).unwrap())
        };
        let sine = |t: f64| 0.5 * (std::f64::consts::TAU * t / period).sin();
        let smooth = log(&rows, &sine);
        // None inside: only within a few knots of the log's end (where the natural end
        // condition φ̈ = 0 bends the spline away from the wave), the end and the stop's.
        let inside = |b: Vec<f64>| b.into_iter().filter(|x| (0.2..9.8).contains(x)).count();
        assert_eq!(inside(breaks(&smooth)), 0, "{:?}", breaks(&smooth));
        assert!(breaks(&smooth).len() < 10, "{:?}", breaks(&smooth));
        assert_eq!(breaks(&smooth.mirrored()), breaks(&smooth));
        // A triangle wave: corners at every half period.
        let tri = |t: f64| {
            let u = (t / period).rem_euclid(1.0);
            if u < 0.5 {
                4.0 * u - 1.0
            } else {
                3.0 - 4.0 * u
            }
        };
        let corners = log(&rows, &|t| 0.3 * tri(t));
        let b = breaks(&corners);
        assert_eq!(breaks(&corners.mirrored()), b);
        for k in 1..16 {
            let corner = 0.5 * period * k as f64;
            assert!(
                b.iter().any(|x| (x - corner).abs() < 0.021),
                "no break near the corner at {corner} s: {b:?}"
            );
        }
        // Six samples a period: most of its 49 interior knots (where φ⃛ crosses zero
        // between two samples it may hardly jump).
        let coarse: Vec<f64> = (0..=50).map(|i| 0.2 * i as f64).collect();
        let few = log(&coarse, &sine);
        assert!(inside(breaks(&few)) > 25, "{:?}", breaks(&few));
    }

    /// The breaks a replay reports: its knots inside the log, the stop's bounds beyond it, in
    /// simulation time (the time offset moves them), none after the stop.
    #[test]
    fn a_replay_reports_its_knots_and_the_ends_of_its_stops_as_breaks() {
        let t = vec![2.0, 2.5, 3.2, 4.0];
        let r = Replay::from_samples(Path::new("x"), t, vec![vec![0.0, 0.1, -0.1, 0.2]]).unwrap();
        let g = Gait::Replay(r);
        let at = |t: f64| g.next_break(t).expect("a break");
        let close = |a: f64, b: f64| assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        // Simulation time 0 is the first sample.
        close(at(0.0), 0.5);
        close(at(0.4999999), 0.5);
        close(at(0.5), 1.2);
        close(at(1.9), 2.0);
        close(at(2.0), 2.0 + REPLAY_STOP_S);
        assert_eq!(g.next_break(2.0 + REPLAY_STOP_S + 1e-6), None);
        close(at(-1.0), -REPLAY_STOP_S);
        close(at(-0.05), 0.0);
        // Shifted by 0.3 s of gait time: every break 0.3 s earlier in simulation time.
        let s = g.shifted(0.3);
        assert!((s.next_break(0.0).unwrap() - 0.2).abs() < 1e-12);
        assert!((s.next_break(0.25).unwrap() - 0.9).abs() < 1e-12);
        // A wave gait is smooth.
        let w = Gait::Wave(Wave::named(
            GaitKind::Forward,
            GaitKind::Forward.paper_params(),
            4,
        ));
        assert_eq!(w.next_break(1.0), None);
    }

    #[test]
    fn spline_reproduces_a_smooth_signal() {
        let t: Vec<f64> = (0..=200).map(|i| i as f64 * 0.05).collect();
        let y: Vec<f64> = t.iter().map(|&x| (2.0 * x).sin()).collect();
        let s = Spline::natural(t, y);
        let (p, dp, ddp) = s.eval(4.321);
        assert!((p - (2.0 * 4.321f64).sin()).abs() < 1e-5);
        assert!((dp - 2.0 * (2.0 * 4.321f64).cos()).abs() < 1e-3);
        assert!((ddp + 4.0 * (2.0 * 4.321f64).sin()).abs() < 2e-2);
    }
}
