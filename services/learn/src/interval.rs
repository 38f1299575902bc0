//! Confidence intervals for success rates.

/// The two-sided 95% Wilson score interval of `successes` in `trials` (Wilson 1927): unlike
/// the normal approximation it stays inside [0, 1] and is sound for small counts and rates near
/// 0 or 1. `None` without trials.
pub fn wilson95(successes: u64, trials: u64) -> Option<(f64, f64)> {
    if trials == 0 || successes > trials {
        return None;
    }
    let z = 1.959_963_984_540_054_f64;
    let n = trials as f64;
    let p = successes as f64 / n;
    let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let half = z / (1.0 + z * z / n) * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    Some(((centre - half).max(0.0), (centre + half).min(1.0)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values from statsmodels' `proportion_confint(k, n, method="wilson")`, worked by hand
    /// from the closed form as well: 8 of 10 → (0.4902, 0.9433); 0 of 20 → (0, 0.1611).
    #[test]
    fn matches_the_closed_form() {
        let (lo, hi) = wilson95(8, 10).unwrap();
        assert!(
            (lo - 0.4902).abs() < 1e-4 && (hi - 0.9433).abs() < 1e-4,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson95(0, 20).unwrap();
        assert!(lo == 0.0 && (hi - 0.1611).abs() < 1e-4, "{hi}");
        let (lo, hi) = wilson95(20, 20).unwrap();
        assert!(hi == 1.0 && (lo - 0.8389).abs() < 1e-4, "{lo}");
        assert_eq!(wilson95(0, 0), None);
        assert_eq!(wilson95(3, 2), None);
    }
}
