//! Output-error fitting with Levenberg–Marquardt (the `levenberg-marquardt` crate): physical
//! parameters shared by all runs, nuisance parameters (gait phase, initial pose) per run.
//!
//! Residuals are measured minus predicted observed pose at every `ok` frame: Δx, Δy \[m\] and
//! L_θ·Δθ with L_θ = 0.1 m/rad (a heading error of 0.1 rad weighs like 1 cm). A robust Huber
//! loss is available (`Loss::Huber`): each residual r becomes sign(r)·√(2ρ(r)).
//!
//! Bounded physical parameters are searched through x = exp(ln lo + (ln hi − ln lo)(1 + sin z)/2)
//! (positive, bounded, smooth). Uncertainties come from the Jacobian in the physical parameters
//! at the optimum: C = s² (JᵀJ)⁻¹ · n/n_eff, where n_eff = n/τ with τ the integrated
//! autocorrelation time of the residuals (Geyer's initial monotone sequence; tracking errors
//! are not white) — the local figure model comparisons use — and the reported 95 % interval
//! is the widest of that, a sandwich clustered over time blocks and one clustered by run
//! ([`super::intervals`]), which hold when the model is wrong.

use super::lm::BlockProblem;
use super::model::{predict_with_joints, Model, Nuisance, Param};
use super::run::Run;
use super::EstimateError;
use crate::dynamics::{Plan, StepPlan};
use crate::geometry::unwrap_near;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use std::f64::consts::PI;

/// Relative tolerance of the optimiser on the cost and on the parameters for `fit`: a
/// relative change of 1e-8 in the RSS leaves the estimates within ~0.01 standard errors.
pub const FIT_TOL: f64 = 1e-8;

/// The same for model selection when the residuals' effective count is not known: a
/// relative change of 1e-6 in the RSS moves a BIC by n_eff·1e-6 (≈ 0.01 for 10 000
/// effective residuals) and the estimates by ~0.1 standard errors.
pub const SELECT_TOL: f64 = 1e-6;

/// How far from its optimum a model-selection fit may stop, in BIC units: a hundredth of a
/// unit, a thousandth of the decisive margin (−10).
pub const SELECT_BIC_TOL: f64 = 0.01;

/// Model selection's relative tolerance on the RSS for residuals of `n_eff` effective
/// samples (the model being extended's, which its ΔBICs are counted in): a relative change
/// ε moves a BIC by n_eff·ε, so ε = [`SELECT_BIC_TOL`]/n_eff leaves every ΔBIC within
/// 0.01 of its optimum's and the estimates within ~0.1 standard errors (a step δ standard
/// errors from the optimum changes the RSS by δ²/n_eff of itself). Kept within
/// [1e-7, 1e-4]; [`SELECT_TOL`] when `n_eff` is not a count. The same tolerance bounds the
/// step (`lm`'s xtol, relative to the scaled parameters, nuisance included), a test without
/// that guarantee: on the practice runs it ended 6 of 46 fits (8 at 1e-6), the one with a
/// counterpart 0.006 in BIC above it. On the six practice runs
/// (n_eff ≈ 136) this is 7.4e-5 where a fixed 1e-6 spent a quarter of the diagnosis's
/// Jacobians on ΔBIC changes below 0.01.
pub fn select_tol(n_eff: f64) -> f64 {
    if n_eff.is_finite() && n_eff >= 1.0 {
        (SELECT_BIC_TOL / n_eff).clamp(1e-7, 1e-4)
    } else {
        SELECT_TOL
    }
}

/// Heading weight [m/rad].
pub const HEADING_WEIGHT: f64 = 0.1;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Loss {
    Squared,
    /// Huber with this scale \[m\].
    Huber(f64),
}

/// Residuals of one run, [Δx, Δy, L_θ Δθ] per ok frame.
pub fn run_residuals(model: &Model, run: &Run, n: &Nuisance) -> Option<Vec<f64>> {
    run_residuals_planned(model, run, n, Plan::Adaptive)
}

