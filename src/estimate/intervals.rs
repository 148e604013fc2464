//! Intervals of a path fit that hold when the model is wrong.
//!
//! A fitted model's residuals are not noise: they are the model's misfit (centimetres,
//! smooth over seconds) plus the tracker's correlated bias (about a millimetre) plus its noise
//! (a third of one). The white-noise covariance s²(JᵀJ)⁻¹ — even scaled by n/n_eff — treats
//! them as independent and gives intervals that exclude the truth. Here the covariance is a
//! sandwich clustered over blocks of time:
//!
//!   C = H⁻¹ (Σ_b g_b g_bᵀ) H⁻¹ · G/(G − 1),   H = JᵀJ,   g_b = Σ_{i ∈ b} J_iᵀ r_i,
//!
//! over every parameter (physical and each run's nuisance, so that the nuisance is profiled
//! out), in two clusterings, and the 95 % interval is the widest of three:
//! - **between runs** (each run one cluster, t with R − 1 degrees of freedom; two runs or
//!   more): a shared parameter that the runs pull different ways. This is what a wrong model
//!   does — its misfit differs from gait to gait, and each run's share of the estimate moves
//!   with it — and the only one of the three that sees a misfit the parameters absorb whole
//!   (a speed error along a straight swim looks exactly like a current along it);
//! - **time blocks** (blocks of [`BLOCK_S`] of each run, t with G − 1): the tracker's
//!   correlated bias and the misfit within a run;
//! - **autocorrelation** (s²(JᵀJ)⁻¹ · n/n_eff, 1.96): the white-noise figure with the
//!   residuals' integrated autocorrelation time, the floor when there are few blocks.
//!
//! Chosen by coverage (`estimate::coverage`, the test `coverage.rs`): with the ellipsoid fluid
//! as truth and the paper's drag-only law fitted, the autocorrelation intervals alone cover a
//! current's truth in 10–50 % of trials, the blocks alone in 5–35 %, the widest of the three in
//! ≥ 90 % (the README gives the figure). What it assumes: runs of different gaits or starts
//! whose misfits differ; with one run, only the within-run parts are left, and the interval
//! says nothing about a misfit the run's parameters absorb.

use super::run::Run;
use crate::vision::link_lengths::t975;
use nalgebra::{DMatrix, DVector};

/// Length of a block of a run's residuals treated as independent of the next \[s\].
pub const BLOCK_S: f64 = 2.0;

/// The time \[s\] of every residual row of `run` in a fit's order: three pose rows per ok fix,
/// then one row per joint and posture fix.
pub fn row_times(run: &Run) -> Vec<f64> {
    let fixes: Vec<f64> = run.track.ok().map(|f| f.t).collect();
    let mut t: Vec<f64> = fixes.iter().flat_map(|&t| [t, t, t]).collect();
    if let Some(p) = &run.posture {
        for (i, phi) in &p.fixes {
            let ti = fixes.get(*i).copied().unwrap_or(0.0);
            t.extend(std::iter::repeat_n(ti, phi.len()));
        }
    }
    t
}

/// A clustered sandwich's covariance of all parameters and its degrees of freedom.
#[derive(Debug, Clone)]
pub struct Sandwich {
    /// (k + 4R) × (k + 4R): physical parameters first, then each run's nuisance.
    pub covariance: DMatrix<f64>,
    /// Degrees of freedom of the t quantile.
    pub dof: usize,
}

impl Sandwich {
    /// Half-width of the 95 % interval of parameter `j`.
    pub fn half_width(&self, j: usize) -> Option<f64> {
        let v = self.covariance[(j, j)];
        (v.is_finite() && v >= 0.0).then(|| t975(self.dof) * v.sqrt())
    }
}

/// The clustered sandwich of a fit over `runs` with Jacobian `jac` (rows as the residuals,
/// runs concatenated; columns: physical, then 4 per run) and residuals `resid`, blocks of
/// `block_s` seconds (infinite: one block per run). None when JᵀJ is singular or there are
/// fewer than two blocks.
pub fn sandwich(runs: &[Run], jac: &DMatrix<f64>, resid: &[f64], block_s: f64) -> Option<Sandwich> {
    let p = jac.ncols();
    if jac.nrows() != resid.len() || p == 0 {
        return None;
    }
    let bread = (jac.transpose() * jac).try_inverse()?;
    let mut meat = DMatrix::<f64>::zeros(p, p);
    let mut row = 0;
    let mut blocks = 0usize;
    for run in runs {
        let times = row_times(run);
        let t0 = times.iter().copied().fold(f64::INFINITY, f64::min);
        let block_of = |t: f64| ((t - t0) / block_s).floor().max(0.0) as usize;
        let nb = times
            .iter()
            .map(|&t| block_of(t))
            .max()
            .map_or(0, |m| m + 1);
        let mut g = vec![DVector::<f64>::zeros(p); nb];
        for &t in &times {
            let b = block_of(t);
            let r = *resid.get(row)?;
            for c in 0..p {
                g[b][c] += jac[(row, c)] * r;
            }
            row += 1;
        }
        for gb in g.iter().filter(|g| g.iter().any(|v| *v != 0.0)) {
            meat += gb * gb.transpose();
            blocks += 1;
        }
    }
    if row != resid.len() || blocks < 2 {
        return None;
    }
    let covariance = &bread * meat * &bread * (blocks as f64 / (blocks - 1) as f64);
    let dof = blocks - 1;
    Some(Sandwich { covariance, dof })
}

