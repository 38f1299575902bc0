use nalgebra::Vector3;
use prehend_protocol::experiment::builtin;
use prehend_protocol::kinds::reactive::{EcvdJson, ReachQuery, ReachReply};
use prehend_protocol::trial::{TrialOutcome, TrialSpec};

use super::*;

fn quick() -> Reactive {
    Reactive::new(&builtin("reactive-quick").unwrap()).unwrap()
}

fn ctx(next_item: u64, outstanding: u64) -> PlanCtx {
    PlanCtx {
        next_item,
        outstanding,
        budget: 1000,
    }
}

fn items(plan: Plan) -> Vec<Planned> {
    match plan {
        Plan::Items(v) => v,
        Plan::Wait => panic!("waits"),
        Plan::Done => panic!("done"),
    }
}

/// The demonstration as a worker records it (the simulator's own).
fn demo_outcome() -> Result<TrialOutcome, String> {
    prehend_sim::kinds::reactive::demonstrate(&DEMO)
        .map(TrialOutcome::ReachDemo)
        .map_err(|e| e.to_string())
}

fn absorb_one(
    exp: &mut Reactive,
    item: u64,
    planned: &Planned,
    result: Result<TrialOutcome, String>,
    fx: &mut Effects,
) {
    let c = Committed {
        item,
        phase: planned.phase,
        spec: &planned.spec,
        result: &result,
    };
    exp.absorb(&c, fx);
}

/// Plans and absorbs the demonstration; returns the snapshot it stored.
fn absorb_demo(exp: &mut Reactive) -> Snapshot {
    let mut fx = Effects::default();
    let demo = items(exp.plan(ctx(0, 0), &mut fx).unwrap());
    assert_eq!(demo.len(), 1);
    assert!(matches!(exp.plan(ctx(1, 1), &mut fx).unwrap(), Plan::Wait));
    absorb_one(exp, 0, &demo[0], demo_outcome(), &mut fx);
    assert_eq!(fx.snapshots.len(), 1);
    fx.snapshots.pop().unwrap()
}

#[test]
fn the_demonstration_comes_first_then_every_arm_on_the_same_seeds() {
    let mut exp = quick();
    let snapshot = absorb_demo(&mut exp);
    assert_eq!((snapshot.name.as_str(), snapshot.version), (MODEL, 0));
    assert_eq!(exp.phase(), 1);
    let reaches = items(exp.plan(ctx(1, 0), &mut Effects::default()).unwrap());
    assert_eq!(reaches.len() as u64, exp.reaches());
    assert_eq!(exp.total(), 1 + 10 * 3);
    let specs: Vec<&ReactiveSpec> = reaches
        .iter()
        .map(|p| match &p.spec {
            TrialSpec::Reactive(r) => r,
            other => panic!("{other:?}"),
        })
        .collect();
    // Seed-major: each seed runs every arm before the next seed starts.
    assert_eq!(specs[0].seed, 5000);
    assert_eq!(specs[1].seed, 5000);
    assert_eq!(specs[3].seed, 5001);
    assert_ne!(specs[0].condition, specs[1].condition);
    assert!(specs.iter().all(|s| s.model == model_ref()));
    assert!(matches!(
        exp.plan(ctx(31, 30), &mut Effects::default()).unwrap(),
        Plan::Wait
    ));
    assert!(matches!(
        exp.plan(ctx(31, 0), &mut Effects::default()).unwrap(),
        Plan::Done
    ));
}