/// [`run_residuals`], recording or replaying the integrator's steps.
pub fn run_residuals_planned(
    model: &Model,
    run: &Run,
    n: &Nuisance,
    plan: Plan,
) -> Option<Vec<f64>> {
    let fixes: Vec<_> = run.track.ok().copied().collect();
    let times: Vec<f64> = fixes.iter().map(|f| f.t).collect();
    let pred = predict_with_joints(model, &run.gait, n, &times, plan).ok()?;
    let mut r = Vec::with_capacity(run.residual_len());
    for (f, (p, _)) in fixes.iter().zip(&pred) {
        r.push(f.pose[0] - p[0]);
        r.push(f.pose[1] - p[1]);
        r.push(HEADING_WEIGHT * (unwrap_near(f.pose[2], p[2], 2.0 * PI) - p[2]));
    }
    // Joint angles, each weighted by the position noise over its own.
    if let Some(post) = &run.posture {
        for (i, phi) in &post.fixes {
            let model_phi = &pred.get(*i)?.1;
            for (j, m) in phi.iter().enumerate() {
                let w = post.weight_m_per_rad.get(j).copied().unwrap_or(0.0);
                r.push(w * crate::vision::posture::wrap(m - model_phi.get(j)?));
            }
        }
    }
    r.iter().all(|v| v.is_finite()).then_some(r)
}

fn robust(r: f64, loss: Loss) -> f64 {
    match loss {
        Loss::Squared => r,
        Loss::Huber(k) => {
            if r.abs() <= k {
                r
            } else {
                r.signum() * (2.0 * k * (r.abs() - 0.5 * k)).sqrt()
            }
        }
    }
}

/// d robust(r) / dr.
fn robust_slope(r: f64, loss: Loss) -> f64 {
    match loss {
        Loss::Squared => 1.0,
        Loss::Huber(k) => {
            if r.abs() <= k {
                1.0
            } else {
                k / (2.0 * k * (r.abs() - 0.5 * k)).sqrt()
            }
        }
    }
}

/// What a fit estimates and how.
pub struct FitSetup<'a> {
    pub params: Vec<Param>,
    /// Initial values of the physical parameters (same order).
    pub initial: Vec<f64>,
    pub loss: Loss,
    pub runs: &'a [Run],
    /// Each run's own model (its model file), before the shared parameters are set.
    pub models: Vec<Model>,
    /// Start the nuisance parameters here (a previous fit's) instead of a grid search.
    pub start: Option<Vec<Nuisance>>,
    /// Relative tolerance of the optimiser on the cost and the parameters ([`FIT_TOL`]).
    pub tol: f64,
    /// At most this many residual evaluations (the optimiser stops early with a warning).
    pub max_evaluations: usize,
    /// Compute the Jacobian at the optimum, hence the uncertainties (false: estimates only,
    /// e.g. for cross-validation folds).
    pub uncertainties: bool,
}

/// Evaluation budget of `fit`.
pub const FIT_EVALUATIONS: usize = 3000;

impl<'a> FitSetup<'a> {
    /// A fit of `runs` (each with its model) at `fit`'s own settings: no physical parameter
    /// (phase and pose only), squared loss, a grid start, [`FIT_TOL`], [`FIT_EVALUATIONS`],
    /// uncertainties. Fill the rest with struct-update syntax.
    pub fn new(runs: &'a [Run], models: Vec<Model>) -> FitSetup<'a> {
        FitSetup {
            params: Vec::new(),
            initial: Vec::new(),
            loss: Loss::Squared,
            runs,
            models,
            start: None,
            tol: FIT_TOL,
            max_evaluations: FIT_EVALUATIONS,
            uncertainties: true,
        }
    }
}

struct Problem<'a> {
    setup: &'a FitSetup<'a>,
    z: DVector<f64>,
    /// Residual blocks per run, at `z`.
    blocks: Vec<Option<Vec<f64>>>,
    /// The integrator's steps of each run at `z`, which the Jacobian's columns replay.
    plans: Vec<StepPlan>,
}

/// Search coordinate of a parameter: its range mapped onto \[−1, 1\], log-scaled for a
/// positive range, linear otherwise. The range's ends are bounds of the minimiser
/// ([`super::lm`] projects its steps on them). An earlier version mapped z through sin,
/// which needs no bounds, but its flat ends make Gauss–Newton step badly near an optimum at
/// a bound when the misfit is large (the residuals' curvature there, which the linear model
/// omits, dominates): fits crawled to a drag coefficient's lower bound for 50–90 Jacobians.
fn to_x(def: &Param, z: f64) -> f64 {
    let s = 0.5 * (1.0 + z.clamp(-1.0, 1.0));
    if def.lo() <= 0.0 {
        return def.lo() + (def.hi() - def.lo()) * s;
    }
    let (a, b) = (def.lo().ln(), def.hi().ln());
    (a + (b - a) * s).exp()
}

/// dx/dz of [`to_x`] at z.
fn dx_dz(def: &Param, z: f64) -> f64 {
    if def.lo() <= 0.0 {
        return 0.5 * (def.hi() - def.lo());
    }
    0.5 * (def.hi().ln() - def.lo().ln()) * to_x(def, z)
}

