use prehend_protocol::experiment::builtin;
use prehend_protocol::public::ExperimentState;
use prehend_protocol::trial::TrialOutcome;
use prehend_store::*;

mod common;
use common::{commit_fresh, item, open_store, req};

#[test]
fn commit_is_idempotent_and_ordered() {
    let dir = tempfile::tempdir().unwrap();
    let store = open_store(dir.path());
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
    let store = open_store(dir.path());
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
        let store = open_store(dir.path());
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
                summary: None,
            })
            .unwrap();
        store
            .put_items("e1", &[(0, item(0)), (1, item(0))])
            .unwrap();
        store.commit(&[req("e1", 0)]).unwrap();
        store.put_model("e1", "q", 1, b"one").unwrap();
        store.put_model("e1", "q", 2, b"two").unwrap();
        store.flush().unwrap();
    }
    let store = open_store(dir.path());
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
    let err = loop {
        match Store::open(dir.path()) {
            Err(StoreError::InUse { .. }) => {
                std::thread::sleep(std::time::Duration::from_millis(50))
            }
            other => break other.err().expect("refused").to_string(),
        }
    };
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
/// A running smoke experiment's record.
fn running_smoke(id: &str) -> ExperimentRecord {
    ExperimentRecord {
        id: id.into(),
        spec: builtin("smoke").unwrap(),
        state: ExperimentState::Running,
        phase: 0,
        created_unix: 0,
        elapsed_before_s: 0.0,
        error: None,
        summary: None,
    }
}