#[test]
fn a_failing_demonstration_is_retried_then_fails_the_experiment_with_its_reason() {
    let mut exp = quick();
    let mut fx = Effects::default();
    for attempt in 1..=DEMO_ATTEMPTS {
        let demo = items(exp.plan(ctx(u64::from(attempt) - 1, 0), &mut fx).unwrap());
        assert!(
            matches!(demo[0].spec, TrialSpec::ReachDemo(_)),
            "attempt {attempt}"
        );
        let failed = Err("the worker's simulator panicked".to_string());
        absorb_one(&mut exp, u64::from(attempt) - 1, &demo[0], failed, &mut fx);
    }
    let err = exp.plan(ctx(3, 0), &mut fx).err().unwrap();
    assert!(
        err.contains("demonstration") && err.contains("panicked"),
        "{err}"
    );
    assert!(err.contains("3 attempts"), "{err}");
    // A retry that succeeds stores the model, whatever its item number.
    let mut exp = quick();
    let demo = items(exp.plan(ctx(0, 0), &mut fx).unwrap());
    absorb_one(&mut exp, 0, &demo[0], Err("lost".into()), &mut fx);
    let again = items(exp.plan(ctx(1, 0), &mut fx).unwrap());
    let mut stored = Effects::default();
    absorb_one(&mut exp, 1, &again[0], demo_outcome(), &mut stored);
    assert_eq!(stored.snapshots.len(), 1);
    assert_eq!(exp.phase(), 1);
}

/// A restart resumes the checkpoint, restores the items planned after it, and plans on from
/// exactly where the first run was.
#[test]
fn resume_then_restore_plans_the_same_items() {
    let mut a = quick();
    absorb_demo(&mut a);
    let window = |budget| PlanCtx {
        next_item: 0,
        outstanding: 0,
        budget,
    };
    items(a.plan(window(5), &mut Effects::default()).unwrap());
    let cp = a.checkpoint().unwrap();
    let after = items(a.plan(window(4), &mut Effects::default()).unwrap());
    let next = items(a.plan(window(100), &mut Effects::default()).unwrap());
    let mut b = quick();
    b.resume(&cp).unwrap();
    for (i, p) in after.iter().enumerate() {
        b.restore(6 + i as u64, p);
    }
    let b_next = items(b.plan(window(100), &mut Effects::default()).unwrap());
    let specs = |v: &[Planned]| v.iter().map(|p| p.spec.clone()).collect::<Vec<_>>();
    assert_eq!(specs(&b_next), specs(&next));
    assert_eq!(next.len() as u64, a.reaches() - 9);
}

/// Replaying the log (a fresh experiment absorbing the same demonstration) stores the same
/// model bit for bit, and a checkpoint resumes to the same scores and answers.
#[test]
fn replay_and_checkpoints_rebuild_the_model() {
    let mut first = quick();
    let a = absorb_demo(&mut first);
    let mut replayed = quick();
    let b = absorb_demo(&mut replayed);
    assert_eq!(a, b);
    let stored: StoredReach = from_postcard(&a.bytes).unwrap();
    assert_eq!(Some(&stored), first.learned.stored.as_ref());
    let mut resumed = quick();
    resumed.resume(&first.checkpoint().unwrap()).unwrap();
    let q = serde_json::to_vec(&query()).unwrap();
    assert_eq!(
        resumed.policy(MODEL, &q).unwrap(),
        first.policy(MODEL, &q).unwrap()
    );
    assert_eq!(resumed.scores(), first.scores());
    assert_eq!(resumed.phase(), 1);
}

fn query() -> ReachQuery {
    serde_json::from_str(
        r#"{"start": [-0.35, 0.04, 0.22], "goal": [-0.09, 0.0, 0.15], "approach": [1, 0, -0.25]}"#,
    )
    .unwrap()
}

fn ask(exp: &Reactive, q: &ReachQuery) -> Result<ReachReply, ErrorReply> {
    exp.policy(MODEL, &serde_json::to_vec(q).unwrap())
        .map(|bytes| serde_json::from_slice(&bytes).unwrap())
}