/// Where a fit's parameters hold the uniform current's components (`current.V_x`, `.V_y`).
#[derive(Debug, Clone, Copy)]
struct FittedCurrent {
    x: usize,
    y: usize,
}

/// The fitted uniform current among `params`, when both its components are free.
fn fitted_current(params: &[Param]) -> Option<FittedCurrent> {
    let at = |name: &str| params.iter().position(|p| p.name() == name);
    Some(FittedCurrent {
        x: at("current.V_x")?,
        y: at("current.V_y")?,
    })
}

/// Whether a fit of `params` takes the initial-heading column of a run with model `m` from
/// the current's columns, without a simulation: `m`'s only tie to the pool's frame is a
/// uniform current (every effect's law frame-invariant), whose components are both among
/// `params` and which is the water's whole velocity in `m`.
pub fn heading_from_current(m: &Model, params: &[Param]) -> bool {
    let Some(c) = fitted_current(params) else {
        return false;
    };
    let v = nalgebra::Vector2::new(params[c.x].get(m), params[c.y].get(m));
    let (_, effects) = m.build();
    m.translation_invariant() && !m.frame_invariant() && effects.fluid_env().current == v
}

fn to_z(def: &Param, x: f64) -> f64 {
    let x = x.clamp(def.lo(), def.hi());
    let s = if def.lo() <= 0.0 {
        2.0 * (x - def.lo()) / (def.hi() - def.lo()) - 1.0
    } else {
        let (a, b) = (def.lo().ln(), def.hi().ln());
        2.0 * (x.ln() - a) / (b - a) - 1.0
    };
    s.clamp(-1.0, 1.0)
}

impl<'a> Problem<'a> {
    fn k(&self) -> usize {
        self.setup.params.len()
    }
    fn phys(&self, z: &DVector<f64>) -> Vec<f64> {
        self.setup
            .params
            .iter()
            .enumerate()
            .map(|(i, d)| to_x(d, z[i]))
            .collect()
    }
    fn nuisance(&self, z: &DVector<f64>, r: usize) -> Nuisance {
        let o = self.k() + 4 * r;
        Nuisance {
            time_offset_s: z[o],
            initial_pose: [z[o + 1], z[o + 2], z[o + 3]],
        }
    }
    fn model(&self, x: &[f64], r: usize) -> Model {
        let mut m = self.setup.models[r].clone();
        for (d, v) in self.setup.params.iter().zip(x) {
            d.set(&mut m, *v);
        }
        m.servo_fixed = !self.setup.params.iter().any(Param::is_servo);
        m
    }
    /// Residuals of run `r` at `z`, taking the steps of the current plan of that run.
    fn block(&self, z: &DVector<f64>, r: usize) -> Option<Vec<f64>> {
        let x = self.phys(z);
        run_residuals_planned(
            &self.model(&x, r),
            &self.setup.runs[r],
            &self.nuisance(z, r),
            match self.plans.get(r) {
                Some(p) => Plan::Replay(p),
                None => Plan::Adaptive,
            },
        )
    }
    fn all_blocks(&self, z: &DVector<f64>) -> Vec<(Option<Vec<f64>>, StepPlan)> {
        let x = self.phys(z);
        (0..self.setup.runs.len())
            .into_par_iter()
            .map(|r| {
                let mut plan = StepPlan::default();
                let b = run_residuals_planned(
                    &self.model(&x, r),
                    &self.setup.runs[r],
                    &self.nuisance(z, r),
                    Plan::Record(&mut plan),
                );
                (b, plan)
            })
            .collect()
    }
    /// ∂(robust residual)/∂(initial pose component `c`: 1 = x₀, 2 = y₀, 3 = θ₀) of run `r`:
    /// for a translation-invariant model shifting the initial pose shifts the prediction (x₀,
    /// y₀); for a frame-invariant one turning its heading turns the prediction about (x₀, y₀).
    fn rigid_column(&self, r: usize, c: usize, base: &[f64]) -> Vec<f64> {
        let n = self.nuisance(&self.z, r);
        let [x0, y0, _] = n.initial_pose;
        let slope = |v: f64| robust_slope(v, self.setup.loss);
        let mut col = Vec::with_capacity(base.len());
        for (f, b) in self.setup.runs[r].track.ok().zip(base.chunks(3)) {
            let (px, py) = (f.pose[0] - b[0], f.pose[1] - b[1]);
            let d = match c {
                1 => [-1.0, 0.0, 0.0],
                2 => [0.0, -1.0, 0.0],
                _ => [py - y0, -(px - x0), -HEADING_WEIGHT],
            };
            col.extend((0..3).map(|i| d[i] * slope(b[i])));
        }
        col
    }
    /// ∂(robust residual)/∂θ₀ of run `r` (rows `rows` of `jac`, whose current columns are
    /// filled) for a model whose only tie to the pool's frame is the uniform current V:
    /// turning the start by δ gives the prediction of the start with the current turned by
    /// −δ, turned by δ about (x₀, y₀), so ∂/∂θ₀ = (the rigid turn's column) + V_y ∂/∂V_x −
    /// V_x ∂/∂V_y. The current's columns are in the search coordinate z; divided by dV/dz
    /// they are ∂/∂V. No simulation, where the difference costs one per run; tested against
    /// that difference (`initial_pose_columns_equal_finite_differences` in `tests/it/compare.rs`).
    fn current_heading_column(
        &self,
        r: usize,
        base: &[f64],
        c: &FittedCurrent,
        x: &[f64],
        jac: &DMatrix<f64>,
        rows: std::ops::Range<usize>,
    ) -> DVector<f64> {
        let params = &self.setup.params;
        let (vx, vy) = (x[c.x], x[c.y]);
        let (sx, sy) = (
            dx_dz(&params[c.x], self.z[c.x]),
            dx_dz(&params[c.y], self.z[c.y]),
        );
        let mut col = DVector::zeros(jac.nrows());
        for (i, v) in self.rigid_column(r, 3, base).into_iter().enumerate() {
            col[rows.start + i] = v;
        }
        for i in rows {
            col[i] += vy * jac[(i, c.x)] / sx - vx * jac[(i, c.y)] / sy;
        }
        col
    }
    fn sizes(&self) -> Vec<usize> {
        self.setup.runs.iter().map(|r| r.residual_len()).collect()
    }
    fn steps(&self) -> Vec<f64> {
        let mut h = vec![1e-5; self.k()];
        for _ in self.setup.runs {
            h.extend([1e-4, 1e-5, 1e-5, 1e-5]);
        }
        h
    }
}

