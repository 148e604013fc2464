//! Levenberg–Marquardt for the fits' block-arrow structure: k physical parameters shared by
//! every run, and per run r its own nuisance block (4 parameters: time offset, initial pose)
//! that touches only that run's residual rows. The Jacobian J = [A | B₁ … B_R] (A the shared
//! columns, B_r nonzero in run r's rows only) gives normal equations whose nuisance part is
//! block-diagonal, so each damped step
//!
//!   (JᵀJ + λD²) δ = −Jᵀr
//!
//! is solved by eliminating the nuisance blocks (Schur complement, Cholesky factorisations of
//! nalgebra): per run M_r = B_rᵀB_r + λD_r² (4 × 4), S = AᵀA + λD_p² − Σ_r A_rᵀB_r M_r⁻¹ B_rᵀA_r
//! (k × k), δ_p = S⁻¹(−g_p + Σ_r A_rᵀB_r M_r⁻¹ g_r), δ_r = M_r⁻¹(−g_r − B_rᵀA_r δ_p). The
//! blocks are formed run by run in parallel: O(m (k + 4)²) per Jacobian, where a QR of the
//! dense m × (k + 4R) Jacobian costs O(m (k + 4R)²) on one core (a fifth of a ten-run
//! diagnosis went to it).
//!
//! The iteration is MINPACK's (Moré 1978, the `lmder` the general `levenberg-marquardt`
//! crate also follows, which this replaced for the fits): the trust region ‖Dδ‖ ≤ Δ with D the
//! running maximum of the column norms (1 for a column that is zero), Δ₀ = 100‖Dz₀‖; the
//! Levenberg parameter λ found for each trial so that ‖Dδ(λ)‖ is Δ within 10 % (λ = 0 when the
//! Gauss–Newton step is shorter), each try one Schur solve; Δ halved (or cut to a tenth)
//! after a poor step and doubled after a good one; a step taken when it achieves 10⁻⁴ of
//! its predicted reduction; the tests MINPACK stops on: the actual and the predicted relative
//! reduction of ‖r‖² both at most `ftol`, Δ at most `xtol` of ‖Dz‖, the gradient orthogonal
//! to the residual.
//!
//! Invariant: the problem is left at the best point found (the last step taken), with the
//! state of that evaluation restored, not re-evaluated.

use nalgebra::{Cholesky, Const, DMatrix, DVector, Dyn, Matrix4, OMatrix, Vector4};
use rayon::prelude::*;
use std::ops::Range;

/// Nuisance parameters per run.
pub const BLOCK: usize = 4;

/// A least-squares problem of the fits' structure. Parameters: the k shared ones, then
/// [`BLOCK`] per run; residual rows: each run's `run_rows` range.
pub trait BlockProblem {
    /// What `save` keeps of an evaluation (so that a refused trial costs no re-evaluation).
    type State;
    /// The number of shared parameters.
    fn shared(&self) -> usize;
    /// Each run's residual rows, in order, covering every row.
    fn run_rows(&self) -> Vec<Range<usize>>;
    /// Evaluate at `z`.
    fn set_params(&mut self, z: &DVector<f64>);
    /// The residuals at the last `set_params` (None: the evaluation failed).
    fn residuals(&self) -> Option<DVector<f64>>;
    /// The Jacobian there (None: a column failed). Nuisance column k + 4r + c must be zero
    /// outside run r's rows.
    fn jacobian(&self) -> Option<DMatrix<f64>>;
    fn save(&self) -> Self::State;
    fn restore(&mut self, state: Self::State);
    /// Each shared parameter's bounds \[lower, upper\] (infinite: none). The minimiser keeps
    /// every trial point inside them.
    fn shared_bounds(&self) -> Vec<[f64; 2]> {
        vec![[f64::NEG_INFINITY, f64::INFINITY]; self.shared()]
    }
}

/// Stopping rules and budget.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    pub ftol: f64,
    pub xtol: f64,
    /// Residual evaluations at most (the Jacobians not counted).
    pub max_evaluations: usize,
}