/// The delete-one-run jackknife of the physical parameters, one Newton step from the joint
/// optimum per left-out run (run r's rows and its nuisance columns dropped; the rest's
/// gradient there is minus run r's share): var = (R−1)/R Σ_r (δ_r − δ̄)(δ_r − δ̄)ᵀ, t with R − 1.
/// None with fewer than two runs or when a run's removal leaves JᵀJ singular.
pub fn jackknife_runs(
    runs: &[Run],
    jac: &DMatrix<f64>,
    resid: &[f64],
    k: usize,
) -> Option<Sandwich> {
    let sizes: Vec<usize> = runs.iter().map(Run::residual_len).collect();
    jackknife(&sizes, 4, jac, resid, k)
}

/// [`jackknife_runs`] on groups of rows of the given `sizes`, each with `per_group` nuisance
/// columns after the `k` shared ones.
fn jackknife(
    sizes: &[usize],
    per_group: usize,
    jac: &DMatrix<f64>,
    resid: &[f64],
    k: usize,
) -> Option<Sandwich> {
    let r_n = sizes.len();
    let p = jac.ncols();
    if r_n < 2
        || jac.nrows() != resid.len()
        || p != k + per_group * r_n
        || sizes.iter().sum::<usize>() != resid.len()
    {
        return None;
    }
    let rvec = DVector::from_column_slice(resid);
    let mut deltas: Vec<DVector<f64>> = Vec::with_capacity(r_n);
    let mut start = 0;
    for (r, &len) in sizes.iter().enumerate() {
        let keep_rows: Vec<usize> = (0..resid.len())
            .filter(|i| *i < start || *i >= start + len)
            .collect();
        let own = k + per_group * r..k + per_group * (r + 1);
        let keep_cols: Vec<usize> = (0..p).filter(|c| !own.contains(c)).collect();
        let j = jac.select_rows(&keep_rows).select_columns(&keep_cols);
        let res = rvec.select_rows(&keep_rows);
        let h = j.transpose() * &j;
        let g = j.transpose() * res;
        // Residuals are measured − predicted and the Jacobian is the prediction's: the
        // Gauss–Newton step of the fit without run r is (JᵀJ)⁻¹Jᵀr.
        let step = h.cholesky()?.solve(&g);
        deltas.push(step.rows(0, k).into_owned());
        start += len;
    }
    let mean = deltas.iter().fold(DVector::zeros(k), |a, d| a + d) / r_n as f64;
    let mut phys = DMatrix::<f64>::zeros(k, k);
    for d in &deltas {
        let e = d - &mean;
        phys += &e * e.transpose();
    }
    phys *= (r_n as f64 - 1.0) / r_n as f64;
    let mut covariance = DMatrix::<f64>::zeros(p, p);
    covariance.view_mut((0, 0), (k, k)).copy_from(&phys);
    Some(Sandwich {
        covariance,
        dof: r_n - 1,
    })
}

/// How a parameter's interval was obtained. JSON (`ci95_method`): `between_runs`,
/// `time_blocks`, `autocorrelation`, `linearised`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IntervalMethod {
    BetweenRuns,
    TimeBlocks,
    Autocorrelation,
    /// A screen's first-order figure (the linearised step from the current model), not a fit.
    Linearised,
}

impl IntervalMethod {
    /// In words, for reports.
    pub fn describe(self) -> &'static str {
        match self {
            IntervalMethod::BetweenRuns => "delete-one-run jackknife (t, R − 1)",
            IntervalMethod::TimeBlocks => "sandwich clustered over time blocks (t, G − 1)",
            IntervalMethod::Autocorrelation => "curvature × autocorrelation time (1.96)",
            IntervalMethod::Linearised => "linearised screen (1.96)",
        }
    }
}

/// One parameter's interval: its standard error, the 95 % half-width and how.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    pub stderr: f64,
    pub half_width: f64,
    pub method: IntervalMethod,
}