impl BlockProblem for Problem<'_> {
    type State = (DVector<f64>, Vec<Option<Vec<f64>>>, Vec<StepPlan>);
    fn shared(&self) -> usize {
        self.k()
    }
    fn run_rows(&self) -> Vec<std::ops::Range<usize>> {
        let mut at = 0;
        self.sizes()
            .into_iter()
            .map(|s| {
                at += s;
                at - s..at
            })
            .collect()
    }
    fn set_params(&mut self, z: &DVector<f64>) {
        self.z.copy_from(z);
        let (blocks, plans) = self.all_blocks(z).into_iter().unzip();
        self.blocks = blocks;
        self.plans = plans;
    }
    fn residuals(&self) -> Option<DVector<f64>> {
        let mut v = Vec::new();
        for b in &self.blocks {
            v.extend(b.as_ref()?.iter().map(|r| robust(*r, self.setup.loss)));
        }
        Some(DVector::from_vec(v))
    }
    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let sizes = self.sizes();
        let offsets: Vec<usize> = sizes
            .iter()
            .scan(0, |acc, s| {
                let o = *acc;
                *acc += s;
                Some(o)
            })
            .collect();
        let m: usize = sizes.iter().sum();
        let h = self.steps();
        let k = self.k();
        let base: Vec<Vec<f64>> = self.blocks.iter().cloned().collect::<Option<_>>()?;
        // Runs whose model is the same in any rotated and shifted frame: their initial-pose
        // columns are those of a rigid motion of the prediction (exact, no simulation); in
        // any shifted frame (a uniform current): their translation columns. A run whose only
        // tie to the pool's frame is a fitted uniform current: its heading column from the
        // current's columns (`current_heading_column`).
        let x = self.phys(&self.z);
        let current = fitted_current(&self.setup.params);
        let rigid: Vec<[bool; 3]> = (0..self.setup.runs.len())
            .map(|r| {
                let m = self.model(&x, r);
                let (shift, turn) = (m.translation_invariant(), m.frame_invariant());
                [shift, turn, heading_from_current(&m, &self.setup.params)]
            })
            .collect();
        // One column per parameter; a nuisance column touches only its own run.
        let cols: Vec<Option<Vec<(usize, f64)>>> = (0..self.z.len())
            .into_par_iter()
            .map(|j| {
                let exact = j >= k && {
                    let (r, c) = ((j - k) / 4, (j - k) % 4);
                    match c {
                        1 | 2 => rigid[r][0],
                        3 => rigid[r][1],
                        _ => false,
                    }
                };
                // Filled below from the current's columns.
                if j >= k && (j - k) % 4 == 3 && rigid[(j - k) / 4][2] {
                    return Some(Vec::new());
                }
                if exact {
                    let r = (j - k) / 4;
                    return Some(
                        self.rigid_column(r, (j - k) % 4, &base[r])
                            .into_iter()
                            .enumerate()
                            .map(|(i, d)| (offsets[r] + i, d))
                            .collect(),
                    );
                }
                // At a shared parameter's upper bound the difference is taken inwards.
                let h = if j < k && self.z[j] + h[j] > 1.0 {
                    -h[j]
                } else {
                    h[j]
                };
                let mut z = self.z.clone();
                z[j] += h;
                let runs: Vec<usize> = if j < k {
                    (0..self.setup.runs.len()).collect()
                } else {
                    vec![(j - k) / 4]
                };
                let mut col = Vec::new();
                for r in runs {
                    let b = self.block(&z, r)?;
                    for (i, (v, v0)) in b.iter().zip(&base[r]).enumerate() {
                        let d = (robust(*v, self.setup.loss) - robust(*v0, self.setup.loss)) / h;
                        col.push((offsets[r] + i, d));
                    }
                }
                Some(col)
            })
            .collect();
        let mut jac = DMatrix::zeros(m, self.z.len());
        for (j, c) in cols.into_iter().enumerate() {
            for (i, v) in c? {
                jac[(i, j)] = v;
            }
        }
        if let Some(c) = current {
            for (r, _) in rigid.iter().enumerate().filter(|(_, f)| f[2]) {
                let rows = offsets[r]..offsets[r] + sizes[r];
                let col = self.current_heading_column(r, &base[r], &c, &x, &jac, rows);
                jac.column_mut(k + 4 * r + 3).copy_from(&col);
            }
        }
        Some(jac)
    }
    fn shared_bounds(&self) -> Vec<[f64; 2]> {
        vec![[-1.0, 1.0]; self.k()]
    }
    fn save(&self) -> Self::State {
        (self.z.clone(), self.blocks.clone(), self.plans.clone())
    }
    fn restore(&mut self, (z, blocks, plans): Self::State) {
        self.z = z;
        self.blocks = blocks;
        self.plans = plans;
    }
}

