//! The score test: every candidate's Jacobian columns at the current fit (a secant from its
//! off value to a probe value) and the least-squares step they allow, without a fit.

use super::refit::searched;
use crate::dynamics::effects::catalog::EffectDef;
use crate::estimate::fit::{run_residuals, FitResult};
use crate::estimate::model::Param;
use crate::estimate::run::Run;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Where the score test probes a parameter: its default, or 1 % into its range when the
/// default is the off value.
pub(super) fn probe_value(spec: &crate::dynamics::effects::catalog::ParamSpec) -> f64 {
    if spec.default != spec.off {
        spec.default
    } else if spec.off < spec.hi {
        spec.off + 0.01 * (spec.hi - spec.lo)
    } else {
        spec.off - 0.01 * (spec.hi - spec.lo)
    }
}

/// The score test of one candidate at the current fit.
#[derive(Debug, Clone)]
pub(super) struct Screen {
    /// Residual sum of squares the candidate's least-squares step removes beyond what the
    /// current model's own parameters still could.
    pub(super) delta_rss: f64,
    /// Linearised estimates of the candidate's parameters and their standard errors.
    pub(super) values: Vec<f64>,
    pub(super) stderr: Vec<Option<f64>>,
    /// The smallest residual sum of squares of the probes (the effect at its default in one
    /// parameter's direction, the current fit's other values).
    pub(super) probe_rss: f64,
}

/// min ‖r + A δ‖² over δ, by the pseudo-inverse of the column-scaled normal equations:
/// (the reduction ‖r‖² − min, δ, diag of the pseudo-inverse in A's units).
pub(super) fn ls_step(a: &DMatrix<f64>, r: &DVector<f64>) -> (f64, DVector<f64>, DVector<f64>) {
    let scale: Vec<f64> = a
        .column_iter()
        .map(|c| {
            let n = c.norm();
            if n > 0.0 && n.is_finite() {
                n
            } else {
                1.0
            }
        })
        .collect();
    let mut b = a.clone();
    for (j, s) in scale.iter().enumerate() {
        b.column_mut(j).scale_mut(1.0 / s);
    }
    let g = b.transpose() * &b;
    let rhs = b.transpose() * r;
    let dim = g.nrows();
    let eig = g.symmetric_eigen();
    let lmax = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
    let mut inv = DMatrix::zeros(dim, dim);
    for (i, l) in eig.eigenvalues.iter().enumerate() {
        if *l > 1e-10 * lmax {
            let v = eig.eigenvectors.column(i);
            inv += (v * v.transpose()) / *l;
        }
    }
    let step = -(&inv * &rhs);
    let reduction = rhs.dot(&(&inv * &rhs));
    let mut d = step.clone();
    let mut var = DVector::zeros(d.len());
    for j in 0..d.len() {
        d[j] /= scale[j];
        var[j] = inv[(j, j)] / (scale[j] * scale[j]);
    }
    (reduction, d, var)
}

/// The least-squares step over `a`'s columns (the first `p` the current model's, then one
/// per candidate parameter `specs`, in units of the parameter from its off value) with every
/// candidate parameter kept in its range: a parameter whose unconstrained estimate falls
/// outside is held at the bound it crossed (at its off value: its column dropped) and the
/// rest solved again, until all are inside (an active set, one parameter at a time, the one
/// furthest out first). A one-sided parameter — a lag τ ≥ 0, a slew rate at most its off
/// value — whose data ask for the other side is no evidence for the effect: without this,
/// τ = −20 ms (a joint that leads its command), nearly a time offset, screened at ΔBIC −711
/// on the bench, and its refit (25 s) found nothing. Returns (the residual sum of squares
/// removed from ‖r‖², the candidate's values, their variance factors — None when held).
pub(super) fn bounded_step(
    a: &DMatrix<f64>,
    r: &DVector<f64>,
    p: usize,
    specs: &[&crate::dynamics::effects::catalog::ParamSpec],
) -> (f64, Vec<f64>, Vec<Option<f64>>) {
    let ke = specs.len();
    // Held parameters and the value each is held at.
    let mut held: Vec<Option<f64>> = vec![None; ke];
    loop {
        let free: Vec<usize> = (0..ke).filter(|&i| held[i].is_none()).collect();
        let mut rr = r.clone();
        for (i, h) in held.iter().enumerate() {
            if let Some(v) = h {
                rr.axpy(v - specs[i].off, &a.column(p + i), 1.0);
            }
        }
        let cols: Vec<usize> = (0..p).chain(free.iter().map(|&i| p + i)).collect();
        let sub = a.select_columns(&cols);
        let (red, step, var) = ls_step(&sub, &rr);
        let with = r.norm_squared() - (rr.norm_squared() - red);
        let mut values: Vec<f64> = held.iter().map(|h| h.unwrap_or(f64::NAN)).collect();
        let mut vars: Vec<Option<f64>> = vec![None; ke];
        for (c, &i) in free.iter().enumerate() {
            values[i] = specs[i].off + step[p + c];
            vars[i] = Some(var[p + c]);
        }
        let out = free
            .iter()
            .map(|&i| {
                let q = specs[i];
                let beyond = (q.lo - values[i]).max(values[i] - q.hi) / (q.hi - q.lo);
                (i, beyond)
            })
            .filter(|&(_, b)| b > 0.0 || b.is_nan())
            .max_by(|x, y| x.1.total_cmp(&y.1));
        match out {
            None => return (with, values, vars),
            Some((i, _)) => {
                let q = specs[i];
                held[i] = Some(if values[i] > q.hi {
                    q.hi
                } else if values[i] < q.lo {
                    q.lo
                } else {
                    q.off
                });
            }
        }
    }
}

