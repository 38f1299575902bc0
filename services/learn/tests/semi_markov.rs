//! The haptic learner's semi-Markov pieces against hand-computed cases: per-probe discounting,
//! backward absorption of an episode, counterfactual stop values, the native tie-break for
//! unvisited states, and piecewise (ε-band) dynamic models.

use nalgebra::Vector2;
use prehend_learn::dynamic_model::{MergeConfig, ModelLibrary, RunTrace, band_of};
use prehend_learn::kinds::haptic::EpisodeRecorder;
use prehend_learn::membership::Pattern;
use prehend_learn::qlearning::{HapticState, QConfig, QTable};
use prehend_learn::supervisor::{Action, ActionMask};
use prehend_protocol::grasp::ContactSubset;

fn st(c: ContactSubset, ids: &[u32]) -> HapticState {
    HapticState::of(c, Pattern(ids.to_vec()))
}

/// State A: stop now for 0.8, or run T12 for 5 probes to B, where stopping gives 0.9.
/// Q(A, T12) = γ_p⁵ · 0.9: 0.7766 < 0.8 at γ_p = 0.97 (stop), 0.8560 > 0.8 at γ_p = 0.99 (go on).
#[test]
fn per_probe_discount_trades_score_for_probes() {
    let a = st(ContactSubset::T12, &[1]);
    let b = st(ContactSubset::T12, &[2]);
    for (gp, expect) in [(0.97, Action::Terminate), (0.99, Action::T12)] {
        let mut table = QTable::new(QConfig {
            gamma: 1.0,
            gamma_probe: gp,
            ..QConfig::default()
        })
        .unwrap();
        let mut rec = EpisodeRecorder::new();
        rec.stop_value(a.clone(), 0.8);
        rec.decide(a.clone(), ActionMask::ALL, Action::T12, 2);
        rec.decide(b.clone(), ActionMask::ALL, Action::Terminate, 7);
        let ts = rec.finish(0.9, 7);
        assert_eq!(ts.iter().map(|t| t.probes).collect::<Vec<_>>(), [0, 5, 0]);
        table.absorb_episode(&ts).unwrap();
        let q = table.values(&a);
        // First visits average exactly (α = 1), and the backward pass has already valued B.
        assert!(
            (q[Action::T12.index()] - gp.powi(5) * 0.9).abs() < 1e-12,
            "{q:?}"
        );
        assert_eq!(q[Action::Terminate.index()], 0.8);
        assert_eq!(
            table.greedy(&a, ActionMask::ALL),
            Some(expect),
            "γ_p = {gp}"
        );
    }
}

#[test]
fn a_stop_value_is_recorded_as_a_terminal_transition() {
    let a = st(ContactSubset::T1, &[0]);
    let mut rec = EpisodeRecorder::new();
    rec.decide(HapticState::start(), ActionMask(0b1111), Action::T1, 0);
    rec.stop_value(a.clone(), 0.42);
    rec.decide(a.clone(), ActionMask::ALL, Action::T1, 3);
    let ts = rec.finish(0.1, 9);
    let stop = ts.iter().find(|t| t.action == Action::Terminate).unwrap();
    assert_eq!(
        (
            stop.state.clone(),
            stop.reward,
            stop.probes,
            stop.next.clone()
        ),
        (a, 0.42, 0, None)
    );
    assert_eq!(ts.len(), 3);
}

#[test]
fn unvisited_states_keep_the_native_behaviour() {
    let table = QTable::new(QConfig::default()).unwrap();
    let s = st(ContactSubset::OneTwo, &[3, 4]);
    // Mid-run: keep running the controller.
    assert_eq!(table.greedy(&s, ActionMask::ALL), Some(Action::OneTwo));
    // At its equilibrium (re-running it is not offered): stop.
    let mut eq = ActionMask::ALL;
    eq.remove(Action::OneTwo);
    assert_eq!(table.greedy(&s, eq), Some(Action::Terminate));
    // At the start (no terminate): the lowest index.
    assert_eq!(
        table.greedy(&HapticState::start(), ActionMask(0b1111)),
        Some(Action::T1)
    );
}

/// A run from ε = 0.5 down to 0.005 crosses the decades at 0.1 and 0.01: with one band per
/// decade it becomes three models (bands −1, −2, −3), the attractor's μ₀ on the last one; a second
/// run with the same dynamics merges piece by piece.
#[test]
fn piecewise_models_follow_the_epsilon_decades() {
    assert_eq!(band_of(0.5, 1), -1);
    assert_eq!(band_of(0.05, 1), -2);
    assert_eq!(band_of(0.0, 1), -4);
    assert_eq!(band_of(123.0, 0), 0);
    assert_eq!(band_of(0.05, 2), -3);
    // ε_{k+1} = 0.5 ε_k: ε̇ = −0.5 ε (K = 0.5, ε₀ = 0) exactly.
    let obs: Vec<Vector2<f64>> = (0..8)
        .map(|k| {
            let e = 0.5 * 0.5f64.powi(k);
            Vector2::new(e, -0.5 * e)
        })
        .collect();
    let run = RunTrace {
        controller: ContactSubset::T12,
        observations: obs,
        mu0: Some(0.2),
    };
    let mut lib = ModelLibrary::new(MergeConfig {
        bands_per_decade: 1,
        ..MergeConfig::default()
    })
    .unwrap();
    let last = lib.absorb(&run).unwrap();
    let bands: Vec<i32> = lib.models.iter().map(|m| m.band).collect();
    assert_eq!(bands, [-1, -2, -3]);
    assert_eq!(lib.get(last).unwrap().band, -3);
    assert_eq!(lib.get(last).unwrap().mu0_mean(), Some(0.2));
    assert!(lib.models[..2].iter().all(|m| m.mu0_count == 0));
    for m in &lib.models {
        // Each piece's domain covers its own stretch of ε only.
        let lo = 10f64.powi(m.band);
        assert!(m.domain.eps_lo > lo - 0.2 * lo - 2e-3 && m.domain.eps_hi < 10.0 * lo + 2e-3);
    }
    // The band-(−1) piece has 3 points on the line: K = 0.5, ε₀ = 0.
    assert!((lib.models[0].theta.k - 0.5).abs() < 1e-9);
    assert!(lib.models[0].theta.eps0.abs() < 1e-9);
    lib.absorb(&run).unwrap();
    assert_eq!(lib.models.len(), 3);
    assert!(lib.models.iter().all(|m| m.runs == 2));
    assert_eq!(lib.runs_absorbed, 2);
    // Bands off: one model per run, as before.
    let mut whole = ModelLibrary::new(MergeConfig::default()).unwrap();
    whole.absorb(&run).unwrap();
    assert_eq!(whole.models.len(), 1);
}