/// One estimated physical parameter.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Estimate {
    pub name: String,
    pub unit: String,
    pub value: f64,
    /// None when the uncertainty could not be estimated.
    pub stderr: Option<f64>,
    /// The 95 % interval: the widest of three estimates (`intervals`), which holds under a
    /// model's misfit.
    pub ci95: Option<[f64; 2]>,
    /// How `ci95` (and `stderr`) was obtained.
    pub ci95_method: Option<super::intervals::IntervalMethod>,
    /// The white-noise standard error × √(n/n_eff) alone: the local curvature, which the
    /// diagnosis' tests of an effect's presence read (they compare models on the same data,
    /// where a common misfit cancels).
    #[serde(skip)]
    pub stderr_local: Option<f64>,
    pub at_bound: bool,
}

/// The outcome of a fit.
#[derive(Debug, Clone)]
pub struct FitResult {
    pub estimates: Vec<Estimate>,
    /// Correlations between the physical parameters (k × k), when estimable.
    pub correlation: Option<DMatrix<f64>>,
    pub nuisance: Vec<Nuisance>,
    /// Fitted models per run.
    pub models: Vec<Model>,
    pub warnings: Vec<String>,
    /// Sum of squared (raw) residuals and their count.
    pub rss: f64,
    pub n: usize,
    /// Effective sample size after the autocorrelation correction.
    pub n_eff: f64,
    pub iterations: usize,
    /// ∂residual/∂parameter at the optimum (n × (k + 4 runs)): physical parameters in their
    /// units, then each run's time offset and initial pose. None when a column failed.
    pub jacobian: Option<DMatrix<f64>>,
    /// The raw residuals at the optimum, runs concatenated (as in `jacobian`'s rows).
    pub residuals: Vec<f64>,
}

