use prehend_protocol::experiment::builtin;
use prehend_protocol::public::ExperimentState;
use prehend_protocol::trial::{TrialOutcome, TrialSpec};
use prehend_store::*;

fn item(phase: u32) -> ItemRecord {
    ItemRecord {
        phase,
        spec: TrialSpec::Null,
        state: ItemState::Pending,
        attempts: 0,
    }
}

fn req(exp: &str, item: u64) -> CommitRequest {
    CommitRequest {
        exp: exp.into(),
        item,
        attempt: 1,
        worker: "w".into(),
        result: Ok(TrialOutcome::Null),
    }
}

#[test]
fn commit_is_idempotent_and_ordered() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    store
        .put_items("e1", &(0..5).map(|i| (i, item(0))).collect::<Vec<_>>())
        .unwrap();
    let r = store
        .commit(&[req("e1", 3), req("e1", 1), req("e1", 3), req("e1", 9)])
        .unwrap();
    assert_eq!(
        r,
        vec![
            CommitOutcome::Committed { seq: 0 },
            CommitOutcome::Committed { seq: 1 },
            CommitOutcome::Duplicate,
            CommitOutcome::UnknownItem
        ]
    );
    assert_eq!(
        store.commit(&[req("e1", 1)]).unwrap(),
        vec![CommitOutcome::Duplicate]
    );
    let mut failed = req("e1", 0);
    failed.result = Err("boom".into());
    assert_eq!(
        store.commit(&[failed]).unwrap(),
        vec![CommitOutcome::Committed { seq: 2 }]
    );
    let log: Vec<_> = store.log("e1", 0).map(|r| r.unwrap()).collect();
    assert_eq!(
        log.iter().map(|(s, o)| (*s, o.item)).collect::<Vec<_>>(),
        vec![(0, 3), (1, 1), (2, 0)]
    );
    assert_eq!(
        store.item("e1", 0).unwrap().unwrap().state,
        ItemState::Failed { seq: 2 }
    );
    assert_eq!(store.log_len("e1").unwrap(), 3);
    assert_eq!(store.log("e1", 2).count(), 1);
}

#[test]
fn experiments_are_separate() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    // "e1" is a prefix of "e10": their records must not mix.
    store.put_items("e1", &[(0, item(0))]).unwrap();
    store
        .put_items("e10", &[(0, item(0)), (1, item(0))])
        .unwrap();
    store.commit(&[req("e10", 1), req("e1", 0)]).unwrap();
    assert_eq!(store.items("e1").count(), 1);
    assert_eq!(store.log_len("e1").unwrap(), 1);
    assert_eq!(store.log_len("e10").unwrap(), 1);
}

#[test]
fn survives_reopen_and_keeps_log_positions() {
    let dir = tempfile::tempdir().unwrap();
    {
        let store = Store::open(dir.path()).unwrap();
        let spec = builtin("smoke").unwrap();
        store
            .put_experiment(&ExperimentRecord {
                id: "e1".into(),
                spec,
                state: ExperimentState::Running,
                phase: 0,
                created_unix: 1,
                elapsed_before_s: 0.0,
                error: None,
            })
            .unwrap();
        store
            .put_items("e1", &[(0, item(0)), (1, item(0))])
            .unwrap();
        store.commit(&[req("e1", 0)]).unwrap();
        store.put_model("e1", "q", 1, b"one").unwrap();
        store.put_model("e1", "q", 2, b"two").unwrap();
        store.flush_blocking().unwrap();
    }
    let store = Store::open(dir.path()).unwrap();
    assert_eq!(store.experiments().unwrap().len(), 1);
    assert_eq!(
        store.commit(&[req("e1", 1)]).unwrap(),
        vec![CommitOutcome::Committed { seq: 1 }]
    );
    assert_eq!(
        store.latest_model("e1", "q").unwrap(),
        Some((2, b"two".to_vec()))
    );
    assert_eq!(store.latest_model("e1", "x").unwrap(), None);
}

#[test]
fn unknown_schema_version_is_refused_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    Store::open(dir.path())
        .unwrap()
        .force_schema_version(99)
        .unwrap();
    let err = Store::open(dir.path()).err().expect("refused").to_string();
    assert!(err.contains("schema version 99"), "{err}");
    assert!(err.contains(&dir.path().display().to_string()), "{err}");
}

/// A store that a running coordinator holds is reported as in use, with the advice to stop it
/// or connect to it, and never the advice to start afresh.
#[test]
fn a_store_in_use_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s");
    let _held = Store::open(&path).unwrap();
    let err = Store::open(&path).err().expect("a second open fails");
    assert!(matches!(err, StoreError::InUse { .. }), "{err:?}");
    let message = err.to_string();
    assert!(message.contains("in use by another process"), "{message}");
    assert!(!message.contains("fresh"), "{message}");
}

/// `check` finds what a damaged store would show: an item that claims a log position the log
/// lacks. A whole store passes.
#[test]
fn check_finds_a_log_that_does_not_match_its_items() {
    let dir = tempfile::tempdir().unwrap();
    let s = Store::open(&dir.path().join("s")).unwrap();
    let rec = ExperimentRecord {
        id: "e-1".into(),
        spec: builtin("smoke").unwrap(),
        state: ExperimentState::Running,
        phase: 0,
        created_unix: 0,
        elapsed_before_s: 0.0,
        error: None,
    };
    s.put_experiment(&rec).unwrap();
    s.put_items("e-1", &[(0, item(0)), (1, item(0))]).unwrap();
    s.commit(&[req("e-1", 0)]).unwrap();
    let ok = export::check(&s).unwrap();
    assert_eq!((ok[0].done, ok[0].pending, ok[0].outcomes), (1, 1, 1));
    assert!(ok[0].problems.is_empty(), "{:?}", ok[0].problems);
    let mut damaged = item(0);
    damaged.state = ItemState::Done { seq: 7 };
    s.put_items("e-1", &[(1, damaged)]).unwrap();
    let bad = export::check(&s).unwrap();
    assert_eq!(bad[0].problems.len(), 1, "{:?}", bad[0].problems);
    assert!(
        bad[0].problems[0].contains("log position 7"),
        "{:?}",
        bad[0].problems
    );
}
