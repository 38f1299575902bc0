//! In-process runs of the whole experiment with the real simulation.

use std::collections::BTreeMap;

use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::grasp::ObjectFamily;
use prehend_protocol::kinds::KindParams;
use prehend_protocol::kinds::haptic::{HapticKindParams, HapticParams, STOP_GRID};
use prehend_protocol::trial::{TrialOutcome, TrialSpec};
use prehend_protocol::work::ModelRef;

use super::*;
use crate::experiments::{Committed, Effects, Experiment, Plan, Planned};

fn spec() -> ExperimentSpec {
    ExperimentSpec::new(
        "h",
        5,
        KindParams::Haptic(HapticKindParams {
            haptic: HapticParams {
                model_trials: 2,
                runs: 2,
                learning_trials: 12,
                test_trials: 3,
                in_flight: 3,
                ..HapticParams::default()
            },
        }),
    )
}

pub(super) struct Logged {
    item: u64,
    phase: u32,
    spec: TrialSpec,
    result: Result<TrialOutcome, String>,
}

/// Runs the whole experiment in-process with the real simulation, as the coordinator does:
/// outcomes absorbed in item order. After each plan, only `chunk` of the outstanding items
/// are absorbed before planning again (the coordinator plans whenever its queue runs dry,
/// so when plans happen depends on timing). Returns the experiment, the planned items, the
/// log and the stored snapshots.
fn run_chunked(chunk: usize) -> (Haptic, Vec<Planned>, Vec<Logged>, Models) {
    run_chunked_with(chunk, &mut |_, _| {})
}

/// [`run_chunked`], calling `seen(run, table)` after every absorbed outcome.
fn run_chunked_with(
    chunk: usize,
    seen: &mut dyn FnMut(&Haptic, u64),
) -> (Haptic, Vec<Planned>, Vec<Logged>, Models) {
    let mut exp = Haptic::new(&spec()).unwrap();
    let mut planned: Vec<Planned> = Vec::new();
    let mut log: Vec<Logged> = Vec::new();
    let mut models = Models::new();
    let mut costs = [(0u32, 0.0f64); 3];
    loop {
        let next = planned.len() as u64;
        let outstanding = next - log.len() as u64;
        let mut fx = Effects::default();
        let plan = exp
            .plan(PlanCtx::unbounded(next, outstanding), &mut fx)
            .unwrap();
        store(&mut models, fx);
        match plan {
            Plan::Done => break,
            Plan::Wait if outstanding == 0 => panic!("waiting with nothing outstanding"),
            Plan::Wait => {}
            Plan::Items(items) => planned.extend(items),
        }
        let from = log.len();
        let to = planned.len().min(from.saturating_add(chunk));
        for (i, p) in planned.iter().enumerate().take(to).skip(from) {
            let p = p.clone();
            let t = std::time::Instant::now();
            let result = prehend_sim_run(&p.spec, &models);
            let cost = &mut costs[p.phase as usize];
            cost.0 += 1;
            cost.1 += t.elapsed().as_secs_f64();
            let entry = Logged {
                item: i as u64,
                phase: p.phase,
                spec: p.spec,
                result,
            };
            let mut fx = Effects::default();
            exp.absorb(
                &Committed {
                    item: entry.item,
                    phase: entry.phase,
                    spec: &entry.spec,
                    result: &entry.result,
                },
                &mut fx,
            );
            store(&mut models, fx);
            seen(&exp, entry.item);
            log.push(entry);
        }
    }
    for (phase, (n, t)) in costs.iter().enumerate() {
        eprintln!(
            "phase {phase}: {n} trials, {:.2} ms per trial",
            1e3 * t / f64::from((*n).max(1))
        );
    }
    (exp, planned, log, models)
}

pub(super) fn run_all() -> (Haptic, Vec<Planned>, Vec<Logged>) {
    let (exp, planned, log, _) = run_chunked(usize::MAX);
    (exp, planned, log)
}

type Models = BTreeMap<ModelRef, Vec<u8>>;

/// Stores snapshots as the coordinator does; a version, once written, never changes.
fn store(models: &mut Models, fx: Effects) {
    for s in fx.snapshots {
        let key = ModelRef {
            name: s.name,
            version: s.version,
        };
        if let Some(old) = models.get(&key) {
            assert_eq!(old, &s.bytes, "{key:?} rewritten with other bytes");
        }
        models.insert(key, s.bytes);
    }
}