/// Each of the first `k` parameters' widest interval (module doc): between runs, over time
/// blocks, and from `autocorrelation_se` (the white-noise standard errors × √(n/n_eff)).
pub fn widest(
    runs: &[Run],
    jac: &DMatrix<f64>,
    resid: &[f64],
    k: usize,
    autocorrelation_se: &[Option<f64>],
) -> Vec<Option<Interval>> {
    let blocks = sandwich(runs, jac, resid, BLOCK_S);
    let by_run = if runs.len() >= 2 {
        jackknife_runs(runs, jac, resid, k)
    } else {
        None
    };
    (0..k)
        .map(|j| {
            let mut options: Vec<Interval> = Vec::new();
            if let Some(se) = autocorrelation_se.get(j).copied().flatten() {
                options.push(Interval {
                    stderr: se,
                    half_width: 1.959_964 * se,
                    method: IntervalMethod::Autocorrelation,
                });
            }
            for (s, method) in [
                (&blocks, IntervalMethod::TimeBlocks),
                (&by_run, IntervalMethod::BetweenRuns),
            ] {
                if let Some(w) = s.as_ref() {
                    if let Some(h) = w.half_width(j) {
                        options.push(Interval {
                            stderr: h / t975(w.dof),
                            half_width: h,
                            method,
                        });
                    }
                }
            }
            options
                .into_iter()
                .filter(|o| o.half_width.is_finite())
                .max_by(|a, b| a.half_width.total_cmp(&b.half_width))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// On a linear model the one-step jackknife is the exact delete-one jackknife: refit
    /// without each group by least squares (an SVD solve, not the normal equations) and
    /// compare.
    #[test]
    fn the_one_step_jackknife_is_exact_on_a_linear_model() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let noise = Normal::new(0.0, 0.3).unwrap();
        let (k, per, sizes) = (2usize, 2usize, [30usize, 25, 40, 35]);
        let n: usize = sizes.iter().sum();
        let p = k + per * sizes.len();
        let mut x = DMatrix::<f64>::zeros(n, p);
        let mut y = DVector::<f64>::zeros(n);
        let mut row = 0;
        for (g, &len) in sizes.iter().enumerate() {
            let slope_bias = 0.2 * (g as f64 - 1.5); // each group's own misfit
            for i in 0..len {
                let t = i as f64 / len as f64;
                let u = (3.0 * t + g as f64).sin();
                x[(row, 0)] = t;
                x[(row, 1)] = u;
                x[(row, k + per * g)] = 1.0;
                x[(row, k + per * g + 1)] = t * t;
                y[row] = (1.0 + slope_bias) * t - 0.5 * u + noise.sample(&mut rng);
                row += 1;
            }
        }
        let solve =
            |a: &DMatrix<f64>, b: &DVector<f64>| a.clone().svd(true, true).solve(b, 1e-12).unwrap();
        let beta = solve(&x, &y);
        let resid: Vec<f64> = (&y - &x * &beta).iter().copied().collect();
        let jk = jackknife(&sizes, per, &x, &resid, k).unwrap();
        // Exact: refit without each group.
        let mut thetas = Vec::new();
        let mut start = 0;
        for (g, &len) in sizes.iter().enumerate() {
            let rows: Vec<usize> = (0..n).filter(|i| *i < start || *i >= start + len).collect();
            let own = k + per * g..k + per * (g + 1);
            let cols: Vec<usize> = (0..p).filter(|c| !own.contains(c)).collect();
            let b = solve(
                &x.select_rows(&rows).select_columns(&cols),
                &y.select_rows(&rows),
            );
            thetas.push([b[0], b[1]]);
            start += len;
        }
        let r = sizes.len() as f64;
        for c in 0..k {
            let mean = thetas.iter().map(|t| t[c]).sum::<f64>() / r;
            let var = (r - 1.0) / r * thetas.iter().map(|t| (t[c] - mean).powi(2)).sum::<f64>();
            let got = jk.covariance[(c, c)];
            assert!(
                (got - var).abs() <= 1e-9 * var.max(1e-12),
                "{c}: {got} vs {var}"
            );
        }
        // The groups' own misfit makes it wider than the pooled white-noise figure.
        let s2 = resid.iter().map(|v| v * v).sum::<f64>() / (n - p) as f64;
        let white = (x.transpose() * &x).try_inverse().unwrap()[(0, 0)] * s2;
        assert!(
            jk.covariance[(0, 0)] > 2.0 * white,
            "{} vs {white}",
            jk.covariance[(0, 0)]
        );
        assert_eq!(jk.dof, 3);
    }
}