/// Score test of `def` at the current fit `cur`: its Jacobian columns by a secant from the
/// off value to the probe value (one simulation per run and parameter), then the
/// least-squares step over them and the current model's columns.
pub(super) fn screen(runs: &[Run], cur: &FitResult, def: &'static EffectDef) -> Option<Screen> {
    let jb = cur.jacobian.as_ref()?;
    let n = cur.residuals.len();
    let r0 = DVector::from_column_slice(&cur.residuals);
    let idx = searched(def);
    let ke = idx.len();
    let cols: Vec<Option<Vec<f64>>> = idx
        .par_iter()
        .map(|&i| {
            let spec = &def.params[i];
            let v = probe_value(spec);
            let blocks: Vec<Option<Vec<f64>>> = runs
                .par_iter()
                .enumerate()
                .map(|(r, run)| {
                    let mut m = cur.models[r].clone();
                    // The effect at its default in this one parameter's direction: its
                    // options at their defaults, the other searched parameters off.
                    for (j, q) in def.params.iter().enumerate() {
                        if !q.search {
                            Param::Effect(def, j).set(&mut m, q.default);
                        }
                    }
                    Param::Effect(def, i).set(&mut m, v);
                    run_residuals(&m, run, &cur.nuisance[r])
                })
                .collect();
            let col: Vec<f64> = blocks.into_iter().collect::<Option<Vec<_>>>()?.concat();
            (col.len() == n).then(|| {
                col.iter()
                    .zip(&cur.residuals)
                    .map(|(a, b)| (a - b) / (v - spec.off))
                    .collect()
            })
        })
        .collect();
    let p = jb.ncols();
    let mut a = DMatrix::zeros(n, p + ke);
    a.view_mut((0, 0), (n, p)).copy_from(jb);
    for (i, c) in cols.into_iter().enumerate() {
        a.set_column(p + i, &DVector::from_vec(c?));
    }
    let probe_rss = (p..p + ke)
        .map(|c| {
            let spec = &def.params[idx[c - p]];
            let dv = probe_value(spec) - spec.off;
            (0..n)
                .map(|i| (r0[i] + a[(i, c)] * dv).powi(2))
                .sum::<f64>()
        })
        .fold(f64::INFINITY, f64::min);
    let (with, values, var) = bounded_step(
        &a,
        &r0,
        p,
        &idx.iter().map(|&i| &def.params[i]).collect::<Vec<_>>(),
    );
    let (without, _, _) = ls_step(jb, &r0);
    let delta_rss = (with - without).max(0.0);
    let rss = r0.norm_squared();
    let dof = (n as f64 - (p + ke) as f64).max(1.0);
    let s2 = (rss - with).max(0.0) / dof * n as f64 / cur.n_eff.max(1.0);
    Some(Screen {
        delta_rss,
        values,
        stderr: var
            .iter()
            .map(|v| {
                v.map(|v| v * s2)
                    .filter(|v| v.is_finite() && *v >= 0.0)
                    .map(f64::sqrt)
            })
            .collect(),
        probe_rss,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::effects::catalog::{opt, p};

    #[test]
    fn the_step_solves_a_full_rank_least_squares_problem_exactly() {
        // Columns of very different scales: the scaling must not change the answer.
        let a = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1000.0, 1.0, 1000.0]);
        let truth = DVector::from_vec(vec![0.5, -0.002]);
        let r = -(&a * &truth);
        let (reduction, step, var) = ls_step(&a, &r);
        assert!((step - &truth).norm() < 1e-12);
        assert!((reduction - r.norm_squared()).abs() < 1e-12 * r.norm_squared());
        // The variance factor is diag((AᵀA)⁻¹).
        let inv = (a.transpose() * &a).try_inverse().unwrap();
        for j in 0..2 {
            assert!((var[j] - inv[(j, j)]).abs() < 1e-9 * inv[(j, j)]);
        }
    }

    #[test]
    fn the_step_of_a_duplicated_column_is_the_minimum_norm_one() {
        let a = DMatrix::from_row_slice(3, 2, &[1.0, 1.0, 2.0, 2.0, 0.0, 0.0]);
        let r = DVector::from_vec(vec![-1.0, -2.0, 3.0]);
        let (reduction, step, _) = ls_step(&a, &r);
        // Only the first two residuals can be removed (‖(−1, −2)‖² = 5), split equally.
        assert!((reduction - 5.0).abs() < 1e-9, "{reduction}");
        assert!(
            (step[0] - 0.5).abs() < 1e-9 && (step[1] - 0.5).abs() < 1e-9,
            "{step}"
        );
    }

    #[test]
    fn a_one_sided_parameter_asked_for_the_other_side_explains_nothing() {
        // One current-model column and one candidate column (a lag τ ≥ 0, off at 0).
        let a = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0, -1.0]);
        let tau = opt("tau", "s", 0.0, 2.0, 0.0, 0.05);
        // Residuals that τ = −0.3 (and the first column at 0.5) would remove exactly.
        let r = -(&a * DVector::from_vec(vec![0.5, -0.3]));
        let (unbounded, _, _) = ls_step(&a, &r);
        assert!((unbounded - r.norm_squared()).abs() < 1e-12);
        let (with, values, var) = bounded_step(&a, &r, 1, &[&tau]);
        let (without, _, _) = ls_step(&a.columns(0, 1).into_owned(), &r);
        assert!((with - without).abs() < 1e-12, "{with} vs {without}");
        assert_eq!(values, vec![0.0]);
        assert!(var[0].is_none());
        // The same data with the sign of the column turned: τ = +0.3 is inside, found whole.
        let mut b = a.clone();
        b.column_mut(1).neg_mut();
        let (with, values, var) = bounded_step(&b, &r, 1, &[&tau]);
        assert!((with - r.norm_squared()).abs() < 1e-12);
        assert!(
            (values[0] - 0.3).abs() < 1e-12 && var[0].is_some(),
            "{values:?}"
        );
    }

    #[test]
    fn a_parameter_past_its_far_bound_is_held_there_and_the_rest_solved_again() {
        let a = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
        let spec = p("V_x", "m/s", -0.2, 0.2, 0.0, 0.01);
        let r = -(&a * DVector::from_vec(vec![0.1, 0.5]));
        let (with, values, _) = bounded_step(&a, &r, 1, &[&spec]);
        assert_eq!(values, vec![0.2]);
        // Held at 0.2, the first column is fitted to what is left.
        let left = &r + a.column(1) * 0.2;
        let (red, _, _) = ls_step(&a.columns(0, 1).into_owned(), &left);
        let expect = r.norm_squared() - (left.norm_squared() - red);
        assert!((with - expect).abs() < 1e-12, "{with} vs {expect}");
    }

    #[test]
    fn a_probe_sits_at_the_default_or_just_inside_the_range() {
        assert_eq!(probe_value(&p("V_x", "m/s", -0.2, 0.2, 0.0, 0.01)), 0.01);
        // Default at the off value: 1 % into the range, on the side that has room.
        let up = probe_value(&opt("tau", "s", 0.0, 2.0, 0.0, 0.0));
        assert!((up - 0.02).abs() < 1e-12, "{up}");
        let down = probe_value(&p("rate", "rad/s", 0.05, 1000.0, 1000.0, 1000.0));
        assert!((down - (1000.0 - 9.9995)).abs() < 1e-9, "{down}");
    }
}