#[test]
fn check_finds_a_log_that_does_not_match_its_items() {
    let dir = tempfile::tempdir().unwrap();
    let s = Store::open(&dir.path().join("s")).unwrap();
    let rec = running_smoke("e-1");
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

/// Every read of an experiment: items (state and attempts), the log, their lengths.
type Snapshot = (Vec<(u64, ItemRecord)>, Vec<(u64, LoggedOutcome)>, u64);

fn snapshot(store: &Store, exp: &str) -> Snapshot {
    let items = store.items(exp).map(|r| r.unwrap()).collect();
    let log = store.log(exp, 0).map(|r| r.unwrap()).collect();
    (items, log, store.log_len(exp).unwrap())
}

#[test]
fn archiving_moves_committed_items_and_every_read_still_finds_them() {
    let dir = tempfile::tempdir().unwrap();
    let store = open_store(dir.path());
    store
        .put_items("e", &(0..10_000).map(|i| (i, item(0))).collect::<Vec<_>>())
        .unwrap();
    // Items 0..6000 committed out of order, except 4321; then 7000.
    let mut order: Vec<u64> = (0..6000).filter(|&i| i != 4321).collect();
    order.reverse();
    for group in order.chunks(97) {
        let reqs: Vec<_> = group.iter().map(|&i| req("e", i)).collect();
        store.commit(&reqs).unwrap();
    }
    store.commit(&[req("e", 7000)]).unwrap();
    let before = snapshot(&store, "e");

    // At most `max` per call; items stop at the first pending one.
    assert_eq!(store.archive("e", 8000, 1000).unwrap(), 1000);
    assert_eq!(store.archive("e", 8000, u64::MAX).unwrap(), 3321);
    assert_eq!(snapshot(&store, "e"), before);
    assert_eq!(store.item("e", 17).unwrap(), before.0[17].1.clone().into());
    assert_eq!(
        store.outcome("e", 42).unwrap(),
        Some(before.1[42].1.clone())
    );
    assert_eq!(store.items_from("e", 4000).next().unwrap().unwrap().0, 4000);
    assert_eq!(store.log("e", 4990).count() as u64, before.2 - 4990);
    let usage = store.usage().unwrap();
    let archive = usage.iter().find(|u| u.what == "archive").unwrap();
    assert_eq!(archive.entries, 4321);
    let items = usage.iter().find(|u| u.what == "items").unwrap();
    // Blocks of 64 items: those wholly archived leave sled, the one holding 4288..4351 stays.
    assert_eq!(
        items.entries,
        10_000u64.div_ceil(64) - 4321 / 64,
        "archived items leave sled"
    );

    // An archived item is a duplicate; the log goes on where it was.
    let r = store
        .commit(&[req("e", 10), req("e", 4321), req("e", 10_001)])
        .unwrap();
    assert_eq!(
        r,
        vec![
            CommitOutcome::Duplicate,
            CommitOutcome::Committed { seq: before.2 },
            CommitOutcome::UnknownItem
        ]
    );
    // Again, now past 4321: moving is idempotent and goes on from where it stopped.
    assert_eq!(store.archive("e", 8000, u64::MAX).unwrap(), 6000 - 4321);
    assert_eq!(store.archive("e", 8000, u64::MAX).unwrap(), 0);
    let after = snapshot(&store, "e");
    store.flush().unwrap();
    drop(store);
    let store = open_store(dir.path());
    assert_eq!(snapshot(&store, "e"), after);
    assert_eq!(
        store.commit(&[req("e", 5)]).unwrap(),
        vec![CommitOutcome::Duplicate]
    );
    assert_eq!(
        store.commit(&[req("e", 9000)]).unwrap(),
        vec![CommitOutcome::Committed { seq: before.2 + 1 }]
    );
}

#[test]
fn an_interrupted_archive_append_is_dropped_on_open() {
    let dir = tempfile::tempdir().unwrap();
    let store = open_store(dir.path());
    store
        .put_items("e", &(0..100).map(|i| (i, item(0))).collect::<Vec<_>>())
        .unwrap();
    store
        .commit(&(0..100).map(|i| req("e", i)).collect::<Vec<_>>())
        .unwrap();
    store.archive("e", 70, u64::MAX).unwrap();
    let before = snapshot(&store, "e");
    store.flush().unwrap();
    drop(store);
    // A crash mid-append: half a record in the segment, an index entry pointing past it, and
    // a torn index entry.
    let seg = dir.path().join("archive/e/items.seg");
    let idx = dir.path().join("archive/e/items.idx");
    let seg_len = std::fs::metadata(&seg).unwrap().len();
    let mut f = std::fs::OpenOptions::new().append(true).open(&seg).unwrap();
    std::io::Write::write_all(&mut f, &[200, 0, 0, 0, 1, 2]).unwrap();
    let mut f = std::fs::OpenOptions::new().append(true).open(&idx).unwrap();
    std::io::Write::write_all(&mut f, &seg_len.to_le_bytes()).unwrap();
    std::io::Write::write_all(&mut f, &[1, 2, 3]).unwrap();
    let store = open_store(dir.path());
    assert_eq!(snapshot(&store, "e"), before);
    assert_eq!(std::fs::metadata(&seg).unwrap().len(), seg_len);
    assert_eq!(std::fs::metadata(&idx).unwrap().len(), 70 * 8);
    // A torn index: its last entries zeroed (offset 0 is record 0, whole by itself), then
    // an index behind its records. Every whole record is indexed again.
    drop(store);
    let mut index = std::fs::read(&idx).unwrap();
    index[67 * 8..].fill(0);
    std::fs::write(&idx, &index).unwrap();
    let store = open_store(dir.path());
    assert_eq!(snapshot(&store, "e"), before);
    drop(store);
    std::fs::write(&idx, &std::fs::read(&idx).unwrap()[..10 * 8]).unwrap();
    let store = open_store(dir.path());
    assert_eq!(snapshot(&store, "e"), before);
    assert_eq!(std::fs::metadata(&idx).unwrap().len(), 70 * 8);
    // A flipped byte inside an archived record is reported, not returned (item 0's block,
    // 0..63, is wholly archived, so only the archive holds it).
    drop(store);
    let mut bytes = std::fs::read(&seg).unwrap();
    bytes[12] ^= 0xff;
    std::fs::write(&seg, bytes).unwrap();
    let store = open_store(dir.path());
    let err = store.item("e", 0).unwrap_err().to_string();
    assert!(err.contains("checksum"), "{err}");
}

#[test]
fn readers_see_every_record_once_while_records_move() {
    let dir = tempfile::tempdir().unwrap();
    let store = std::sync::Arc::new(open_store(dir.path()));
    let n = 20_000;
    store
        .put_items("e", &(0..n).map(|i| (i, item(0))).collect::<Vec<_>>())
        .unwrap();
    store
        .commit(&(0..n).map(|i| req("e", i)).collect::<Vec<_>>())
        .unwrap();
    let mover = {
        let store = store.clone();
        std::thread::spawn(move || {
            for below in (0..=n).step_by(700) {
                store.archive("e", below, u64::MAX).unwrap();
            }
            store.archive("e", n, u64::MAX).unwrap();
        })
    };
    let mut passes = 0;
    while !mover.is_finished() || passes < 3 {
        let items: Vec<u64> = store.items("e").map(|r| r.unwrap().0).collect();
        assert!(
            items.iter().copied().eq(0..n),
            "pass {passes}: items out of place"
        );
        let log: Vec<u64> = store.log("e", 0).map(|r| r.unwrap().1.item).collect();
        assert_eq!(
            log.len() as u64,
            n,
            "pass {passes}: log entries lost or repeated"
        );
        passes += 1;
    }
    mover.join().unwrap();
    assert_eq!(store.usage().unwrap().last().unwrap().entries, n);
}

#[test]
fn a_schema_4_store_is_read_as_it_is() {
    let dir = tempfile::tempdir().unwrap();
    let store = open_store(dir.path());
    store.put_items("e", &[(0, item(0))]).unwrap();
    store.force_schema_version(4).unwrap();
    drop(store);
    let store = open_store(dir.path());
    assert!(store.item("e", 0).unwrap().is_some());
}

/// sled itself on a store's directory; a dropped `Store`'s flusher thread may still hold
/// sled's file lock for a moment.
fn raw_sled(path: &std::path::Path) -> sled::Db {
    for _ in 0..100 {
        if let Ok(db) = sled::open(path) {
            return db;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    panic!("sled would not open {}", path.display())
}

fn raw_key(exp: &str, n: u64) -> Vec<u8> {
    let mut k = exp.as_bytes().to_vec();
    k.push(0);
    k.extend_from_slice(&n.to_be_bytes());
    k
}

#[test]
fn a_schema_4_stores_log_moves_out_of_sled_on_open() {
    let dir = tempfile::tempdir().unwrap();
    {
        // What schema 4 wrote: the log in sled's `outcomes` tree.
        let db = raw_sled(dir.path());
        db.open_tree("meta")
            .unwrap()
            .insert("schema", &4u32.to_be_bytes())
            .unwrap();
        let (items, log) = (
            db.open_tree("items").unwrap(),
            db.open_tree("outcomes").unwrap(),
        );
        for (exp, n) in [("a", 3u64), ("b", 5000)] {
            for i in 0..n + 1 {
                let mut rec = item(0);
                if i < n {
                    rec.state = ItemState::Done { seq: n - 1 - i };
                    let logged = LoggedOutcome {
                        item: i,
                        attempt: 1,
                        worker: "w".into(),
                        result: Ok(TrialOutcome::Null),
                    };
                    log.insert(
                        raw_key(exp, n - 1 - i),
                        postcard::to_stdvec(&logged).unwrap(),
                    )
                    .unwrap();
                }
                items
                    .insert(raw_key(exp, i), postcard::to_stdvec(&rec).unwrap())
                    .unwrap();
            }
        }
        db.flush().unwrap();
    }
    let store = open_store(dir.path());
    for (exp, n) in [("a", 3u64), ("b", 5000)] {
        assert_eq!(store.log_len(exp).unwrap(), n);
        let logged: Vec<(u64, u64)> = store
            .log(exp, 0)
            .map(|r| r.map(|(s, o)| (s, o.item)).unwrap())
            .collect();
        assert_eq!(logged, (0..n).map(|s| (s, n - 1 - s)).collect::<Vec<_>>());
        assert_eq!(
            store.commit(&[req(exp, n), req(exp, 0)]).unwrap(),
            vec![
                CommitOutcome::Committed { seq: n },
                CommitOutcome::Duplicate
            ]
        );
    }
    assert_eq!(store.items("b").count(), 5001);
    drop(store);
    let db = raw_sled(dir.path());
    assert!(
        !db.tree_names().iter().any(|n| n.as_ref() == b"outcomes"),
        "sled keeps no log"
    );
    assert_eq!(
        db.open_tree("items").unwrap().len() as u64,
        1 + 5001u64.div_ceil(64),
        "one key per block"
    );
    let schema = db
        .open_tree("meta")
        .unwrap()
        .get("schema")
        .unwrap()
        .unwrap();
    assert_eq!(schema.as_ref(), &SCHEMA_VERSION.to_be_bytes());
}

#[test]
fn log_entries_of_items_a_crash_left_pending_are_dropped_on_open() {
    let dir = tempfile::tempdir().unwrap();
    let store = open_store(dir.path());
    store
        .put_items("e", &(0..10).map(|i| (i, item(0))).collect::<Vec<_>>())
        .unwrap();
    store
        .commit(&[req("e", 4), req("e", 2), req("e", 7)])
        .unwrap();
    store.flush().unwrap();
    drop(store);
    {
        // The log's entries were written, the marks of the last two items were not.
        let store = open_store(dir.path());
        store.put_items("e", &[(2, item(0)), (7, item(0))]).unwrap();
        store.flush().unwrap();
    }
    let store = open_store(dir.path());
    assert_eq!(store.log_len("e").unwrap(), 1);
    assert_eq!(
        store.commit(&[req("e", 7), req("e", 4)]).unwrap(),
        vec![
            CommitOutcome::Committed { seq: 1 },
            CommitOutcome::Duplicate
        ]
    );
    let logged: Vec<u64> = store.log("e", 0).map(|r| r.unwrap().1.item).collect();
    assert_eq!(logged, [4, 7]);
}

#[test]
fn a_schema_5_stores_items_go_into_blocks_on_open() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (0..150u64, 1000..1003u64);
    {
        // What schema 5 wrote: one sled key per item.
        let db = raw_sled(dir.path());
        db.open_tree("meta")
            .unwrap()
            .insert("schema", &5u32.to_be_bytes())
            .unwrap();
        let items = db.open_tree("items").unwrap();
        for (exp, range) in [("a", a.clone()), ("a-b", b.clone())] {
            for i in range {
                items
                    .insert(
                        raw_key(exp, i),
                        postcard::to_stdvec(&item(i as u32)).unwrap(),
                    )
                    .unwrap();
            }
        }
        db.flush().unwrap();
    }
    let store = open_store(dir.path());
    for (exp, range) in [("a", a.clone()), ("a-b", b.clone())] {
        let read: Vec<(u64, u32)> = store
            .items(exp)
            .map(|r| r.map(|(n, rec)| (n, rec.phase)).unwrap())
            .collect();
        assert_eq!(read, range.map(|i| (i, i as u32)).collect::<Vec<_>>());
    }
    assert_eq!(
        store
            .commit(&[req("a", 149), req("a", 150), req("a-b", 1001)])
            .unwrap(),
        vec![
            CommitOutcome::Committed { seq: 0 },
            CommitOutcome::UnknownItem,
            CommitOutcome::Committed { seq: 0 }
        ]
    );
    store.flush().unwrap();
    drop(store);
    let db = raw_sled(dir.path());
    let keys = db.open_tree("items").unwrap().len();
    assert_eq!(keys, 3 + 1, "blocks 0..2 of a, block 15 of a-b");
    let meta = db.open_tree("meta").unwrap();
    assert_eq!(
        meta.get("schema").unwrap().unwrap().as_ref(),
        &SCHEMA_VERSION.to_be_bytes()
    );
    assert!(!meta.contains_key("items-into-blocks").unwrap());
    drop(meta);
    drop(db);
    let store = open_store(dir.path());
    assert_eq!(
        store.item("a", 149).unwrap().unwrap().state,
        ItemState::Done { seq: 0 }
    );
}

#[test]
fn a_conversion_into_blocks_cut_short_is_finished_on_the_next_open() {
    let dir = tempfile::tempdir().unwrap();
    {
        // What a crash in the middle leaves: the store marked 6 with the flag, block 0 written
        // (`[offset][u32 length][record]` per item), items 64..100 still one key each.
        let db = raw_sled(dir.path());
        let meta = db.open_tree("meta").unwrap();
        meta.insert("schema", &6u32.to_be_bytes()).unwrap();
        meta.insert("items-into-blocks", &[]).unwrap();
        let items = db.open_tree("items").unwrap();
        let mut block = Vec::new();
        for i in 0..64u64 {
            let rec = postcard::to_stdvec(&item(i as u32)).unwrap();
            block.push(i as u8);
            block.extend_from_slice(&(rec.len() as u32).to_le_bytes());
            block.extend_from_slice(&rec);
        }
        let mut key = b"e\0B".to_vec();
        key.extend_from_slice(&0u64.to_be_bytes());
        items.insert(key, block).unwrap();
        for i in 64..100u64 {
            items
                .insert(
                    raw_key("e", i),
                    postcard::to_stdvec(&item(i as u32)).unwrap(),
                )
                .unwrap();
        }
        db.flush().unwrap();
    }
    let store = open_store(dir.path());
    let read: Vec<(u64, u32)> = store
        .items("e")
        .map(|r| r.map(|(n, rec)| (n, rec.phase)).unwrap())
        .collect();
    assert_eq!(read, (0..100).map(|i| (i, i as u32)).collect::<Vec<_>>());
    drop(store);
    let db = raw_sled(dir.path());
    assert_eq!(
        db.open_tree("items").unwrap().len(),
        2,
        "two blocks, no item keys"
    );
    assert!(
        !db.open_tree("meta")
            .unwrap()
            .contains_key("items-into-blocks")
            .unwrap(),
        "the flag goes once the job is done"
    );
}

#[test]
fn planning_committing_and_archiving_at_once_lose_and_repeat_nothing() {
    // Three threads share blocks of 64: one plans 37 items at a time, one commits what is
    // planned 29 at a time, one archives what is committed. Chunks cut blocks anywhere. (With
    // `put_items` off the writer lock, it fails: a commit's marks are lost.)
    use std::sync::atomic::{AtomicU64, Ordering};
    let dir = tempfile::tempdir().unwrap();
    let store = std::sync::Arc::new(open_store(dir.path()));
    let n = 6_000u64;
    let (planned, committed) = (
        std::sync::Arc::new(AtomicU64::new(0)),
        std::sync::Arc::new(AtomicU64::new(0)),
    );
    let planner = {
        let (store, planned, committed) = (store.clone(), planned.clone(), committed.clone());
        std::thread::spawn(move || {
            for from in (0..n).step_by(37) {
                // Close behind the commits, so that both keep writing the same blocks.
                while from > committed.load(Ordering::SeqCst) + 40 {
                    std::thread::yield_now();
                }
                let items: Vec<_> = (from..(from + 37).min(n)).map(|i| (i, item(7))).collect();
                store.put_items("e", &items).unwrap();
                planned.store(from + items.len() as u64, Ordering::SeqCst);
            }
        })
    };
    let committer = {
        let (store, planned, committed) = (store.clone(), planned.clone(), committed.clone());
        std::thread::spawn(move || {
            let mut next = 0;
            while next < n {
                let to = planned.load(Ordering::SeqCst).min(next + 29);
                let reqs: Vec<_> = (next..to).map(|i| req("e", i)).collect();
                commit_fresh(&store, &reqs);
                committed.store(to, Ordering::SeqCst);
                next = to;
            }
        })
    };
    while !committer.is_finished() {
        store
            .archive("e", committed.load(Ordering::SeqCst), u64::MAX)
            .unwrap();
    }
    // The committer first: if it fails, the planner waits for it forever.
    committer.join().unwrap();
    planner.join().unwrap();
    store.archive("e", n - 10, u64::MAX).unwrap();
    let items: Vec<(u64, ItemRecord)> = store.items("e").map(|r| r.unwrap()).collect();
    assert!(items.iter().map(|(i, _)| *i).eq(0..n), "every item once");
    assert!(
        items
            .iter()
            .all(|(_, r)| r.phase == 7 && matches!(r.state, ItemState::Done { .. })),
        "every item committed"
    );
    let mut logged: Vec<u64> = store.log("e", 0).map(|r| r.unwrap().1.item).collect();
    logged.sort();
    assert!(logged.into_iter().eq(0..n), "one log entry per item");
    let again = store.commit(&[req("e", 3), req("e", n - 1)]).unwrap();
    assert_eq!(again, [CommitOutcome::Duplicate, CommitOutcome::Duplicate]);
}

/// The secret is drawn once per store and kept across reopens; an operator's secret is taken
/// by a store without experiments and refused by one that holds some.
#[test]
fn the_secret_is_kept_and_not_changed_under_experiments() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let first = Store::open(&a).unwrap().secret();
    assert_eq!(Store::open(&a).unwrap().secret(), first);
    assert_ne!(
        Store::open(&b).unwrap().secret(),
        first,
        "each store draws its own"
    );
    let s = Store::open(&a).unwrap();
    s.set_secret(7).unwrap();
    assert_eq!(s.secret(), 7);
    drop(s);
    let s = Store::open(&a).unwrap();
    assert_eq!(s.secret(), 7);
    s.put_experiment(&running_smoke("e-1")).unwrap();
    s.set_secret(7).unwrap();
    let e = s.set_secret(8).unwrap_err().to_string();
    assert!(e.contains("another secret"), "{e}");
    assert_eq!(s.secret(), 7);
}
