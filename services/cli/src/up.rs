//! `prehend up`: a coordinator and N worker processes on this machine, in Zenoh peer mode on
//! loopback with no router; runs experiments with progress bars and prints a summary.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use indicatif::MultiProgress;
use prehend_protocol::Keys;
use prehend_protocol::net::NetOptions;
use prehend_protocol::public::{ExperimentState, Status};

use crate::client::{fetch_status, progress_bar, status_table, submit_spec};

#[derive(Args, Debug)]
pub struct UpArgs {
    /// Worker processes to start (default: the number of cores).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Trial threads per worker process.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Store directory (default: a fresh one under the user's data directory).
    #[arg(long)]
    pub store: Option<PathBuf>,
    /// Experiments to run: built-in names or TOML files (repeatable; default: haptic-quick, the
    /// quick configuration of the haptic learning experiment).
    #[arg(long = "experiment", value_name = "NAME|FILE")]
    pub experiments: Vec<String>,
    /// Run each experiment once per master seed (e.g. `11..15` or `1,4,9`; overrides a file's
    /// `replicates`), and write a summary with 95% intervals over the seeds.
    #[arg(long, value_name = "SEEDS", value_parser = crate::spec::seeds_arg)]
    pub replicates: Option<crate::spec::Seeds>,
    /// Keep serving (status, models, policies, dashboards) after the experiments finish.
    #[arg(long)]
    pub serve: bool,
    /// Endpoint the coordinator listens on, for other clients and dashboards.
    #[arg(long, default_value = crate::DEFAULT_ENDPOINT)]
    pub listen: String,
    #[arg(long, default_value = prehend_protocol::keys::DEFAULT_PREFIX)]
    pub prefix: String,
}

/// A coordinator running in this process plus worker child processes.
pub struct LocalCluster {
    pub session: zenoh::Session,
    pub keys: Keys,
    pub store: PathBuf,
    workers: Vec<Child>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    coordinator: tokio::task::JoinHandle<anyhow::Result<()>>,
}

