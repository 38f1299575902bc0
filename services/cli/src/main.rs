//! `prehend`: run a coordinator and workers, submit and watch experiments, benchmark.

mod bench;
mod bench_em;
mod bench_scale;
mod client;
mod kinds;
mod render;
mod replicates;
mod report;
mod spec;
mod trial_show;
mod up;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use prehend_protocol::net::NetOptions;

pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

#[derive(Parser)]
#[command(
    name = "prehend",
    version,
    about = "Distributed experiment service for robot grasp learning"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Args, Clone, Debug)]
pub struct NetArgs {
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/10.0.0.5:7447.
    #[arg(long = "connect", value_name = "EP")]
    pub connect: Vec<String>,
    /// zenoh json5 config file (mode, endpoints, TLS, access control); flags override endpoints.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Key prefix, so several deployments can share one Zenoh network.
    #[arg(long, default_value = prehend_protocol::keys::DEFAULT_PREFIX)]
    pub prefix: String,
}

impl NetArgs {
    fn options(&self, listen: Vec<String>, default_connect: bool) -> NetOptions {
        let mut connect = self.connect.clone();
        if connect.is_empty() && default_connect && self.zenoh_config.is_none() {
            connect.push(DEFAULT_ENDPOINT.to_string());
        }
        // Without a listener of its own a process joins as a Zenoh client of the peer it
        // connects to (the coordinator, `prehend up`, or a router), which routes for it: it
        // opens no port, and nothing can connect to it.
        let mode = (listen.is_empty() && self.zenoh_config.is_none()).then(|| "client".to_string());
        NetOptions {
            mode,
            listen,
            connect,
            config_file: self.zenoh_config.clone(),
            fail_after: None,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Start a coordinator and N worker processes here, run experiments, print a summary.
    Up(up::UpArgs),
    /// Run the coordinator.
    Coordinator {
        /// Store directory (created if missing).
        #[arg(long)]
        store: PathBuf,
        /// Endpoint to listen on (repeatable); default tcp/127.0.0.1:7447 unless a config file is given.
        #[arg(long = "listen", value_name = "EP")]
        listen: Vec<String>,
        /// Seconds a worker may hold a lease before its items are reclaimed.
        #[arg(long, default_value_t = 30.0)]
        lease_timeout: f64,
        /// Items of a large single-phase experiment (null, smoke) planned and stored ahead of
        /// the workers; memory grows with this, not with the experiment's size.
        #[arg(long, env = "PREHEND_PLAN_WINDOW", default_value_t = prehend_coordinator::Limits::default().plan_window)]
        plan_window: u64,
        /// Write a checkpoint after this many outcomes, so a restart replays at most this many.
        #[arg(long, env = "PREHEND_CHECKPOINT_EVERY", default_value_t = prehend_coordinator::Limits::default().checkpoint_every)]
        checkpoint_every: u64,
        /// Seconds a commit group, a flush or an archive move may take before the watchdog
        /// stops the coordinator with status 70 (nothing is lost: restart it on the same store;
        /// `prehend up` does so itself).
        #[arg(long, env = "PREHEND_STALL_TIMEOUT", default_value_t = prehend_coordinator::DEFAULT_STALL_TIMEOUT.as_secs_f64())]
        stall_timeout: f64,
        /// The secret hidden seeds are drawn from (the canonical kind's demonstrations), to
        /// repeat a finished run whose report names it. A fresh store draws its own; a store
        /// that holds experiments refuses another. `prehend up` passes the variable on.
        #[arg(long, env = "PREHEND_SECRET")]
        secret: Option<u64>,
        /// Stop when the parent process goes away (`prehend up` starts its coordinator so).
        #[arg(long, hide = true)]
        exit_with_parent: bool,
        #[command(flatten)]
        net: NetArgs,
    },
    /// Run a worker.
    Worker {
        /// Concurrent trials (OS threads); default: the number of cores.
        #[arg(long)]
        threads: Option<usize>,
        /// Worker name (a liveliness token key segment); default: <host>-<pid>.
        #[arg(long)]
        name: Option<String>,
        /// Sleep this many milliseconds before each trial (fault-injection tests, demos).
        #[arg(long, default_value_t = 0)]
        throttle_ms: u64,
        /// Stop when the parent process goes away (`prehend up` starts its workers so, to
        /// leave none behind however it ends).
        #[arg(long, hide = true)]
        exit_with_parent: bool,
        #[command(flatten)]
        net: NetArgs,
    },
    /// Submit an experiment (a built-in name or a TOML file); prints its id on stdout (one per
    /// line when replicated).
    Submit {
        experiment: String,
        /// Run it once per master seed (e.g. `11..15` or `1,4,9`); overrides the file's
        /// `replicates`. Each replicate is named `<name>-s<seed>`.
        #[arg(long, value_name = "SEEDS", value_parser = spec::seeds_arg)]
        replicates: Option<spec::Seeds>,
        #[command(flatten)]
        net: NetArgs,
    },
    /// Show experiments' status.
    Status {
        id: Option<String>,
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        net: NetArgs,
    },
    /// Follow an experiment's progress live until it ends.
    Watch {
        id: String,
        #[command(flatten)]
        net: NetArgs,
    },
    /// Print an experiment's items and outcomes.
    Results {
        id: String,
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        net: NetArgs,
    },
    /// List the live workers (their liveliness tokens).
    Workers {
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        net: NetArgs,
    },
    /// Cancel an experiment.
    Cancel {
        id: String,
        #[command(flatten)]
        net: NetArgs,
    },
    /// Inspect one trial.
    #[command(subcommand)]
    Trial(TrialCommand),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Look into a store directory (the coordinator must not be running on it).
    #[command(subcommand)]
    Store(StoreCommand),
    /// Render one of seed 004's aspect images (the `vision` kind's input) to a grey PNG.
    AspectImage {
        /// cup, block, mug or spray-bottle.
        #[arg(long)]
        object: String,
        /// The direction from the object to the camera, object frame: x,y,z.
        #[arg(long, default_value = "0.6,0.3,0.5")]
        aspect: String,
        /// Turn about the line of sight (rad).
        #[arg(long, default_value_t = 0.0)]
        roll: f64,
        #[arg(long, default_value_t = 128)]
        size: u32,
        /// Seeds the lamp's jitter, the noise and the occluder.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
    },
    /// Render a prism of the vision experiment's part (a) from above (the `orientation`
    /// policy's input) to a grey PNG: the prism a data item of `seed` draws.
    PrismImage {
        /// rect-prism or tri-prism.
        #[arg(long, default_value = "rect-prism")]
        family: String,
        /// Draws the prism's geometry and yaw (and the image's light and noise).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The image side: the experiment's `[vision.grasp] size` (64 in the built-ins).
        #[arg(long, default_value_t = 64)]
        size: u32,
        #[arg(long)]
        out: PathBuf,
    },
    /// Write an experiment's report (Markdown and PNG figures) into a directory.
    Report {
        /// One experiment id, or several: the replicates of one experiment, summarised with
        /// 95% intervals over their seeds (`replicates.md`) besides each one's report.
        #[arg(required = true)]
        ids: Vec<String>,
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        net: NetArgs,
    },
}

#[derive(Subcommand)]
enum StoreCommand {
    /// Entries and bytes per tree, and per model name: what takes the space.
    Usage { dir: PathBuf },
    /// Copy a store written by an earlier schema (3) into a new directory. The old store is
    /// only read.
    Migrate { old: PathBuf, new: PathBuf },
    /// Read every record and check the trial logs (exit 1 if anything is wrong).
    Check { dir: PathBuf },
    /// Write the whole store as JSON lines (experiments, items, trial logs, model snapshots).
    Export {
        dir: PathBuf,
        /// Output file (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Build a new store from an export (NEW must not exist or be empty).
    Import { file: PathBuf, new: PathBuf },
}

#[derive(Subcommand)]
enum TrialCommand {
    /// PNG renders of a grasp trial's start, first contact and final grasp, and its (ε, ε̇)
    /// trace; for a reactive reach, its paths and set-points (reach.png) and its timeline.
    Show {
        id: String,
        item: u64,
        #[arg(long)]
        out: PathBuf,
        /// Reactive reaches: also write a rerun recording here (needs `pip install rerun-sdk`).
        #[arg(long)]
        rrd: Option<PathBuf>,
        #[command(flatten)]
        net: NetArgs,
    },
}

fn store_migrate(old: &std::path::Path, new: &std::path::Path) -> anyhow::Result<i32> {
    let m = prehend_store::migrate::migrate(old, new)
        .with_context(|| format!("migrating {} into {}", old.display(), new.display()))?;
    for (id, n) in &m.copied {
        eprintln!("copied {id}: spec, items and {n} logged outcomes");
    }
    for id in &m.requeued {
        eprintln!(
            "re-queued {id} from its spec: its learning log belongs to the old per-item policy snapshots"
        );
    }
    println!("{}", new.display());
    Ok(0)
}

fn store_check(dir: &std::path::Path) -> anyhow::Result<i32> {
    let store = prehend_store::Store::open(dir)?;
    let checked = prehend_store::export::check(&store)?;
    let mut ok = true;
    println!(
        "{:<28} {:>9} {:>9} {:>8} {:>9} {:>9}",
        "experiment", "items", "done", "failed", "pending", "logged"
    );
    for c in &checked {
        println!(
            "{:<28} {:>9} {:>9} {:>8} {:>9} {:>9}",
            c.id, c.items, c.done, c.failed, c.pending, c.outcomes
        );
        for p in &c.problems {
            ok = false;
            println!("  problem: {p}");
        }
    }
    eprintln!(
        "{}: {} experiments, {}",
        dir.display(),
        checked.len(),
        if ok {
            "every record readable, every trial log whole"
        } else {
            "PROBLEMS above"
        }
    );
    Ok(if ok { 0 } else { 1 })
}

fn store_export(dir: &std::path::Path, out: Option<&std::path::Path>) -> anyhow::Result<i32> {
    let store = prehend_store::Store::open(dir)?;
    let sink: Box<dyn std::io::Write> = match out {
        Some(path) => Box::new(
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
        ),
        None => Box::new(std::io::stdout().lock()),
    };
    let mut w = std::io::BufWriter::new(sink);
    let n = prehend_store::export::export(&store, &mut w)?;
    std::io::Write::flush(&mut w)?;
    eprintln!(
        "exported {} experiments, {} items, {} logged outcomes, {} model snapshots",
        n.experiments, n.items, n.outcomes, n.models
    );
    Ok(0)
}

fn store_import(file: &std::path::Path, new: &std::path::Path) -> anyhow::Result<i32> {
    let input = std::fs::File::open(file).with_context(|| format!("opening {}", file.display()))?;
    let n = prehend_store::export::import(std::io::BufReader::new(input), new)
        .with_context(|| format!("importing {} into {}", file.display(), new.display()))?;
    eprintln!(
        "imported {} experiments, {} items, {} logged outcomes, {} model snapshots",
        n.experiments, n.items, n.outcomes, n.models
    );
    println!("{}", new.display());
    Ok(0)
}

fn store_usage(dir: &std::path::Path) -> anyhow::Result<i32> {
    let store = prehend_store::Store::open(dir)?;
    println!("{:<28} {:>10} {:>14}", "tree", "entries", "bytes");
    for u in store.usage()? {
        println!("{:<28} {:>10} {:>14}", u.what, u.entries, u.bytes);
    }
    Ok(0)
}

fn init_logging(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_env("PREHEND_LOG").unwrap_or_else(|_| {
        // Zenoh's own warnings quote its source paths; what matters reaches the user as our
        // error (a short-lived client's "cannot connect", say), so they are off for clients.
        let zenoh = if default == "warn" { "error" } else { "warn" };
        tracing_subscriber::EnvFilter::new(format!(
            "{default},zenoh={zenoh},zenoh_transport={zenoh}"
        ))
    });
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

/// glibc gives each thread that allocates its own arena (up to 8 per core), and memory freed
/// in one is not reused by the others: the coordinator's tokio, blocking-pool and sled threads
/// kept its resident set at twice its heap. Two arenas serve a process of this many threads.
fn limit_malloc_arenas() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 2);
    }
}

/// The store keeps four files open per experiment in use, beside sled's and the sockets:
/// take the hard limit on open files rather than the usual soft 1,024.
fn raise_open_files_limit() {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    unsafe {
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) == 0 && lim.rlim_cur < lim.rlim_max {
            lim.rlim_cur = lim.rlim_max;
            libc::setrlimit(libc::RLIMIT_NOFILE, &lim);
        }
    }
}

