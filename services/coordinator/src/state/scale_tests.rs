//! Bounded memory and short restarts: windowed planning, slots leaving at absorption, and
//! checkpoints, each against the unbounded way of doing the same work.

use std::sync::Arc;
use std::time::Instant;

use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::kinds::KindParams;
use prehend_protocol::kinds::trials::SmokeParams;
use prehend_protocol::trial::{SmokeOutcome, TrialOutcome, TrialSpec};
use prehend_protocol::work::{ItemResult, ItemStatus, WorkItem};
use prehend_store::Store;

use super::tests::report;
use super::{Limits, State, checkpoint};

fn smoke(n: u64) -> ExperimentSpec {
    ExperimentSpec::new("s", 3, KindParams::Smoke(SmokeParams { trials: n }))
}

fn open(path: &std::path::Path, limits: Limits) -> State {
    let store = Arc::new(Store::open(path).unwrap());
    let mut s = State::recover(store, limits).unwrap();
    s.workers.extend(["a", "b", "c"].map(String::from));
    s
}

/// A smoke outcome that is a function of the trial's seed, so that the learned state depends
/// on which item each outcome belongs to. Every seventh trial fails.
fn outcomes(items: &[WorkItem]) -> Vec<ItemResult> {
    items
        .iter()
        .map(|w| {
            let TrialSpec::Smoke(spec) = &w.spec else {
                panic!("not a smoke item");
            };
            let result = if spec.seed % 7 == 0 {
                ItemStatus::Failed("dropped".into())
            } else {
                ItemStatus::Done(TrialOutcome::Smoke(SmokeOutcome {
                    shape: ["box", "cylinder", "prism"][(spec.seed % 3) as usize].into(),
                    rest_position: [0.0, 0.0, 0.05],
                    rest_rotation: [0.0, 0.0, 0.0, 1.0],
                    settle_time_s: (spec.seed % 1000) as f64 / 1000.0,
                    contacts: (spec.seed % 4) as u32,
                    settled: spec.seed % 5 != 0,
                }))
            };
            ItemResult {
                exp: w.exp.clone(),
                item: w.item,
                attempt: w.attempt,
                result,
            }
        })
        .collect()
}

/// One round of three workers: c reports first, then a all but its last item, then b, then
/// a's last item. Outcomes commit out of item order, so some wait (held) at every step.
fn round(s: &mut State, batch: u32) -> usize {
    let now = Instant::now();
    let [a, b, c] = ["a", "b", "c"].map(|w| s.lease(w, batch, now));
    let n = a.items.len() + b.items.len() + c.items.len();
    report(s, "c", c.lease, outcomes(&c.items));
    let split = a.items.len().saturating_sub(1);
    report(s, "a", a.lease, outcomes(&a.items[..split]));
    report(s, "b", b.lease, outcomes(&b.items));
    report(s, "a", a.lease, outcomes(&a.items[split..]));
    // What the server's archiver does beside the commits.
    for job in s.take_archive_due() {
        job.run(&s.store, u64::MAX).unwrap();
    }
    n
}

/// Entries in sled's tree `what`, in the log or in the archive.
fn entries(s: &State, what: &str) -> u64 {
    let usage = s.store.usage().unwrap();
    usage.iter().find(|u| u.what == what).unwrap().entries
}

/// A smoke experiment of `trials` on a fresh store with these limits, run in rounds of
/// `batch` until at least `done` trials are done.
fn run_until(
    plan_window: u64,
    checkpoint_every: u64,
    trials: u64,
    done: u64,
    batch: u32,
) -> (tempfile::TempDir, Limits, State, String) {
    let dir = tempfile::tempdir().unwrap();
    let limits = Limits {
        plan_window,
        checkpoint_every,
        ..Limits::default()
    };
    let mut s = open(&dir.path().join("s"), limits);
    let id = s.submit(smoke(trials)).unwrap().id;
    while s.exps[&id].done < done {
        round(&mut s, batch);
    }
    (dir, limits, s, id)
}

/// Everything a restart must rebuild, in a comparable form.
#[derive(Debug, PartialEq)]
struct Fingerprint {
    done: u64,
    failed: u64,
    absorbed: u64,
    log_position: u64,
    next_item: u64,
    queue: Vec<u64>,
    held: Vec<u64>,
    slots: Vec<u64>,
    scores: String,
    curves: String,
    kind: Option<Vec<u8>>,
}

