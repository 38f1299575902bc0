//! How long `Store::archive` takes to move committed null items out of sled, in eight steps,
//! against committing them: `cargo run --release -p prehend-store --example archive_speed`.

use std::time::Instant;

use prehend_protocol::trial::{TrialOutcome, TrialSpec};
use prehend_store::*;

fn main() -> Result<()> {
    let dir = std::env::temp_dir().join("prehend-archive-speed");
    let _ = std::fs::remove_dir_all(&dir);
    let store = Store::open(&dir)?;
    let n: u64 = std::env::args()
        .nth(1)
        .map_or(1 << 17, |v| v.parse().expect("a number of items"));
    let items: Vec<_> = (0..n)
        .map(|i| {
            let rec = ItemRecord {
                phase: 0,
                spec: TrialSpec::Null,
                state: ItemState::Pending,
                attempts: 0,
            };
            (i, rec)
        })
        .collect();
    for chunk in items.chunks(8192) {
        store.put_items("e", chunk)?;
    }
    let t = Instant::now();
    for first in (0..n).step_by(256) {
        let group: Vec<_> = (first..first + 256)
            .map(|item| CommitRequest {
                exp: "e".into(),
                item,
                attempt: 1,
                worker: "w".into(),
                result: Ok(TrialOutcome::Null),
            })
            .collect();
        store.commit(&group)?;
    }
    store.flush()?;
    let commit_s = t.elapsed().as_secs_f64();
    println!("commit {n}: {commit_s:.2} s");
    // In steps, as checkpoints come: a step must not cost more as the archive grows.
    let steps = 8;
    for k in 1..=steps {
        let below = n * k / steps;
        let t = Instant::now();
        let moved = store.archive("e", below, u64::MAX)?;
        store.flush()?;
        let archive_s = t.elapsed().as_secs_f64();
        println!(
            "archive step {k}: {moved} items in {archive_s:.3} s (ratio to commit {:.2})",
            archive_s / commit_s * steps as f64
        );
    }
    Ok(())
}
