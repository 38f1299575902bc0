//! Dynamic models, membership, Q-learning and the supervisor (issue 4, section 6) against
//! closed forms, direct computations and value iteration written here.

use nalgebra::{Matrix2, Vector2};
use prehend_learn::dynamic_model::{
    DynamicModel, FitStats, MergeConfig, ModelLibrary, RunTrace, fit, split_trace,
};
use prehend_learn::membership::{MembershipTracker, Pattern, pattern, posterior};
use prehend_learn::qlearning::{Explorer, HapticState, QConfig, QTable, Transition};
use prehend_learn::supervisor::{Action, ActionMask};
use prehend_protocol::grasp::{ContactSubset, TracePoint};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller (no rand_distr dependency).
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Phase-plane samples of `ε̇ = −K(ε − ε₀) + N(0, σ²)` with ε uniform in `[lo, hi]`.
fn linear_run(
    k: f64,
    eps0: f64,
    sigma: f64,
    lo: f64,
    hi: f64,
    n: usize,
    seed: u64,
) -> Vec<Vector2<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let e = lo + (hi - lo) * rng.random::<f64>();
            Vector2::new(e, -k * (e - eps0) + sigma * gauss(&mut rng))
        })
        .collect()
}

/// A trajectory `ε_{t+1} = ε_t + ε̇_t`, `ε̇_t = −K(ε_t − ε₀) + noise`, as a controller run gives.
fn trajectory(k: f64, eps0: f64, sigma: f64, start: f64, n: usize, seed: u64) -> Vec<Vector2<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut e = start;
    (0..n)
        .map(|_| {
            let d = -k * (e - eps0) + sigma * gauss(&mut rng);
            let o = Vector2::new(e, d);
            e += d;
            o
        })
        .collect()
}

#[test]
fn fit_recovers_k_and_eps0_from_noisy_linear_traces() {
    for (i, &(k, eps0, sigma)) in [(0.3, 0.2, 0.002), (0.1, 0.8, 0.005), (0.6, 0.05, 0.01)]
        .iter()
        .enumerate()
    {
        let obs = trajectory(k, eps0, sigma, 2.0, 40, 7 + i as u64);
        let th = fit(&FitStats::from_observations(&obs).unwrap()).unwrap();
        assert!((th.k - k).abs() < 0.01, "K {} vs {k}", th.k);
        assert!((th.eps0 - eps0).abs() < 0.03, "ε₀ {} vs {eps0}", th.eps0);
        assert!(
            th.sigma2 > 0.3 * sigma * sigma && th.sigma2 < 3.0 * sigma * sigma,
            "σ² {}",
            th.sigma2
        );

        // Direct least squares through the normal equations (no running moments).
        let n = obs.len() as f64;
        let (se, sd) = obs.iter().fold((0.0, 0.0), |a, o| (a.0 + o.x, a.1 + o.y));
        let see: f64 = obs.iter().map(|o| o.x * o.x).sum();
        let sed: f64 = obs.iter().map(|o| o.x * o.y).sum();
        let ab = Matrix2::new(n, se, se, see).try_inverse().unwrap() * Vector2::new(sd, sed);
        let (a, b) = (ab.x, ab.y);
        assert!((th.k + b).abs() < 1e-9 && (th.eps0 - a / -b).abs() < 1e-9);
        let ssr: f64 = obs.iter().map(|o| (o.y - a - b * o.x).powi(2)).sum();
        assert!((th.sigma2 - ssr / (n - 2.0)).abs() < 1e-9 * th.sigma2.max(1e-12));
    }
}

#[test]
fn pooled_statistics_equal_statistics_of_the_concatenation() {
    let a = linear_run(0.3, 0.2, 0.01, 0.0, 1.0, 25, 1);
    let b = linear_run(0.35, 0.1, 0.02, 0.5, 2.0, 17, 2);
    let pooled = FitStats::from_observations(&a)
        .unwrap()
        .merge(&FitStats::from_observations(&b).unwrap());
    let all: Vec<_> = a.iter().chain(&b).copied().collect();
    let direct = FitStats::from_observations(&all).unwrap();
    let (t1, t2) = (fit(&pooled).unwrap(), fit(&direct).unwrap());
    assert!((t1.k - t2.k).abs() < 1e-12 && (t1.eps0 - t2.eps0).abs() < 1e-12);
    assert!((t1.sigma2 - t2.sigma2).abs() < 1e-14);
    assert_eq!(pooled.n, 42);
    assert_eq!(pooled.e_min, direct.e_min);
}