#[test]
fn the_policy_plans_a_reach_to_the_goal_and_says_when_no_field_acts() {
    let mut exp = quick();
    let unavailable = exp.policy(MODEL, b"{}").unwrap_err();
    assert_eq!(unavailable.error, "unavailable");
    absorb_demo(&mut exp);
    let q = query();
    let bare = ask(&exp, &q).unwrap();
    assert_eq!(bare.fields, "none");
    assert!(bare.note.as_deref().unwrap().contains("no field acts"));
    let end = Vector3::from(*bare.palm_position.last().unwrap());
    assert!((end - Vector3::from(q.goal)).norm() < 0.01, "{end}");
    assert!((Vector3::from(bare.palm_position[0]) - Vector3::from(q.start)).norm() < 1e-9);
    assert_eq!(bare.t.len(), bare.apertures.len());
    assert_eq!(bare.apertures[0].len(), 3);
    // Without object descriptors every finger ends at the demonstration's goal (nearly: at
    // 1.3 τ the preshape is still settling, 0.011 rad off).
    assert_eq!(bare.finger_goal_sources, vec!["demonstration"; 3]);
    for (a, g) in bare
        .apertures
        .last()
        .unwrap()
        .iter()
        .zip(&bare.finger_goals)
    {
        assert!((a - g).abs() < 0.02, "{a} against the goal {g}");
    }
    // A cylinder's outline lines ahead of the goal: every finger's goal is its contact plane's.
    let approach = Vector3::from(q.approach).normalize();
    let axis = Vector3::from(q.goal) + approach * 0.07;
    let object: Vec<EcvdJson> = (0..24)
        .flat_map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 24.0;
            (-5..=5).map(move |h| EcvdJson {
                position: [
                    axis.x + 0.035 * a.cos(),
                    axis.y + 0.035 * a.sin(),
                    axis.z + 0.01 * h as f64,
                ],
                direction: [0.0, 0.0, 1.0],
            })
        })
        .collect();
    let wrapped = ask(
        &exp,
        &ReachQuery {
            object,
            ..q.clone()
        },
    )
    .unwrap();
    assert_eq!(wrapped.finger_goal_sources, vec!["contact-plane"; 3]);
    assert_ne!(wrapped.finger_goals, bare.finger_goals);
    // An edge beside the way in pushes the hand off the bare path.
    let with_edge = ReachQuery {
        obstacles: vec![EcvdJson {
            position: [-0.22, -0.05, 0.18],
            direction: [0.0, 0.0, 2.0],
        }],
        ..q.clone()
    };
    let pushed = ask(&exp, &with_edge).unwrap();
    assert_eq!(pushed.fields, "active");
    assert!(pushed.note.is_none());
    let apart = bare
        .palm_position
        .iter()
        .zip(&pushed.palm_position)
        .map(|(a, b)| (Vector3::from(*a) - Vector3::from(*b)).norm())
        .fold(0.0, f64::max);
    assert!(apart > 0.002, "the field moved the path by {apart} m");
}

