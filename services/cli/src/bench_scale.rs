//! `prehend bench scale`: what an experiment's size costs the coordinator. For each size, a
//! coordinator child process (so that its memory is its own) and worker processes run a null
//! experiment; at half done the coordinator is killed with SIGKILL and started again on the
//! same store, and the run must still end with every trial done exactly once.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::keys::{DEFAULT_PREFIX, Keys};
use prehend_protocol::kinds::{KindParams, trials::NullParams};
use prehend_protocol::net::{self, NetOptions};
use prehend_protocol::public::{ExperimentState, ResultsPage};

use crate::bench::{free_endpoint, median, raw_zenoh_rate};
use crate::client::{fetch_status, submit_spec};
use crate::up::spawn_workers;

/// One size's figures.
struct Row {
    trials: u64,
    submit_s: f64,
    peak_mb: f64,
    restart_peak_mb: f64,
    restart_s: f64,
    store_open_s: f64,
    status_ms: f64,
    page_ms: f64,
    trials_per_s: f64,
}

pub async fn run(sizes: &[u64], workers: usize) -> anyhow::Result<i32> {
    let round_trip_ms = 1e3 / raw_zenoh_rate(1, Duration::from_secs(1), 3).await?;
    let mut rows = Vec::new();
    for &n in sizes {
        eprintln!("{n} null trials, {workers} workers ...");
        rows.push(one_size(n.max(2), workers).await?);
    }
    println!(
        "{:>10} {:>9} {:>9} {:>12} {:>10} {:>10} {:>10} {:>11} {:>9}",
        "trials",
        "submit s",
        "peak MB",
        "restart MB",
        "restart s",
        "sled open",
        "status ms",
        "page ms",
        "trials/s"
    );
    for r in &rows {
        println!(
            "{:>10} {:>9.3} {:>9.0} {:>12.0} {:>10.2} {:>10.2} {:>10.1} {:>11.1} {:>9.0}",
            r.trials,
            r.submit_s,
            r.peak_mb,
            r.restart_peak_mb,
            r.restart_s,
            r.store_open_s,
            r.status_ms,
            r.page_ms,
            r.trials_per_s
        );
    }
    println!(
        "peak MB: the coordinator's VmHWM up to the kill at half done; restart MB: from the restart to the end.\n\
         restart s: from starting the coordinator again to its first answer; sled open: opening that store alone.\n\
         status and results page ({}-item page at a quarter): median of 5; a raw Zenoh round trip here \
         takes {round_trip_ms:.2} ms.\n\
         trials/s: the first half, from the submit.",
        ResultsPage::DEFAULT_LIMIT,
    );
    Ok(0)
}

async fn one_size(n: u64, workers: usize) -> anyhow::Result<Row> {
    let dir = std::env::temp_dir().join(format!("prehend-bench-scale-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let ep = free_endpoint()?;
    let keys = Keys::new(DEFAULT_PREFIX);
    let session = NetOptions {
        connect: vec![ep.clone()],
        ..Default::default()
    }
    .open()
    .await?;
    let mut coordinator = spawn_coordinator(&dir, &ep)?;
    wait_ready(&session, &keys, &mut coordinator).await?;
    let log = std::fs::File::create(dir.join("workers.log"))?;
    let mut children = spawn_workers(&ep, DEFAULT_PREFIX, workers, 1, &log)?;

    let spec = ExperimentSpec::new("scale", 1, KindParams::Null(NullParams { trials: n }));
    let t = Instant::now();
    let id = submit_spec(&session, &keys, &spec).await?.id;
    let submit_s = t.elapsed().as_secs_f64();
    let started = Instant::now();
    wait_done(&session, &keys, &id, n / 2).await?;
    let rate_before = n as f64 / 2.0 / started.elapsed().as_secs_f64();

    let mut status_ms = Vec::new();
    let mut page_ms = Vec::new();
    let page = format!("from={};limit={}", n / 4, ResultsPage::DEFAULT_LIMIT);
    for _ in 0..5 {
        let t = Instant::now();
        fetch_status(&session, &keys, &id).await?;
        status_ms.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        net::query_with(
            &session,
            &keys.results(&id),
            &page,
            None,
            Duration::from_secs(30),
        )
        .await?;
        page_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }

    let peak_mb = peak_rss_mb(coordinator.id());
    coordinator.kill()?;
    let killed = Instant::now();
    coordinator.wait()?;
    let store_open_s = {
        let path = dir.join("store");
        tokio::task::spawn_blocking(move || {
            let t = Instant::now();
            prehend_store::Store::open(&path).map(|_| t.elapsed().as_secs_f64())
        })
        .await??
    };
    let t = Instant::now();
    let mut coordinator = spawn_coordinator(&dir, &ep)?;
    wait_ready(&session, &keys, &mut coordinator).await?;
    let restart_s = t.elapsed().as_secs_f64();
    eprintln!(
        "  killed at half done; ready again {restart_s:.2} s later ({:.2} s with the sled open)",
        killed.elapsed().as_secs_f64()
    );
    // At small sizes the workers finish while the queries above run: say so, not a rate.
    let left = n - fetch_status(&session, &keys, &id).await?.done;
    let resumed = Instant::now();
    let end = wait_done(&session, &keys, &id, n).await?;
    anyhow::ensure!(
        end.state == ExperimentState::Done && end.done == n,
        "the run ended {:?} with {} of {n} trials done",
        end.state,
        end.done
    );
    if left == 0 {
        eprintln!("  every trial was done before the kill");
    } else {
        eprintln!(
            "  after the restart: {left} trials at {:.0} trials/s",
            left as f64 / resumed.elapsed().as_secs_f64()
        );
    }
    let restart_peak_mb = peak_rss_mb(coordinator.id());

    for c in &children {
        unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
    }
    unsafe { libc::kill(coordinator.id() as i32, libc::SIGTERM) };
    for c in children.iter_mut().chain(std::iter::once(&mut coordinator)) {
        let _ = c.wait();
    }
    let _ = session.close().await;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(Row {
        trials: n,
        submit_s,
        peak_mb,
        restart_peak_mb,
        restart_s,
        store_open_s,
        status_ms: median(&mut status_ms),
        page_ms: median(&mut page_ms),
        trials_per_s: rate_before,
    })
}

fn spawn_coordinator(dir: &std::path::Path, ep: &str) -> anyhow::Result<Child> {
    let exe = std::env::current_exe().context("locating the prehend binary")?;
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join("coordinator.log"))?;
    Command::new(exe)
        .args(["coordinator", "--listen", ep, "--store"])
        .arg(dir.join("store"))
        .env("PREHEND_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .context("starting the coordinator")
}

/// Until the coordinator answers its list query.
async fn wait_ready(
    session: &zenoh::Session,
    keys: &Keys,
    child: &mut Child,
) -> anyhow::Result<()> {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        if net::query(
            session,
            &keys.experiments(),
            None,
            Duration::from_millis(200),
        )
        .await
        .is_ok()
        {
            return Ok(());
        }
        anyhow::ensure!(
            child.try_wait()?.is_none(),
            "the coordinator exited (see its log)"
        );
        anyhow::ensure!(Instant::now() < deadline, "the coordinator did not start");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

async fn wait_done(
    session: &zenoh::Session,
    keys: &Keys,
    id: &str,
    done: u64,
) -> anyhow::Result<prehend_protocol::public::Status> {
    loop {
        let s = fetch_status(session, keys, id).await?;
        if s.done >= done || s.state.is_final() {
            return Ok(s);
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The process's peak resident set (VmHWM), MB.
fn peak_rss_mb(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(0.0, |kb| kb / 1024.0)
}