#[test]
fn equilibrium_runs_give_the_native_convergence_model() {
    let obs = vec![Vector2::new(0.3, 1e-4); 5];
    let th = fit(&FitStats::from_observations(&obs).unwrap()).unwrap();
    assert_eq!(th.k, 0.0);
    assert!((th.eps0 - 0.3).abs() < 1e-15);
    assert!(FitStats::from_observations(&[Vector2::new(f64::NAN, 0.0)]).is_err());
}

#[test]
fn membership_density_integrates_to_one_over_its_domain() {
    let obs = trajectory(0.25, 0.3, 0.01, 1.5, 30, 3);
    let m = DynamicModel::from_stats(
        0,
        ContactSubset::T1,
        FitStats::from_observations(&obs).unwrap(),
    )
    .unwrap();
    let d = m.domain;
    let (ne, nd) = (800, 800);
    let (he, hd) = (
        (d.eps_hi - d.eps_lo) / ne as f64,
        (d.eps_dot_hi - d.eps_dot_lo) / nd as f64,
    );
    let mut total = 0.0;
    for i in 0..ne {
        for j in 0..nd {
            let e = d.eps_lo + (i as f64 + 0.5) * he;
            let v = d.eps_dot_lo + (j as f64 + 0.5) * hd;
            total += m.membership(e, v) * he * hd;
        }
    }
    assert!((total - 1.0).abs() < 2e-3, "∫M = {total}");
    assert_eq!(m.membership(d.eps_hi + 1.0, 0.0), 0.0);
    // The drawn segment lies on the line and inside the box.
    let [(e1, v1), (e2, v2)] = m.segment().unwrap();
    for (e, v) in [(e1, v1), (e2, v2)] {
        assert!(e >= d.eps_lo && e <= d.eps_hi);
        assert!(v >= d.eps_dot_lo - 1e-12 && v <= d.eps_dot_hi + 1e-12);
        assert!((v - m.theta.predict(e)).abs() < 1e-12);
    }
    assert!(e2 > e1);
    assert_eq!(m.membership(f64::NAN, 0.0), 0.0);
}

fn three_model_library() -> (ModelLibrary, [(f64, f64, f64); 3]) {
    let params = [(0.3, 0.2, 0.004), (0.08, 0.9, 0.004), (0.6, 0.05, 0.004)];
    let mut lib = ModelLibrary::new(MergeConfig::default()).unwrap();
    for (i, &(k, e0, s)) in params.iter().enumerate() {
        let obs = linear_run(k, e0, s, 0.0, 2.0, 60, 100 + i as u64);
        let id = lib
            .absorb(&RunTrace {
                controller: ContactSubset::T1,
                observations: obs,
                mu0: Some(0.1 * i as f64),
            })
            .unwrap();
        assert_eq!(id, i as u32);
    }
    (lib, params)
}

