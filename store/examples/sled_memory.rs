//! What sled 0.34 itself keeps in memory as keys are written, and how long it takes to open
//! the store again after an abrupt stop (docs/architecture.md, "Memory and restarts").
//!
//! `cargo run --release -p prehend-store --example sled_memory -- MODE [KEYS] [CACHE_MIB]`
//! with MODE one of:
//! - `batch`: items written in `sled::Batch`es of 4,096 (what `put_items` did);
//! - `tx`: the same in transactions of 4,096 (what `put_items` does);
//! - `commit`: the commit's pattern, two-tree transactions of 64 (item + log entry);
//! - `churn`: the commit's pattern, but keys more than 2^17 behind the newest are deleted
//!   again (what an archive of absorbed items would leave in sled);
//! - `burst`: the commit's pattern, and every 2^17 keys the 2^17 before the newest 2^17 are
//!   deleted one by one (what `Store::archive` does after a checkpoint);
//! - `reopen`: open the store the previous run left (it aborts after its last flush).
//!
//! Prints the resident set after every 2^17 keys, then aborts without closing the store.

use std::time::Instant;

use sled::Transactional;
use sled::transaction::ConflictableTransactionError;

fn rss_mb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb / 1024)
}

fn key(i: u64) -> Vec<u8> {
    let mut k = b"x-1\0".to_vec();
    k.extend_from_slice(&i.to_be_bytes());
    k
}

type TxResult = Result<(), ConflictableTransactionError<()>>;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mode = args.first().map(String::as_str).unwrap_or("tx");
    let n: u64 = args.get(1).map_or(Ok(1 << 20), |v| v.parse())?;
    let cache_mib: u64 = args.get(2).map_or(Ok(16), |v| v.parse())?;
    let dir = std::env::temp_dir().join("prehend-sled-memory");
    let config = sled::Config::new()
        .path(&dir)
        .cache_capacity(cache_mib << 20);
    if mode == "reopen" {
        let t = Instant::now();
        let db = config.open()?;
        println!(
            "open: {:.2} s, {} MB resident",
            t.elapsed().as_secs_f64(),
            rss_mb()
        );
        drop(db);
        return Ok(());
    }
    let _ = std::fs::remove_dir_all(&dir);
    let db = config.open()?;
    let items = db.open_tree("items")?;
    let log = db.open_tree("outcomes")?;
    let step = if matches!(mode, "commit" | "churn") {
        64
    } else {
        4096
    };
    let value = [0u8; 6];
    let mut i = 0;
    while i < n {
        let range = i..(i + step).min(n);
        let end = range.end;
        match mode {
            "batch" => {
                let mut b = sled::Batch::default();
                for j in range {
                    b.insert(key(j), &value[..]);
                }
                items.apply_batch(b)?;
            }
            "tx" => {
                items
                    .transaction(|t| {
                        for j in range.clone() {
                            t.insert(key(j), &value[..])?;
                        }
                        TxResult::Ok(())
                    })
                    .map_err(|e| format!("{e:?}"))?;
            }
            "churn" => {
                let old = range.start.checked_sub(1 << 17);
                (&items, &log)
                    .transaction(|(t, l)| {
                        for j in range.clone() {
                            t.insert(key(j), &value[..])?;
                            l.insert(key(j), &[0u8; 20][..])?;
                            if let Some(o) = old {
                                t.remove(key(o + j - range.start))?;
                                l.remove(key(o + j - range.start))?;
                            }
                        }
                        TxResult::Ok(())
                    })
                    .map_err(|e| format!("{e:?}"))?;
            }
            "burst" | "commit" => {
                (&items, &log)
                    .transaction(|(t, l)| {
                        for j in range.clone() {
                            t.insert(key(j), &value[..])?;
                            l.insert(key(j), &[0u8; 20][..])?;
                        }
                        TxResult::Ok(())
                    })
                    .map_err(|e| format!("{e:?}"))?;
            }
            other => return Err(format!("unknown mode '{other}'").into()),
        }
        // The archive's pattern: every 2^17 keys, delete the keys older than 2^17, one by one.
        if mode == "burst" && end % (1 << 17) == 0 && end >= 1 << 18 {
            for j in end - (1 << 18)..end - (1 << 17) {
                items.remove(key(j))?;
                log.remove(key(j))?;
            }
        }
        if (i / step) % (4096 / step).max(1) == 0 {
            db.flush()?;
        }
        i += step;
        if i % (1 << 17) == 0 {
            println!("{mode}: {i} keys, {} MB resident", rss_mb());
        }
    }
    db.flush()?;
    println!(
        "{mode}: {n} keys, {} MB resident; aborting without closing",
        rss_mb()
    );
    std::process::abort();
}
