//! The silhouette as an observable (issue 11). Besides its pose the camera measures the
//! silhouette's area and its equivalent length along the principal axis, √(12 λ₁/A) (track CSV
//! `area`, `axis_length`; [`crate::geometry::Moments::axis_length`]), without the model. A
//! model predicts both: its body outline (PHYSICS.md §6 — the polygon the renderer draws) at
//! the simulated postures, at the measured fixes' times. Every effect that changes the body's
//! geometry (an asymmetric body's end links) or its posture (a servo that bends it less)
//! changes the prediction, so it must explain the silhouette too, not only the path.
//!
//! The comparison is of ratios, measured over predicted, as the median over a run's fixes
//! (robust to the odd frame whose blob merged with a shadow or lost an end to glare), then the
//! geometric mean over runs (one body swims them all). The equivalent length hardly depends on
//! the links' outline (five rectangles or five ellipses of the same links differ by 0.5 %: it is
//! the spread of the area along the body), the area does (an ellipse has π/4 of its rectangle's
//! area), so the two have different tolerances.
//!
//! Invariant: a model is contradicted by the silhouette only relative to the model it extends —
//! its prediction moves away from the measurement by more than the measurement's accuracy —
//! never for an offset both share (the nominal outline's shape, a tracker bias).

use super::model::{simulate_fitted, Model, Nuisance};
use super::run::Run;
use crate::dynamics::Plan;
use serde::Serialize;

/// How far (relative) the tracker's equivalent length may be off a silhouette's: measured
/// 0.1 % (median per frame) against the truth of our renders, 98.4–100.5 % of the nominal
/// model's on the practice runs (their body is the nominal one, with joint housings and
/// shadows); 5 % leaves room for footage we have not seen. End links 1.5× as long make a
/// straight body of equal widths 20 % longer.
pub const LENGTH_TOLERANCE: f64 = 0.05;

/// The same for the area (relative): 1.9 % against our renders' truth (the edge threshold
/// and the closing move the outline by a fraction of a pixel all round), 88 % of the model's
/// on the practice runs — their links are ellipses with joint housings, the model's outline
/// rectangles (an ellipse has π/4 of its rectangle's area).
pub const AREA_TOLERANCE: f64 = 0.15;

/// A model's silhouette against the measured one. JSON keys are an interface.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SilhouetteFit {
    /// Per run: the median over its measured fixes of measured area / predicted area [-].
    pub run_area_ratio: Vec<f64>,
    /// Per run: the same for the equivalent length [-].
    pub run_length_ratio: Vec<f64>,
    /// Geometric mean over the runs [-].
    pub area_ratio: f64,
    pub length_ratio: f64,
    /// Fixes compared, over all runs.
    pub fixes: usize,
}

/// Measured over predicted area and length (medians over the fixes) of one run, and the
/// number of fixes; `None` when the track has no silhouette columns or the model does not
/// simulate.
pub fn run_ratios(model: &Model, run: &Run, nuisance: &Nuisance) -> Option<(f64, f64, usize)> {
    let fixes: Vec<_> = run.track.ok().filter(|f| f.silhouette.is_some()).collect();
    if fixes.is_empty() {
        return None;
    }
    let times: Vec<f64> = fixes.iter().map(|f| f.t).collect();
    let (body, res) = simulate_fitted(model, &run.gait, nuisance, &times, Plan::Adaptive).ok()?;
    let mut area = Vec::with_capacity(fixes.len());
    let mut length = Vec::with_capacity(fixes.len());
    for (f, s) in fixes.iter().zip(&res.samples) {
        let outline = crate::dynamics::observe::sample_outline(&body, s);
        let (Some(m), Some(meas)) = (crate::geometry::polygon_moments(&outline), f.silhouette)
        else {
            continue;
        };
        let l = m.axis_length();
        if m.area > 0.0 && l > 0.0 {
            area.push(meas.area_m2 / m.area);
            length.push(meas.axis_length_m / l);
        }
    }
    if area.is_empty() {
        return None;
    }
    let n = area.len();
    Some((median(&mut area), median(&mut length), n))
}

