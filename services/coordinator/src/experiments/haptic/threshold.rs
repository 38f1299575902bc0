//! The ε-threshold arm's threshold: a non-learned early stop for the oracle's controller,
//! chosen on the models phase alone.
//!
//! The models phase runs every one of its grasps a second time for each threshold of
//! `STOP_GRID`, stopped at the first probe where every finger touches and ε < τ (a
//! `GraspUntil` trial: the same object, the same trajectory cut short). Once the oracle's
//! controller of a family is known, its τ is the one with the best mean of the learner's own
//! objective, the probe-discounted score `γ_probe^probes × score`, over that family's trials;
//! τ = 0 (run to convergence: the oracle itself) is a candidate too, and ties go to the smaller τ.
//! The intermediate grasps' quality is measured, not guessed: μ₀ at a probe where the trial
//! did not stop is not in the models phase's traces.

use prehend_protocol::kinds::haptic::StopThreshold;

use super::TrialResult;

/// Mean of `γ^probes × score`, and the median probes; `None` without trials.
fn value(trials: &[TrialResult], gamma_probe: f64) -> Option<(f64, f64)> {
    if trials.is_empty() {
        return None;
    }
    let v = trials
        .iter()
        .map(|t| gamma_probe.powf(f64::from(t.probes)) * t.score)
        .sum::<f64>()
        / trials.len() as f64;
    let mut probes: Vec<f64> = trials.iter().map(|t| f64::from(t.probes)).collect();
    Some((v, super::median(&mut probes)))
}

/// The best of `converged` (τ = 0) and each `(τ, trials)` candidate, in increasing τ.
pub fn choose(
    converged: &[TrialResult],
    candidates: &[(f64, &[TrialResult])],
    gamma_probe: f64,
) -> StopThreshold {
    let (v0, p0) = value(converged, gamma_probe).unwrap_or((0.0, 0.0));
    let mut best = StopThreshold {
        tau: 0.0,
        value: v0,
        value_converged: v0,
        median_probes: p0,
        median_probes_converged: p0,
        trials: converged.len() as u32,
    };
    for (tau, trials) in candidates {
        if let Some((v, p)) = value(trials, gamma_probe)
            && v > best.value
        {
            best.tau = *tau;
            best.value = v;
            best.median_probes = p;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use prehend_protocol::grasp::ObjectFamily;

    fn t(score: f64, probes: u32) -> TrialResult {
        TrialResult {
            family: ObjectFamily::RectPrism,
            score,
            probes,
            shake: None,
        }
    }

    /// By hand, γ = 0.9: converged (0.9, 6) and (0.8, 8): (0.9⁶·0.9 + 0.9⁸·0.8) / 2 =
    /// (0.478297 + 0.344374) / 2 = 0.411336. τ = 0.1 stops them at (0.85, 4) and (0.8, 5):
    /// (0.9⁴·0.85 + 0.9⁵·0.8) / 2 = (0.557685 + 0.472392) / 2 = 0.515039, the best. τ = 1
    /// stops at (0.3, 1) and (−1, 1): (0.27 − 0.9) / 2 = −0.315.
    #[test]
    fn the_threshold_maximises_the_discounted_score_computed_by_hand() {
        let converged = [t(0.9, 6), t(0.8, 8)];
        let low = [t(0.85, 4), t(0.8, 5)];
        let high = [t(0.3, 1), t(-1.0, 1)];
        let close = |x: f64, y: f64| assert!((x - y).abs() < 1e-6, "{x} vs {y}");
        close(value(&converged, 0.9).unwrap().0, 0.411_336);
        close(value(&high, 0.9).unwrap().0, -0.315);
        let c = choose(&converged, &[(0.1, &low), (1.0, &high)], 0.9);
        assert_eq!(c.tau, 0.1);
        close(c.value, 0.515_039);
        close(c.value_converged, 0.411_336);
        assert_eq!((c.median_probes, c.median_probes_converged), (4.5, 7.0));
        assert_eq!(c.trials, 2);
    }

    /// Without a discount a cut-short grasp only loses score: the oracle's rule (τ = 0) stays.
    #[test]
    fn when_no_early_stop_pays_the_oracle_rule_is_kept() {
        let converged = [t(0.9, 6), t(0.8, 8)];
        let low = [t(0.85, 4), t(0.8, 5)];
        let c = choose(&converged, &[(0.1, &low)], 1.0);
        assert_eq!(c.tau, 0.0);
        assert!((c.value - 0.85).abs() < 1e-12);
        // A tie goes to the smaller τ.
        let same = [t(0.9, 6), t(0.8, 8)];
        assert_eq!(choose(&converged, &[(0.1, &same)], 0.9).tau, 0.0);
        // No candidate trials: τ = 0.
        assert_eq!(choose(&converged, &[(0.1, &[])], 0.9).tau, 0.0);
    }
}
