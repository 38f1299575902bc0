//! `prehend up`: a coordinator and N worker processes on this machine, in Zenoh peer mode on
//! loopback with no router; runs experiments with progress bars and prints a summary.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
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

/// A coordinator process and worker processes, children of this one, and a client session to
/// them. The coordinator is a process of its own so that its watchdog can end it (status 70,
/// nothing lost) and this process start it again on the same store.
pub struct LocalCluster {
    pub session: zenoh::Session,
    pub keys: Keys,
    pub store: PathBuf,
    workers: Vec<Child>,
    coordinator: Coordinator,
}

/// Watchdog stops (status 70) restarted in a row; the next one ends `prehend up`.
const MAX_RESTARTS: usize = 5;
/// A coordinator that ran this long before it stopped begins a new count.
const RESTARTS_FORGOTTEN: Duration = Duration::from_secs(600);
/// A SIGTERM stop waits this long for the workers, then as long for the coordinator: within
/// 10 s in all.
const WORKER_STOP: Duration = Duration::from_secs(4);
const COORDINATOR_STOP: Duration = Duration::from_secs(5);

/// The coordinator child and how to start it again.
struct Coordinator {
    child: Child,
    store: PathBuf,
    listen: String,
    prefix: String,
    log: PathBuf,
    /// Restarts in a row, and when the running one started.
    restarts: usize,
    started: Instant,
}

impl Coordinator {
    fn spawn(store: &Path, listen: &str, prefix: &str) -> anyhow::Result<Self> {
        let log = store.join("coordinator.log");
        let child = spawn_coordinator(store, listen, prefix, &log)?;
        Ok(Self {
            child,
            store: store.to_path_buf(),
            listen: listen.to_string(),
            prefix: prefix.to_string(),
            log,
            restarts: 0,
            started: Instant::now(),
        })
    }

    /// The last lines of its log, for a message.
    fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
        lines[lines.len().saturating_sub(3)..].join("\n")
    }

    /// Restarts the coordinator if its watchdog stopped it (status 70: nothing was lost); any
    /// other exit is an error with its log's last lines.
    fn supervise(&mut self) -> anyhow::Result<()> {
        let Some(status) = self.child.try_wait()? else {
            return Ok(());
        };
        if status.code() != Some(70) {
            anyhow::bail!(
                "the coordinator exited ({status}); its log, {}, ends:\n{}",
                self.log.display(),
                self.log_tail()
            );
        }
        // In a row: a coordinator that ran a while since its last start begins a new count.
        if self.started.elapsed() > RESTARTS_FORGOTTEN {
            self.restarts = 0;
        }
        if self.restarts == MAX_RESTARTS {
            anyhow::bail!(
                "the coordinator stopped with status 70 {} times in a row; its log, {}, ends:\n{}",
                MAX_RESTARTS + 1,
                self.log.display(),
                self.log_tail()
            );
        }
        self.restarts += 1;
        eprintln!(
            "\nthe coordinator stopped with status 70 (nothing acknowledged is lost):\n{}\nrestarting it on the same store ({} of at most {MAX_RESTARTS})",
            self.log_tail(),
            self.restarts
        );
        self.child = spawn_coordinator(&self.store, &self.listen, &self.prefix, &self.log)?;
        self.started = Instant::now();
        Ok(())
    }
}

/// A coordinator left running by an early exit (an error or a signal during start-up) is
/// killed: nothing acknowledged is lost, and it would hold the store and the port.
impl Drop for Coordinator {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn spawn_coordinator(
    store: &Path,
    listen: &str,
    prefix: &str,
    log: &Path,
) -> anyhow::Result<Child> {
    let exe = std::env::current_exe().context("locating the prehend binary")?;
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("creating {}", log.display()))?;
    use std::os::unix::process::CommandExt;
    Command::new(exe)
        // Its own process group: a Ctrl-C reaches this process and the workers, and the
        // coordinator is stopped after them, so that their last reports are committed.
        .process_group(0)
        .arg("coordinator")
        .arg("--store")
        .arg(store)
        .args(["--listen", listen, "--prefix", prefix, "--exit-with-parent"])
        .env(
            "PREHEND_LOG",
            std::env::var("PREHEND_LOG").unwrap_or_else(|_| "info".into()),
        )
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .context("starting the coordinator")
}

/// Whether a TCP endpoint (`tcp/HOST:PORT`) can be bound here now; other endpoints are left
/// to the coordinator.
fn check_free(listen: &str) -> anyhow::Result<()> {
    let Some(addr) = listen.strip_prefix("tcp/") else {
        return Ok(());
    };
    std::net::TcpListener::bind(addr).map(drop).with_context(|| {
        format!("cannot listen on {listen}: another prehend or zenohd may be using it (pick another port with --listen)")
    })
}