#[test]
fn bad_queries_get_clear_errors() {
    let mut exp = quick();
    absorb_demo(&mut exp);
    let raw = |bytes: &[u8]| exp.policy(MODEL, bytes).unwrap_err();
    let e = raw(b"not json");
    assert_eq!(e.error, "bad_request");
    assert!(e.message.contains("expected JSON like"), "{}", e.message);
    // Python's json.dumps writes NaN and Infinity as bare tokens, which JSON has not.
    let e = raw(br#"{"start": [NaN, 0, 0], "goal": [0, 0, 0], "approach": [1, 0, 0]}"#);
    assert_eq!(e.error, "bad_request");
    assert!(e.message.contains("expected value"), "{}", e.message);
    let e = raw(br#"{"start": [1e999, 0, 0], "goal": [0, 0, 0], "approach": [1, 0, 0]}"#);
    assert!(e.message.contains("number out of range"), "{}", e.message);
    let e = raw(br#"{"start": [1e5, 0, 0], "goal": [0, 0, 0], "approach": [1, 0, 0]}"#);
    assert!(e.message.contains("start must be finite"), "{}", e.message);
    let e = raw(br#"{"start": [0, 0, 0], "goal": [0.3, 0, 0], "approach": [0, 0, 0]}"#);
    assert!(
        e.message.contains("approach has zero length"),
        "{}",
        e.message
    );
    let e = raw(br#"{"start": [0, 0, 0], "goal": [3, 0, 0], "approach": [1, 0, 0]}"#);
    assert!(e.message.contains("out of reach"), "{}", e.message);
    let e = raw(br#"{"start": [0, 0, 0], "goal": [0.3, 0, 0], "approach": [1, 0, 0], "object": [{"position": [0.3, 0, 0], "direction": [0, 0, 0]}]}"#);
    assert!(
        e.message.contains("object[0].direction has zero length"),
        "{}",
        e.message
    );
    let e = raw(br#"{"start": [0, 0, 0], "goal": [0.3, 0, 0], "approach": [1, 0, 0], "eta": 2}"#);
    assert!(e.message.contains("eta"), "{}", e.message);
    let e = raw(br#"{"start": [0, 0, 0], "goal": [0.3, 0, 0], "approach": [1, 0, 0], "speed": 2}"#);
    assert!(e.message.contains("unknown field"), "{}", e.message);
    // Work is bounded: many descriptors at a fine step are refused, not planned for seconds.
    let edges: Vec<String> = (0..4000)
        .map(|i| {
            format!(
                r#"{{"position": [{}, 0.1, 0.1], "direction": [0, 0, 1]}}"#,
                i as f64 * 1e-4
            )
        })
        .collect();
    let heavy = format!(
        r#"{{"start": [0, 0, 0], "goal": [0.3, 0, 0], "approach": [1, 0, 0], "dt": 0.001, "obstacles": [{}]}}"#,
        edges.join(",")
    );
    let e = raw(heavy.as_bytes());
    assert!(e.message.contains("too much work"), "{}", e.message);
    let e = exp.policy("grasp", b"{}").unwrap_err();
    assert_eq!(e.error, "not_found");
}

#[test]
fn the_report_validates_with_and_without_data() {
    let mut exp = quick();
    exp.document().validate().unwrap();
    absorb_demo(&mut exp);
    let reaches = items(exp.plan(ctx(1, 0), &mut Effects::default()).unwrap());
    let mut fx = Effects::default();
    // Two real reaches (seed 5000, the first two arms) from the simulator.
    let stored = exp.learned.stored.clone().unwrap();
    for (i, p) in reaches.iter().take(2).enumerate() {
        let TrialSpec::Reactive(spec) = &p.spec else {
            unreachable!()
        };
        let result = prehend_sim::kinds::reactive::run(spec, &stored)
            .map(TrialOutcome::Reactive)
            .map_err(|e| e.to_string());
        prehend_protocol::outcome_check::check(&p.spec, result.as_ref().unwrap()).unwrap();
        absorb_one(&mut exp, 1 + i as u64, p, result, &mut fx);
    }
    assert_eq!(fx.points.len(), 2);
    let scores = exp.scores();
    assert_eq!(scores["n/fields"], 1.0);
    assert_eq!(scores["n/static-preshape"], 1.0);
    assert_eq!(scores["n/no-fields"], 0.0);
    let doc = exp.document();
    doc.validate().unwrap();
    assert_eq!(doc.figures().count(), 1);
}

/// A reach outcome built by hand: clutter touched or not.
fn outcome(contact: bool) -> ReactiveOutcome {
    ReactiveOutcome {
        clutter_contact: if contact {
            ClutterContact::Hard
        } else {
            ClutterContact::None
        },
        clutter_impulse: if contact { 0.1 } else { 0.0 },
        knocked_over: false,
        lifted: !contact,
        lift_slip_m: 0.0,
        fingertip_gap_m: 0.07,
        first_contact_spread_s: None,
        object_ecvds: 100,
        obstacle_ecvds: 100,
        palm_path: vec![[0.0; 3]; prehend_protocol::kinds::reactive::PATH_POINTS],
        aperture_path: vec![0.5; prehend_protocol::kinds::reactive::PATH_POINTS],
        clutter: Vec::new(),
    }
}

/// The sweep runs after the main seeds, every arm at every density on the same further seeds;
/// the paired counts come from the main seeds only, once every arm of a seed is in, and match
/// a count by hand; the report shows both.
#[test]
fn the_sweep_follows_the_main_seeds_and_pairs_count_the_discordant_seeds() {
    use prehend_protocol::kinds::reactive::{Arm, ReactiveParams};
    let mut spec = builtin("reactive-quick").unwrap();
    let table = ReactiveTable {
        seeds: 4,
        first_seed: 100,
        clutter: 12,
        arms: vec![
            Arm::new(ReachCondition::NoFields),
            Arm::new(ReachCondition::Fields),
        ],
        sweep: vec![0, 24],
        sweep_seeds: 2,
    };
    spec.params = prehend_protocol::kinds::KindParams::Reactive(ReactiveParams {
        reactive: table.clone(),
    });
    let mut exp = Reactive::new(&spec).unwrap();
    assert_eq!(exp.total(), 1 + 4 * 2 + 2 * 2 * 2);
    absorb_demo(&mut exp);
    let reaches = items(exp.plan(ctx(1, 0), &mut Effects::default()).unwrap());
    let specs: Vec<ReactiveSpec> = reaches
        .iter()
        .map(|p| p.spec.view::<ReactiveSpec>().unwrap().clone())
        .collect();
    let at = |k: usize| (specs[k].seed, specs[k].clutter, specs[k].condition);
    assert_eq!(at(0), (100, 12, ReachCondition::NoFields));
    assert_eq!(at(7), (103, 12, ReachCondition::Fields));
    assert_eq!(at(8), (104, 0, ReachCondition::NoFields));
    assert_eq!(at(11), (105, 0, ReachCondition::Fields));
    assert_eq!(at(12), (104, 24, ReachCondition::NoFields));
    assert_eq!(at(15), (105, 24, ReachCondition::Fields));
    // No fields touches on seeds 100, 101, 102; fields on 101 and 103. By hand: only the
    // reference (fields) touched on 103, only no-fields on 100 and 102.
    let touched = |s: &ReactiveSpec| match (s.clutter, s.condition) {
        (12, ReachCondition::NoFields) => s.seed != 103,
        (12, _) => s.seed == 101 || s.seed == 103,
        (0, _) => false,
        _ => true,
    };
    let mut fx = Effects::default();
    // Absorbed out of order, arm by arm: a seed counts only once both arms are in.
    let mut order: Vec<usize> = (0..specs.len()).collect();
    order.sort_by_key(|k| (k % 2, *k));
    for (n, k) in order.into_iter().enumerate() {
        let result = Ok(TrialOutcome::Reactive(outcome(touched(&specs[k]))));
        absorb_one(&mut exp, 1 + k as u64, &reaches[k], result, &mut fx);
        if n == 7 {
            assert_eq!(exp.learned.pairs[0].seeds, 0, "no seed has both arms yet");
        }
    }
    assert!(exp.learned.pending.is_empty());
    let pairs = exp.learned.pairs[0];
    assert_eq!(
        (pairs.seeds, pairs.only_reference, pairs.only_other),
        (4, 1, 2)
    );
    let scores = exp.scores();
    assert_eq!(scores["clutter_contact/no-fields"], 0.75);
    assert_eq!(scores["sweep_contact/no-fields/0"], 0.0);
    assert_eq!(scores["sweep_contact/fields/24"], 1.0);
    // McNemar on (1, 2): p = 2 · P(X ≤ 1 | n = 3) = 2 · 4/8 = 1, capped at 1.
    assert_eq!(scores["mcnemar_p/no-fields"], 1.0);
    assert!(!scores.contains_key("mcnemar_p/fields"));
    let doc = exp.document();
    doc.validate().unwrap();
    let files: Vec<&str> = doc.figures().map(|f| f.file.as_str()).collect();
    assert_eq!(files, ["reactive-sweep.png", "reactive-paths.png"]);
    // A checkpoint holds the pairs and the sweep.
    let mut again = Reactive::new(&spec).unwrap();
    again.resume(&exp.checkpoint().unwrap()).unwrap();
    assert_eq!(again.scores(), scores);
    // A failed sweep reach is left out of its rate, and the sweep's caption says so.
    let mut failing = Reactive::new(&spec).unwrap();
    absorb_demo(&mut failing);
    let k = 8; // the sweep's first reach: seed 104 at 0 items
    absorb_one(
        &mut failing,
        1 + k as u64,
        &reaches[k],
        Err("diverged".into()),
        &mut fx,
    );
    let ok = Ok(TrialOutcome::Reactive(outcome(false)));
    absorb_one(&mut failing, 2 + k as u64, &reaches[k + 1], ok, &mut fx);
    assert_eq!(failing.learned.sweep[0][0].failed, 1);
    assert!(!failing.scores().contains_key("sweep_contact/no-fields/0"));
    let doc = failing.document();
    let caption = &doc.figures().next().unwrap().caption;
    assert!(caption.contains("1 sweep reaches failed"), "{caption}");
}