impl LocalCluster {
    pub async fn start(
        store: PathBuf,
        listen: &str,
        prefix: &str,
        workers: usize,
        threads: usize,
    ) -> anyhow::Result<Self> {
        std::fs::create_dir_all(&store)
            .with_context(|| format!("creating the store directory {}", store.display()))?;
        let options = NetOptions {
            listen: vec![listen.to_string()],
            ..Default::default()
        };
        let session = options
            .open()
            .await
            .with_context(|| format!("cannot listen on {listen}: another prehend or zenohd may be using it (pick another port with --listen)"))?;
        let mut config = prehend_coordinator::CoordinatorConfig::new(store.clone());
        config.prefix = prefix.to_string();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let coordinator = tokio::spawn(prehend_coordinator::run(
            config,
            session.clone(),
            async move {
                let _ = rx.await;
            },
        ));
        let keys = Keys::new(prefix);
        // Ready once the coordinator answers its own list query.
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if prehend_protocol::net::query(
                &session,
                &keys.experiments(),
                None,
                Duration::from_secs(1),
            )
            .await
            .is_ok()
            {
                break;
            }
            if coordinator.is_finished() || Instant::now() > deadline {
                let err = match coordinator.await {
                    Ok(Err(e)) => e,
                    _ => anyhow::anyhow!("the coordinator did not start within 30 s"),
                };
                return Err(err);
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let log =
            std::fs::File::create(store.join("workers.log")).context("creating workers.log")?;
        let children = spawn_workers(listen, prefix, workers, threads, &log)?;
        Ok(Self {
            session,
            keys,
            store,
            workers: children,
            stop: Some(tx),
            coordinator,
        })
    }

    /// SIGTERM the workers (they finish or release their batch), then stop the coordinator.
    pub async fn stop(mut self) -> anyhow::Result<()> {
        for child in &self.workers {
            unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
        }
        let deadline = Instant::now() + Duration::from_secs(15);
        for child in &mut self.workers {
            while child.try_wait()?.is_none() {
                if Instant::now() > deadline {
                    let _ = child.kill();
                    let _ = child.wait();
                    break;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        (&mut self.coordinator).await??;
        let _ = self.session.close().await;
        Ok(())
    }

    pub fn dead_workers(&mut self) -> usize {
        self.workers
            .iter_mut()
            .map(|c| c.try_wait())
            .filter(|r| matches!(r, Ok(Some(_))))
            .count()
    }
}

/// Starts `n` worker processes connected to `listen`, their stderr into `log`. They exit with
/// this process.
pub fn spawn_workers(
    listen: &str,
    prefix: &str,
    n: usize,
    threads: usize,
    log: &std::fs::File,
) -> anyhow::Result<Vec<Child>> {
    let exe = std::env::current_exe().context("locating the prehend binary")?;
    let mut children = Vec::new();
    for i in 0..n {
        let child = Command::new(&exe)
            .args([
                "worker",
                "--connect",
                listen,
                "--prefix",
                prefix,
                "--threads",
                &threads.to_string(),
                "--exit-with-parent",
            ])
            .args(["--name", &format!("local-{}-{i}", std::process::id())])
            .env(
                "PREHEND_LOG",
                std::env::var("PREHEND_LOG").unwrap_or_else(|_| "warn".into()),
            )
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log.try_clone()?)
            .spawn()
            .with_context(|| format!("starting worker {i}"))?;
        children.push(child);
    }
    Ok(children)
}

/// On any early exit (an error before `stop`), no worker process is left behind.
impl Drop for LocalCluster {
    fn drop(&mut self) {
        for child in &mut self.workers {
            if matches!(child.try_wait(), Ok(None)) {
                let _ = child.kill();
                let _ = child.wait();
            }
        }
    }
}

pub fn default_store() -> PathBuf {
    let base = dirs::data_dir()
        .unwrap_or_else(std::env::temp_dir)
        .join("prehend");
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    base.join(format!("up-{stamp}-{}", std::process::id()))
}

pub async fn run(args: UpArgs) -> anyhow::Result<i32> {
    let names = if args.experiments.is_empty() {
        vec!["haptic-quick".to_string()]
    } else {
        args.experiments.clone()
    };
    let seeds = args.replicates.clone().map(|s| s.0).unwrap_or_default();
    // One group per experiment argument: its replicates, or the experiment alone.
    let groups = names
        .iter()
        .map(|n| crate::load_experiments(n, &seeds))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let store = args.store.clone().unwrap_or_else(default_store);
    let workers = args.workers.unwrap_or_else(crate::num_cores).max(1);
    eprintln!("store: {}", store.display());

    // A signal at any point stops the run cleanly: workers finish or release their batch,
    // nothing is left running, and the store keeps every committed trial.
    let signal = crate::shutdown_signal();
    tokio::pin!(signal);
    let start = LocalCluster::start(store, &args.listen, &args.prefix, workers, args.threads);
    let mut cluster = tokio::select! {
        c = start => c?,
        _ = &mut signal => return Ok(130),
    };
    eprintln!(
        "listening on {} (prefix '{}'); {workers} worker processes",
        args.listen, args.prefix
    );
    let started = Instant::now();
    let run = async {
        let mut ids = Vec::new();
        let mut group_ids = Vec::new();
        for group in &groups {
            let mut g = Vec::new();
            for spec in group {
                let id = submit_spec(&cluster.session, &cluster.keys, spec).await?.id;
                ids.push(id.clone());
                g.push(id);
            }
            // Replicates are named `<name>-s<seed>`; the summary is named after `<name>`.
            let base = group
                .first()
                .map_or(String::new(), |s| crate::spec::base_name(s).to_string());
            group_ids.push((base, g));
        }
        let finals = follow(&mut cluster, &ids).await?;
        anyhow::Ok((finals, group_ids))
    };
    let result = tokio::select! {
        r = run => Some(r),
        _ = &mut signal => None,
    };
    let Some(result) = result else {
        eprintln!("\nsignal received: stopping the workers and the coordinator");
        let store = cluster.store.clone();
        cluster.stop().await?;
        eprintln!(
            "stopped; every committed trial is in {} (`prehend coordinator --store` resumes it)",
            store.display()
        );
        return Ok(130);
    };
    let (finals, group_ids) = match result {
        Ok(f) => f,
        Err(e) => {
            let _ = cluster.stop().await;
            return Err(e);
        }
    };
    eprintln!();
    print!("{}", status_table(&finals));
    eprintln!(
        "wall time {:.1} s; store {}",
        started.elapsed().as_secs_f64(),
        cluster.store.display()
    );
    // Every finished experiment comes with a written report (Markdown and PNG figures); its
    // kind's summary table is printed here.
    for s in finals.iter().filter(|s| s.state == ExperimentState::Done) {
        let dir = cluster.store.join("reports").join(&s.id);
        match crate::report::fetch_and_write(&cluster.session, &cluster.keys, &s.id, &dir).await {
            Ok((path, table)) => {
                if !table.is_empty() {
                    println!("\n{}:\n{table}", s.id);
                }
                eprintln!("report for {}: {}", s.id, path.display());
            }
            Err(e) => eprintln!("could not write the report for {}: {e:#}", s.id),
        }
    }
    // Replicated experiments: every score's 95% interval over the seeds.
    for (base, ids) in group_ids.iter().filter(|(_, g)| g.len() > 1) {
        let group: Vec<Status> = finals
            .iter()
            .filter(|s| ids.contains(&s.id))
            .cloned()
            .collect();
        // Two groups of one name (the same file twice) get a directory each.
        let mut dir = cluster
            .store
            .join("reports")
            .join(format!("{base}-replicates"));
        let mut n = 1;
        while dir.exists() {
            n += 1;
            dir = cluster
                .store
                .join("reports")
                .join(format!("{base}-replicates-{n}"));
        }
        match crate::replicates::write(&group, &dir) {
            Ok(path) => {
                println!("\n{}", crate::replicates::terminal(&group));
                eprintln!("replicate summary: {}", path.display());
            }
            Err(e) => eprintln!("could not write the replicate summary: {e:#}"),
        }
    }
    let ok = finals.iter().all(|s| s.state == ExperimentState::Done);
    if args.serve {
        eprintln!("serving on {}; press Ctrl-C to stop", args.listen);
        crate::shutdown_signal().await;
    }
    cluster.stop().await?;
    Ok(if ok { 0 } else { 1 })
}

/// Progress bars until every experiment reaches a final state.
async fn follow(cluster: &mut LocalCluster, ids: &[String]) -> anyhow::Result<Vec<Status>> {
    let multi = MultiProgress::new();
    let mut bars = BTreeMap::new();
    loop {
        let mut finals = Vec::new();
        for id in ids {
            let s = fetch_status(&cluster.session, &cluster.keys, id).await?;
            let bar = bars
                .entry(id.clone())
                .or_insert_with(|| multi.add(progress_bar(id, s.total)));
            bar.set_length(s.total);
            bar.set_position(s.done);
            bar.set_message(format!("{} {}", s.phase, s.state.as_str()));
            if s.state.is_final() {
                bar.finish();
                finals.push(s);
            }
        }
        if finals.len() == ids.len() {
            return Ok(finals);
        }
        if cluster.dead_workers() == cluster.workers.len() {
            anyhow::bail!(
                "every worker process exited; see {}",
                cluster.store.join("workers.log").display()
            );
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}