/// Why the minimisation stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// The relative reduction of ‖r‖², actual and predicted, at most `ftol`.
    Ftol,
    /// The scaled step at most `xtol` of the scaled parameters.
    Xtol,
    /// The gradient orthogonal to the residual (to machine precision), or ‖r‖ = 0.
    Orthogonal,
    /// The evaluation budget spent.
    Budget,
    /// The Jacobian (or every trial step) could not be computed.
    Failed,
}

impl Stop {
    pub fn converged(self) -> bool {
        matches!(self, Stop::Ftol | Stop::Xtol | Stop::Orthogonal)
    }
}

/// What the minimisation did.
#[derive(Debug, Clone, Copy)]
pub struct Report {
    pub stop: Stop,
    pub evaluations: usize,
    pub jacobians: usize,
    /// ‖r‖² at the point returned.
    pub cost: f64,
}

/// The normal equations' blocks at one Jacobian: g = Jᵀr and H = JᵀJ as its shared block
/// AᵀA, the coupling blocks A_rᵀB_r (k × 4) and the nuisance blocks B_rᵀB_r.
#[derive(Debug, Clone)]
pub struct Normal {
    pub k: usize,
    pub g: DVector<f64>,
    pub hpp: DMatrix<f64>,
    pub hpn: Vec<OMatrix<f64, Dyn, Const<4>>>,
    pub hnn: Vec<Matrix4<f64>>,
}

type RunBlocks = (
    DMatrix<f64>,
    DVector<f64>,
    OMatrix<f64, Dyn, Const<4>>,
    Matrix4<f64>,
    Vector4<f64>,
);

impl Normal {
    /// The blocks of `j` (m × (k + 4R)) and `r` for runs of rows `rows`.
    pub fn of(j: &DMatrix<f64>, r: &DVector<f64>, k: usize, rows: &[Range<usize>]) -> Normal {
        let per_run: Vec<RunBlocks> = rows
            .par_iter()
            .enumerate()
            .map(|(run, range)| {
                let m = range.len();
                let a = j.view((range.start, 0), (m, k));
                let b = j.generic_view((range.start, k + BLOCK * run), (Dyn(m), Const::<4>));
                let rr = r.rows(range.start, m);
                (
                    a.transpose() * a,
                    a.transpose() * rr,
                    a.transpose() * b,
                    b.transpose() * b,
                    b.transpose() * rr,
                )
            })
            .collect();
        let n = k + BLOCK * rows.len();
        let mut g = DVector::zeros(n);
        let mut hpp = DMatrix::zeros(k, k);
        let mut hpn = Vec::with_capacity(rows.len());
        let mut hnn = Vec::with_capacity(rows.len());
        for (run, (ata, atr, atb, btb, btr)) in per_run.into_iter().enumerate() {
            hpp += ata;
            for i in 0..k {
                g[i] += atr[i];
            }
            g.fixed_rows_mut::<4>(k + BLOCK * run).copy_from(&btr);
            hpn.push(atb);
            hnn.push(btb);
        }
        Normal {
            k,
            g,
            hpp,
            hpn,
            hnn,
        }
    }

    /// The diagonal of JᵀJ.
    pub fn diagonal(&self) -> DVector<f64> {
        let mut d = DVector::zeros(self.g.len());
        for i in 0..self.k {
            d[i] = self.hpp[(i, i)];
        }
        for (run, h) in self.hnn.iter().enumerate() {
            for c in 0..BLOCK {
                d[self.k + BLOCK * run + c] = h[(c, c)];
            }
        }
        d
    }

    /// The blocks with the shared parameters of `fixed` held where they are: their rows and
    /// columns zeroed (a unit diagonal keeps the system definite), so that every step leaves
    /// them unchanged.
    fn holding(&self, fixed: &[bool]) -> Normal {
        let mut ne = self.clone();
        for (i, _) in fixed.iter().enumerate().filter(|(_, f)| **f) {
            ne.g[i] = 0.0;
            ne.hpp.row_mut(i).fill(0.0);
            ne.hpp.column_mut(i).fill(0.0);
            ne.hpp[(i, i)] = 1.0;
            for c in &mut ne.hpn {
                c.row_mut(i).fill(0.0);
            }
        }
        ne
    }

