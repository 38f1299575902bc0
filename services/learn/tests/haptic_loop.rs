//! The whole haptic loop on a toy world whose controller dynamics depend on a hidden object type:
//! models phase → library, learning phase (membership states, supervisor, Boltzmann Q-learning,
//! transitions absorbed by replayable episodes), test phase against the random native controller
//! and the oracle that knows the object type.

use prehend_learn::dynamic_model::{MergeConfig, ModelLibrary, RunTrace};
use prehend_learn::kinds::haptic::EpisodeRecorder;
use prehend_learn::membership::MembershipTracker;
use prehend_learn::qlearning::{Explorer, HapticState, QConfig, QTable};
use prehend_learn::quality::score;
use prehend_learn::supervisor::{Action, Context, Supervisor};
use prehend_protocol::grasp::ContactSubset;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// (K, ε₀, μ₀ at the attractor) for object type × controller (T1, T2, 12, T12).
const WORLD: [[(f64, f64, f64); 4]; 3] = [
    [
        (0.30, 0.10, 0.10),
        (0.45, 0.60, 1.20),
        (0.20, 0.90, 0.90),
        (0.50, 0.30, 0.70),
    ],
    [
        (0.25, 0.70, 1.00),
        (0.35, 0.40, 0.80),
        (0.55, 0.80, 1.30),
        (0.40, 0.05, 0.15),
    ],
    [
        (0.50, 0.95, 1.40),
        (0.20, 0.35, 0.95),
        (0.35, 0.12, 0.12),
        (0.30, 0.55, 0.75),
    ],
];
const BUDGET: u32 = 50;
const DELTA_CONVERGED: f64 = 1e-3;
const NOISE: f64 = 0.002;

fn idx(c: ContactSubset) -> usize {
    ContactSubset::ALL.iter().position(|&x| x == c).unwrap()
}

fn step(obj: usize, c: ContactSubset, eps: f64, rng: &mut ChaCha8Rng) -> f64 {
    let (k, e0, _) = WORLD[obj][idx(c)];
    let u: f64 = rng.random::<f64>() - 0.5;
    -k * (eps - e0) + NOISE * u * 3.4 // uniform noise with σ ≈ NOISE
}

fn build_library() -> ModelLibrary {
    let mut lib = ModelLibrary::new(MergeConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..35 {
        for (obj, row) in WORLD.iter().enumerate() {
            for c in ContactSubset::ALL {
                let mut eps = 1.2 + 0.6 * rng.random::<f64>();
                let mut obs = Vec::new();
                for _ in 0..BUDGET {
                    let d = step(obj, c, eps, &mut rng);
                    eps += d;
                    obs.push(nalgebra::Vector2::new(eps, d));
                    if d.abs() < DELTA_CONVERGED {
                        break;
                    }
                }
                lib.absorb(&RunTrace {
                    controller: c,
                    observations: obs,
                    mu0: Some(row[idx(c)].2),
                })
                .unwrap();
            }
        }
    }
    lib
}

enum Chooser<'a> {
    Explore(&'a mut Explorer),
    Greedy,
}

/// One trial; returns (score, probes, transitions).
fn episode(
    lib: &ModelLibrary,
    table: &QTable,
    chooser: &mut Chooser,
    obj: usize,
    rng: &mut ChaCha8Rng,
) -> (f64, u32, Vec<prehend_learn::qlearning::Transition>) {
    let sup = Supervisor::seed000();
    let mut rec = EpisodeRecorder::new();
    let mut ctx = Context {
        controller: None,
        touching: 0b111,
        available: 0b111,
        probes_used: 0,
        probe_budget: BUDGET,
        converged: false,
    };
    let mut decide = |state: HapticState, ctx: &Context, rec: &mut EpisodeRecorder| {
        let allowed = sup.allowed(ctx);
        let a = match chooser {
            Chooser::Explore(e) => e.choose(table, &state, allowed).unwrap(),
            Chooser::Greedy => table.greedy(&state, allowed).unwrap(),
        };
        assert!(allowed.contains(a));
        rec.decide(state, allowed, a, ctx.probes_used);
        a
    };
    let mut action = decide(HapticState::start(), &ctx, &mut rec);
    let mut eps = 1.2 + 0.6 * rng.random::<f64>();
    let mut last = ContactSubset::T12;
    let mut tracker = MembershipTracker::new(last);
    'trial: while let Some(c) = action.controller() {
        if c != last || ctx.controller.is_none() {
            tracker = MembershipTracker::new(c);
        }
        last = c;
        ctx.controller = Some(c);
        loop {
            if ctx.probes_used >= BUDGET {
                break 'trial;
            }
            let d = step(obj, c, eps, rng);
            eps += d;
            ctx.probes_used += 1;
            ctx.converged = d.abs() < DELTA_CONVERGED;
            let changed = tracker.observe(lib, eps, d).is_some();
            if changed || ctx.converged {
                let state = HapticState::of(c, tracker.current.clone());
                let next = decide(state, &ctx, &mut rec);
                if next != Action::run(c) {
                    action = next;
                    continue 'trial;
                }
            }
        }
    }
    let s = score(WORLD[obj][idx(last)].2);
    (s, ctx.probes_used, rec.finish(s, ctx.probes_used))
}

