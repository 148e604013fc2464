//! What one job may ask for: the bounds every boundary (command-line values, the calibration,
//! run, model, track and command files) checks before any work, so that a typing slip (a
//! duration of 1e9 s, 10⁸ links, a 10⁵ px kernel) is an error that names the value instead of
//! an allocation failure or an endless loop. The README lists them; each is far beyond what
//! a pool experiment needs.

/// Links of a body.
pub const MAX_LINKS: usize = 64;
/// Simulated or tracked time of one run \[s\] (an hour).
pub const MAX_DURATION_S: f64 = 3600.0;
/// Output samples per second of a simulation \[Hz\].
pub const MAX_RATE_HZ: f64 = 10_000.0;
/// Output samples of one simulation (duration × rate + 1).
pub const MAX_SAMPLES: usize = 2_000_000;
/// Integration steps of one simulation, accepted and rejected (RK4: duration / dt).
pub const MAX_STEPS: usize = 20_000_000;
/// Smallest fixed step of RK4 \[s\].
pub const MIN_DT_S: f64 = 1e-6;
/// Frame rate of a video or of a render \[Hz\].
pub const MIN_FPS: f64 = 0.1;
pub const MAX_FPS: f64 = 10_000.0;
/// Diameter of the morphological closing kernel \[px\].
pub const MAX_CLOSE_PX: i32 = 101;
/// σ of the Gaussian blur before Canny \[px\].
pub const MAX_BLUR_SIGMA_PX: f64 = 25.0;
/// Canny's hysteresis thresholds [gray levels of gradient].
pub const MAX_CANNY: f64 = 10_000.0;
/// A plausible robot silhouette's area bounds \[m²\].
pub const MAX_AREA_M2: f64 = 100.0;
/// Smallest elongation bound [-].
pub const MAX_ELONGATION: f64 = 1000.0;
/// The tracker's speed gate [m/s].
pub const MAX_GATE_SPEED_M_S: f64 = 100.0;
/// Longest interpolated gap \[frames\].
pub const MAX_GAP_FRAMES: usize = 10_000;
/// Any heading given as a value (initial heading, θ₀) \[rad\].
pub const MAX_HEADING_RAD: f64 = 1e3;
/// Reference points of one calibration.
pub const MAX_CALIB_POINTS: usize = 1000;
/// Rows of a track, posture or command CSV.
pub const MAX_CSV_ROWS: usize = 10_000_000;
/// Largest coordinate of any position: a pose, a track's x and y, a calibration's world
/// point \[m\].
pub const MAX_POSITION_M: f64 = 10_000.0;
/// Joint amplitude of a travelling-wave gait \[rad\]: beyond ±π/2 neighbouring links fold onto
/// each other.
pub const MAX_AMPLITUDE_RAD: f64 = std::f64::consts::FRAC_PI_2;
/// |ω| of a gait [rad/s] (16 Hz: no servo of a swimming robot beats faster).
pub const MAX_OMEGA_RAD_S: f64 = 100.0;
/// |phase| and |offset| of a gait \[rad\] (angles modulo 2π need no more).
pub const MAX_ANGLE_PARAM_RAD: f64 = 4.0 * std::f64::consts::PI;
/// Fastest speed between consecutive fixes of a measured track [m/s]: a robot eel swims at
/// centimetres per second, a tracker's glitch jumps metres in a frame.
pub const MAX_TRACK_SPEED_M_S: f64 = 5.0;

/// A value outside what one job may ask, or not a number at all; `what` names the value as the
/// user wrote it (a flag, a file's key).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LimitError {
    #[error("{what} must be a finite number, got {value}")]
    NotFinite { what: String, value: f64 },
    #[error("{what} must lie in [{lo}, {hi}], got {value}")]
    OutOfRange {
        what: String,
        value: f64,
        lo: f64,
        hi: f64,
    },
    #[error("{what} must be a finite number > 0, got {value}")]
    NotPositive { what: String, value: f64 },
    #[error("{what} must be at most {hi}, got {value}")]
    TooLarge { what: String, value: f64, hi: f64 },
    #[error("`{text}` is not a number")]
    NotANumber { text: String },
}

/// `v` is a finite number in [lo, hi]; the error names `what` and the range.
pub fn in_range(what: &str, v: f64, lo: f64, hi: f64) -> Result<f64, LimitError> {
    let what = what.to_string();
    if !v.is_finite() {
        return Err(LimitError::NotFinite { what, value: v });
    }
    if v < lo || v > hi {
        return Err(LimitError::OutOfRange {
            what,
            value: v,
            lo,
            hi,
        });
    }
    Ok(v)
}

/// `v` is a finite number > 0 and ≤ hi.
pub fn positive(what: &str, v: f64, hi: f64) -> Result<f64, LimitError> {
    let what = what.to_string();
    if !v.is_finite() || v <= 0.0 {
        return Err(LimitError::NotPositive { what, value: v });
    }
    if v > hi {
        return Err(LimitError::TooLarge { what, value: v, hi });
    }
    Ok(v)
}

fn number(s: &str) -> Result<f64, LimitError> {
    s.trim().parse().map_err(|_| LimitError::NotANumber {
        text: s.to_string(),
    })
}

/// Parse a command-line value: a finite number in [lo, hi].
pub fn parse_in(s: &str, lo: f64, hi: f64) -> Result<f64, LimitError> {
    in_range("the value", number(s)?, lo, hi)
}

/// Parse a command-line value: a finite number in (0, hi].
pub fn parse_positive(s: &str, hi: f64) -> Result<f64, LimitError> {
    positive("the value", number(s)?, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_refuse_non_finite_and_outside_values() {
        assert!(in_range("x", f64::NAN, 0.0, 1.0).is_err());
        assert!(in_range("x", 2.0, 0.0, 1.0)
            .unwrap_err()
            .to_string()
            .contains("[0, 1]"));
        assert_eq!(in_range("x", 0.5, 0.0, 1.0), Ok(0.5));
        assert!(positive("dt", 0.0, 1.0).is_err());
        assert!(positive("dt", f64::INFINITY, 1.0).is_err());
        assert!(positive("dt", 2.0, 1.0)
            .unwrap_err()
            .to_string()
            .contains("at most 1"));
        assert_eq!(positive("dt", 1e-3, 1.0), Ok(1e-3));
    }
}
