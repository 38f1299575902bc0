//! McNemar's exact test for two arms run on the same seeds: did one arm's binary outcome
//! (say, clutter contact) differ from the other's more often in one direction than chance
//! allows? Only the discordant pairs count; under the null each is either way with
//! probability ½, so the two-sided p-value is a binomial tail (as `scipy.stats.binomtest`).

use crate::numerics::log_sum_exp;

/// The discordant pairs and the two-sided exact p-value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct McNemar {
    /// Pairs where only arm `a`'s outcome is true.
    pub only_a: u64,
    /// Pairs where only arm `b`'s outcome is true.
    pub only_b: u64,
    pub p: f64,
}

/// The test on paired outcomes (`a[i]` and `b[i]` from the same seed). `None` when the arms
/// have different lengths.
pub fn paired(a: &[bool], b: &[bool]) -> Option<McNemar> {
    if a.len() != b.len() {
        return None;
    }
    let only_a = a.iter().zip(b).filter(|(x, y)| **x && !**y).count() as u64;
    let only_b = a.iter().zip(b).filter(|(x, y)| !**x && **y).count() as u64;
    Some(McNemar {
        only_a,
        only_b,
        p: exact_p(only_a, only_b),
    })
}

/// Two-sided p-value of `only_a` against `only_b` discordant pairs:
/// min(1, 2 · P[Binomial(n, ½) ≤ min]) with n = only_a + only_b; 1 without discordant pairs.
pub fn exact_p(only_a: u64, only_b: u64) -> f64 {
    let n = only_a + only_b;
    let k = only_a.min(only_b);
    // ln C(n, i) for i = 0..=k, built up term by term (no gamma function needed).
    let mut ln_c = 0.0;
    let mut terms = Vec::with_capacity(k as usize + 1);
    for i in 0..=k {
        terms.push(ln_c);
        ln_c += ((n - i) as f64).ln() - ((i + 1) as f64).ln();
    }
    let tail = (log_sum_exp(&terms) - n as f64 * std::f64::consts::LN_2).exp();
    (2.0 * tail).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_cases_by_hand() {
        // 0 against 5: both tails are 1/32 each.
        assert!((exact_p(0, 5) - 2.0 / 32.0).abs() < 1e-15);
        // 1 against 6: P[X ≤ 1] = (1 + 7) / 128.
        assert!((exact_p(6, 1) - 2.0 * 8.0 / 128.0).abs() < 1e-15);
        // Balanced, or no discordant pair: no evidence.
        assert_eq!(exact_p(4, 4), 1.0);
        assert_eq!(exact_p(0, 0), 1.0);
    }

    #[test]
    fn pairs_are_counted_by_direction() {
        let a = [true, true, false, false, true];
        let b = [true, false, true, false, false];
        let t = paired(&a, &b).unwrap();
        assert_eq!((t.only_a, t.only_b), (2, 1));
        assert_eq!(t.p, 1.0);
        assert!(paired(&a, &b[..4]).is_none());
    }
}