/// A run's residual block as time series: Δx, Δy, L_θΔθ over the ok fixes, then each joint's
/// weighted angle residual over the posture's fixes.
pub fn components(run: &Run, block: &[f64]) -> Vec<Vec<f64>> {
    let pose_len = (3 * run.track.ok().count()).min(block.len());
    let (pose, joints) = block.split_at(pose_len);
    let mut out: Vec<Vec<f64>> = (0..3)
        .map(|c| pose.iter().skip(c).step_by(3).copied().collect())
        .collect();
    let nj = run
        .posture
        .as_ref()
        .map_or(0, |_| run.model.body.n_joints());
    if nj > 0 {
        out.extend((0..nj).map(|j| joints.iter().skip(j).step_by(nj).copied().collect()));
    }
    out
}

/// Integrated autocorrelation time τ = 1 + 2 Σ_k ρ_k of the residual series, pooled over runs
/// and components, by Geyer's initial monotone sequence estimator (sums of adjacent pairs
/// Γ_m = ρ_2m + ρ_2m+1, kept while positive and non-increasing). Tracking errors follow the
/// body's shape through the gait, so their autocorrelation oscillates and decays slowly; a
/// window that stops at the first small ρ would miss that. n/τ is the effective number of
/// independent residuals.
fn autocorrelation_time(runs: &[Run], blocks: &[Vec<f64>]) -> f64 {
    let series: Vec<Vec<f64>> = runs
        .iter()
        .zip(blocks)
        .flat_map(|(r, b)| components(r, b))
        .filter(|s| s.len() > 4)
        .map(|s| {
            let mean = s.iter().sum::<f64>() / s.len() as f64;
            s.iter().map(|v| v - mean).collect()
        })
        .collect();
    let var: f64 = series.iter().flatten().map(|v| v * v).sum();
    if var <= 0.0 {
        return 1.0;
    }
    let rho = |k: usize| -> f64 {
        let mut c = 0.0;
        for s in &series {
            for i in k..s.len() {
                c += s[i] * s[i - k];
            }
        }
        c / var
    };
    let max_lag = series.iter().map(|s| s.len() / 2).max().unwrap_or(0);
    let mut sum = 0.0;
    let mut prev = f64::INFINITY;
    let mut m = 0;
    while 2 * m < max_lag {
        let gamma = (rho(2 * m) + rho(2 * m + 1)).min(prev);
        if gamma <= 0.0 {
            break;
        }
        sum += gamma;
        prev = gamma;
        m += 1;
    }
    (2.0 * sum - 1.0).max(1.0)
}

/// Best initial time offset per run by a grid over one gait period (the cost is periodic in
/// it, with local minima), each with the run's first fix as initial pose.
fn initial_nuisance(model: &Model, run: &Run) -> Nuisance {
    let first = run.track.ok().next().map(|f| f.pose).unwrap_or([0.0; 3]);
    let period = run.gait.period().max(1e-3);
    let grid = 16;
    let candidates: Vec<(f64, Nuisance)> = (0..grid)
        .into_par_iter()
        .map(|i| {
            let n = Nuisance {
                time_offset_s: period * i as f64 / grid as f64,
                initial_pose: first,
            };
            let cost = run_residuals(model, run, &n)
                .map(|r| r.iter().map(|v| v * v).sum::<f64>())
                .unwrap_or(f64::INFINITY);
            (cost, n)
        })
        .collect();
    candidates
        .into_iter()
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|c| c.1)
        .unwrap_or(Nuisance {
            time_offset_s: 0.0,
            initial_pose: first,
        })
}

/// The Jacobian at the optimum (n × (k + 4R)), physical parameters in their own units (not
/// the search transform's), nuisance parameters as they are: the uncertainties, and what a
/// score test of a further parameter projects against. `false` when a column failed or the
/// setup asks for no uncertainties (then the matrix has no columns).
fn optimum_jacobian(
    problem: &Problem,
    x: &[f64],
    blocks: &[Vec<f64>],
    n: usize,
) -> (DMatrix<f64>, bool) {
    let setup = problem.setup;
    let runs = setup.runs;
    let k = setup.params.len();
    let z = &problem.z;
    let p = z.len();
    let k_jac = if setup.uncertainties { k } else { 0 };
    let cols: Vec<Option<Vec<f64>>> = (0..k_jac)
        .into_par_iter()
        .map(|j| {
            let h = 1e-4 * x[j].abs().max(1e-12);
            let mut xp = x.to_vec();
            xp[j] += h;
            let mut col = Vec::with_capacity(n);
            for (r, run) in runs.iter().enumerate() {
                let b = run_residuals_planned(
                    &problem.model(&xp, r),
                    run,
                    &problem.nuisance(z, r),
                    Plan::Replay(&problem.plans[r]),
                )?;
                col.extend(b.iter().zip(&blocks[r]).map(|(v, v0)| (v - v0) / h));
            }
            Some(col)
        })
        .collect();
    let mut jac = DMatrix::zeros(n, if setup.uncertainties { p } else { 0 });
    let mut ok = setup.uncertainties;
    for (j, c) in cols.into_iter().enumerate() {
        match c {
            Some(c) => jac.set_column(j, &DVector::from_vec(c)),
            None => ok = false,
        }
    }
    if !setup.uncertainties {
    } else if let Some(jz) = problem.jacobian() {
        // Raw (non-robust) columns are close enough for the nuisance block.
        for j in k..p {
            jac.set_column(j, &jz.column(j));
        }
    } else {
        ok = false;
    }
    (jac, ok)
}

