//! Residual tests of an output-error fit, as MATLAB's `resid` does them (Ljung, "System
//! Identification" §16.6; Box, Jenkins & Reinsel §8.2, §11.3):
//! - whiteness: the Ljung–Box portmanteau Q = n(n+2) Σ_{k=1..K} ρ_k²/(n−k) of each residual
//!   component (Δx, Δy, L_θΔθ), χ²(K) under white residuals;
//! - input: the cross-correlation of each component with the input (the commanded angle of
//!   the middle joint) at lags −K..K, against the band a correlation between two independent
//!   series would stay in: ±2.58 √(Σ_m ρ_ε(m) ρ_u(m) / n) (Bartlett's formula, 99 %). For an
//!   output-error model this is the test that matters: residuals correlated with the input say
//!   the model's response to the gait is wrong, whatever their colour.
//!
//! The residuals are taken at the ok frames in order; gaps (dropped or rejected frames) are
//! closed up, which a few missing frames hardly change.

use super::fit::run_residuals;
use super::model::{Model, Nuisance};
use super::run::Run;
use crate::dynamics::gait::JointState;
use serde::Serialize;
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// Lags of both tests.
pub const LAGS: usize = 20;

/// The residual tests of one run. JSON keys are an interface.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct ResidualTests {
    pub run: String,
    pub lags: usize,
    /// Largest Ljung–Box Q over the components, and its p-value under white residuals.
    pub ljung_box_q: f64,
    pub whiteness_p: f64,
    /// Largest lag-1 autocorrelation over the components.
    pub lag1_autocorrelation: f64,
    /// Largest |cross-correlation| of a component with the input over lags −K..K, and the
    /// 99 % band it would stay in if they were independent.
    pub input_xcorr: f64,
    pub input_band: f64,
    /// The input test fails: the residuals follow the gait.
    pub input_correlated: bool,
}

fn centred(v: &[f64]) -> Vec<f64> {
    let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
    v.iter().map(|x| x - m).collect()
}

/// Autocorrelation ρ_0..ρ_K.
fn autocorr(v: &[f64], lags: usize) -> Vec<f64> {
    let c0: f64 = v.iter().map(|x| x * x).sum();
    (0..=lags)
        .map(|k| {
            if c0 <= 0.0 || k >= v.len() {
                return 0.0;
            }
            v[k..].iter().zip(v).map(|(a, b)| a * b).sum::<f64>() / c0
        })
        .collect()
}

/// Cross-correlation r_eu(k) = Σ e(t+k) u(t) / √(Σe² Σu²) for k = −K..K.
fn crosscorr(e: &[f64], u: &[f64], lags: usize) -> Vec<f64> {
    let n = e.len().min(u.len());
    let norm = (e.iter().map(|x| x * x).sum::<f64>() * u.iter().map(|x| x * x).sum::<f64>()).sqrt();
    let lags = lags as isize;
    (-lags..=lags)
        .map(|k| {
            if norm <= 0.0 {
                return 0.0;
            }
            let mut s = 0.0;
            for t in 0..n as isize {
                let j = t + k;
                if j >= 0 && (j as usize) < n {
                    s += e[j as usize] * u[t as usize];
                }
            }
            s / norm
        })
        .collect()
}

/// The tests on the residuals of `model` with `nuisance` on `run`; None when the simulation
/// fails or the run is too short for the lags.
pub fn residual_tests(run: &Run, model: &Model, nuisance: &Nuisance) -> Option<ResidualTests> {
    let mut r = run_residuals(model, run, nuisance)?;
    // The position and heading residuals (the joint angles' follow them).
    r.truncate(3 * run.track.ok().count());
    let n = r.len() / 3;
    let lags = LAGS.min(n / 5);
    if lags < 2 {
        return None;
    }
    let gait = run.gait.shifted(nuisance.time_offset_s);
    let mid = run.model.body.n_joints() / 2;
    let mut js = JointState::zeros(run.model.body.n_joints());
    let u: Vec<f64> = centred(
        &run.track
            .ok()
            .map(|f| {
                gait.eval(f.t, &mut js);
                js.phi.get(mid).copied().unwrap_or(0.0)
            })
            .collect::<Vec<_>>(),
    );
    let rho_u = autocorr(&u, n - 1);
    let chi = ChiSquared::new(lags as f64).ok()?;
    let mut out = ResidualTests {
        run: run.name.clone(),
        lags,
        ljung_box_q: 0.0,
        whiteness_p: 1.0,
        lag1_autocorrelation: 0.0,
        input_xcorr: 0.0,
        input_band: 0.0,
        input_correlated: false,
    };
    for c in 0..3 {
        let e = centred(&r.iter().skip(c).step_by(3).copied().collect::<Vec<_>>());
        let rho = autocorr(&e, n - 1);
        let nf = n as f64;
        let q = nf
            * (nf + 2.0)
            * (1..=lags)
                .map(|k| rho[k] * rho[k] / (nf - k as f64))
                .sum::<f64>();
        if q > out.ljung_box_q {
            out.ljung_box_q = q;
            out.whiteness_p = 1.0 - chi.cdf(q);
        }
        out.lag1_autocorrelation = out.lag1_autocorrelation.max(rho[1]);
        // Bartlett: var r_eu ≈ (1/n) Σ_m ρ_e(m) ρ_u(m), both sides of m.
        let s: f64 = 1.0
            + 2.0
                * (1..n)
                    .map(|m| rho[m] * rho_u[m] * (1.0 - m as f64 / nf))
                    .sum::<f64>();
        let band = 2.58 * (s.max(1.0) / nf).sqrt();
        let x = crosscorr(&e, &u, lags)
            .iter()
            .fold(0.0_f64, |a, v| a.max(v.abs()));
        if x / band > out.input_xcorr / out.input_band.max(1e-300) || out.input_band == 0.0 {
            out.input_xcorr = x;
            out.input_band = band;
        }
    }
    out.input_correlated = out.input_xcorr > out.input_band;
    Some(out)
}

/// One line per run: "whiteness p = 0.00 (Q 312 over 20 lags, ρ₁ 0.93); input
/// cross-correlation 0.41 (99 % band 0.12): correlated".
pub fn describe(t: &ResidualTests) -> String {
    format!(
        "whiteness p = {:.3} (Ljung–Box Q {:.0} over {} lags, ρ₁ {:.2}); input cross-correlation {:.2} (99 % band {:.2}){}",
        t.whiteness_p,
        t.ljung_box_q,
        t.lags,
        t.lag1_autocorrelation,
        t.input_xcorr,
        t.input_band,
        if t.input_correlated {
            ": the residuals follow the gait"
        } else {
            ""
        }
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn correlations_of_known_series() {
        // A sine against itself shifted by 3 samples: the cross-correlation peaks at lag 3.
        let u: Vec<f64> = (0..400).map(|i| (i as f64 * 0.2).sin()).collect();
        let e: Vec<f64> = (0..400).map(|i| ((i as f64 - 3.0) * 0.2).sin()).collect();
        let x = crosscorr(&e, &u, 5);
        let best = x
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i as isize - 5);
        assert_eq!(best, Some(3));
        let rho = autocorr(&u, 2);
        assert!((rho[0] - 1.0).abs() < 1e-12 && rho[1] > 0.9);
    }
}