#[test]
fn membership_picks_the_generating_model() {
    let (lib, params) = three_model_library();
    assert_eq!(lib.models.len(), 3);
    for (i, &(k, e0, s)) in params.iter().enumerate() {
        let history = linear_run(k, e0, s, 0.6, 1.6, 6, 900 + i as u64);
        let post = posterior(&lib, ContactSubset::T1, &history);
        let best = post
            .iter()
            .cloned()
            .fold((u32::MAX, -1.0), |a, b| if b.1 > a.1 { b } else { a });
        assert_eq!(best.0, i as u32, "posterior {post:?}");
        assert_eq!(
            pattern(&lib, ContactSubset::T1, &history),
            Pattern(vec![i as u32])
        );
    }
    // Another controller's set is empty: unknown context.
    let h = linear_run(0.3, 0.2, 0.004, 0.5, 1.0, 4, 5);
    assert!(pattern(&lib, ContactSubset::T2, &h).is_empty());
    // Where two models' lines cross they both explain the data: a combined label.
    // Models 0 and 2 cross where 0.3(ε−0.2) = 0.6(ε−0.05), i.e. ε = −0.1: outside ε ≥ 0 — use
    // models 0 and 1: 0.3(ε−0.2) = 0.08(ε−0.9) → ε = −0.0545 … also outside. Build a crossing
    // pair instead.
    let mut lib2 = ModelLibrary::new(MergeConfig::default()).unwrap();
    for (k, e0, seed) in [(0.3, 0.5, 1u64), (0.8, 0.5, 2)] {
        lib2.absorb(&RunTrace {
            controller: ContactSubset::T12,
            observations: linear_run(k, e0, 0.01, 0.0, 1.0, 60, seed),
            mu0: None,
        })
        .unwrap();
    }
    let at_cross = vec![Vector2::new(0.5, 0.0), Vector2::new(0.501, -0.0005)];
    assert_eq!(
        pattern(&lib2, ContactSubset::T12, &at_cross),
        Pattern(vec![0, 1])
    );
}

#[test]
fn tracker_reports_pattern_changes_only() {
    let (lib, params) = three_model_library();
    let mut tr = MembershipTracker::new(ContactSubset::T1);
    let (k, e0, _) = params[0];
    let mut changes = 0;
    for i in 0..8 {
        let e = 1.5 - 0.1 * i as f64;
        if tr.observe(&lib, e, -k * (e - e0)).is_some() {
            changes += 1;
        }
    }
    assert_eq!(changes, 1);
    assert_eq!(tr.current, Pattern(vec![0]));
}

#[test]
fn close_models_merge_and_distant_ones_do_not() {
    let mut lib = ModelLibrary::new(MergeConfig::default()).unwrap();
    let run = |k, e0, seed| RunTrace {
        controller: ContactSubset::OneTwo,
        observations: linear_run(k, e0, 0.003, 0.0, 1.5, 40, seed),
        mu0: Some(0.5),
    };
    let a = lib.absorb(&run(0.3, 0.2, 1)).unwrap();
    let b = lib.absorb(&run(0.31, 0.21, 2)).unwrap();
    let c = lib.absorb(&run(0.7, 0.9, 3)).unwrap();
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert_eq!(lib.models.len(), 2);
    let m = lib.get(a).unwrap();
    assert_eq!(m.runs, 2);
    assert_eq!(m.stats.n, 80);
    assert_eq!(m.mu0_mean(), Some(0.5));
    // Same dynamics under another controller stay separate.
    let mut other = run(0.3, 0.2, 4);
    other.controller = ContactSubset::T2;
    let d = lib.absorb(&other).unwrap();
    assert_ne!(d, a);
    assert_eq!(lib.runs_absorbed, 4);
    // A heavy run between two models merges into the nearer one, and the grown model then
    // lies within δ of the other: all three end in the lowest id.
    let mut lib2 = ModelLibrary::new(MergeConfig::default()).unwrap();
    let sized = |e0, n, seed| RunTrace {
        controller: ContactSubset::OneTwo,
        observations: linear_run(0.2, e0, 0.003, 0.0, 1.5, n, seed),
        mu0: None,
    };
    let r1 = lib2.absorb(&sized(0.2, 40, 5)).unwrap();
    let r2 = lib2.absorb(&sized(0.35, 40, 6)).unwrap();
    assert_ne!(r1, r2);
    let r3 = lib2.absorb(&sized(0.27, 400, 7)).unwrap();
    assert_eq!(r3, r1);
    assert_eq!(lib2.models.len(), 1);
    assert_eq!(lib2.models[0].runs, 3);
    assert!(
        ModelLibrary::new(MergeConfig {
            k_scale: 0.0,
            ..MergeConfig::default()
        })
        .is_err()
    );
}