/// Every learning episode's policy reference resolves, through the stored checkpoints and
/// deltas, to exactly the table its run had at that version.
#[test]
fn stored_checkpoints_and_deltas_rebuild_every_version() {
    let mut exact: BTreeMap<(usize, u32), Vec<u8>> = BTreeMap::new();
    let (exp, _, log, models) = run_chunked_with(usize::MAX, &mut |e, _| {
        for r in 0..e.runs.len() {
            exact
                .entry((r, e.runs[r].committed))
                .or_insert_with(|| e.table_bytes(r).unwrap());
        }
    });
    let mut checked = 0;
    for l in &log {
        if let TrialSpec::Haptic(h) = &l.spec {
            let policy = prehend_sim::kinds::haptic::resolve(h, &models).unwrap();
            let version = if l.phase == 1 {
                exp.table_version(h.index)
            } else {
                exp.params.learning_trials
            };
            assert_eq!(
                postcard::to_stdvec(&policy.table).unwrap(),
                exact[&(h.run as usize, version)],
                "run {} version {version}",
                h.run
            );
            checked += 1;
        }
    }
    assert!(checked > 24, "{checked}");
    // With in_flight 3 the stride is 2: deltas exist and are used.
    assert!(models.keys().any(|k| k.name.ends_with("-delta")));
}

/// The same spec gives the same tables, models and report bit for bit, however planning
/// and absorbing interleave; each episode's snapshot is the stored version it names.
#[test]
fn results_do_not_depend_on_when_plans_happen() {
    let (a, _, log_a, models_a) = run_chunked(usize::MAX);
    let (b, _, log_b, models_b) = run_chunked(1);
    for r in 0..2 {
        assert_eq!(a.table_bytes(r), b.table_bytes(r), "run {r}");
    }
    assert_eq!(a.report(), b.report());
    assert_eq!(a.model("dynamic-models"), b.model("dynamic-models"));
    assert_eq!(models_a, models_b);
    assert_eq!(log_a.len(), log_b.len());
    // Every learning episode names the version t + 1 - in_flight rounded down to the stride.
    for l in &log_a {
        if let (1, TrialSpec::Haptic(h)) = (l.phase, &l.spec) {
            let last = h.policy.deltas.last().unwrap_or(&h.policy.table);
            let v = last.version as u32;
            assert_eq!(v, a.table_version(h.index));
            assert!(v == 0 || v + 2 <= h.index, "{v} vs {}", h.index);
            assert!(models_a.contains_key(&h.policy.table));
            assert!(h.policy.deltas.iter().all(|d| models_a.contains_key(d)));
        }
    }
}

fn prehend_sim_run(spec: &TrialSpec, models: &Models) -> Result<TrialOutcome, String> {
    prehend_sim::run_trial(spec, models).map_err(|e| e.to_string())
}

