//! The ε-threshold arm's threshold: a non-learned early stop for the oracle's controller,
//! chosen on the models phase alone.
//!
//! A stop rule "stop at the first probe where every finger of the controller touches and
//! ε < τ" is scored on the models phase's trials of the oracle's controller on one family by the
//! learner's own objective, the probe-discounted score `γ_probe^probes × score`:
//! * a trial that does not cross τ before its last point ends as it did: its own score and
//!   probes;
//! * a trial that crosses τ earlier stops at that probe, with the score the models phase
//!   reports for grasps that reached ε < τ: the mean score of its trials whose final ε < τ
//!   (the models phase has no μ₀ at intermediate probes; where none reached τ, τ is not a
//!   candidate).
//!
//! τ = 0 (never stop early: the oracle) is always a candidate, so the chosen rule scores at
//! least the oracle's value on the models phase. Candidates are the midpoints between the
//! distinct ε values the trials visit; ties go to the smaller τ.

use prehend_protocol::grasp::{ContactSubset, GraspOutcome};
use prehend_protocol::haptic::StopThreshold as Threshold;
use serde::{Deserialize, Serialize};

/// A models-phase trial as the threshold choice needs it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StopTrace {
    /// (probe, ε) of every trace point at which all the controller's fingers touch.
    pub points: Vec<(u32, f64)>,
    /// ε of the final grasp (the trace's last point), `None` without a trace.
    pub final_epsilon: Option<f64>,
    pub score: f64,
    pub probes: u32,
}

impl StopTrace {
    /// A single-controller grasp's trace. A finger touches from its first contact on (fingers
    /// re-contact after every probe).
    pub fn of(o: &GraspOutcome, controller: ContactSubset, score: f64) -> Self {
        let touching_from = controller
            .fingers()
            .iter()
            .map(|f| o.first_contact_probe.get(*f).copied().unwrap_or(u32::MAX))
            .max()
            .unwrap_or(u32::MAX);
        Self {
            points: o
                .trace
                .iter()
                .filter(|p| p.probe >= touching_from)
                .map(|p| (p.probe, p.epsilon))
                .collect(),
            final_epsilon: o.trace.last().map(|p| p.epsilon),
            score,
            probes: o.probes,
        }
    }
}

/// The rule's value at `tau`, and how many trials it stops early; `None` when some trial would
/// stop early and no trial's final ε is below `tau`.
fn value(traces: &[StopTrace], tau: f64, gamma_probe: f64) -> Option<(f64, u32)> {
    let reached: Vec<f64> = traces
        .iter()
        .filter(|t| t.final_epsilon.is_some_and(|e| e < tau))
        .map(|t| t.score)
        .collect();
    let estimate = (!reached.is_empty()).then(|| reached.iter().sum::<f64>() / reached.len() as f64);
    let mut total = 0.0;
    let mut stopped = 0;
    for t in traces {
        let early = t.points.iter().position(|(_, e)| *e < tau).and_then(|i| {
            let last = t.points.len() - 1;
            (i < last || t.points[i].0 < t.probes).then_some(t.points[i].0)
        });
        total += match early {
            Some(probe) => {
                stopped += 1;
                gamma_probe.powf(f64::from(probe)) * estimate?
            }
            None => gamma_probe.powf(f64::from(t.probes)) * t.score,
        };
    }
    Some((total / traces.len().max(1) as f64, stopped))
}