/// Each physical parameter's estimate with its interval ([`super::intervals::widest`]), their
/// correlations, and the warnings (bound, singular, indistinguishable, wider than the range).
#[allow(clippy::too_many_arguments)]
fn estimates_at(
    setup: &FitSetup,
    z: &DVector<f64>,
    x: &[f64],
    jac: &DMatrix<f64>,
    ok: bool,
    residuals: &[f64],
    (rss, n, n_eff): (f64, usize, f64),
    warnings: &mut Vec<String>,
) -> (Vec<Estimate>, Option<DMatrix<f64>>) {
    let k = setup.params.len();
    let runs = setup.runs;
    let p = z.len();
    let mut estimates = Vec::new();
    let mut correlation = None;
    if k > 0 && !setup.uncertainties {
        for (j, d) in setup.params.iter().enumerate() {
            estimates.push(Estimate {
                name: d.name(),
                unit: d.unit().into(),
                value: x[j],
                stderr: None,
                ci95: None,
                ci95_method: None,
                stderr_local: None,
                at_bound: false,
            });
        }
    } else if k > 0 {
        let dof = (n as f64 - p as f64).max(1.0);
        let s2 = rss / dof;
        let jtj = jac.transpose() * jac;
        let cov = if ok {
            let svd = jtj.clone().svd(false, false);
            let smax = svd.singular_values.max();
            let smin = svd.singular_values.min();
            if smin > 1e-12 * smax && smin > 0.0 {
                jtj.try_inverse().map(|inv| inv * (s2 * n as f64 / n_eff))
            } else {
                None
            }
        } else {
            None
        };
        let local: Vec<Option<f64>> = (0..k)
            .map(|j| {
                cov.as_ref()
                    .map(|c| c[(j, j)])
                    .filter(|v| *v >= 0.0 && v.is_finite())
                    .map(f64::sqrt)
            })
            .collect();
        let robust = if cov.is_some() {
            super::intervals::widest(runs, jac, residuals, k, &local)
        } else {
            vec![None; k]
        };
        if cov.is_none() {
            warnings.push(
                "uncertainties cannot be estimated: the Jacobian is singular (a parameter has no effect, or two parameters have the same effect)"
                    .into(),
            );
        }
        for (j, d) in setup.params.iter().enumerate() {
            let s = (1.0 + z[j]) * 0.5;
            let at_bound = !(1e-4..=1.0 - 1e-4).contains(&s);
            if at_bound {
                warnings.push(format!(
                    "{} = {:.6} {} sits at a bound of its search range [{}, {}]: the data push it outside; its uncertainty is meaningless",
                    d.name(),
                    x[j],
                    d.unit(),
                    d.lo(),
                    d.hi()
                ));
            }
            let se = robust[j].map(|i| i.stderr);
            if let Some(se) = se.filter(|&se| !at_bound && se > (d.hi() - d.lo()).abs()) {
                warnings.push(format!(
                    "{} = {:.6} ± {se:.3} {}: the uncertainty is wider than the whole search range [{}, {}]: the data do not determine it",
                    d.name(),
                    x[j],
                    d.unit(),
                    d.lo(),
                    d.hi()
                ));
            }
            estimates.push(Estimate {
                name: d.name(),
                unit: d.unit().into(),
                value: x[j],
                stderr: se,
                ci95: robust[j].map(|i| [x[j] - i.half_width, x[j] + i.half_width]),
                ci95_method: robust[j].map(|i| i.method),
                stderr_local: local[j],
                at_bound,
            });
        }
        let corr_from = |c: &DMatrix<f64>| {
            let mut r = DMatrix::zeros(k, k);
            for i in 0..k {
                for j in 0..k {
                    r[(i, j)] = c[(i, j)] / (c[(i, i)] * c[(j, j)]).sqrt();
                }
            }
            r
        };
        if let Some(c) = &cov {
            let r = corr_from(c);
            for i in 0..k {
                for j in i + 1..k {
                    if r[(i, j)].abs() > 0.98 {
                        warnings.push(format!(
                            "{} and {} cannot be told apart (correlation {:+.3}): the data constrain only a combination of them",
                            setup.params[i].name(), setup.params[j].name(), r[(i, j)]
                        ));
                    }
                }
            }
            correlation = Some(r);
        } else if k >= 2 {
            // Singular: find the pair whose columns are (nearly) parallel.
            for i in 0..k {
                for j in i + 1..k {
                    let (a, b) = (jac.column(i), jac.column(j));
                    let c = a.dot(&b) / (a.norm() * b.norm()).max(1e-300);
                    if c.abs() > 0.98 {
                        warnings.push(format!(
                            "{} and {} cannot be told apart (their effects on the residuals are parallel, cosine {:+.4})",
                            setup.params[i].name(), setup.params[j].name(), c
                        ));
                    }
                }
            }
        }
    }
    (estimates, correlation)
}