fn main() {
    parent_at_start();
    limit_malloc_arenas();
    raise_open_files_limit();
    let cli = Cli::parse();
    let quiet = !matches!(
        cli.command,
        Command::Coordinator { .. } | Command::Worker { .. }
    );
    init_logging(if quiet { "warn" } else { "info" });
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("prehend: cannot start the async runtime: {e}");
            std::process::exit(1);
        }
    };
    let result = runtime.block_on(dispatch(cli.command));
    match result {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("prehend: {e:#}");
            std::process::exit(1);
        }
    }
}

async fn dispatch(command: Command) -> anyhow::Result<i32> {
    match command {
        Command::Up(args) => up::run(args).await,
        Command::Coordinator {
            store,
            listen,
            lease_timeout,
            plan_window,
            checkpoint_every,
            stall_timeout,
            secret,
            exit_with_parent,
            net,
        } => {
            let listen = if listen.is_empty() && net.zenoh_config.is_none() {
                vec![DEFAULT_ENDPOINT.into()]
            } else {
                listen
            };
            let session = net.options(listen, false).open().await?;
            let mut config = prehend_coordinator::CoordinatorConfig::new(store);
            config.prefix = net.prefix.clone();
            config.limits.lease_timeout =
                std::time::Duration::from_secs_f64(lease_timeout.max(0.1));
            config.limits.plan_window = plan_window.max(1);
            config.limits.checkpoint_every = checkpoint_every.max(1);
            config.secret = secret;
            if !(stall_timeout.is_finite() && stall_timeout > 0.0) {
                anyhow::bail!("--stall-timeout must be a positive number of seconds");
            }
            config.limits.stall_timeout = std::time::Duration::from_secs_f64(stall_timeout);
            let parent = parent_at_start();
            if exit_with_parent && parent == 1 {
                anyhow::bail!("the parent process (prehend up) is gone already");
            }
            // Noticed on a thread of its own, and bounded: a stop comes within 10 s even if
            // every runtime thread is held by the store.
            let signal = signal_with_deadline(STOP_DEADLINE, "coordinator");
            let stop = async move {
                tokio::select! {
                    _ = signal => tracing::info!("signal received: stopping"),
                    _ = parent_gone(parent), if exit_with_parent => {
                        tracing::warn!("the parent process (prehend up) is gone: stopping")
                    }
                }
            };
            prehend_coordinator::run(config, session, stop).await?;
            Ok(0)
        }
        Command::Worker {
            threads,
            name,
            throttle_ms,
            exit_with_parent,
            net,
        } => {
            let threads = threads.unwrap_or_else(num_cores);
            let name = name.unwrap_or_else(default_worker_name);
            if !prehend_protocol::keys::valid_segment(&name) {
                anyhow::bail!("worker name '{name}' must be letters, digits, '-', '_' or '.'");
            }
            let session = net.options(vec![], true).open().await?;
            let mut config = prehend_worker::WorkerConfig::new(name, threads);
            config.prefix = net.prefix.clone();
            config.throttle = std::time::Duration::from_millis(throttle_ms);
            let stop = Arc::new(AtomicBool::new(false));
            let flag = stop.clone();
            tokio::spawn(async move {
                shutdown_signal().await;
                tracing::info!("signal received: finishing the current batch, then stopping");
                flag.store(true, std::sync::atomic::Ordering::SeqCst);
            });
            if exit_with_parent {
                tokio::spawn(exit_with(parent_at_start(), stop.clone()));
            }
            prehend_worker::run(config, session.clone(), stop).await?;
            let _ = session.close().await;
            Ok(0)
        }
        Command::Submit {
            experiment,
            replicates,
            net,
        } => {
            let seeds = replicates.map(|s| s.0).unwrap_or_default();
            client::submit(&net, &experiment, &seeds).await
        }
        Command::Status { id, json, net } => client::status(&net, id.as_deref(), json).await,
        Command::Watch { id, net } => client::watch(&net, &id).await,
        Command::Results { id, json, net } => client::results(&net, &id, json).await,
        Command::Workers { json, net } => client::workers(&net, json).await,
        Command::Cancel { id, net } => client::cancel(&net, &id).await,
        Command::Trial(TrialCommand::Show {
            id,
            item,
            out,
            rrd,
            net,
        }) => client::trial_show(&net, &id, item, &out, rrd.as_deref()).await,
        Command::Bench(cmd) => bench::run(cmd).await,
        Command::AspectImage {
            object,
            aspect,
            roll,
            size,
            seed,
            out,
        } => kinds::vision::write(&object, &aspect, roll, size, seed, &out),
        Command::PrismImage {
            family,
            seed,
            size,
            out,
        } => kinds::vision::write_prism(&family, seed, size, &out),
        Command::Store(StoreCommand::Usage { dir }) => store_usage(&dir),
        Command::Store(StoreCommand::Migrate { old, new }) => store_migrate(&old, &new),
        Command::Store(StoreCommand::Check { dir }) => store_check(&dir),
        Command::Store(StoreCommand::Export { dir, out }) => store_export(&dir, out.as_deref()),
        Command::Store(StoreCommand::Import { file, new }) => store_import(&file, &new),
        Command::Report { ids, out, net } => report::run(&net, &ids, &out).await,
    }
}

