//! `prehend bench`: throughput figures printed beside a baseline measured in the same run.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Subcommand;
use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::kinds::{KindParams, trials::NullParams};
use prehend_protocol::net::{self, NetOptions};
use prehend_protocol::public::ExperimentState;

use crate::client::{fetch_status, submit_spec};
use crate::up::LocalCluster;

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Durably acknowledged null-trial throughput against raw Zenoh get/reply.
    Dispatch {
        #[arg(long, default_value_t = 4)]
        workers: usize,
        #[arg(long, default_value_t = 100_000)]
        trials: u64,
        /// Timed runs; medians are reported.
        #[arg(long, default_value_t = 3)]
        repeats: usize,
    },
    /// CPU per grasp trial, and its ratio to a raw rapier step of the same scene.
    Sim {
        /// Seed-000 grasp trials per repeat (cycling over 3 families x 4 controllers).
        #[arg(long, default_value_t = 120)]
        trials: usize,
        #[arg(long, default_value_t = 3)]
        repeats: usize,
    },
    /// Rendered intensity + depth images per second on one core, against rapier's raw ray
    /// casts of the same rays.
    Render {
        /// Image width and height, pixels.
        #[arg(long, default_value_t = 128)]
        size: u32,
        /// Images per repeat.
        #[arg(long, default_value_t = 200)]
        images: usize,
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
    /// EM of the BIC sweep (seed 003's 19-D data) against scikit-learn on the same data.
    Em {
        #[arg(long, default_value_t = 2000)]
        samples: u32,
        #[arg(long, default_value_t = 8)]
        max_k: u32,
        #[arg(long, default_value_t = 5)]
        restarts: u32,
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
    /// The coordinator's submit time, peak memory, restart time and query latency against an
    /// experiment's size (null trials; a SIGKILL and restart at half done).
    Scale {
        /// Experiment sizes, comma-separated.
        #[arg(long, value_delimiter = ',', default_values_t = [100_000u64, 1_000_000, 10_000_000])]
        trials: Vec<u64>,
        #[arg(long, default_value_t = 4)]
        workers: usize,
    },
    /// A bare queryable that echoes its payload (the baseline's server side).
    #[command(hide = true)]
    EchoServer {
        #[arg(long)]
        listen: String,
    },
}

pub async fn run(cmd: BenchCommand) -> anyhow::Result<i32> {
    match cmd {
        BenchCommand::Dispatch {
            workers,
            trials,
            repeats,
        } => dispatch(workers, trials, repeats.max(1)).await,
        BenchCommand::Sim { trials, repeats } => {
            let report =
                tokio::task::spawn_blocking(move || prehend_sim::bench::bench_sim(trials, repeats))
                    .await??;
            print!("{report}");
            Ok(0)
        }
        BenchCommand::Render {
            size,
            images,
            repeats,
        } => {
            let report = tokio::task::spawn_blocking(move || {
                prehend_sim::bench_render::bench_render(size, images, repeats)
            })
            .await??;
            print!("{report}");
            Ok(0)
        }
        BenchCommand::Em {
            samples,
            max_k,
            restarts,
            repeats,
        } => {
            tokio::task::spawn_blocking(move || {
                crate::bench_em::run(samples, max_k, restarts, repeats.max(1))
            })
            .await?
        }
        BenchCommand::Scale { trials, workers } => {
            crate::bench_scale::run(&trials, workers.max(1)).await
        }
        BenchCommand::EchoServer { listen } => echo_server(&listen).await,
    }
}

pub fn free_endpoint() -> anyhow::Result<String> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(format!("tcp/127.0.0.1:{}", l.local_addr()?.port()))
}

pub fn median(xs: &mut [f64]) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

