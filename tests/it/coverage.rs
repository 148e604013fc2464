//! Intervals that cover the truth (issue 28): a calibration on simulated runs whose model is
//! deliberately wrong (the ellipsoid fluid as truth, the paper's drag-only law fitted, with
//! tracking errors that wander and follow the gait), and the same with the right model.
//!
//! The data come from our simulator, so this checks that the intervals account for a misfit
//! and a correlated error of the kind they meet, not that the simulator is right; the
//! practice runs (`practice.rs`) hold the intervals against data nobody here made.

use eeltrack::dynamics::gait::GaitKind;
use eeltrack::dynamics::Body;
use eeltrack::estimate::coverage::{calibrate, Coverage, Scenario};

const TRIALS: usize = 48;

fn check(c: &Coverage, what: &str) {
    assert_eq!(c.failed, 0, "{what}: {c:#?}");
    assert!(c.trials >= 40, "{what}: {c:#?}");
}

/// Wrong drag law, two runs (circular and sideways) and three (with forward): the reported
/// 95 % intervals hold the current's truth in ≥ 90 % of 48 trials; the autocorrelation
/// figure alone (what the fit reported before) holds it in under half, so a fit that fell
/// back to it fails here; the intervals still say something (median half-width under a
/// quarter of the current's ±0.5 m/s range).
#[test]
fn intervals_cover_the_truth_when_the_drag_law_is_wrong() {
    for gaits in [
        vec![GaitKind::Circular, GaitKind::Sideways],
        vec![GaitKind::Circular, GaitKind::Sideways, GaitKind::Forward],
    ] {
        let mut s = Scenario::wrong_drag_law(Body::reel2());
        s.gaits = gaits.clone();
        let c = calibrate(&s, TRIALS, 1000);
        let what = format!("wrong drag law, {} runs", gaits.len());
        check(&c, &what);
        eprintln!("{what}: {c:#?}");
        for p in &c.params {
            assert!(p.coverage >= 0.90, "{what}: {p:#?}");
            assert!(p.coverage_autocorrelation < 0.5, "{what}: {p:#?}");
            assert!(p.median_half_width < 0.25, "{what}: {p:#?}");
            // The misfit is real: the estimates miss the truth by more than the old
            // intervals' width.
            assert!(p.median_error > 2e-3, "{what}: {p:#?}");
        }
    }
}

/// The right model (the truth's own law fitted), the same tracking errors: the intervals
/// still cover (≥ 90 %), and they are narrow (median half-width under 2 mm/s against
/// currents of 5–15 mm/s): the width above comes from the misfit, not from a rule that
/// widens everything.
#[test]
fn intervals_are_narrow_and_cover_when_the_model_is_right() {
    let mut s = Scenario::wrong_drag_law(Body::reel2());
    s.gaits = vec![GaitKind::Circular, GaitKind::Sideways, GaitKind::Forward];
    s.fitted = s.truth.clone();
    s.extra_params.clear();
    let c = calibrate(&s, TRIALS, 2000);
    check(&c, "right model");
    eprintln!("right model: {c:#?}");
    for p in &c.params {
        assert!(p.coverage >= 0.90, "{p:#?}");
        assert!(p.median_half_width < 2e-3, "{p:#?}");
    }
}