pub fn num_cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

fn default_worker_name() -> String {
    let host = std::fs::read_to_string("/etc/hostname").unwrap_or_else(|_| "worker".into());
    let host: String = host
        .trim()
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || *c == '-')
        .collect();
    format!(
        "{}-{}",
        if host.is_empty() { "worker" } else { &host },
        std::process::id()
    )
}

/// This process's parent when `main` began (before any slow start-up, so that a parent that
/// dies meanwhile is still noticed).
fn parent_at_start() -> i32 {
    // SAFETY: getppid has no preconditions.
    *PARENT.get_or_init(|| unsafe { libc::getppid() })
}

static PARENT: std::sync::OnceLock<i32> = std::sync::OnceLock::new();

/// A stopping coordinator exits by then, whatever holds it.
const STOP_DEADLINE: std::time::Duration = std::time::Duration::from_secs(9);

/// Resolves on the first SIGINT or SIGTERM, noticed on an OS thread with a runtime of its own
/// (the main runtime's threads may all be blocked). If the process still runs `deadline`
/// later, it says so and exits.
fn signal_with_deadline(
    deadline: std::time::Duration,
    what: &'static str,
) -> impl std::future::Future<Output = ()> {
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let watcher = std::thread::Builder::new()
        .name("prehend-signals".into())
        .spawn(move || {
            let Ok(rt) = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            else {
                return;
            };
            rt.block_on(shutdown_signal());
            let _ = tx.send(());
            std::thread::sleep(deadline);
            eprintln!(
                "prehend {what}: still running {} s after the signal: exiting anyway (every \
                 acknowledged trial is on disk, and the store reopens)",
                deadline.as_secs()
            );
            std::process::exit(1);
        });
    async move {
        match watcher {
            Ok(_) => {
                if rx.await.is_err() {
                    // The watcher could not start its runtime: wait here instead.
                    shutdown_signal().await;
                }
            }
            Err(_) => shutdown_signal().await,
        }
    }
}