async fn dispatch(workers: usize, trials: u64, repeats: usize) -> anyhow::Result<i32> {
    let dir = std::env::temp_dir().join(format!("prehend-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let ep = free_endpoint()?;
    eprintln!(
        "starting a coordinator and {workers} worker processes on {ep} (store {})",
        dir.display()
    );
    let cluster = LocalCluster::start(dir.clone(), &ep, "prehend", workers, 1).await?;
    let run_one = |n: u64| {
        let spec = ExperimentSpec::new("bench", 1, KindParams::Null(NullParams { trials: n }));
        let (session, keys) = (cluster.session.clone(), cluster.keys.clone());
        async move {
            let start = Instant::now();
            let status = submit_spec(&session, &keys, &spec).await?;
            loop {
                let s = fetch_status(&session, &keys, &status.id).await?;
                if s.state.is_final() {
                    anyhow::ensure!(
                        s.state == ExperimentState::Done && s.done == n,
                        "bench run ended {:?}",
                        s.state
                    );
                    return anyhow::Ok(n as f64 / start.elapsed().as_secs_f64());
                }
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        }
    };
    run_one(trials.min(5_000)).await?; // warm-up: workers connected, pages faulted in
    let mut rates = Vec::new();
    for r in 0..repeats {
        let rate = run_one(trials).await?;
        eprintln!("  run {}: {:.0} trials/s", r + 1, rate);
        rates.push(rate);
    }
    cluster.stop().await?;
    let _ = std::fs::remove_dir_all(&dir);

    let raw = raw_zenoh_rate(32, Duration::from_secs(2), repeats).await?;
    let trials_per_s = median(&mut rates);
    println!(
        "durably acknowledged null trials: {trials_per_s:.0} trials/s ({workers} workers, {trials} trials, median of {repeats})"
    );
    println!(
        "raw Zenoh get/reply on loopback:  {raw:.0} replies/s (32 in flight, two processes, median of {repeats})"
    );
    println!("ratio: {:.2} trials per raw round trip", trials_per_s / raw);
    Ok(0)
}

/// Gets against an echo queryable in another process, `in_flight` at a time.
pub async fn raw_zenoh_rate(
    in_flight: usize,
    period: Duration,
    repeats: usize,
) -> anyhow::Result<f64> {
    let ep = free_endpoint()?;
    let exe = std::env::current_exe()?;
    let mut server = Command::new(exe)
        .args(["bench", "echo-server", "--listen", &ep])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("starting the echo server")?;
    let session = NetOptions {
        connect: vec![ep],
        ..Default::default()
    }
    .open()
    .await?;
    let key = "prehend-bench/echo";
    let payload = vec![7u8; 24];
    let deadline = Instant::now() + Duration::from_secs(20);
    while net::query(
        &session,
        key,
        Some(payload.clone()),
        Duration::from_millis(500),
    )
    .await
    .is_err()
    {
        anyhow::ensure!(Instant::now() < deadline, "the echo server did not answer");
    }
    let mut rates = Vec::new();
    for _ in 0..repeats {
        let start = Instant::now();
        let mut tasks = Vec::new();
        for _ in 0..in_flight {
            let (session, payload) = (session.clone(), payload.clone());
            tasks.push(tokio::spawn(async move {
                let mut n = 0u64;
                while start.elapsed() < period {
                    if net::query(&session, key, Some(payload.clone()), Duration::from_secs(5))
                        .await
                        .is_ok()
                    {
                        n += 1;
                    }
                }
                n
            }));
        }
        let mut total = 0;
        for t in tasks {
            total += t.await?;
        }
        rates.push(total as f64 / start.elapsed().as_secs_f64());
    }
    let _ = session.close().await;
    let _ = server.kill();
    let _ = server.wait();
    Ok(median(&mut rates))
}

async fn echo_server(listen: &str) -> anyhow::Result<i32> {
    let session = NetOptions {
        listen: vec![listen.to_string()],
        ..Default::default()
    }
    .open()
    .await?;
    let q = session
        .declare_queryable("prehend-bench/echo")
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    while let Ok(query) = q.recv_async().await {
        let body = query
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let _ = query.reply(query.key_expr().clone(), body).await;
    }
    Ok(0)
}