#[test]
fn split_trace_drops_first_points_and_labels_the_last_run() {
    let tp = |controller, epsilon, epsilon_dot| TracePoint {
        controller,
        probe: 0,
        epsilon,
        epsilon_dot,
        converged: false,
    };
    let trace = vec![
        tp(0, 1.0, 0.0),
        tp(0, 0.8, -0.2),
        tp(0, 0.7, -0.1),
        tp(1, 0.7, 0.0),
        tp(1, 0.5, -0.2),
    ];
    let runs = split_trace(&trace, &[ContactSubset::T1, ContactSubset::T12], Some(0.3)).unwrap();
    assert_eq!(runs.len(), 2);
    assert_eq!(runs[0].controller, ContactSubset::T1);
    assert_eq!(
        runs[0].observations,
        vec![Vector2::new(0.8, -0.2), Vector2::new(0.7, -0.1)]
    );
    assert_eq!(runs[0].mu0, None);
    assert_eq!(runs[1].mu0, Some(0.3));
    assert!(split_trace(&trace, &[ContactSubset::T1], None).is_err());
}

// ---------------------------------------------------------------------------------------------
// Q-learning on a small MDP vs value iteration.

/// Outcome of an action: list of (probability, next state or None = terminal, reward).
type Outcomes = Vec<(f64, Option<usize>, f64)>;

fn small_mdp() -> Vec<Vec<Outcomes>> {
    // States A = 0 (start), B = 1, C = 2; actions in Action::ALL order.
    vec![
        vec![
            vec![(1.0, Some(1), 0.0)],
            vec![(1.0, Some(2), 0.0)],
            vec![(1.0, None, 0.3)],
            vec![(0.2, Some(1), 0.0), (0.8, Some(2), 0.0)],
            vec![(1.0, None, 0.1)],
        ],
        vec![
            vec![(0.5, None, 0.9), (0.5, None, 0.8)],
            vec![(1.0, Some(2), 0.0)],
            vec![(1.0, None, 0.5)],
            vec![(1.0, Some(0), 0.0)],
            vec![(1.0, None, 0.0)],
        ],
        vec![
            vec![(1.0, None, 0.2)],
            vec![(0.5, None, 0.85), (0.5, None, 0.75)],
            vec![(1.0, Some(1), 0.0)],
            vec![(1.0, Some(0), 0.0)],
            vec![(1.0, None, -0.2)],
        ],
    ]
}

fn state(i: usize) -> HapticState {
    HapticState {
        controller: if i == 0 {
            None
        } else {
            Some(ContactSubset::ALL[i])
        },
        pattern: Pattern(vec![i as u32]),
        band: None,
    }
}

fn value_iteration(mdp: &[Vec<Outcomes>], gamma: f64) -> Vec<[f64; 5]> {
    let mut v = vec![0.0; mdp.len()];
    let mut q = vec![[0.0; 5]; mdp.len()];
    for _ in 0..10_000 {
        for (s, acts) in mdp.iter().enumerate() {
            for (a, outs) in acts.iter().enumerate() {
                q[s][a] = outs
                    .iter()
                    .map(|(p, n, r)| p * (r + gamma * n.map_or(0.0, |n| v[n])))
                    .sum();
            }
        }
        for s in 0..mdp.len() {
            v[s] = q[s].iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        }
    }
    q
}

fn run_episodes(
    table: &mut QTable,
    mdp: &[Vec<Outcomes>],
    episodes: usize,
    seed: u64,
) -> Vec<Vec<Transition>> {
    let mut explorer = Explorer::new(seed);
    let mut env = ChaCha8Rng::seed_from_u64(seed ^ 0xdead_beef);
    let mut log = Vec::new();
    for _ in 0..episodes {
        let mut s = 0usize;
        let mut episode = Vec::new();
        for _ in 0..50 {
            let a = explorer.choose(table, &state(s), ActionMask::ALL).unwrap();
            let outs = &mdp[s][a.index()];
            let u: f64 = env.random();
            let mut acc = 0.0;
            let mut pick = outs[outs.len() - 1];
            for o in outs {
                acc += o.0;
                if u < acc {
                    pick = *o;
                    break;
                }
            }
            let t = Transition {
                state: state(s),
                action: a,
                reward: pick.2,
                probes: 1,
                next: pick.1.map(state),
                next_allowed: if pick.1.is_some() {
                    ActionMask::ALL
                } else {
                    ActionMask::NONE
                },
            };
            episode.push(t);
            match pick.1 {
                Some(n) => s = n,
                None => break,
            }
        }
        // As the coordinator does: the episode's transitions at its end, last decision first.
        table.absorb_episode(&episode).unwrap();
        log.push(episode);
    }
    log
}