    /// gᵀd and dᵀ(JᵀJ)d: the linear model's change of ‖r‖² along `d` is 2gᵀd + dᵀJᵀJd.
    fn along(&self, d: &DVector<f64>) -> (f64, f64) {
        let k = self.k;
        let dp = d.rows(0, k);
        let mut quad = (dp.transpose() * &self.hpp * dp)[(0, 0)];
        for (run, (c, h)) in self.hpn.iter().zip(&self.hnn).enumerate() {
            let dn: Vector4<f64> = d.fixed_rows::<4>(k + BLOCK * run).into_owned();
            if k > 0 {
                quad += 2.0 * (dp.transpose() * (c * dn))[(0, 0)];
            }
            quad += dn.dot(&(h * dn));
        }
        (self.g.dot(d), quad)
    }

    /// The step δ of (JᵀJ + diag(damp)) δ = −g, by eliminating the nuisance blocks. None when
    /// a block is not positive definite.
    pub fn step(&self, damp: &DVector<f64>) -> Option<DVector<f64>> {
        let k = self.k;
        let mut s = self.hpp.clone();
        for i in 0..k {
            s[(i, i)] += damp[i];
        }
        let mut b: DVector<f64> = -self.g.rows(0, k);
        let mut factors: Vec<Cholesky<f64, Const<4>>> = Vec::with_capacity(self.hnn.len());
        for (run, h) in self.hnn.iter().enumerate() {
            let mut m = *h;
            for c in 0..BLOCK {
                m[(c, c)] += damp[k + BLOCK * run + c];
            }
            let ch = Cholesky::new(m)?;
            if k > 0 {
                let c = &self.hpn[run];
                let gr: Vector4<f64> = self.g.fixed_rows::<4>(k + BLOCK * run).into_owned();
                // S −= C M⁻¹ Cᵀ, b += C M⁻¹ g_r.
                let mct = ch.solve(&c.transpose());
                s -= c * mct;
                b += c * ch.solve(&gr);
            }
            factors.push(ch);
        }
        let dp = if k > 0 {
            Cholesky::new(s)?.solve(&b)
        } else {
            DVector::zeros(0)
        };
        let mut d = DVector::zeros(self.g.len());
        d.rows_mut(0, k).copy_from(&dp);
        for (run, ch) in factors.iter().enumerate() {
            let gr: Vector4<f64> = self.g.fixed_rows::<4>(k + BLOCK * run).into_owned();
            let rhs = if k > 0 {
                -gr - self.hpn[run].transpose() * &dp
            } else {
                -gr
            };
            d.fixed_rows_mut::<4>(k + BLOCK * run)
                .copy_from(&ch.solve(&rhs));
        }
        d.iter().all(|v| v.is_finite()).then_some(d)
    }
}