#[test]
fn replay_rebuilds_the_served_q_tables_bit_for_bit() {
    let (exp, planned, log) = run_all();
    assert_eq!(log.len() as u64, exp.total());
    assert!(log.iter().all(|l| l.result.is_ok()), "a trial failed");
    assert!(exp.library().models.len() > 3);
    // Every learning episode was absorbed by its run's table.
    for r in 0..2 {
        let t = &exp.runs[r].table;
        assert_eq!(t.episodes(), 12);
        assert!(!t.is_empty());
    }

    let mut replay = Haptic::new(&spec()).unwrap();
    for (i, p) in planned.iter().enumerate() {
        replay.restore(i as u64, p);
    }
    for l in &log {
        replay.absorb(
            &Committed {
                item: l.item,
                phase: l.phase,
                spec: &l.spec,
                result: &l.result,
            },
            &mut Effects::default(),
        );
    }
    for r in 0..2 {
        assert_eq!(exp.table_bytes(r), replay.table_bytes(r), "run {r}");
    }
    assert_eq!(exp.model("q-table"), replay.model("q-table"));
    assert_eq!(exp.model("dynamic-models"), replay.model("dynamic-models"));
    assert_eq!(exp.report(), replay.report());
    // After the replay, the planner agrees that nothing is left.
    assert!(matches!(
        replay
            .plan(
                PlanCtx::unbounded(planned.len() as u64, 0),
                &mut Effects::default()
            )
            .unwrap(),
        Plan::Done
    ));

    // The served q-table body carries the exact bytes of the table it was built from.
    let (_, body) = exp.model("q-table").unwrap();
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    let served = v["runs"][1]["postcard_hex"].as_str().unwrap().to_string();
    assert_eq!(served, serve::hex(&replay.table_bytes(1).unwrap()));

    // Every learned test episode got its lift/shake result from a second-stage trial, which
    // re-ran the same episode (same score and probes) with the physical test.
    let a_end = exp.test_base() + exp.phase_total(2);
    let stage_b: Vec<&Logged> = log.iter().filter(|l| l.item >= a_end).collect();
    assert!(
        !stage_b.is_empty() && stage_b.len() <= 6,
        "{}",
        stage_b.len()
    );
    for b in &stage_b {
        let Ok(TrialOutcome::Haptic(bo)) = &b.result else {
            panic!("stage b outcome")
        };
        assert!(bo.shake.is_some());
        let a = log
                .iter()
                .find(|l| {
                    l.item < a_end
                        && matches!(&l.result, Ok(TrialOutcome::Haptic(o)) if o.run == bo.run && o.index == bo.index && l.phase == 2)
                })
                .unwrap();
        let Ok(TrialOutcome::Haptic(ao)) = &a.result else {
            unreachable!()
        };
        assert!(ao.shake.is_none());
        assert_eq!(
            (ao.score, ao.probes, &ao.segments),
            (bo.score, bo.probes, &bo.segments)
        );
    }
    for r in 0..2 {
        assert!(exp.test[&Arm::Learned(r)].iter().all(|t| t.shake.is_some()));
    }
    // A group's runs share its lift/shake result, so they must have run the very same
    // episode: same object, same controllers stopped after the same probes.
    let stage_a = |run: u32, j: u32| {
        log.iter()
            .filter(|l| l.item < a_end && l.phase == 2)
            .find_map(|l| match &l.result {
                Ok(TrialOutcome::Haptic(o)) if o.run == run && o.index == j => {
                    Some(o.segments.clone())
                }
                _ => None,
            })
            .unwrap()
    };
    for (j, runs) in exp.shake_groups.as_ref().unwrap() {
        let first = stage_a(runs[0], *j);
        for r in runs {
            assert_eq!(stage_a(*r, *j), first, "object {j}, run {r}");
        }
    }

    // The test phase filled every arm, native and oracle from the fixed-controller trials.
    let report = exp.report();
    for arm in [
        "learned",
        "native-random",
        "oracle",
        "fixed-T12",
        "epsilon-threshold",
    ] {
        let row = report
            .rows
            .iter()
            .find(|r| r.arm == arm && r.family == "all")
            .unwrap_or_else(|| panic!("no row {arm}"));
        assert_eq!(row.stats.n, if arm == "learned" { 6 } else { 3 }, "{arm}");
    }

    // The ε-threshold arm ran each object's oracle controller with its family's threshold,
    // and its trial is the oracle's trial on the same object cut short: never more probes, and
    // the same trace up to the stop.
    // The models phase's threshold trials are cut-short copies of its own grasps, likewise.
    assert_eq!(report.thresholds.len(), 3);
    let mut cut_short = [0, 0];
    for l in &log {
        let TrialSpec::GraspUntil(g) = &l.spec else {
            continue;
        };
        let f = fam(g.grasp.object.family);
        if l.phase == 2 {
            assert_eq!(g.grasp.controllers, vec![exp.oracle[&f]]);
            assert_eq!(g.stop_epsilon, exp.thresholds[&f].tau);
        } else {
            assert!(STOP_GRID.contains(&g.stop_epsilon));
        }
        let oracle = log
            .iter()
            .find(|o| matches!(&o.spec, TrialSpec::Grasp(x) if *x == g.grasp))
            .expect("the fixed-controller trial on the same object");
        let (Ok(TrialOutcome::Grasp(cut)), Ok(TrialOutcome::Grasp(full))) =
            (&l.result, &oracle.result)
        else {
            panic!("grasp outcomes")
        };
        assert!(cut.probes <= full.probes);
        assert_eq!(cut.trace[..], full.trace[..cut.trace.len()]);
        if cut.probes < full.probes {
            let stop = cut.trace.last().unwrap();
            assert!(stop.epsilon < g.stop_epsilon, "{stop:?}");
            cut_short[(l.phase == 2) as usize] += 1;
        }
    }
    assert_eq!(
        log.iter()
            .filter(|l| l.phase == 0 && matches!(l.spec, TrialSpec::GraspUntil(_)))
            .count(),
        24 * STOP_GRID.len()
    );
    assert!(
        cut_short[0] > 0,
        "no models-phase threshold stopped a grasp early"
    );
    // This configuration (seed 5) picks τ = 0.03 on every family, which stops 2 test grasps
    // before their oracle trial converges.
    assert!(
        exp.thresholds.values().all(|t| t.tau > 0.0),
        "{:?}",
        exp.thresholds
    );
    assert!(
        cut_short[1] > 0,
        "no test-phase threshold trial stopped early"
    );
}

