//! A bounded soak: null and grasp trials under random worker kills and repeated coordinator
//! kill -9 / restart cycles. Passes when every experiment ends with each trial done exactly
//! once, the store reopens every time, a long-lived worker's anonymous memory stays flat (growth after
//! its warm-up under 10% in the 10-minute soak, 50% + 8 MiB in the suite's 60 s) and the store stays
//! bounded.
//!
//! In the suite it runs 60 s with 4 workers and 20 coordinator cycles; `scripts/soak` runs it
//! for 10 minutes with 8 workers (`PREHEND_SOAK_SECS`, `PREHEND_SOAK_WORKERS`,
//! `PREHEND_SOAK_CYCLES`).

mod common;

use std::time::{Duration, Instant};

use common::*;

fn env(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Anonymous resident memory (heap, stacks): what a leak grows. VmRSS also counts the binary's
/// code pages as they are first run (a debug worker's grew 20 → 24 MB that way while its heap
/// stayed flat), which made VmRSS growth a flaky leak signal.
fn rss_kb(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("RssAnon:"))
        .and_then(|v| v.trim().trim_end_matches(" kB").trim().parse().ok())
        .unwrap_or(0)
}

fn dir_bytes(path: &std::path::Path) -> u64 {
    std::fs::read_dir(path)
        .map(|d| {
            d.flatten()
                .map(|e| match e.metadata() {
                    Ok(m) if m.is_dir() => dir_bytes(&e.path()),
                    Ok(m) => m.len(),
                    Err(_) => 0,
                })
                .sum()
        })
        .unwrap_or(0)
}

/// A tiny deterministic generator for which worker to kill (no test randomness to chase).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self, n: usize) -> usize {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 33) % n as u64) as usize
    }
}

#[test]
fn soak_with_worker_kills_and_coordinator_restarts() {
    let secs = env("PREHEND_SOAK_SECS", 60);
    let workers = env("PREHEND_SOAK_WORKERS", 4) as usize;
    let cycles = env("PREHEND_SOAK_CYCLES", 20);
    // The bound, 10%, is the 10-minute soak's (scripts/soak sets it). In the suite's
    // 60 s the debug worker's heap is still settling (its median rose 5%, 16% and 34% from the
    // middle to the last third on three runs), so the suite catches only gross leaks: 50%, and
    // 8 MiB beyond it, since the whole heap is about 8 MB and one step as a buffer or a size
    // class first fills moves it by megabytes (a CI run went 8.2 → 12.9 MB in two steps, at 35
    // and 55 s, flat in between). Only a gross leak grows the heap by both within the run;
    // subtler ones are the 10-minute soak's, which has no slack.
    let rss_pct = env("PREHEND_SOAK_RSS_PCT", 50);
    let rss_slack_kb = env("PREHEND_SOAK_RSS_SLACK_KB", 8192);
    let mut c = Cluster::new();
    c.start_coordinator(&["--lease-timeout", "5"]);
    // Worker 0 lives through the whole soak: its memory is the one measured.
    for i in 0..workers {
        c.start_worker(&format!("s{i}"), &[]);
    }
    c.wait_workers(workers);
    let null = c.write_experiment(
        "null",
        "name = \"soak-null\"\nkind = \"null\"\ntrials = 20000\n",
    );
    let grasp = c.write_experiment(
        "grasp",
        "name = \"soak-grasp\"\nkind = \"grasp-demo\"\ntrials = 12\n",
    );
    let mut runs: Vec<(String, usize)> = vec![(c.submit(&null), 20_000), (c.submit(&grasp), 12)];
    let steady = c.workers[0].child.id();
    let start = Instant::now();
    // (seconds since start, anonymous RSS) of the steady worker, once per cycle.
    let mut rss: Vec<(u64, u64)> = Vec::new();
    let mut rng = Lcg(7);
    let (mut restarts, mut kills) = (0, 0);
    let period = Duration::from_secs(secs) / cycles.max(1) as u32;
    // Every cycle runs, however long restarts take on a loaded machine.
    while restarts < cycles || start.elapsed() < Duration::from_secs(secs) {
        let cycle = Instant::now();
        rss.push((start.elapsed().as_secs(), rss_kb(steady)));
        eprintln!(
            "t={}s anon rss={} kB",
            rss.last().unwrap().0,
            rss.last().unwrap().1
        );
        // The coordinator: kill -9 and restart on the same store, which must reopen.
        if restarts < cycles {
            c.coordinator.as_mut().unwrap().kill9();
            c.start_coordinator(&["--lease-timeout", "5"]);
            restarts += 1;
        }
        // A worker other than the measured one, every other cycle.
        if workers > 1 && restarts % 2 == 0 {
            let i = 1 + rng.next(workers - 1);
            c.workers[i].kill9();
            let name = format!("s{i}-{kills}");
            c.start_worker(&name, &[]);
            let fresh = c.workers.pop().unwrap();
            c.workers[i] = fresh;
            kills += 1;
        }
        std::thread::sleep(period.saturating_sub(cycle.elapsed()));
        // Keep both kinds of trial flowing: a finished run is checked and resubmitted.
        for (id, n) in runs.iter_mut() {
            if c.status(id).is_some_and(|s| s["state"] == "done") {
                assert_exactly_once(&c.results(id), *n);
                let file = if *n == 12 { &grasp } else { &null };
                *id = c.submit(file);
            }
        }
    }
    for (id, n) in &runs {
        c.wait_done(id, Duration::from_secs(300));
        assert_exactly_once(&c.results(id), *n);
    }
    rss.push((start.elapsed().as_secs(), rss_kb(steady)));
    // The first third warms the worker up (allocator arenas, the simulator's buffers). A leak
    // grows steadily, so the last third's median must not exceed the middle third's by more than
    // the bound (the cycles may overrun `secs`: those samples count in the last third); medians, because the heap swings with the work in flight.
    let third = |k: u64| {
        let mut v: Vec<u64> = rss
            .iter()
            .filter(|&&(t, _)| t >= k * secs / 3 && (k == 2 || t < (k + 1) * secs / 3))
            .map(|&(_, kb)| kb)
            .collect();
        v.sort_unstable();
        v.get(v.len() / 2).copied().unwrap_or(0)
    };
    let (rss_start, rss_end) = (third(1), third(2));
    let store = dir_bytes(&c.store());
    eprintln!(
        "soak: {secs} s, {workers} workers, {restarts} coordinator restarts, {kills} worker kills; \
         steady worker's median anonymous RSS {rss_start} → {rss_end} kB (middle → last third); store {:.1} MB",
        store as f64 / 1e6
    );
    assert_eq!(restarts, cycles, "every coordinator cycle ran");
    assert!(
        rss_start > 0 && rss_end * 100 < rss_start * (100 + rss_pct) + rss_slack_kb * 100,
        "worker anonymous RSS grew {rss_start} → {rss_end} kB (bound {rss_pct}% + {rss_slack_kb} kB)"
    );
    assert!(store < 1 << 30, "the store grew to {store} bytes");
}