/// ‖Dv‖: `v` scaled by the column scales `scale`.
fn scaled_norm(v: &DVector<f64>, scale: &DVector<f64>) -> f64 {
    v.iter()
        .zip(scale.iter())
        .map(|(a, s)| (a * s).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// The damped step whose scaled length ‖Dδ‖ is the trust radius `delta` (within 10 %), or the
/// Gauss–Newton step when that is shorter (λ = 0): Moré's Levenberg parameter, found by a
/// safeguarded secant on 1/‖Dδ(λ)‖, which is nearly linear in λ. Each try is one Schur solve.
/// Returns the step and its λ.
fn trust_step(
    ne: &Normal,
    scale: &DVector<f64>,
    delta: f64,
    guess: f64,
) -> Option<(DVector<f64>, f64)> {
    let n = scale.len();
    let scaled = |d: &DVector<f64>| scaled_norm(d, scale);
    let solve = |lam: f64| {
        let damp = DVector::from_iterator(n, scale.iter().map(|s| lam * s * s));
        ne.step(&damp)
    };
    let mut best = None;
    if let Some(d0) = solve(0.0) {
        let n0 = scaled(&d0);
        if n0 <= 1.1 * delta {
            return Some((d0, 0.0));
        }
    }
    // λ above ‖D⁻¹g‖/Δ gives a step shorter than Δ.
    let gnorm =
        ne.g.iter()
            .zip(scale.iter())
            .map(|(g, s)| (g / s).powi(2))
            .sum::<f64>()
            .sqrt();
    let (mut lo, mut hi) = (0.0_f64, gnorm / delta);
    if !(hi > 0.0 && hi.is_finite()) {
        return None;
    }
    let mut lam = if guess > 0.0 && guess < hi {
        guess
    } else {
        1e-3 * hi
    };
    let mut prev: Option<(f64, f64)> = None;
    for _ in 0..12 {
        let Some(d) = solve(lam) else {
            lo = lam;
            lam = if hi > 2.0 * lo {
                2.0 * lo
            } else {
                0.5 * (lo + hi)
            };
            continue;
        };
        let len = scaled(&d);
        let psi = 1.0 / len - 1.0 / delta;
        if (len - delta).abs() <= 0.1 * delta {
            return Some((d, lam));
        }
        if len > delta {
            lo = lam;
        } else {
            hi = lam;
        }
        best = Some((d, lam));
        let next = match prev {
            Some((l0, p0)) if psi != p0 => lam - psi * (lam - l0) / (psi - p0),
            _ => lam * (len / delta).powi(2),
        };
        prev = Some((lam, psi));
        lam = if next > lo && next < hi {
            next
        } else if lo > 0.0 {
            (lo * hi).sqrt()
        } else {
            0.5 * hi
        };
    }
    best
}

/// Minimise ‖r(z)‖² from `z0` (at which `p` has been evaluated): MINPACK's trust-region
/// Levenberg–Marquardt (Moré 1978) on the Schur-reduced normal equations. Returns the best
/// point and the report; `p` is left at that point.
pub fn minimize<P: BlockProblem>(
    p: &mut P,
    z0: &DVector<f64>,
    settings: Settings,
) -> (DVector<f64>, Report) {
    let k = p.shared();
    let rows = p.run_rows();
    let bounds = p.shared_bounds();
    let n = z0.len();
    let mut z = z0.clone();
    let mut report = Report {
        stop: Stop::Failed,
        evaluations: 1,
        jacobians: 0,
        cost: f64::INFINITY,
    };
    let Some(mut r) = p.residuals() else {
        return (z, report);
    };
    let mut cost = r.norm_squared();
    report.cost = cost;
    if cost == 0.0 {
        report.stop = Stop::Orthogonal;
        return (z, report);
    }
    let scaled = scaled_norm;
    let mut scale = DVector::<f64>::zeros(n);
    let mut delta = 0.0;
    let mut lambda = 0.0;
    loop {
        let Some(j) = p.jacobian() else {
            report.stop = Stop::Failed;
            return (z, report);
        };
        report.jacobians += 1;
        let full = Normal::of(&j, &r, k, &rows);
        let diag = full.diagonal();
        for i in 0..n {
            let c = diag[i].max(0.0).sqrt();
            scale[i] = scale[i].max(if c > 0.0 { c } else { 1.0 });
        }
        // A shared parameter at a bound that the descent direction −g pushes out of it is
        // held there for this Jacobian's steps (the active set of a projected method).
        let mut held: Vec<bool> = (0..k)
            .map(|i| {
                let [lo, hi] = bounds[i];
                (z[i] <= lo && full.g[i] > 0.0) || (z[i] >= hi && full.g[i] < 0.0)
            })
            .collect();
        let mut restricted = held.contains(&true).then(|| full.holding(&held));
        let ne = restricted.as_ref().unwrap_or(&full);
        let gmax = (0..n)
            .map(|i| {
                let c = diag[i].max(0.0).sqrt();
                if c > 0.0 {
                    (ne.g[i] / (c * cost.sqrt())).abs()
                } else {
                    0.0
                }
            })
            .fold(0.0_f64, f64::max);
        if gmax <= f64::EPSILON {
            report.stop = Stop::Orthogonal;
            return (z, report);
        }
        if report.jacobians == 1 {
            let zn = scaled(&z, &scale);
            delta = if zn > 0.0 { 100.0 * zn } else { 100.0 };
        }
        let saved = p.save();
        loop {
            if report.evaluations >= settings.max_evaluations {
                report.stop = Stop::Budget;
                p.restore(saved);
                return (z, report);
            }
            let ne = restricted.as_ref().unwrap_or(&full);
            let Some((d, lam)) = trust_step(ne, &scale, delta, lambda) else {
                report.stop = Stop::Failed;
                p.restore(saved);
                return (z, report);
            };
            // A parameter at a bound that the step takes out of it (its gradient points
            // inwards, a correlated one's pull outwards) is held too, and the step solved
            // again: projected, the step would not be the model's best, and the trust
            // region could shrink to a stop short of the bounded optimum.
            let outwards: Vec<usize> = (0..k)
                .filter(|&i| {
                    let [lo, hi] = bounds[i];
                    !held[i] && ((z[i] <= lo && d[i] < 0.0) || (z[i] >= hi && d[i] > 0.0))
                })
                .collect();
            if !outwards.is_empty() {
                for i in outwards {
                    held[i] = true;
                }
                restricted = Some(full.holding(&held));
                continue;
            }
            lambda = lam;
            // The trial point projected on the bounds.
            let mut trial = &z + &d;
            let mut projected = false;
            for (i, [lo, hi]) in bounds.iter().enumerate() {
                let v = trial[i].clamp(*lo, *hi);
                projected |= v != trial[i];
                trial[i] = v;
            }
            let (pnorm, predicted, dirder) = if projected {
                // The linear model along the projected step.
                let d = &trial - &z;
                let (gd, quad) = full.along(&d);
                (scaled(&d, &scale), (-2.0 * gd - quad) / cost, gd / cost)
            } else {
                let pnorm = scaled(&d, &scale);
                let damped = lam * pnorm * pnorm;
                // ‖r + Jδ‖² = ‖r‖² − ‖Jδ‖² − 2λ‖Dδ‖² at the damped step (‖Jδ‖² = −gᵀδ − λ‖Dδ‖²).
                let jd2 = (-ne.g.dot(&d) - damped).max(0.0);
                (pnorm, (jd2 + 2.0 * damped) / cost, -(jd2 + damped) / cost)
            };
            if report.jacobians == 1 && report.evaluations == 1 {
                delta = delta.min(pnorm);
            }
            p.set_params(&trial);
            report.evaluations += 1;
            let new = p
                .residuals()
                .map(|v| (v.norm_squared(), v))
                .filter(|(c, _)| c.is_finite());
            let new_cost = new.as_ref().map_or(f64::INFINITY, |(c, _)| *c);
            let actual = if new_cost.is_finite() {
                1.0 - new_cost / cost
            } else {
                -1.0
            };
            let ratio = if predicted > 0.0 {
                actual / predicted
            } else {
                0.0
            };
            // The trust radius, as MINPACK updates it.
            if ratio <= 0.25 {
                let mut temp = if actual >= 0.0 {
                    0.5
                } else if dirder >= 0.0 {
                    // A projected step that is no descent: MINPACK's ratio assumes one.
                    0.1
                } else {
                    0.5 * dirder / (dirder + 0.5 * actual)
                };
                if 0.1 * (new_cost / cost).sqrt() >= 1.0 || temp < 0.1 {
                    temp = 0.1;
                }
                delta = temp * delta.min(10.0 * pnorm);
                lambda /= temp;
            } else if lambda == 0.0 || ratio >= 0.75 {
                delta = 2.0 * pnorm;
                lambda *= 0.5;
            }
            let small = actual.abs() <= settings.ftol && predicted <= settings.ftol && ratio <= 2.0;
            let xnorm = scaled(&z, &scale);
            if ratio >= 1e-4 {
                if let Some((c, v)) = new {
                    z = trial;
                    r = v;
                    cost = c;
                    report.cost = cost;
                    if small {
                        report.stop = Stop::Ftol;
                        return (z, report);
                    }
                    if delta <= settings.xtol * scaled(&z, &scale) {
                        report.stop = Stop::Xtol;
                        return (z, report);
                    }
                    break;
                }
            }
            if small {
                report.stop = Stop::Ftol;
                p.restore(saved);
                return (z, report);
            }
            if delta <= settings.xtol * xnorm {
                report.stop = Stop::Xtol;
                p.restore(saved);
                return (z, report);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
    use nalgebra::storage::Owned;

    /// Three "runs" of a curve y = a·exp(−θ₁t) + b·sin(θ₂t) + c + d·t with θ shared and
    /// (a, b, c, d) per run: nonlinear in θ, the block structure of the fits.
    #[derive(Clone)]
    struct Curves {
        t: Vec<f64>,
        y: Vec<Vec<f64>>,
        z: DVector<f64>,
        r: Option<DVector<f64>>,
        bounds: Vec<[f64; 2]>,
        /// The largest first shared parameter evaluated.
        highest: f64,
    }

    fn model(t: f64, th: &[f64], n: &[f64]) -> f64 {
        n[0] * (-th[0] * t).exp() + n[1] * (th[1] * t).sin() + n[2] + n[3] * t
    }

    impl Curves {
        fn new() -> Curves {
            let t: Vec<f64> = (0..60).map(|i| 0.05 * i as f64).collect();
            let truth = [0.8, 2.3];
            let runs = [
                [1.0, 0.5, 0.1, -0.2],
                [2.0, -0.3, 0.0, 0.1],
                [0.5, 0.8, -0.4, 0.3],
            ];
            let y = runs
                .iter()
                .enumerate()
                .map(|(r, n)| {
                    t.iter()
                        .enumerate()
                        // A deterministic misfit, so that the optimum is not at r = 0.
                        .map(|(i, &t)| model(t, &truth, n) + 0.01 * ((7 * i + 3 * r) as f64).sin())
                        .collect()
                })
                .collect();
            Curves {
                t,
                y,
                z: DVector::zeros(2 + 12),
                r: None,
                bounds: vec![[f64::NEG_INFINITY, f64::INFINITY]; 2],
                highest: f64::NEG_INFINITY,
            }
        }
        fn eval(&mut self, z: &DVector<f64>) {
            self.z = z.clone();
            self.highest = self.highest.max(z[0]);
            let mut v = Vec::new();
            for (r, y) in self.y.iter().enumerate() {
                let n = &z.as_slice()[2 + 4 * r..6 + 4 * r];
                for (t, y) in self.t.iter().zip(y) {
                    v.push(y - model(*t, &z.as_slice()[..2], n));
                }
            }
            self.r = Some(DVector::from_vec(v));
        }
        fn jac(&self) -> DMatrix<f64> {
            let m = self.t.len();
            let mut j = DMatrix::zeros(3 * m, 14);
            let z = self.z.as_slice();
            for r in 0..3 {
                let n = &z[2 + 4 * r..6 + 4 * r];
                for (i, &t) in self.t.iter().enumerate() {
                    let row = r * m + i;
                    j[(row, 0)] = n[0] * t * (-z[0] * t).exp();
                    j[(row, 1)] = -n[1] * t * (z[1] * t).cos();
                    j[(row, 2 + 4 * r)] = -(-z[0] * t).exp();
                    j[(row, 3 + 4 * r)] = -(z[1] * t).sin();
                    j[(row, 4 + 4 * r)] = -1.0;
                    j[(row, 5 + 4 * r)] = -t;
                }
            }
            j
        }
    }

    impl BlockProblem for Curves {
        type State = Curves;
        fn shared(&self) -> usize {
            2
        }
        fn run_rows(&self) -> Vec<Range<usize>> {
            let m = self.t.len();
            (0..3).map(|r| r * m..(r + 1) * m).collect()
        }
        fn set_params(&mut self, z: &DVector<f64>) {
            self.eval(z)
        }
        fn residuals(&self) -> Option<DVector<f64>> {
            self.r.clone()
        }
        fn jacobian(&self) -> Option<DMatrix<f64>> {
            Some(self.jac())
        }
        fn save(&self) -> Curves {
            self.clone()
        }
        fn restore(&mut self, s: Curves) {
            *self = s;
        }
        fn shared_bounds(&self) -> Vec<[f64; 2]> {
            self.bounds.clone()
        }
    }

    impl LeastSquaresProblem<f64, Dyn, Dyn> for Curves {
        type ResidualStorage = Owned<f64, Dyn>;
        type JacobianStorage = Owned<f64, Dyn, Dyn>;
        type ParameterStorage = Owned<f64, Dyn>;
        fn set_params(&mut self, z: &DVector<f64>) {
            self.eval(z)
        }
        fn params(&self) -> DVector<f64> {
            self.z.clone()
        }
        fn residuals(&self) -> Option<DVector<f64>> {
            self.r.clone()
        }
        fn jacobian(&self) -> Option<DMatrix<f64>> {
            Some(self.jac())
        }
    }

    /// A start away from the curves' optimum (shared rates 0.3 and 2.6 against 0.8 and 2.3).
    fn away() -> DVector<f64> {
        DVector::from_vec(vec![
            0.3, 2.6, 0.5, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0,
        ])
    }

    /// Stopping rules tight enough that the minimiser stops at the optimum.
    const TIGHT: Settings = Settings {
        ftol: 1e-12,
        xtol: 1e-12,
        max_evaluations: 2000,
    };

    /// The Schur-eliminated damped step equals the dense solve of (JᵀJ + diag(damp))δ = −Jᵀr,
    /// with and without damping, and with no shared parameter at all.
    #[test]
    fn the_eliminated_step_is_the_dense_one() {
        let mut c = Curves::new();
        let z0 = DVector::from_vec(vec![
            0.5, 2.0, 1.2, 0.4, 0.0, 0.0, 1.5, -0.2, 0.1, 0.0, 0.7, 0.6, -0.2, 0.2,
        ]);
        c.eval(&z0);
        let (j, r) = (c.jac(), c.r.clone().unwrap());
        for lam in [0.0, 1e-3, 0.7] {
            let ne = Normal::of(&j, &r, 2, &c.run_rows());
            let damp = DVector::from_iterator(14, (0..14).map(|i| lam * (1.0 + i as f64)));
            let d = ne.step(&damp).unwrap();
            let h = j.transpose() * &j + DMatrix::from_diagonal(&damp);
            let dense = h.lu().solve(&(-(j.transpose() * &r))).unwrap();
            assert!((&d - &dense).norm() <= 1e-9 * dense.norm(), "λ = {lam}");
        }
        // No shared parameter: each run's block alone.
        let j0 = j.columns(2, 12).into_owned();
        let ne = Normal::of(&j0, &r, 0, &c.run_rows());
        let d = ne.step(&DVector::zeros(12)).unwrap();
        let dense = (j0.transpose() * &j0)
            .lu()
            .solve(&(-(j0.transpose() * &r)))
            .unwrap();
        assert!((&d - &dense).norm() <= 1e-9 * dense.norm());
    }

    /// From a start away from the optimum, the structured minimiser and the general
    /// `levenberg-marquardt` crate reach the same optimum (cost and parameters), near the
    /// curves' true shared rates; the problem is left at the point returned.
    #[test]
    fn the_structured_minimiser_finds_the_general_one_s_optimum() {
        let z0 = away();
        let mut ours = Curves::new();
        ours.eval(&z0);
        let settings = TIGHT;
        let (z, report) = minimize(&mut ours, &z0, settings);
        assert!(report.stop.converged(), "{report:?}");
        assert_eq!(z, ours.z);
        assert!((ours.r.as_ref().unwrap().norm_squared() - report.cost).abs() < 1e-15);
        let mut general = Curves::new();
        general.eval(&z0);
        let (general, _) = LevenbergMarquardt::new()
            .with_ftol(1e-12)
            .with_xtol(1e-12)
            .minimize(general);
        let cost_general = general.r.as_ref().unwrap().norm_squared();
        assert!(
            (report.cost - cost_general).abs() <= 1e-9 * cost_general,
            "{} vs {cost_general}",
            report.cost
        );
        assert!((&z - &general.z).norm() <= 1e-5, "{z} vs {}", general.z);
        assert!(
            (z[0] - 0.8).abs() < 0.02 && (z[1] - 2.3).abs() < 0.02,
            "{z}"
        );
        // A start already at the optimum stops there.
        let mut again = Curves::new();
        again.eval(&z);
        let (z2, r2) = minimize(&mut again, &z, settings);
        assert!(
            r2.stop.converged()
                && r2.cost <= report.cost * (1.0 + 1e-12)
                && (&z2 - &z).norm() < 1e-5,
            "{r2:?}"
        );
    }

    /// The budget stops the minimiser and leaves the problem at the best point it found.
    #[test]
    fn the_budget_stops_at_the_best_point_found() {
        let z0 = away();
        let mut c = Curves::new();
        c.eval(&z0);
        let start = c.r.as_ref().unwrap().norm_squared();
        let (z, report) = minimize(
            &mut c,
            &z0,
            Settings {
                ftol: 1e-15,
                xtol: 1e-15,
                max_evaluations: 3,
            },
        );
        assert_eq!(report.stop, Stop::Budget);
        assert_eq!(report.evaluations, 3);
        assert_eq!(z, c.z);
        let now = c.r.as_ref().unwrap().norm_squared();
        assert!(now <= start && (now - report.cost).abs() < 1e-15);
    }

    /// A shared parameter that the data push beyond its bound (the curves' decay rate, 0.8,
    /// bounded above at 0.6) ends exactly at the bound, with the first-order conditions of the
    /// bounded problem met: the descent direction points out of the bound, and the gradient
    /// of every other parameter vanishes; and it gets there in a few Jacobians. Every trial
    /// point respects the bound.
    #[test]
    fn a_bound_holds_a_parameter_that_the_data_push_outside() {
        let z0 = away();
        let mut c = Curves::new();
        c.bounds[0] = [0.0, 0.6];
        c.eval(&z0);
        let settings = TIGHT;
        let (z, report) = minimize(&mut c, &z0, settings);
        assert!(report.stop.converged(), "{report:?}");
        assert_eq!(z[0], 0.6, "{z}");
        let (j, r) = (c.jac(), c.r.clone().unwrap());
        let g = j.transpose() * &r;
        assert!(
            g[0] < 0.0,
            "the cost falls as the rate grows past its bound: {g}"
        );
        for i in 1..z.len() {
            let scale = j.column(i).norm() * r.norm();
            assert!(
                g[i].abs() <= 1e-6 * scale,
                "parameter {i}: gradient {}",
                g[i]
            );
        }
        assert!(report.jacobians <= 30, "{report:?}");
        assert_eq!(c.highest, 0.6, "a trial point beyond the bound");
        // Started at the bound itself (held there from the first Jacobian), and with the other
        // shared rate at the far side of its optimum: the same bounded optimum.
        let mut from_bound = z0.clone();
        from_bound[0] = 0.6;
        from_bound[1] = 2.0;
        let mut b = Curves::new();
        b.bounds[0] = [0.0, 0.6];
        b.eval(&from_bound);
        let (zb, rb) = minimize(&mut b, &from_bound, settings);
        assert!(rb.stop.converged(), "{rb:?}");
        assert_eq!(b.highest, 0.6, "a trial point beyond the bound");
        assert!((&zb - &z).norm() <= 1e-6, "{zb} vs {z}");
        assert!((rb.cost - report.cost).abs() <= 1e-9 * report.cost);
    }
}
