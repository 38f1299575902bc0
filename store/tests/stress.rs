//! The store never hangs under the coordinator's concurrent work: commits with their flushes,
//! archive moves, model snapshots, the flushes of submissions, and shutdowns (everything
//! stopped, a final flush, the store closed and opened again), several hundred times over.
//!
//! sled 0.34's `flush_async` hung a coordinator for an hour (sled#1241: its flushes wait on
//! sled's own I/O pool for writes queued on that pool). With `Store::flush` built on
//! `flush_async` this test hangs in its first round (measured); a round that does not end within its
//! bound fails the test with the round named, rather than leaving CI waiting.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

mod common;
use common::{commit_fresh, item, open_store, req};

const ROUNDS: u64 = 300;
/// Items each round plans and commits, in groups.
const ITEMS_PER_ROUND: u64 = 256;
const GROUP: u64 = 16;
/// Threads that flush as submissions and experiment ends do, beside the commit loop's and the
/// archiver's flushes: more than sled's seven waiting I/O threads.
const FLUSHERS: usize = 8;
/// No round takes near this on a healthy store (about 0.1 s here).
const ROUND_BOUND: Duration = Duration::from_secs(60);

/// Ends the test process with the round named if a round outlives [`ROUND_BOUND`]: a hang
/// must fail, not wait for CI's limit.
fn hang_detector(round: Arc<AtomicU64>, started: Arc<std::sync::Mutex<Instant>>) {
    std::thread::spawn(move || {
        loop {
            std::thread::sleep(Duration::from_millis(500));
            let began = *started.lock().unwrap();
            if began.elapsed() > ROUND_BOUND {
                eprintln!(
                    "store stress: round {} has not ended after {:?}: the store hung",
                    round.load(Ordering::SeqCst),
                    ROUND_BOUND
                );
                std::process::exit(101);
            }
        }
    });
}

#[test]
fn commits_archives_snapshots_flushes_and_shutdowns_at_once_never_hang() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("store");
    let round = Arc::new(AtomicU64::new(0));
    let started = Arc::new(std::sync::Mutex::new(Instant::now()));
    hang_detector(round.clone(), started.clone());
    let t0 = Instant::now();
    for r in 0..ROUNDS {
        round.store(r, Ordering::SeqCst);
        *started.lock().unwrap() = Instant::now();
        let store = Arc::new(open_store(&path));
        let first = r * ITEMS_PER_ROUND;
        let end = first + ITEMS_PER_ROUND;
        let committed = Arc::new(AtomicU64::new(first));
        let stop = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        // The commit loop: plan a group, commit it, flush.
        threads.push({
            let (store, committed) = (store.clone(), committed.clone());
            std::thread::spawn(move || {
                for from in (first..end).step_by(GROUP as usize) {
                    let items: Vec<_> = (from..from + GROUP).map(|i| (i, item(0))).collect();
                    store.put_items("e", &items).unwrap();
                    let reqs: Vec<_> = (from..from + GROUP).map(|i| req("e", i)).collect();
                    commit_fresh(&store, &reqs);
                    committed.store(from + GROUP, Ordering::SeqCst);
                }
            })
        });
        // The archiver: move what is committed out of sled, then flush.
        threads.push({
            let (store, committed, stop) = (store.clone(), committed.clone(), stop.clone());
            std::thread::spawn(move || {
                while !stop.load(Ordering::SeqCst) {
                    store
                        .archive("e", committed.load(Ordering::SeqCst), 64)
                        .unwrap();
                    store.flush().unwrap();
                }
            })
        });
        // Model snapshots, as checkpoints write them, pruned to the newest few.
        threads.push({
            let (store, stop) = (store.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut version = r * 1_000;
                while !stop.load(Ordering::SeqCst) {
                    version += 1;
                    store
                        .put_model("e", "q-table", version, &[version as u8; 2048])
                        .unwrap();
                    store.keep_latest_models("e", "q-table", 3).unwrap();
                    store.flush().unwrap();
                }
            })
        });
        for _ in 0..FLUSHERS {
            let (store, stop) = (store.clone(), stop.clone());
            threads.push(std::thread::spawn(move || {
                while !stop.load(Ordering::SeqCst) {
                    store.flush().unwrap();
                    // Let the commit loop in: the flusher's lock is not fair.
                    std::thread::yield_now();
                }
            }));
        }
        // The shutdown: once the commits are in, every task stops, a final flush, the store
        // closes; the next round opens it again.
        let committer = threads.remove(0);
        committer.join().unwrap();
        stop.store(true, Ordering::SeqCst);
        for t in threads {
            t.join().unwrap();
        }
        store.flush().unwrap();
        drop(store);
    }
    let store = open_store(&path);
    let n = ROUNDS * ITEMS_PER_ROUND;
    let items: Vec<u64> = store.items("e").map(|r| r.unwrap().0).collect();
    assert!(items.into_iter().eq(0..n), "every item once");
    let mut logged: Vec<u64> = store.log("e", 0).map(|r| r.unwrap().1.item).collect();
    logged.sort();
    assert!(logged.into_iter().eq(0..n), "one log entry per item");
    let models = store.latest_models("e", "q-table", 10).unwrap();
    assert_eq!(models.len(), 3, "the newest three snapshots");
    eprintln!(
        "store stress: {ROUNDS} rounds in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
}