/// Fit the physical parameters (possibly none) and every run's nuisance parameters (started
/// from a grid search over the gait phase).
pub fn fit(setup: &FitSetup) -> Result<FitResult, EstimateError> {
    let k = setup.params.len();
    let runs = setup.runs;
    if runs.is_empty() {
        return Err(EstimateError::NoRuns);
    }
    let mut models0 = setup.models.clone();
    for m in &mut models0 {
        for (d, v) in setup.params.iter().zip(&setup.initial) {
            d.set(m, *v);
        }
    }
    let starts: Vec<Nuisance> = match &setup.start {
        Some(s) if s.len() == runs.len() => s.clone(),
        _ => runs
            .iter()
            .zip(&models0)
            .map(|(r, m)| initial_nuisance(m, r))
            .collect(),
    };
    let mut z0 = Vec::with_capacity(k + 4 * runs.len());
    for (d, v) in setup.params.iter().zip(&setup.initial) {
        z0.push(to_z(d, *v));
    }
    for n in &starts {
        z0.extend([
            n.time_offset_s,
            n.initial_pose[0],
            n.initial_pose[1],
            n.initial_pose[2],
        ]);
    }
    let z0 = DVector::from_vec(z0);
    let mut problem = Problem {
        setup,
        z: z0.clone(),
        blocks: vec![],
        plans: vec![],
    };
    problem.set_params(&z0);
    if problem.blocks.iter().any(|b| b.is_none()) {
        return Err(EstimateError::InitialSimulation);
    }
    // The budget as the general solver this replaced counted it: (n + 1) evaluations per unit
    // of its patience.
    let budget = setup.max_evaluations.div_ceil(z0.len() + 1).max(1) * (z0.len() + 1);
    let (z, report) = super::lm::minimize(
        &mut problem,
        &z0,
        super::lm::Settings {
            ftol: setup.tol,
            xtol: setup.tol,
            max_evaluations: budget,
        },
    );
    debug_assert_eq!(z, problem.z);
    let mut warnings = Vec::new();
    if !report.stop.converged() {
        warnings.push(format!("the optimiser stopped early: {:?}", report.stop));
    }
    let x = problem.phys(&z);
    let blocks: Vec<Vec<f64>> = problem
        .blocks
        .iter()
        .cloned()
        .collect::<Option<_>>()
        .ok_or(EstimateError::OptimumSimulation)?;
    let n: usize = blocks.iter().map(|b| b.len()).sum();
    let rss: f64 = blocks.iter().flatten().map(|v| v * v).sum();
    let tau = autocorrelation_time(runs, &blocks);
    let n_eff = (n as f64 / tau).clamp((k + 4 * runs.len() + 1) as f64, n as f64);
    let (jac, ok) = optimum_jacobian(&problem, &x, &blocks, n);
    let residuals = blocks.concat();
    let (estimates, correlation) = estimates_at(
        setup,
        &z,
        &x,
        &jac,
        ok,
        &residuals,
        (rss, n, n_eff),
        &mut warnings,
    );
    let nuisance: Vec<Nuisance> = (0..runs.len()).map(|r| problem.nuisance(&z, r)).collect();
    let models = (0..runs.len()).map(|r| problem.model(&x, r)).collect();
    Ok(FitResult {
        estimates,
        correlation,
        nuisance,
        models,
        warnings,
        rss,
        n,
        n_eff,
        iterations: report.evaluations,
        jacobian: ok.then_some(jac),
        residuals,
    })
}