#[test]
fn q_learning_converges_to_the_value_iteration_policy() {
    let mdp = small_mdp();
    let config = QConfig {
        alpha_min: 0.01,
        tau0: 0.5,
        tau_min: 0.05,
        tau_episodes: 3000.0,
        ..QConfig::default()
    };
    let q_star = value_iteration(&mdp, config.gamma);
    let mut table = QTable::new(config).unwrap();
    run_episodes(&mut table, &mdp, 20_000, 42);
    for (s, qs) in q_star.iter().enumerate() {
        let best = (0..5).max_by(|&a, &b| qs[a].total_cmp(&qs[b])).unwrap();
        let mut sorted = *qs;
        sorted.sort_by(|a, b| b.total_cmp(a));
        assert!(
            sorted[0] - sorted[1] > 0.02,
            "test MDP must have a clear optimum in state {s}"
        );
        let learned = table.greedy(&state(s), ActionMask::ALL).unwrap();
        assert_eq!(
            learned,
            Action::from_index(best).unwrap(),
            "state {s}: Q {:?} vs Q* {qs:?}",
            table.values(&state(s))
        );
        // The optimal action's value is learned accurately.
        assert!((table.values(&state(s))[best] - qs[best]).abs() < 0.03);
    }
}

#[test]
fn replaying_the_transition_log_rebuilds_the_table_bit_for_bit() {
    let mdp = small_mdp();
    let mut live = QTable::new(QConfig::default()).unwrap();
    let log = run_episodes(&mut live, &mdp, 500, 7);
    let mut rebuilt = QTable::new(QConfig::default()).unwrap();
    for ep in &log {
        rebuilt.absorb_episode(ep).unwrap();
    }
    assert_eq!(live, rebuilt);
    let a = postcard::to_stdvec(&live).unwrap();
    let b = postcard::to_stdvec(&rebuilt).unwrap();
    assert_eq!(a, b);
    let decoded: QTable = postcard::from_bytes(&a).unwrap();
    assert_eq!(decoded, live);
    // The same seed explores the same way.
    let mut again = QTable::new(QConfig::default()).unwrap();
    let log2 = run_episodes(&mut again, &mdp, 500, 7);
    assert_eq!(log, log2);
    // JSON is readable by any client; f64 survive to within an ulp.
    let json = serde_json::to_string(&live).unwrap();
    let back: QTable = serde_json::from_str(&json).unwrap();
    for ((s1, e1), (s2, e2)) in live.entries().zip(back.entries()) {
        assert_eq!(s1, s2);
        for i in 0..5 {
            assert!((e1.q[i] - e2.q[i]).abs() <= 1e-15 * e1.q[i].abs().max(1.0));
        }
    }
    // A bad reward is rejected and leaves the table unchanged.
    let mut bad = log[0].clone();
    bad[0].reward = f64::NAN;
    let before = rebuilt.clone();
    assert!(rebuilt.absorb_episode(&bad).is_err());
    assert_eq!(rebuilt, before);
}

#[test]
fn library_and_patterns_serialise_with_postcard_and_json() {
    let (lib, _) = three_model_library();
    let bytes = postcard::to_stdvec(&lib).unwrap();
    let back: ModelLibrary = postcard::from_bytes(&bytes).unwrap();
    assert_eq!(back, lib);
    let json = serde_json::to_string(&lib).unwrap();
    let _: ModelLibrary = serde_json::from_str(&json).unwrap();
    let s = HapticState {
        controller: Some(ContactSubset::T12),
        pattern: Pattern::from_ids(vec![3, 1, 3]),
        band: None,
    };
    assert_eq!(s.pattern, Pattern(vec![1, 3]));
    let js = serde_json::to_string(&s).unwrap();
    assert_eq!(serde_json::from_str::<HapticState>(&js).unwrap(), s);
}