fn native(obj: usize, rng: &mut ChaCha8Rng) -> (f64, u32) {
    let c = ContactSubset::ALL[rng.random_range(0..4)];
    let mut eps = 1.2 + 0.6 * rng.random::<f64>();
    let mut probes = 0;
    while probes < BUDGET {
        let d = step(obj, c, eps, rng);
        eps += d;
        probes += 1;
        if d.abs() < DELTA_CONVERGED {
            break;
        }
    }
    (score(WORLD[obj][idx(c)].2), probes)
}

#[test]
fn learned_switching_policy_beats_native_controllers() {
    let lib = build_library();
    // Twelve (object, controller) dynamics: merging keeps about one model per cluster.
    assert!(
        lib.models.len() >= 12 && lib.models.len() <= 30,
        "{} models",
        lib.models.len()
    );
    assert_eq!(lib.runs_absorbed, 420);

    let mut table = QTable::new(QConfig::default()).unwrap();
    let mut explorer = Explorer::new(11);
    let mut world = ChaCha8Rng::seed_from_u64(12);
    let mut log = Vec::new();
    for _ in 0..1600 {
        let obj = world.random_range(0..3);
        let (_, _, ts) = episode(
            &lib,
            &table,
            &mut Chooser::Explore(&mut explorer),
            obj,
            &mut world,
        );
        table.absorb_episode(&ts).unwrap();
        log.push(ts);
    }
    // Replay rebuilds the served table exactly.
    let mut replay = QTable::new(QConfig::default()).unwrap();
    for ts in &log {
        replay.absorb_episode(ts).unwrap();
    }
    assert_eq!(
        postcard::to_stdvec(&replay).unwrap(),
        postcard::to_stdvec(&table).unwrap()
    );

    let mut test_world = ChaCha8Rng::seed_from_u64(99);
    let (mut learned, mut nat, mut oracle) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..300 {
        let obj = i % 3;
        learned.push(episode(&lib, &table, &mut Chooser::Greedy, obj, &mut test_world).0);
        nat.push(native(obj, &mut test_world).0);
        let best = WORLD[obj].iter().map(|w| w.2).fold(f64::INFINITY, f64::min);
        oracle.push(score(best));
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let frac = |v: &[f64]| v.iter().filter(|s| **s > 0.7).count() as f64 / v.len() as f64;
    let (ml, mn, mo) = (mean(&learned), mean(&nat), mean(&oracle));
    eprintln!(
        "models {} states {} learned {ml:.3} ({:.2}) native {mn:.3} ({:.2}) oracle {mo:.3}",
        lib.models.len(),
        table.len(),
        frac(&learned),
        frac(&nat)
    );
    assert!(ml > mn + 0.3, "learned {ml} vs native {mn}");
    assert!(ml > 0.9 * mo, "learned {ml} vs oracle {mo}");
    assert!(frac(&learned) > 0.9, "learned > 0.7 in {}", frac(&learned));
    assert!(frac(&nat) < 0.5);
}
