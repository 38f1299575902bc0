//! Log-sum-exp and softmax, once, with one convention for the degenerate case.
//!
//! Both subtract the largest value before exponentiating, so values of ±1e3 neither overflow
//! nor underflow to 0/0. A NaN entry makes the result NaN (it is skipped only when finding the
//! largest value, as `f64::max` skips it); callers that may hold NaN filter it first.
//!
//! **Convention.** When no value is larger than −∞ (an empty slice, or every value −∞),
//! [`log_sum_exp`] is −∞ (the log of an empty sum), and [`softmax`] is `None`: there is no
//! distribution to normalise, and each caller says what that means for it (uniform, no
//! candidates, or an error).

/// The largest value, ignoring NaN; −∞ for an empty slice.
pub fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}

/// ln Σ exp(vᵢ), computed as m + ln Σ exp(vᵢ − m) with m the largest value. −∞ when every
/// value is −∞ or the slice is empty; +∞ when a value is +∞.
pub fn log_sum_exp(v: &[f64]) -> f64 {
    let m = max(v);
    if !m.is_finite() {
        return m;
    }
    m + v.iter().map(|x| (x - m).exp()).sum::<f64>().ln()
}

/// exp((vᵢ − m)/τ) / Σⱼ exp((vⱼ − m)/τ), the Boltzmann distribution at temperature τ > 0 (τ = 1
/// is the plain softmax). `None` when no value is finite-or-above −∞ (see the module's
/// convention) or when the largest value is +∞.
pub fn softmax_at(v: &[f64], tau: f64) -> Option<Vec<f64>> {
    let m = max(v);
    if !m.is_finite() {
        return None;
    }
    let e: Vec<f64> = v.iter().map(|x| ((x - m) / tau).exp()).collect();
    let sum: f64 = e.iter().sum();
    Some(e.into_iter().map(|x| x / sum).collect())
}

/// exp(vᵢ) / Σⱼ exp(vⱼ); `None` when every value is −∞ (see the module's convention).
pub fn softmax(v: &[f64]) -> Option<Vec<f64>> {
    softmax_at(v, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1.0)
    }

    /// Closed forms: ln(1 + 2 + 3) = ln 6; two equal huge values give v + ln 2 (the naive sum
    /// overflows); a −∞ entry adds nothing.
    #[test]
    fn log_sum_exp_matches_closed_forms() {
        let v = [1f64.ln(), 2f64.ln(), 3f64.ln()];
        assert!(close(log_sum_exp(&v), 6f64.ln()));
        assert!(close(log_sum_exp(&[1000.0, 1000.0]), 1000.0 + 2f64.ln()));
        assert!(close(log_sum_exp(&[-1000.0, -1000.0]), -1000.0 + 2f64.ln()));
        assert!(close(log_sum_exp(&[0.0, f64::NEG_INFINITY]), 0.0));
        assert_eq!(log_sum_exp(&[f64::NEG_INFINITY; 3]), f64::NEG_INFINITY);
        assert_eq!(log_sum_exp(&[]), f64::NEG_INFINITY);
        assert_eq!(log_sum_exp(&[0.0, f64::INFINITY]), f64::INFINITY);
        assert!(log_sum_exp(&[2.0, f64::NAN]).is_nan(), "NaN propagates");
        assert!(
            softmax(&[2.0, f64::NAN])
                .unwrap()
                .iter()
                .all(|p| p.is_nan())
        );
    }

    /// softmax(0, ln 3) = (1/4, 3/4); at τ = 1/2, softmax(0, 1) = (1, e²)/(1 + e²); huge values
    /// do not overflow; all −∞ has no distribution.
    #[test]
    fn softmax_matches_closed_forms() {
        let p = softmax(&[0.0, 3f64.ln()]).unwrap();
        assert!(close(p[0], 0.25) && close(p[1], 0.75), "{p:?}");
        let e2 = 2f64.exp();
        let p = softmax_at(&[0.0, 1.0], 0.5).unwrap();
        assert!(
            close(p[0], 1.0 / (1.0 + e2)) && close(p[1], e2 / (1.0 + e2)),
            "{p:?}"
        );
        let p = softmax(&[1e3, 1e3, f64::NEG_INFINITY]).unwrap();
        assert_eq!(p, vec![0.5, 0.5, 0.0]);
        assert_eq!(softmax(&[f64::NEG_INFINITY, f64::NEG_INFINITY]), None);
        assert_eq!(softmax(&[]), None);
        assert_eq!(softmax(&[f64::INFINITY, 0.0]), None);
    }

    /// The softmax is exp(v − LSE(v)), up to rounding.
    #[test]
    fn softmax_is_exp_of_v_minus_log_sum_exp() {
        let v = [-3.5, 0.25, 7.0, -0.5, 2.0];
        let z = log_sum_exp(&v);
        for (p, x) in softmax(&v).unwrap().iter().zip(v) {
            assert!(close(*p, (x - z).exp()));
        }
    }
}