/// [`run_ratios`] over every run, with each run's model and nuisance (a fit's).
pub fn silhouette_fit(
    runs: &[Run],
    models: &[Model],
    nuisance: &[Nuisance],
) -> Option<SilhouetteFit> {
    use rayon::prelude::*;
    let per: Vec<(f64, f64, usize)> = runs
        .par_iter()
        .zip(models)
        .zip(nuisance)
        .filter_map(|((r, m), n)| run_ratios(m, r, n))
        .collect();
    if per.is_empty() {
        return None;
    }
    let gmean = |v: &[f64]| (v.iter().map(|x| x.ln()).sum::<f64>() / v.len() as f64).exp();
    let run_area_ratio: Vec<f64> = per.iter().map(|p| p.0).collect();
    let run_length_ratio: Vec<f64> = per.iter().map(|p| p.1).collect();
    Some(SilhouetteFit {
        area_ratio: gmean(&run_area_ratio),
        length_ratio: gmean(&run_length_ratio),
        run_area_ratio,
        run_length_ratio,
        fixes: per.iter().map(|p| p.2).sum(),
    })
}

/// Why `candidate`'s silhouette contradicts the measurement, relative to `current` (the model
/// it extends): its equivalent length or its area is further from the measured one than
/// `current`'s, by more than [`LENGTH_TOLERANCE`] or [`AREA_TOLERANCE`] (in log ratio).
pub fn contradicts(candidate: &SilhouetteFit, current: &SilhouetteFit) -> Option<String> {
    let worse = |c: f64, b: f64, tol: f64| c.ln().abs() - b.ln().abs() > (1.0 + tol).ln();
    let mut why = Vec::new();
    for (what, c, b, tol) in [
        (
            "equivalent length",
            candidate.length_ratio,
            current.length_ratio,
            LENGTH_TOLERANCE,
        ),
        (
            "area",
            candidate.area_ratio,
            current.area_ratio,
            AREA_TOLERANCE,
        ),
    ] {
        if worse(c, b, tol) {
            why.push(format!(
                "the measured silhouette's {what} is {} of the model's (against {} before it)",
                percent(c),
                percent(b)
            ));
        }
    }
    (!why.is_empty()).then(|| why.join("; "))
}

/// A sentence when the measured silhouette differs from the model's beyond the tolerances
/// (the model file's body may be wrong, or a body-geometry effect is missing).
pub fn mismatch(s: &SilhouetteFit) -> Option<String> {
    let off = |r: f64, tol: f64| r.ln().abs() > (1.0 + tol).ln();
    let mut parts = Vec::new();
    if off(s.length_ratio, LENGTH_TOLERANCE) {
        parts.push(format!("equivalent length {}", percent(s.length_ratio)));
    }
    if off(s.area_ratio, AREA_TOLERANCE) {
        parts.push(format!("area {}", percent(s.area_ratio)));
    }
    (!parts.is_empty()).then(|| {
        format!(
            "the measured silhouette differs from the model's body ({} of the model's, over {} fixes): check the model file's link lengths and widths; an effect that changes the body must explain this too",
            parts.join(", "),
            s.fixes
        )
    })
}

fn percent(r: f64) -> String {
    format!("{:.1} %", 100.0 * r)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fit(area: f64, length: f64) -> SilhouetteFit {
        SilhouetteFit {
            run_area_ratio: vec![area],
            run_length_ratio: vec![length],
            area_ratio: area,
            length_ratio: length,
            fixes: 100,
        }
    }

    #[test]
    fn only_a_move_away_from_the_measurement_contradicts() {
        // The measured body 20 % longer than the nominal model's; end links a third as long
        // move the prediction away (measured 1.6× the candidate's): contradicted.
        let base = fit(1.1, 1.2);
        assert!(contradicts(&fit(1.4, 1.6), &base).is_some());
        // End links longer (towards the measurement): not contradicted.
        assert!(contradicts(&fit(1.0, 1.01), &base).is_none());
        // An offset both share (the outline's shape) is no contradiction.
        assert!(contradicts(&base, &base).is_none());
        // Within the tolerance either way: none.
        assert!(contradicts(&fit(1.1, 1.23), &base).is_none());
        assert!(contradicts(&fit(0.88, 1.0), &fit(0.88, 1.0)).is_none());
        // The area alone, far beyond its tolerance.
        assert!(contradicts(&fit(1.4, 1.2), &base)
            .is_some_and(|w| w.contains("area") && !w.contains("length")));
        // A mismatch of the baseline is named; a small one is not.
        assert!(mismatch(&base).is_some_and(|m| m.contains("equivalent length 120.0 %")));
        assert!(mismatch(&fit(0.9, 1.01)).is_none());
    }
}