fn fingerprint(s: &State, id: &str) -> Fingerprint {
    let rt = &s.exps[id];
    let mut queue: Vec<u64> = rt.queue.iter().copied().collect();
    queue.sort();
    Fingerprint {
        done: rt.done,
        failed: rt.failed,
        absorbed: rt.absorbed,
        log_position: rt.log_position,
        next_item: rt.next_item,
        queue,
        held: rt.held.keys().copied().collect(),
        slots: rt.slots.keys().copied().collect(),
        scores: format!("{:?}", rt.exp.scores()),
        curves: format!("{:?}", rt.curves),
        kind: rt.exp.checkpoint(),
    }
}

fn specs(s: &State, id: &str) -> Vec<TrialSpec> {
    s.store.items(id).map(|r| r.unwrap().1.spec).collect()
}

#[test]
fn the_window_bounds_what_is_planned_and_not_what_is_learned() {
    let mut runs = Vec::new();
    for window in [7, 40, 1 << 20] {
        let dir = tempfile::tempdir().unwrap();
        let limits = Limits {
            plan_window: window,
            ..Limits::default()
        };
        let mut s = open(&dir.path().join("s"), limits);
        let id = s.submit(smoke(300)).unwrap().id;
        let mut first = None;
        while s.exps[&id].done < 300 {
            let now = Instant::now();
            let l = s.lease("a", 5, now);
            first.get_or_insert_with(|| l.clone());
            round(&mut s, 5);
            report(&mut s, "a", l.lease, outcomes(&l.items));
            let rt = &s.exps[&id];
            assert!(rt.slots.len() as u64 <= window, "slots within the window");
            let stored = s.store.items(&id).count() as u64;
            assert!(
                stored <= rt.absorbed + window,
                "{stored} stored, {} absorbed",
                rt.absorbed
            );
        }
        // A retry of the first report, long absorbed, is a duplicate.
        let l = first.unwrap();
        let n = l.items.len() as u32;
        assert!(n > 0);
        assert_eq!(
            report(&mut s, "a", l.lease, outcomes(&l.items)),
            [0, n, 0, 0]
        );
        let st = s.status(&id).unwrap();
        assert_eq!((st.done, st.total), (300, 300));
        assert!(s.exps[&id].slots.is_empty(), "absorbed items leave memory");
        let detail = s.item(&id, "17").unwrap();
        assert_eq!(
            detail.view.state, "done",
            "an absorbed item is read from the store"
        );
        runs.push((
            specs(&s, &id),
            st.scores,
            format!("{:?}", s.exps[&id].curves),
        ));
    }
    assert_eq!(runs[0], runs[1], "window 7 against 40");
    assert_eq!(runs[0], runs[2], "window 7 against unbounded");
}