#[test]
fn recorder_and_policy_answers() {
    use prehend_learn::kinds::haptic::{EpisodeRecorder, HapticPolicy};
    use prehend_learn::supervisor::Supervisor;
    let (lib, params) = three_model_library();
    let mut rec = EpisodeRecorder::new();
    let s0 = HapticState::start();
    let s1 = HapticState {
        controller: Some(ContactSubset::T1),
        pattern: Pattern(vec![0]),
        band: None,
    };
    rec.decide(s0.clone(), ActionMask(0b1111), Action::T1, 0);
    rec.decide(s1.clone(), ActionMask::ALL, Action::Terminate, 6);
    assert_eq!(rec.decisions(), 2);
    let ts = rec.finish(0.8, 6);
    assert_eq!(ts.len(), 2);
    assert_eq!(
        (
            ts[0].reward,
            ts[0].probes,
            ts[0].next.clone(),
            ts[0].next_allowed
        ),
        (0.0, 6, Some(s1.clone()), ActionMask::ALL)
    );
    assert_eq!(
        (ts[1].reward, ts[1].probes, ts[1].next.clone()),
        (0.8, 0, None)
    );
    let mut table = QTable::new(QConfig::default()).unwrap();
    table.absorb_episode(&ts).unwrap();
    let policy = HapticPolicy {
        library: lib,
        table,
        supervisor: Supervisor::seed000(),
        state_bands: 0,
    };
    let ans = policy.answer(&s1, ActionMask::ALL).unwrap();
    assert_eq!(ans.greedy, Action::Terminate);
    assert!(!ans.unvisited);
    let (k, e0, s) = params[0];
    let h = linear_run(k, e0, s, 0.6, 1.6, 5, 77);
    assert_eq!(
        policy
            .answer_history(ContactSubset::T1, &h, ActionMask::ALL)
            .unwrap()
            .state,
        s1
    );
    // Malformed and unknown states are clear errors.
    let unknown = HapticState {
        controller: Some(ContactSubset::T1),
        pattern: Pattern(vec![99]),
        band: None,
    };
    assert!(policy.answer(&unknown, ActionMask::ALL).is_err());
    let unsorted = HapticState {
        controller: Some(ContactSubset::T1),
        pattern: Pattern(vec![2, 0]),
        band: None,
    };
    assert!(policy.answer(&unsorted, ActionMask::ALL).is_err());
    let wrong_set = HapticState {
        controller: Some(ContactSubset::T2),
        pattern: Pattern(vec![0]),
        band: None,
    };
    assert!(policy.answer(&wrong_set, ActionMask::ALL).is_err());
    let start_with_ids = HapticState {
        controller: None,
        pattern: Pattern(vec![0]),
        band: None,
    };
    assert!(policy.answer(&start_with_ids, ActionMask::ALL).is_err());
    assert!(policy.answer(&s1, ActionMask::NONE).is_err());
    let nan = vec![Vector2::new(f64::NAN, 0.0)];
    assert!(
        policy
            .answer_history(ContactSubset::T1, &nan, ActionMask::ALL)
            .is_err()
    );
}

#[test]
fn transitions_from_wire_parts_are_validated() {
    let s = HapticState::from_parts(Some(ContactSubset::T1), vec![0, 2], None).unwrap();
    assert_eq!(s.pattern, Pattern(vec![0, 2]));
    assert!(HapticState::from_parts(Some(ContactSubset::T1), vec![2, 0], None).is_err());
    assert!(HapticState::from_parts(Some(ContactSubset::T1), vec![1, 1], None).is_err());
    assert!(HapticState::from_parts(None, vec![1], None).is_err());
    assert!(HapticState::from_parts(None, vec![], Some(-1)).is_err());
    let banded = HapticState::from_parts(Some(ContactSubset::T1), vec![0], Some(-2)).unwrap();
    assert_eq!(banded.band, Some(-2));
    let t = Transition::from_parts(s.clone(), 4, 0.7, 0, None, 0).unwrap();
    assert_eq!(t.action, Action::Terminate);
    assert!(Transition::from_parts(s.clone(), 5, 0.7, 0, None, 0).is_err());
    assert!(Transition::from_parts(s.clone(), 0, f64::INFINITY, 0, None, 0).is_err());
    assert!(Transition::from_parts(s, 0, 0.0, 1, Some(HapticState::start()), 0b10_0000).is_err());
}