/// The threshold that maximises the models-phase value (see the module docs).
pub fn choose(traces: &[StopTrace], gamma_probe: f64) -> Threshold {
    let mut eps: Vec<f64> = traces
        .iter()
        .flat_map(|t| t.points.iter().map(|(_, e)| *e))
        .filter(|e| e.is_finite())
        .collect();
    eps.sort_by(f64::total_cmp);
    eps.dedup();
    let candidates = eps.windows(2).map(|w| 0.5 * (w[0] + w[1]));
    let (converged, _) = value(traces, 0.0, gamma_probe).unwrap_or((0.0, 0));
    let mut best = Threshold {
        tau: 0.0,
        value: converged,
        value_converged: converged,
        stopped: 0,
        trials: traces.len() as u32,
    };
    for tau in candidates {
        if let Some((v, stopped)) = value(traces, tau, gamma_probe)
            && v > best.value
        {
            best.tau = tau;
            best.value = v;
            best.stopped = stopped;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace(points: &[(u32, f64)], score: f64) -> StopTrace {
        StopTrace {
            points: points.to_vec(),
            final_epsilon: points.last().map(|p| p.1),
            score,
            probes: points.last().map_or(0, |p| p.0),
        }
    }

    /// Two trials computed by hand. A visits ε 1.0, 0.5, 0.1 at probes 1–3 and scores 0.9; B
    /// visits 0.8, 0.3, 0.2 at probes 1, 4, 8 and scores 0.8. γ = 0.9. Candidates: the
    /// midpoints 0.15, 0.25, 0.4, 0.65, 0.9.
    /// * τ = 0: (0.9³·0.9 + 0.9⁸·0.8) / 2 = (0.656100 + 0.344374) / 2 = 0.500237; τ = 0.15 and
    ///   0.25 cross only at last points, so the same.
    /// * τ = 0.4: A crosses at its last point (its own result), B at probe 4 with the mean score
    ///   of finals below 0.4 (A 0.9, B 0.8: 0.85): (0.656100 + 0.9⁴·0.85) / 2 = 0.606893.
    /// * τ = 0.65: A at probe 2, B at 4: (0.9²·0.85 + 0.557685) / 2 = 0.623093.
    /// * τ = 0.9: A at 2, B at 1: (0.688500 + 0.9·0.85) / 2 = 0.726750, the best.
    #[test]
    fn the_threshold_maximises_the_discounted_score_computed_by_hand() {
        let a = trace(&[(1, 1.0), (2, 0.5), (3, 0.1)], 0.9);
        let b = trace(&[(1, 0.8), (4, 0.3), (8, 0.2)], 0.8);
        let traces = [a, b];
        let v = |tau| value(&traces, tau, 0.9).unwrap().0;
        let close = |x: f64, y: f64| assert!((x - y).abs() < 1e-6, "{x} vs {y}");
        close(v(0.0), 0.500_237);
        close(v(0.15), v(0.0));
        close(v(0.25), v(0.0));
        close(v(0.4), 0.606_893);
        close(v(0.65), 0.623_093);
        close(v(0.9), 0.726_750);
        let t = choose(&traces, 0.9);
        assert_eq!(t.tau, 0.9, "midpoint of 0.8 and 1.0");
        close(t.value, 0.726_750);
        close(t.value_converged, 0.500_237);
        assert_eq!((t.stopped, t.trials), (2, 2));
    }

    /// No discount, and the grasps that reach a low ε score worse on average than an early
    /// crosser's own result: every early stop loses, so τ = 0 (the oracle) is kept.
    /// A: ε 0.3, 0.1 (probes 1, 5), 0.9; B: 0.6, 0.2 (1, 3), −1. τ = 0.45 stops A at probe 1
    /// with the mean of finals below 0.45, (0.9 − 1) / 2 = −0.05: (−0.05 − 1) / 2 < −0.05.
    #[test]
    fn when_no_early_stop_pays_the_oracle_rule_is_kept() {
        let a = trace(&[(1, 0.3), (5, 0.1)], 0.9);
        let b = trace(&[(1, 0.6), (3, 0.2)], -1.0);
        let traces = [a, b];
        assert!((value(&traces, 0.45, 1.0).unwrap().0 + 0.525).abs() < 1e-12);
        let t = choose(&traces, 1.0);
        assert_eq!((t.tau, t.stopped), (0.0, 0));
        assert!((t.value + 0.05).abs() < 1e-12);
    }

    #[test]
    fn a_threshold_no_final_grasp_reached_is_not_a_candidate() {
        // Only trial A is below 0.6 at the end; a τ between 0.6 and 0.7 stops B early at
        // probe 1, judged by A's score.
        let a = trace(&[(1, 0.9), (2, 0.1)], 0.5);
        let b = trace(&[(1, 0.65), (5, 0.7)], 0.9);
        assert!(value(&[a.clone(), b.clone()], 0.05, 0.9).is_some());
        let only_b = [b];
        assert_eq!(value(&only_b, 0.68, 0.9), None, "b crosses early, no final < τ");
    }
}
