//! The store's ceiling for dispatch: null items planned, committed in groups and flushed, as the
//! coordinator does, against raw sled inserts with a flush every 256 in the same run:
//! `cargo run --release -p prehend-store --example commit_speed [N] [GROUP]`.

use std::time::Instant;

use prehend_protocol::trial::{TrialOutcome, TrialSpec};
use prehend_store::*;

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let n: u64 = args.next().map_or(1 << 18, |v| v.parse().expect("items"));
    let group: u64 = args.next().map_or(4096, |v| v.parse().expect("group size"));
    let dir = std::env::temp_dir().join(format!("prehend-commit-speed-{}", std::process::id()));
    let mut rates = (Vec::new(), Vec::new());
    for _ in 0..3 {
        let _ = std::fs::remove_dir_all(&dir);
        rates.0.push(store_rate(&dir, n, group)?);
        let _ = std::fs::remove_dir_all(&dir);
        rates.1.push(raw_sled_rate(&dir, n)?);
    }
    let _ = std::fs::remove_dir_all(&dir);
    let (store, raw) = (median(&mut rates.0), median(&mut rates.1));
    println!("store plan + commit + flush, groups of {group}: {store:.0} items/s (median of 3)");
    println!("raw sled inserts, a flush every 256:      {raw:.0} inserts/s (median of 3)");
    println!("ratio: {:.2}", store / raw);
    Ok(())
}

fn store_rate(dir: &std::path::Path, n: u64, group: u64) -> Result<f64> {
    let store = Store::open(dir)?;
    let t = Instant::now();
    let mut spent = [0f64; 3];
    for first in (0..n).step_by(group as usize) {
        let mut lap = Instant::now();
        let mut split = |k: usize| {
            spent[k] += lap.elapsed().as_secs_f64();
            lap = Instant::now();
        };
        let items: Vec<_> = (first..(first + group).min(n))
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
        store.put_items("e", &items)?;
        split(0);
        let requests: Vec<_> = items
            .iter()
            .map(|(item, _)| CommitRequest {
                exp: "e".into(),
                item: *item,
                attempt: 1,
                worker: "w".into(),
                result: Ok(TrialOutcome::Null),
            })
            .collect();
        store.commit(&requests)?;
        split(1);
        store.flush()?;
        split(2);
    }
    eprintln!(
        "  plan {:.2} s, commit {:.2} s, flush {:.2} s",
        spent[0], spent[1], spent[2]
    );
    Ok(n as f64 / t.elapsed().as_secs_f64())
}

fn raw_sled_rate(dir: &std::path::Path, n: u64) -> Result<f64> {
    let db = sled::open(dir)?;
    let t = Instant::now();
    for i in 0..n {
        db.insert(i.to_be_bytes(), &[0u8; 16])?;
        if i % 256 == 255 {
            db.flush()?;
        }
    }
    db.flush()?;
    Ok(n as f64 / t.elapsed().as_secs_f64())
}

fn median(xs: &mut [f64]) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}
