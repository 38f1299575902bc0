//! kill -9 a process that is committing and flushing, many times over, and check after each
//! reopen that every outcome it acknowledged (printed after flush) is in the log exactly once,
//! also when the kill lands while records move to the archive.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use prehend_protocol::trial::{TrialOutcome, TrialSpec};
use prehend_store::*;

const ITEMS: u64 = 200_000;

/// The child side: runs only when the parent sets PREHEND_CRASH_DIR.
#[test]
fn crash_child_writer() {
    let Ok(dir) = std::env::var("PREHEND_CRASH_DIR") else {
        return;
    };
    // The parent's own check of the previous round may still hold sled's file lock for a moment.
    let mut tries = 0;
    let store = loop {
        match Store::open(std::path::Path::new(&dir)) {
            Ok(s) => break s,
            Err(StoreError::InUse { .. }) if tries < 100 => {
                tries += 1;
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => panic!("{e}"),
        }
    };
    if store.items("e").next().is_none() {
        let items: Vec<_> = (0..ITEMS)
            .map(|i| {
                (
                    i,
                    ItemRecord {
                        phase: 0,
                        spec: TrialSpec::Null,
                        state: ItemState::Pending,
                        attempts: 0,
                    },
                )
            })
            .collect();
        store.put_items("e", &items).unwrap();
        store.flush().unwrap();
    }
    let mut next = store.log_len("e").unwrap();
    loop {
        // Commit a group, including one duplicate of an earlier item, then flush, then "ack".
        let mut group: Vec<CommitRequest> = (next..next + 50)
            .map(|item| CommitRequest {
                exp: "e".into(),
                item,
                attempt: 1,
                worker: "w".into(),
                result: Ok(TrialOutcome::Null),
            })
            .collect();
        if next > 0 {
            group.push(CommitRequest {
                item: next - 1,
                ..group[0].clone()
            });
        }
        store.commit(&group).unwrap();
        store.flush().unwrap();
        next += 50;
        println!("acked {next}");
        // Every few groups, move old records to the archive, so that kills land mid-move too.
        if next % 200 == 0 {
            store
                .archive("e", next.saturating_sub(120), u64::MAX)
                .unwrap();
        }
    }
}

#[test]
fn acknowledged_commits_survive_repeated_kill_9() {
    let dir = tempfile::tempdir().unwrap();
    let exe = std::env::current_exe().unwrap();
    let mut acked = 0u64;
    let mut archived = 0;
    for round in 0..25 {
        let mut child = Command::new(&exe)
            .args([
                "--exact",
                "crash_child_writer",
                "--nocapture",
                "--test-threads=1",
            ])
            .env("PREHEND_CRASH_DIR", dir.path())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        // Let it ack a varying number of groups, then kill it without warning.
        let want = 1 + (round * 7) % 13;
        let start = Instant::now();
        let mut seen = 0;
        while seen < want && start.elapsed() < Duration::from_secs(60) {
            match lines.next() {
                Some(Ok(line)) => {
                    if let Some(n) = line.strip_prefix("acked ") {
                        acked = n.parse().unwrap();
                        seen += 1;
                    }
                }
                _ => break,
            }
        }
        assert!(seen > 0, "round {round}: the writer acknowledged nothing");
        unsafe { libc_kill(child.id() as i32) };
        child.wait().unwrap();

        let store =
            Store::open(dir.path()).unwrap_or_else(|e| panic!("round {round}: reopen failed: {e}"));
        let log: Vec<_> = store.log("e", 0).map(|r| r.unwrap()).collect();
        assert!(
            log.len() as u64 >= acked,
            "round {round}: {} in the log, {acked} acked",
            log.len()
        );
        let mut items: Vec<u64> = log.iter().map(|(_, o)| o.item).collect();
        items.sort_unstable();
        items.dedup();
        assert_eq!(
            items.len(),
            log.len(),
            "round {round}: an item was logged twice"
        );
        for (pos, (seq, _)) in log.iter().enumerate() {
            assert_eq!(*seq, pos as u64, "round {round}: gap in the log");
        }
        // Every item is there once, in order, committed exactly when the log has it.
        let mut n = 0;
        for entry in store.items("e") {
            let (i, rec) = entry.unwrap();
            assert_eq!(i, n, "round {round}: items out of place");
            let logged = items.binary_search(&i).is_ok();
            assert_eq!(
                rec.state != ItemState::Pending,
                logged,
                "round {round}: item {i}"
            );
            n += 1;
        }
        assert_eq!(n, ITEMS, "round {round}: items lost");
        archived = store.usage().unwrap().last().unwrap().entries;
    }
    assert!(
        archived > 1000,
        "only {archived} records reached the archive"
    );
}

unsafe extern "C" {
    #[link_name = "kill"]
    fn c_kill(pid: i32, sig: i32) -> i32;
}

unsafe fn libc_kill(pid: i32) {
    unsafe { c_kill(pid, 9) };
}
