//! Leave-one-run-out cross-validation, each fold started from the full fit moved by its
//! first-order step; and the content hash that makes identical runs count once.

use super::screen::ls_step;
use super::SELECT_EVALUATIONS;
use crate::estimate::fit::{fit, select_tol, FitResult, FitSetup, Loss};
use crate::estimate::model::{Model, Nuisance, Param};
use crate::estimate::run::Run;
use crate::estimate::EstimateError;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// First-order start of a leave-one-out fold from the full fit `f` (Jacobian J, residuals r
/// at its optimum): the Gauss–Newton step of the fold's own least-squares problem (rows and
/// nuisance columns of the held-out run `h` removed), then the held-out run's phase and pose
/// adjusted to the fold's physical parameters. Returns (physical values, training
/// nuisances, held-out nuisance).
pub(super) fn fold_start(
    runs: &[Run],
    f: &FitResult,
    params: &[Param],
    h: usize,
) -> Option<(Vec<f64>, Vec<Nuisance>, Nuisance)> {
    let j = f.jacobian.as_ref()?;
    let k = params.len();
    if j.ncols() != k + 4 * runs.len() || j.nrows() != f.residuals.len() {
        return None;
    }
    let sizes: Vec<usize> = runs.iter().map(|r| r.residual_len()).collect();
    let mut offset = vec![0; runs.len() + 1];
    for (i, s) in sizes.iter().enumerate() {
        offset[i + 1] = offset[i] + s;
    }
    if offset[runs.len()] != j.nrows() {
        return None;
    }
    let rows: Vec<usize> = (0..runs.len())
        .filter(|i| *i != h)
        .flat_map(|i| offset[i]..offset[i + 1])
        .collect();
    // A parameter the full fit left at a bound of its range stays there: the data push it
    // outwards, and the fold's unconstrained step would push it further, to be clamped back
    // while the others kept their share of a step not taken (a drag coefficient held at its
    // lower bound while the ellipse's C_blunt went from 1.2 to 2.1: folds of 15–19
    // evaluations from there). The fold's fit frees it if its own data pull it inwards.
    let free: Vec<usize> = (0..k)
        .filter(|&i| !f.estimates.get(i).is_some_and(|e| e.at_bound))
        .collect();
    let kf = free.len();
    let cols: Vec<usize> = free
        .iter()
        .copied()
        .chain(
            (0..runs.len())
                .filter(|i| *i != h)
                .flat_map(|i| k + 4 * i..k + 4 * i + 4),
        )
        .collect();
    let jf = DMatrix::from_fn(rows.len(), cols.len(), |a, b| j[(rows[a], cols[b])]);
    let rf = DVector::from_iterator(rows.len(), rows.iter().map(|&i| f.residuals[i]));
    let (_, d, _) = ls_step(&jf, &rf);
    // The physical step, zero for a parameter held at its bound.
    let mut dp = vec![0.0; k];
    for (a, &i) in free.iter().enumerate() {
        dp[i] = d[a];
    }
    let x: Vec<f64> = params
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let v = f
                .estimates
                .get(i)
                .map(|e| e.value)
                .unwrap_or(p.start(&f.models[0]));
            if !free.contains(&i) {
                return v;
            }
            let m = 1e-6 * (p.hi() - p.lo());
            (v + dp[i]).clamp(p.lo() + m, p.hi() - m)
        })
        .collect();
    let mut train = Vec::new();
    let mut c = kf;
    for (i, n) in f.nuisance.iter().enumerate() {
        if i == h {
            continue;
        }
        train.push(Nuisance {
            time_offset_s: n.time_offset_s + d[c],
            initial_pose: [
                n.initial_pose[0] + d[c + 1],
                n.initial_pose[1] + d[c + 2],
                n.initial_pose[2] + d[c + 3],
            ],
        });
        c += 4;
    }
    // Held-out run: its residuals moved by the physical step, then its own nuisance step.
    let hr: Vec<usize> = (offset[h]..offset[h + 1]).collect();
    let jh = DMatrix::from_fn(hr.len(), 4, |a, b| j[(hr[a], k + 4 * h + b)]);
    let rh = DVector::from_iterator(
        hr.len(),
        hr.iter()
            .map(|&r| f.residuals[r] + (0..k).map(|i| j[(r, i)] * dp[i]).sum::<f64>()),
    );
    let (_, dh, _) = ls_step(&jh, &rh);
    let n = f.nuisance[h];
    let held = Nuisance {
        time_offset_s: n.time_offset_s + dh[0],
        initial_pose: [
            n.initial_pose[0] + dh[1],
            n.initial_pose[1] + dh[2],
            n.initial_pose[2] + dh[3],
        ],
    };
    (x.iter().all(|v| v.is_finite())
        && train
            .iter()
            .chain([&held])
            .all(|n| n.time_offset_s.is_finite() && n.initial_pose.iter().all(|v| v.is_finite())))
    .then_some((x, train, held))
}