/// Waits until something accepts TCP connections at a `tcp/HOST:PORT` endpoint.
fn accepts(listen: &str) -> bool {
    use std::net::ToSocketAddrs;
    let Some(addr) = listen.strip_prefix("tcp/") else {
        return true;
    };
    addr.to_socket_addrs()
        .ok()
        .and_then(|mut a| a.next())
        .is_some_and(|a| {
            std::net::TcpStream::connect_timeout(&a, Duration::from_millis(200)).is_ok()
        })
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
        check_free(listen)?;
        let mut coordinator = Coordinator::spawn(&store, listen, prefix)?;
        let keys = Keys::new(prefix);
        // Ready once our coordinator listens and answers its own list query.
        let deadline = Instant::now() + Duration::from_secs(60);
        let early_exit = |c: &mut Coordinator| -> anyhow::Result<()> {
            if let Some(status) = c.child.try_wait()? {
                anyhow::bail!(
                    "the coordinator exited during start-up ({status}):\n{}\n(its log: {})",
                    c.log_tail(),
                    c.log.display()
                );
            }
            anyhow::ensure!(
                Instant::now() < deadline,
                "the coordinator did not start within 60 s (its log: {})",
                c.log.display()
            );
            Ok(())
        };
        while !accepts(listen) {
            early_exit(&mut coordinator)?;
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let session = NetOptions {
            mode: Some("client".into()),
            connect: vec![listen.to_string()],
            ..Default::default()
        }
        .open()
        .await
        .with_context(|| format!("connecting to the coordinator at {listen}"))?;
        while prehend_protocol::net::query(
            &session,
            &keys.experiments(),
            None,
            Duration::from_secs(1),
        )
        .await
        .is_err()
        {
            early_exit(&mut coordinator)?;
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
            coordinator,
        })
    }

    /// Restarts the coordinator after a watchdog stop; an error when it cannot run.
    pub fn supervise(&mut self) -> anyhow::Result<()> {
        self.coordinator.supervise()
    }

    /// SIGTERM the workers (they finish or release their batch), then the coordinator; each
    /// that does not stop in its time is killed, with a word on which. Within 10 s in all.
    pub async fn stop(mut self) -> anyhow::Result<()> {
        for child in &mut self.workers {
            // Not one already reaped: its pid may belong to another process now.
            if matches!(child.try_wait(), Ok(None)) {
                unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            }
        }
        let deadline = Instant::now() + WORKER_STOP;
        for (i, child) in self.workers.iter_mut().enumerate() {
            if !exits_by(child, deadline).await? {
                eprintln!(
                    "worker {i} did not stop within {} s of SIGTERM (a trial still running): killed; its items go back to the queue",
                    WORKER_STOP.as_secs()
                );
                let _ = child.kill();
                let _ = child.wait();
            }
        }
        let c = &mut self.coordinator;
        if matches!(c.child.try_wait(), Ok(None)) {
            unsafe { libc::kill(c.child.id() as i32, libc::SIGTERM) };
            if !exits_by(&mut c.child, Instant::now() + COORDINATOR_STOP).await? {
                eprintln!(
                    "the coordinator did not stop within {} s of SIGTERM: killed (every acknowledged trial is on disk, and the store reopens); its log, {}, ends:\n{}",
                    COORDINATOR_STOP.as_secs(),
                    c.log.display(),
                    c.log_tail()
                );
                let _ = c.child.kill();
                let _ = c.child.wait();
            }
        }
        let _ = tokio::time::timeout(Duration::from_millis(500), self.session.close()).await;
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

/// Whether `child` exits before `deadline`.
async fn exits_by(child: &mut Child, deadline: Instant) -> anyhow::Result<bool> {
    while child.try_wait()?.is_none() {
        if Instant::now() > deadline {
            return Ok(false);
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    Ok(true)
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
            // The coordinator's secret is for the coordinator alone.
            .env_remove("PREHEND_SECRET")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log.try_clone()?)
            .spawn()
            .with_context(|| format!("starting worker {i}"))?;
        children.push(child);
    }
    Ok(children)
}

/// On any early exit (an error before `stop`), no worker or coordinator process is left behind.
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
        "listening on {} (prefix '{}'); {workers} worker processes; logs in {}",
        args.listen,
        args.prefix,
        cluster.store.join("{coordinator,workers}.log").display()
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
    // The reports, unless a signal comes first (a stop stays within its 10 s).
    let reports = async {
        // Every finished experiment comes with a written report (Markdown and PNG figures); its
        // kind's summary table is printed here.
        for s in finals.iter().filter(|s| s.state == ExperimentState::Done) {
            let dir = cluster.store.join("reports").join(&s.id);
            match crate::report::fetch_and_write(&cluster.session, &cluster.keys, &s.id, &dir).await
            {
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
    };
    let interrupted = tokio::select! {
        _ = reports => false,
        _ = &mut signal => true,
    };
    if interrupted {
        eprintln!("\nsignal received: stopping the workers and the coordinator");
        cluster.stop().await?;
        return Ok(130);
    }
    let ok = finals.iter().all(|s| s.state == ExperimentState::Done);
    if args.serve {
        eprintln!("serving on {}; press Ctrl-C to stop", args.listen);
        loop {
            tokio::select! {
                _ = &mut signal => break,
                _ = tokio::time::sleep(Duration::from_millis(500)) => {
                    if let Err(e) = cluster.supervise() {
                        let _ = cluster.stop().await;
                        return Err(e);
                    }
                }
            }
        }
    }
    cluster.stop().await?;
    Ok(if ok { 0 } else { 1 })
}

/// Progress bars until every experiment reaches a final state.
async fn follow(cluster: &mut LocalCluster, ids: &[String]) -> anyhow::Result<Vec<Status>> {
    let multi = MultiProgress::new();
    let mut bars = BTreeMap::new();
    let mut answered = Instant::now();
    'poll: loop {
        cluster.supervise()?;
        let mut finals = Vec::new();
        for id in ids {
            // A coordinator that its watchdog stopped is restarted above; wait for it.
            let s = match fetch_status(&cluster.session, &cluster.keys, id).await {
                Ok(s) => s,
                Err(e) if answered.elapsed() < Duration::from_secs(60) => {
                    tracing::debug!("no status yet: {e:#}");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                    continue 'poll;
                }
                Err(e) => return Err(e.context("the coordinator stopped answering for 60 s")),
            };
            answered = Instant::now();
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