/// Two runs that ran T12 on the same object but stopped it after different probes reached
/// different grasps: they must not share a lift/shake group.
#[test]
fn shake_groups_tell_apart_runs_that_stopped_at_different_probes() {
    use prehend_protocol::grasp::ObjectPose;
    use prehend_protocol::kinds::haptic::{HapticEpisodeOutcome, Segment};
    let mut exp = Haptic::new(&spec()).unwrap();
    let outcome = |run: u32, probes: u32| {
        Ok(TrialOutcome::Haptic(HapticEpisodeOutcome {
            run,
            index: 0,
            family: ObjectFamily::TriPrism,
            object_params: vec![],
            object_pose: ObjectPose {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            },
            segments: vec![Segment {
                controller: ContactSubset::T12,
                probes,
                converged: false,
            }],
            mu0: Some(0.1),
            score: 0.9,
            probes,
            timed_out: false,
            trace: vec![],
            transitions: vec![],
            shake: None,
        }))
    };
    let n = u64::from(exp.params.test_trials);
    for (run, probes) in [(0u32, 2u32), (1, 5)] {
        let k = u64::from(run) * n;
        assert_eq!(exp.test_arms[k as usize], Arm::Learned(run));
        let spec = exp.test_item(k);
        exp.absorb_test(k, &outcome(run, probes), &spec);
    }
    assert_eq!(exp.sequences.len(), 2);
    // The same stop point on the same object is one group.
    let k = n;
    let spec = exp.test_item(k);
    exp.absorb_test(k, &outcome(1, 2), &spec);
    assert_eq!(exp.sequences.len(), 2);
    assert_eq!(exp.sequences.values().map(Vec::len).max(), Some(2));
}