/// Leave-one-run-out: for each run, fit on the others and predict it (phase and pose
/// fitted). Each fold starts from the full fit `full`, moved by its first-order step, and
/// is converged to model selection's tolerance for the full fit's effective residuals.
pub(super) fn cross_validate(
    runs: &[Run],
    full: &FitResult,
    params: &[Param],
) -> Result<Vec<f64>, EstimateError> {
    let (models, start) = (&full.models, &full.nuisance);
    let tol = select_tol(full.n_eff);
    (0..runs.len())
        .into_par_iter()
        .map(|h| {
            let keep = |i: &usize| *i != h;
            let train: Vec<Run> = (0..runs.len())
                .filter(keep)
                .map(|i| runs[i].clone())
                .collect();
            let tm: Vec<Model> = (0..runs.len())
                .filter(keep)
                .map(|i| models[i].clone())
                .collect();
            let first = fold_start(runs, full, params, h);
            let ts: Vec<Nuisance> = match &first {
                Some((_, t, _)) => t.clone(),
                None => (0..runs.len()).filter(keep).map(|i| start[i]).collect(),
            };
            let initial: Vec<f64> = match &first {
                Some((x, _, _)) => x.clone(),
                None => params.iter().map(|p| p.start(&tm[0])).collect(),
            };
            let f = fit(&FitSetup {
                params: params.to_vec(),
                initial,
                loss: Loss::Squared,
                runs: &train,
                models: tm,
                start: Some(ts),
                tol,
                max_evaluations: SELECT_EVALUATIONS,
                uncertainties: false,
            })?;
            let mut m = models[h].clone();
            for (p, e) in params.iter().zip(&f.estimates) {
                p.set(&mut m, e.value);
            }
            let held_start = first.map(|(_, _, n)| n).unwrap_or(start[h]);
            let held = fit(&FitSetup {
                params: vec![],
                initial: vec![],
                loss: Loss::Squared,
                runs: std::slice::from_ref(&runs[h]),
                models: vec![m.clone()],
                start: Some(vec![held_start]),
                tol,
                max_evaluations: SELECT_EVALUATIONS,
                uncertainties: false,
            })?;
            Ok(run_rmses(std::slice::from_ref(&runs[h]), &held)[0])
        })
        .collect()
}

/// Each run's position RMSE \[m\] from a fit's residuals (Δx, Δy, L_θΔθ per ok frame; the
/// same as `compare_run`'s, without simulating again).
pub(super) fn run_rmses(runs: &[Run], f: &FitResult) -> Vec<f64> {
    let mut out = Vec::with_capacity(runs.len());
    let mut at = 0;
    for r in runs {
        let len = r.residual_len();
        let pose = 3 * r.track.ok().count();
        let block = &f.residuals[at.min(f.residuals.len())..(at + pose).min(f.residuals.len())];
        let frames = (block.len() / 3).max(1) as f64;
        let se: f64 = block.chunks(3).map(|c| c[0] * c[0] + c[1] * c[1]).sum();
        out.push((se / frames).sqrt());
        at += len;
    }
    out
}

/// A content hash of a run's measured fixes (frame, time, pose, status): equal for the same
/// track read twice, under whatever names.
pub(super) fn track_hash(r: &Run) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for f in &r.track.fixes {
        f.frame.hash(&mut h);
        f.t.to_bits().hash(&mut h);
        for v in f.pose {
            v.to_bits().hash(&mut h);
        }
        (f.status as u8).hash(&mut h);
    }
    h.finish()
}

/// The runs with each measurement once: identical tracks (by content hash), or tracks equal
/// within a tenth of the tracking noise floor, count once — the same data twice is not two
/// experiments, and would let an effect "improve" a held-out run that was also trained on.
/// With the notes saying which were dropped; fewer than two left is an error.
pub(super) fn distinct_runs(runs: &[Run]) -> Result<(Vec<Run>, Vec<String>), EstimateError> {
    // The same data twice is not two experiments: it would let an effect "improve" a held-out
    // run that was also in the training set. Identical tracks (by content hash), or tracks
    // equal within a tenth of the tracking noise floor, count once.
    let mut notes = Vec::new();
    let mut unique: Vec<Run> = Vec::new();
    let mut hashes: Vec<u64> = Vec::new();
    for r in runs {
        let h = track_hash(r);
        let same = hashes.iter().position(|&u| u == h).or_else(|| {
            unique
                .iter()
                .position(|u| u.track.same_measurement(&r.track))
        });
        match same {
            Some(k) => notes.push(format!(
                "`{}` has the same track as `{}` (the same measurement twice, equal within a tenth of the tracking noise floor): counted once",
                r.name, unique[k].name
            )),
            None => {
                hashes.push(h);
                unique.push(r.clone());
            }
        }
    }
    if unique.len() < 2 {
        return Err(EstimateError::TooFewRuns(format!(
            "diagnose needs at least two different runs; {}",
            notes.join("; ")
        )));
    }
    Ok((unique, notes))
}