/// Resolves once this process's parent is no longer `parent` (it was re-parented).
async fn parent_gone(parent: i32) {
    loop {
        tokio::time::sleep(std::time::Duration::from_millis(500)).await;
        // SAFETY: getppid has no preconditions.
        if unsafe { libc::getppid() } != parent {
            return;
        }
    }
}

/// Watches the parent: once it is gone (this process was re-parented), stops the worker, and
/// exits a few seconds later whatever it is doing. The parent was `prehend up`, whose
/// coordinator goes with it, so nothing is waiting for the reports.
async fn exit_with(parent: i32, stop: Arc<AtomicBool>) {
    parent_gone(parent).await;
    tracing::warn!("the parent process (prehend up) is gone: stopping");
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    tokio::time::sleep(std::time::Duration::from_secs(3)).await;
    std::process::exit(0);
}

/// Resolves on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = match signal(SignalKind::terminate()) {
        Ok(s) => s,
        Err(_) => return std::future::pending().await,
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
    }
}

/// The experiments an argument (a built-in name or a TOML file) stands for: one, or one per
/// replicate seed.
pub fn load_experiments(
    arg: &str,
    replicates: &[u64],
) -> anyhow::Result<Vec<prehend_protocol::experiment::ExperimentSpec>> {
    spec::load(arg, replicates).context("loading the experiment")
}