#[test]
fn policy_queries_with_bad_states_get_clear_errors() {
    let (exp, _, _) = run_all();
    let ask = |q: &str| exp.policy("haptic", q.as_bytes());
    let ok = ask(r#"{"run": 0, "controller": null}"#).unwrap();
    let v: serde_json::Value = serde_json::from_slice(&ok).unwrap();
    assert!(v["greedy"].is_string(), "{v}");
    let ok = ask(r#"{"run": 1, "controller": "t12", "history": [[0.5, -0.1], [0.04, -0.1]]}"#);
    let v: serde_json::Value = serde_json::from_slice(&ok.unwrap()).unwrap();
    // The state carries the decade of the history's last ε: ⌊log10 0.04⌋ = −2.
    assert_eq!(v["state"]["band"], -2, "{v}");
    let ok = ask(r#"{"run": 1, "controller": "t12", "pattern": [], "band": -1}"#);
    assert!(ok.is_ok(), "{ok:?}");
    for (q, needle) in [
        ("not json", "policy query"),
        (r#"{"run": 0, "controler": "t1"}"#, "controler"),
        (
            r#"{"run": 9, "controller": "t1", "pattern": []}"#,
            "no learning run 9",
        ),
        (r#"{"controller": "t1", "pattern": [999999]}"#, "unknown"),
        (r#"{"controller": "t1", "pattern": [3, 1]}"#, "sorted"),
        (r#"{"controller": null, "pattern": [1]}"#, "start state"),
        (r#"{"controller": "t5", "pattern": []}"#, "t5"),
        (r#"{"controller": "t1", "pattern": []}"#, "carry the ε band"),
        (r#"{"controller": null, "band": -1}"#, "no ε band"),
        (
            r#"{"controller": "t1", "history": [[0.1, 0.2]], "band": -1}"#,
            "drop 'band'",
        ),
        (r#"{"history": [[0.1, 0.2]]}"#, "needs the 'controller'"),
        (
            r#"{"controller": "t1", "pattern": [], "history": []}"#,
            "not both",
        ),
    ] {
        let err = ask(q).unwrap_err();
        assert!(
            err.message.contains(needle),
            "{q}: {} does not mention {needle}",
            err.message
        );
    }
    assert_eq!(exp.policy("other", b"{}").unwrap_err().error, "not_found");
}

/// A store planned by a build before the threshold re-runs has learning items right after the
/// 24 converged models-phase grasps: the experiment fails with a message, never runs on a
/// mislaid layout.
#[test]
fn items_of_an_older_layout_fail_the_experiment_with_a_message() {
    let mut exp = Haptic::new(&spec()).unwrap();
    let mut restore = |item: u64, phase: u32| {
        let spec = if phase == 0 {
            exp.model_item(item)
        } else {
            exp.learning_item(0, 0)
        };
        exp.restore(item, &Planned { phase, spec });
    };
    for i in 0..24 {
        restore(i, 0);
    }
    restore(24, 1);
    let err = match exp.plan(PlanCtx::unbounded(25, 25), &mut Effects::default()) {
        Err(e) => e,
        Ok(_) => panic!("an older layout was planned on"),
    };
    assert!(
        err.contains("older Prehend") && err.contains("item 24"),
        "{err}"
    );
    assert!(
        matches!(&exp.document().blocks[0], prehend_protocol::report::Block::Text(t) if t.contains("Not valid")),
        "the report says so first"
    );
    // This build's own layout restores cleanly.
    let (fresh, planned, _) = run_all();
    assert!(fresh.layout_error.is_none());
    let mut again = Haptic::new(&spec()).unwrap();
    for (i, p) in planned.iter().enumerate() {
        again.restore(i as u64, p);
    }
    assert!(again.layout_error.is_none());
}

/// Checkpoints taken during a live run (models phase, learning, first and second test
/// stage), resumed on a fresh experiment with the items planned after them restored and the
/// log after them absorbed, give the whole run's state bit for bit: every field, the served
/// tables and library, the report.
#[test]
fn a_checkpoint_and_the_log_after_it_rebuild_the_run_bit_for_bit() {
    // Items: models 0–167, learning 168–191, first test stage 192–212, lift/shake 213 on.
    let cut_after = [30u64, 167, 180, 200, 212, 214];
    let mut checkpoints: Vec<(u64, u64, Vec<u8>)> = Vec::new();
    let (exp, planned, log, models) = run_chunked_with(7, &mut |h, item| {
        if cut_after.contains(&item) {
            let next_item = h.planned.iter().sum();
            checkpoints.push((item, next_item, h.checkpoint().unwrap()));
        }
    });
    assert!(
        log.len() > 215,
        "{} items: the cuts must fall inside",
        log.len()
    );
    assert_eq!(exp.test_base(), 192);
    assert_eq!(checkpoints.len(), cut_after.len());
    for (cut, next_item, bytes) in checkpoints {
        let mut r = Haptic::new(&spec()).unwrap();
        r.resume(&bytes).unwrap();
        for (i, p) in planned.iter().enumerate().skip(next_item as usize) {
            r.restore(i as u64, p);
        }
        let mut tail = Models::new();
        for l in log.iter().filter(|l| l.item > cut) {
            let mut fx = Effects::default();
            r.absorb(
                &Committed {
                    item: l.item,
                    phase: l.phase,
                    spec: &l.spec,
                    result: &l.result,
                },
                &mut fx,
            );
            store(&mut tail, fx);
        }
        // What the tail stores (table versions, deltas, the policy) is what the run stored.
        for (key, bytes) in &tail {
            assert_eq!(models.get(key), Some(bytes), "cut after {cut}: {key:?}");
        }
        assert_eq!(r.checkpoint(), exp.checkpoint(), "cut after item {cut}");
        for run in 0..2 {
            assert_eq!(r.table_bytes(run), exp.table_bytes(run));
        }
        assert_eq!(r.model("dynamic-models"), exp.model("dynamic-models"));
        assert_eq!(r.report(), exp.report());
        assert!(matches!(
            r.plan(
                PlanCtx::unbounded(planned.len() as u64, 0),
                &mut Effects::default()
            )
            .unwrap(),
            Plan::Done
        ));
    }
    // A checkpoint of another spec, or bytes that are not one, are refused.
    let mut other = Haptic::new(&spec()).unwrap();
    assert!(other.resume(b"\x04\x00garbage").is_err());
    let mut three_runs = spec();
    if let KindParams::Haptic(h) = &mut three_runs.params {
        h.haptic.runs = 3;
    }
    let err = Haptic::new(&three_runs)
        .unwrap()
        .resume(&exp.checkpoint().unwrap())
        .unwrap_err();
    assert!(err.contains("phases of"), "{err}");
}
