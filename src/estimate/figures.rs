//! Numbers as a reader should see them: as many digits as their uncertainty allows, never
//! `± 0.0000`.

/// Decimal places that show `half` (an interval's half-width) to two significant digits,
/// 0–12.
fn decimals_for(half: f64) -> usize {
    if !(half.is_finite() && half > 0.0) {
        return 4;
    }
    // (A half-width of 0.01 computed as 0.0099999… is still 0.01.)
    (1.0 - (half * (1.0 + 1e-9)).log10().floor()).clamp(0.0, 12.0) as usize
}

/// `value [lo, hi] unit` with digits from the interval (two significant digits of its
/// half-width); `value unit (no interval)` when there is none. An interval narrower than
/// the value's own rounding still shows its digits: `0.0151 [0.01507, 0.01513]`.
pub fn with_interval(value: f64, ci: Option<[f64; 2]>, unit: &str) -> String {
    let unit = if unit.is_empty() || unit == "-" {
        String::new()
    } else {
        format!(" {unit}")
    };
    match ci {
        Some([lo, hi]) if lo.is_finite() && hi.is_finite() => {
            let d = decimals_for(0.5 * (hi - lo));
            format!("{value:.d$} [{lo:.d$}, {hi:.d$}]{unit}")
        }
        _ => format!("{}{unit} (no interval)", significant(value, 4)),
    }
}

/// `NAME = value [lo, hi] unit` for a fitted parameter (`mu_w`, `current.V_x`); "not
/// identified" when its interval is wider than the parameter's whole search range or lies
/// mostly outside it (the data do not pin it: a number would mislead).
pub fn param_text(name: &str, value: f64, ci: Option<[f64; 2]>, unit: &str) -> String {
    if let (Some([lo, hi]), Some(p)) = (ci, super::model::Param::parse(name)) {
        // Wider than the range, or reaching past a bound by more than it reaches inside.
        let (a, b) = (p.lo().min(p.hi()), p.lo().max(p.hi()));
        let past = (a - lo).max(hi - b).max(0.0);
        if hi - lo > b - a || past > 0.5 * (hi - lo) {
            return format!(
                "{name} not identified (its 95 % interval [{}, {}] against its range [{}, {}])",
                significant(lo, 2),
                significant(hi, 2),
                p.lo(),
                p.hi()
            );
        }
    }
    format!("{name} = {}", with_interval(value, ci, unit))
}

/// `value` to `digits` significant digits.
pub fn significant(value: f64, digits: usize) -> String {
    if value == 0.0 || !value.is_finite() {
        return format!("{value}");
    }
    let d = (digits as f64 - 1.0 - value.abs().log10().floor()).clamp(0.0, 12.0) as usize;
    format!("{value:.d$}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_interval_wider_than_the_range_is_not_identified() {
        let s = param_text("mu_w", 0.0026, Some([-3.5, 3.5]), "kg/m");
        assert!(s.starts_with("mu_w not identified"), "{s}");
        let s = param_text("mu_w", 2.5, Some([2.49, 2.51]), "kg/m");
        assert_eq!(s, "mu_w = 2.500 [2.490, 2.510] kg/m");
    }

    #[test]
    fn digits_follow_the_interval() {
        assert_eq!(
            with_interval(0.0151, Some([0.01507, 0.01513]), "m/s"),
            "0.015100 [0.015070, 0.015130] m/s"
        );
        assert_eq!(
            with_interval(1.0453, Some([1.02, 1.07]), "rad/s"),
            "1.045 [1.020, 1.070] rad/s"
        );
        assert_eq!(
            with_interval(140.0, Some([130.0, 150.0]), ""),
            "140 [130, 150]"
        );
        assert_eq!(with_interval(0.25, None, "s"), "0.2500 s (no interval)");
        // Never a zero-width display.
        let s = with_interval(-0.0099, Some([-0.00991, -0.00989]), "m/s");
        assert!(!s.contains("[-0.0099, -0.0099]"), "{s}");
    }
}