#[test]
fn checkpoint_and_tail_equal_a_replay_of_the_whole_log() {
    let (dir, limits, mut s, id) = run_until(60, 5, 400, 150, 7);
    let path = dir.path().join("s");
    // Leave work in flight: b's outcomes wait for a's last, which never reports, and the
    // newest checkpoint is written while they wait.
    let now = Instant::now();
    let a = s.lease("a", 8, now);
    let b = s.lease("b", 6, now);
    assert_eq!((a.items.len(), b.items.len()), (8, 6));
    report(&mut s, "b", b.lease, outcomes(&b.items));
    report(&mut s, "a", a.lease, outcomes(&a.items[..7]));
    let c = s.lease("c", 3, now);
    report(&mut s, "c", c.lease, outcomes(&c.items));
    let live = fingerprint(&s, &id);
    assert_eq!(live.held.len(), 9, "outcomes are held at the end");
    let cps = s.store.latest_models(&id, checkpoint::NAME, 5).unwrap();
    assert_eq!(cps.len(), 2, "the newest two checkpoints are kept");
    let newest: checkpoint::Checkpoint = prehend_protocol::codec::from_postcard(&cps[0].1).unwrap();
    assert!(
        newest.replay_from < newest.log_position,
        "it was written with outcomes held"
    );
    assert!(newest.log_position < live.done, "a tail to replay");
    // sled keeps the items from the newest checkpoint's lowest unabsorbed one (in blocks of
    // 64: from that item's block); the rest are archived.
    for job in s.take_archive_due() {
        job.run(&s.store, u64::MAX).unwrap();
    }
    assert_eq!(entries(&s, "archive"), newest.unabsorbed[0]);
    assert_eq!(
        entries(&s, "items"),
        (live.next_item - 1) / 64 - newest.unabsorbed[0] / 64 + 1
    );
    assert_eq!(entries(&s, "log"), live.log_position);
    drop(s);

    // The same store twice: once with its checkpoints, once without (a full replay).
    let copy = dir.path().join("copy");
    copy_dir(&path, &copy);
    {
        let store = Store::open(&copy).unwrap();
        store.keep_latest_models(&id, checkpoint::NAME, 0).unwrap();
        store.flush().unwrap();
    }
    let mut resumed = fingerprint(&open(&path, limits), &id);
    let replayed = fingerprint(&open(&copy, limits), &id);
    // Leased items are queued again at a restart.
    let mut requeued = live.queue.clone();
    requeued.extend(live.slots.iter().filter(|i| !live.held.contains(i)));
    requeued.sort();
    requeued.dedup();
    assert_eq!(resumed.queue, requeued);
    assert_eq!(resumed, replayed, "checkpoint + tail against the whole log");
    resumed.queue = live.queue.clone();
    assert_eq!(resumed, live, "restart against the state before it");

    // An unusable newest checkpoint is passed over for the one before it.
    {
        let store = Store::open(&path).unwrap();
        store
            .put_model(&id, checkpoint::NAME, u64::MAX, b"not a checkpoint")
            .unwrap();
        store.flush().unwrap();
    }
    let s = open(&path, limits);
    let mut again = fingerprint(&s, &id);
    again.queue = live.queue.clone();
    assert_eq!(again, live, "fallback checkpoint");
    let versions: Vec<u64> = (s.store.latest_models(&id, checkpoint::NAME, 5).unwrap())
        .into_iter()
        .map(|(v, _)| v)
        .collect();
    assert!(!versions.contains(&u64::MAX), "the unusable one is dropped");

    // A checkpoint that names an item the store does not hold: the whole log is replayed.
    let (version, bytes) = s.store.latest_models(&id, checkpoint::NAME, 1).unwrap()[0].clone();
    let mut cp: checkpoint::Checkpoint = prehend_protocol::codec::from_postcard(&bytes).unwrap();
    cp.unabsorbed.push(10_000); // never planned
    let forged = prehend_protocol::codec::to_postcard(&cp);
    s.store
        .put_model(&id, checkpoint::NAME, version, &forged)
        .unwrap();
    s.store.flush().unwrap();
    drop(s);
    let mut whole = fingerprint(&open(&path, limits), &id);
    whole.queue = live.queue.clone();
    assert_eq!(
        whole, live,
        "a checkpoint that does not match the store is dropped"
    );
}

#[test]
fn a_finished_experiment_restarts_without_replaying() {
    let (dir, limits, s, id) = run_until(50, 1000, 90, 90, 8);
    let path = dir.path().join("s");
    let before = fingerprint(&s, &id);
    assert!(s.status(&id).unwrap().state.is_final());
    assert_eq!(
        (entries(&s, "items"), entries(&s, "archive")),
        (0, 90),
        "a finished experiment leaves sled whole"
    );
    drop(s);
    let cps = Store::open(&path)
        .unwrap()
        .latest_models(&id, checkpoint::NAME, 1)
        .unwrap();
    let cp: checkpoint::Checkpoint = prehend_protocol::codec::from_postcard(&cps[0].1).unwrap();
    assert_eq!(
        (cp.log_position, cp.replay_from),
        (90, 90),
        "written at the end"
    );
    assert!(cp.unabsorbed.is_empty());
    let mut s = open(&path, limits);
    assert!(s.exps[&id].asleep, "recovered from its summary");
    s.wake(&id).unwrap();
    assert_eq!(fingerprint(&s, &id), before);
    assert_eq!(
        s.exps[&id].since_checkpoint, 0,
        "woken from its checkpoint, nothing replayed"
    );
}

fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}
