//! Zenoh wiring: queryables, the liveliness watch, the group-commit task and the publishers.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use prehend_protocol::codec::{self, Encoding};
use prehend_protocol::experiment::{self, ExperimentSpec};
use prehend_protocol::public::{Health, ModelSnapshot, ResultsPage, Stats};
use prehend_protocol::work::{LeaseRequest, ModelBlob, ModelRequest, Report, ReportAck};
use prehend_protocol::{ErrorReply, Keys};
use prehend_store::Store;
use tokio::sync::{mpsc, oneshot};
use zenoh::query::Query;
use zenoh::sample::SampleKind;

use crate::CoordinatorConfig;
use crate::experiments::{Endpoint, Experiment};
use crate::state::{Accepted, ArchiveJob, State, Triage};
use crate::watchdog::Watchdog;

/// Upper bound on the results folded into one store transaction and one flush.
const MAX_GROUP: usize = 32_768;

struct Shared {
    state: Mutex<State>,
    /// The store, for reads that need no experiment state (workers' model fetches).
    store: Arc<Store>,
    keys: Keys,
    commits: mpsc::UnboundedSender<PendingReport>,
    watchdog: Arc<Watchdog>,
    /// Reports sent to the commit loop and not acknowledged yet, by arrival.
    unacked: Mutex<BTreeMap<u64, Instant>>,
    next_report: AtomicU64,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn unacked(&self) -> MutexGuard<'_, BTreeMap<u64, Instant>> {
        self.unacked.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Reports waiting for their ack, and seconds the oldest has waited: one read of the map.
    fn unacked_summary(&self, now: Instant) -> (u64, Option<f64>) {
        let unacked = self.unacked();
        let oldest = unacked.values().next();
        let age = oldest.map(|t| now.saturating_duration_since(*t).as_secs_f64());
        (unacked.len() as u64, age)
    }

    fn health(&self) -> Health {
        let now = Instant::now();
        let (unacked_reports, oldest_unacked_report_s) = self.unacked_summary(now);
        Health {
            unacked_reports,
            oldest_unacked_report_s,
            stall_timeout_s: self.watchdog.bound().as_secs_f64(),
            busy: self.watchdog.busy(now),
        }
    }
}

struct PendingReport {
    accepted: Vec<Accepted>,
    /// How many results this report put into the group (they are moved out, in order).
    count: usize,
    triage: Triage,
    ack: oneshot::Sender<Result<ReportAck, ErrorReply>>,
}

/// A SIGTERM stop takes at most this long in all; the final flush gets what the rest leaves.
const FINAL_FLUSH_BOUND: Duration = Duration::from_secs(3);

/// Runs the coordinator on `session` until `shutdown` resolves, then stops within a bounded
/// time (a stop during start-up, a replay say, returns at once: the store reopens after any
/// stop).
pub async fn run(
    config: CoordinatorConfig,
    session: zenoh::Session,
    shutdown: impl std::future::Future<Output = ()>,
) -> anyhow::Result<()> {
    tokio::pin!(shutdown);
    let running = tokio::select! {
        r = start(config, session) => r?,
        _ = &mut shutdown => {
            tracing::info!("stopped during start-up");
            return Ok(());
        }
    };
    shutdown.await;
    running.stop().await;
    Ok(())
}

struct Running {
    tasks: Vec<tokio::task::JoinHandle<()>>,
    store: Arc<Store>,
    watchdog: Arc<Watchdog>,
}

impl Running {
    /// Ends every task and makes the store durable, waiting for sled at most
    /// [`FINAL_FLUSH_BOUND`]: every acknowledged trial was flushed before its ack, so a flush
    /// that does not return loses nothing by the exit.
    async fn stop(self) {
        for t in &self.tasks {
            t.abort();
        }
        let store = self.store.clone();
        let flush = tokio::task::spawn_blocking(move || store.flush());
        match tokio::time::timeout(FINAL_FLUSH_BOUND, flush).await {
            Ok(Ok(Ok(()))) => tracing::info!("coordinator stopped"),
            Ok(Ok(Err(e))) => tracing::error!("final flush failed: {e}; stopping anyway"),
            Ok(Err(e)) => tracing::error!("final flush task failed: {e}; stopping anyway"),
            Err(_) => {
                let busy: Vec<String> = self
                    .watchdog
                    .busy(Instant::now())
                    .iter()
                    .map(|b| {
                        format!(
                            "{} ({}) in '{}' for {:.1} s",
                            b.task, b.detail, b.stage, b.elapsed_s
                        )
                    })
                    .collect();
                tracing::error!(
                    "the final flush did not return within {} s (store work still running: {}); \
                     stopping without it: every acknowledged trial is on disk, and the store \
                     reopens",
                    FINAL_FLUSH_BOUND.as_secs(),
                    if busy.is_empty() {
                        "none".to_string()
                    } else {
                        busy.join("; ")
                    }
                );
            }
        }
    }
}

async fn start(config: CoordinatorConfig, session: zenoh::Session) -> anyhow::Result<Running> {
    let store = {
        let path = config.store.clone();
        let secret = config.secret;
        tokio::task::spawn_blocking(move || {
            let store = Store::open(&path)?;
            if let Some(s) = secret {
                store.set_secret(s)?;
            }
            Ok::<_, prehend_store::StoreError>(store)
        })
        .await??
    };
    let store = Arc::new(store);
    let state = {
        let store = store.clone();
        let limits = config.limits;
        tokio::task::spawn_blocking(move || State::recover(store, limits)).await??
    };
    let keys = Keys::new(&config.prefix);
    let (tx, rx) = mpsc::unbounded_channel();
    let watchdog = state.watchdog.clone();
    watchdog.spawn_monitor(fatal);
    let shared = Arc::new(Shared {
        state: Mutex::new(state),
        store: store.clone(),
        keys: keys.clone(),
        commits: tx,
        watchdog: watchdog.clone(),
        unacked: Mutex::new(BTreeMap::new()),
        next_report: AtomicU64::new(0),
    });

    let experiments_q = session
        .declare_queryable(format!("{}/experiments/**", keys.prefix()))
        .await
        .map_err(zerr)?;
    let health_q = session
        .declare_queryable(keys.coordinator())
        .await
        .map_err(zerr)?;
    let lease_q = session
        .declare_queryable(keys.lease())
        .await
        .map_err(zerr)?;
    let report_q = session
        .declare_queryable(keys.report())
        .await
        .map_err(zerr)?;
    let work_model_q = session
        .declare_queryable(keys.work_model())
        .await
        .map_err(zerr)?;
    let models_q = session
        .declare_queryable(format!("{}/models/**", keys.prefix()))
        .await
        .map_err(zerr)?;
    let policies_q = session
        .declare_queryable(format!("{}/policies/**", keys.prefix()))
        .await
        .map_err(zerr)?;
    let workers_sub = session
        .liveliness()
        .declare_subscriber(keys.workers_any())
        .history(true)
        .await
        .map_err(zerr)?;
    tracing::info!(
        store = %config.store.display(),
        prefix = keys.prefix(),
        stall_timeout_s = config.limits.stall_timeout.as_secs_f64(),
        "coordinator ready"
    );

    let tasks = vec![
        critical(
            "experiments",
            serve(experiments_q, shared.clone(), handle_experiments),
        ),
        critical("health", serve(health_q, shared.clone(), handle_health)),
        critical("lease", serve(lease_q, shared.clone(), handle_lease)),
        critical("models", serve(models_q, shared.clone(), handle_models)),
        critical(
            "work/model",
            serve(work_model_q, shared.clone(), handle_work_model),
        ),
        critical(
            "policies",
            serve(policies_q, shared.clone(), handle_policies),
        ),
        critical("report", serve_reports(report_q, shared.clone())),
        critical("commit loop", commit_loop(rx, shared.clone())),
        critical(
            "worker watch",
            watch_workers(session.clone(), workers_sub, shared.clone()),
        ),
        critical(
            "publish loop",
            publish_loop(session.clone(), shared.clone()),
        ),
    ];
    Ok(Running {
        tasks,
        store,
        watchdog,
    })
}

/// Spawns one of the coordinator's tasks. A panic in it is a bug that may have left the state
/// half-changed, and a task that died would leave its queryable unanswered for ever, so the
/// process exits with status 70 instead: every acknowledged trial is on disk, and a restart (by
/// a supervisor, or by hand) recovers from the store.
fn critical(
    name: &'static str,
    task: impl std::future::Future<Output = ()> + Send + 'static,
) -> tokio::task::JoinHandle<()> {
    use futures::FutureExt;
    tokio::spawn(async move {
        if let Err(panic) = std::panic::AssertUnwindSafe(task).catch_unwind().await {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            fatal(&format!("the {name} task panicked ({what}), a bug"));
        }
    })
}

/// Fault injection for the tests: `PREHEND_INJECT_PANIC=<text>` makes the handlers panic on a
/// query whose key contains `<text>` (read once, not on every query).
fn injected_panic(key: &str) {
    static NEEDLE: std::sync::OnceLock<Option<String>> = std::sync::OnceLock::new();
    let needle = NEEDLE.get_or_init(|| {
        std::env::var("PREHEND_INJECT_PANIC")
            .ok()
            .filter(|n| !n.is_empty())
    });
    if let Some(needle) = needle
        && key.contains(needle.as_str())
    {
        panic!("injected panic on {key}");
    }
}

fn zerr(e: zenoh::Error) -> anyhow::Error {
    anyhow::anyhow!("zenoh: {e}")
}

type Handler = fn(&Shared, &Query) -> Result<(String, Vec<u8>), ErrorReply>;

async fn serve(
    q: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<Query>>,
    shared: Arc<Shared>,
    handler: Handler,
) {
    while let Ok(query) = q.recv_async().await {
        injected_panic(query.key_expr().as_str());
        let result = handler(&shared, &query);
        let flush_due = result.is_ok() && shared.lock().take_flush_due();
        if !flush_due {
            reply(&query, result).await;
            continue;
        }
        // What the handler wrote (a submission, an experiment's end) is durable before the
        // reply says so. The flush runs on a blocking thread with the state unlocked, and the
        // reply waits for it on a task of its own, so this queryable keeps answering.
        let shared = shared.clone();
        tokio::spawn(async move {
            let flushed = tokio::task::spawn_blocking(move || {
                let w = shared
                    .watchdog
                    .watch("flush", "of a submission or an experiment's end".into());
                w.stage("flush");
                shared.store.flush()
            })
            .await;
            let result = match flushed {
                Ok(Ok(())) => result,
                Ok(Err(e)) => Err(ErrorReply::new("internal", format!("flush failed: {e}"))),
                Err(e) => Err(ErrorReply::new(
                    "internal",
                    format!("flush task failed: {e}"),
                )),
            };
            reply(&query, result).await;
        });
    }
}

async fn reply(query: &Query, result: Result<(String, Vec<u8>), ErrorReply>) {
    let sent = match result {
        Ok((key, bytes)) => query.reply(key, bytes).await,
        Err(e) => {
            let e = capped(e);
            tracing::debug!(key = %query.key_expr(), "error reply: {}", e.message);
            query.reply_err(e.to_json()).await
        }
    };
    if let Err(e) = sent {
        tracing::warn!("cannot send a reply: {e}");
    }
}

/// Largest payload each queryable takes. A report carries whole episodes (an adaptation
/// episode's samples are about 230 kB), so it gets the most room.
const MAX_REQUEST: usize = 1 << 20;
const MAX_REPORT: usize = 64 << 20;

/// The query's payload, or a `bad_request` when it is larger than `limit` bytes.
fn payload(query: &Query, limit: usize) -> Result<Vec<u8>, ErrorReply> {
    let Some(p) = query.payload() else {
        return Ok(Vec::new());
    };
    if p.len() > limit {
        return Err(ErrorReply::bad_request(format!(
            "the request is {} bytes; {} takes at most {limit}",
            p.len(),
            query.key_expr()
        )));
    }
    Ok(p.to_bytes().into_owned())
}

/// Error replies quote at most this much (of a bad input, mostly).
const MAX_ERROR_MESSAGE: usize = 600;

fn capped(mut e: ErrorReply) -> ErrorReply {
    if e.message.len() > MAX_ERROR_MESSAGE {
        let mut cut = MAX_ERROR_MESSAGE;
        while !e.message.is_char_boundary(cut) {
            cut -= 1;
        }
        let total = e.message.len();
        e.message.truncate(cut);
        e.message.push_str(&format!("… ({total} bytes in all)"));
    }
    e
}

fn encoding(query: &Query) -> Result<Encoding, ErrorReply> {
    Encoding::from_parameters(query.parameters().as_str()).map_err(|e| ErrorReply::from(&e))
}

fn handle_experiments(shared: &Shared, query: &Query) -> Result<(String, Vec<u8>), ErrorReply> {
    // Replies go on the query's own key: a reply must intersect what was asked for.
    let key = query.key_expr().as_str().to_string();
    let enc = encoding(query)?;
    let segments = shared
        .keys
        .segments_after(&key, "experiments")
        .unwrap_or_default();
    let body = payload(query, MAX_REQUEST)?;
    let reply = match segments.as_slice() {
        [] if body.is_empty() => enc.encode(&shared.lock().list()),
        [] => {
            let spec = parse_submission(&body)?;
            enc.encode(&shared.lock().submit(spec)?)
        }
        [id] if id.contains('*') => enc.encode(&shared.lock().list()),
        [id] => enc.encode(&shared.lock().status(id)?),
        [id, "results"] => {
            let page = ResultsPage::from_parameters(query.parameters().as_str())
                .map_err(|e| ErrorReply::from(&e))?;
            let read = shared.lock().results_read(id, page)?;
            enc.encode(&read.read(&shared.store)?)
        }
        [id, "curves"] => enc.encode(&shared.lock().curves(id)?),
        [id, "report"] => enc.encode(&shared.lock().report(id)?),
        [id, "items", item] => enc.encode(&shared.lock().item(id, item)?),
        [id, "cancel"] => enc.encode(&shared.lock().cancel(id)?),
        _ => {
            return Err(ErrorReply::not_found(format!(
                "no such key: {key} (see docs/protocol.md)"
            )));
        }
    };
    Ok((key, reply))
}

fn handle_health(shared: &Shared, query: &Query) -> Result<(String, Vec<u8>), ErrorReply> {
    let enc = encoding(query)?;
    Ok((shared.keys.coordinator(), enc.encode(&shared.health())))
}

/// A submission is an experiment spec in JSON, or `{"builtin": "<name>"}`, or TOML text.
fn parse_submission(body: &[u8]) -> Result<ExperimentSpec, ErrorReply> {
    let text = std::str::from_utf8(body)
        .map_err(|_| ErrorReply::bad_request("submission is not UTF-8 text"))?;
    let trimmed = text.trim_start();
    if trimmed.starts_with('{') {
        if let Ok(value) = serde_json::from_str::<serde_json::Value>(text)
            && let Some(name) = value.get("builtin")
        {
            codec::check_json_version(&value).map_err(|e| ErrorReply::from(&e))?;
            let name = name.as_str().unwrap_or_default();
            return experiment::builtin(name).ok_or_else(|| {
                ErrorReply::not_found(format!(
                    "no built-in experiment '{}'; built-ins: {}",
                    experiment::excerpt(name),
                    experiment::builtin_names().join(", ")
                ))
            });
        }
        ExperimentSpec::from_json(body).map_err(|e| ErrorReply::from(&e))
    } else {
        ExperimentSpec::from_toml(text).map_err(|e| ErrorReply::from(&e))
    }
}

fn handle_lease(shared: &Shared, query: &Query) -> Result<(String, Vec<u8>), ErrorReply> {
    let req: LeaseRequest =
        codec::from_postcard(&payload(query, MAX_REQUEST)?).map_err(|e| ErrorReply::from(&e))?;
    if req.max == 0 || req.max > 65_536 {
        return Err(ErrorReply::bad_request(format!(
            "lease max = {} is out of range (1..=65536)",
            req.max
        )));
    }
    let reply = shared.lock().lease(&req.worker, req.max, Instant::now());
    Ok((shared.keys.lease(), codec::to_postcard(&reply)))
}

async fn serve_reports(
    q: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<Query>>,
    shared: Arc<Shared>,
) {
    while let Ok(query) = q.recv_async().await {
        let decoded = payload(&query, MAX_REPORT)
            .and_then(|p| codec::from_postcard(&p).map_err(|e| ErrorReply::from(&e)));
        let report: Report = match decoded {
            Ok(r) => r,
            Err(e) => {
                reply(&query, Err(e)).await;
                continue;
            }
        };
        let (accepted, triage) = shared
            .lock()
            .triage(&report.worker, report.lease, report.results);
        let (ack_tx, ack_rx) = oneshot::channel();
        let seq = shared.next_report.fetch_add(1, Ordering::Relaxed);
        shared.unacked().insert(seq, Instant::now());
        if shared
            .commits
            .send(PendingReport {
                count: accepted.len(),
                accepted,
                triage,
                ack: ack_tx,
            })
            .is_err()
        {
            shared.unacked().remove(&seq);
            reply(
                &query,
                Err(ErrorReply::new(
                    "unavailable",
                    "coordinator is shutting down",
                )),
            )
            .await;
            continue;
        }
        let key = shared.keys.report();
        let shared = shared.clone();
        // Each report waits for its group's flush on its own task, so reports keep flowing.
        tokio::spawn(async move {
            let result = match ack_rx.await {
                Ok(Ok(ack)) => Ok((key, codec::to_postcard(&ack))),
                Ok(Err(e)) => Err(e),
                Err(_) => Err(ErrorReply::new("unavailable", "commit was interrupted")),
            };
            shared.unacked().remove(&seq);
            reply(&query, result).await;
        });
    }
}

/// Group commit: every report waiting when a commit starts goes into one transaction and one
/// flush; acks go out only after the flush.
async fn commit_loop(mut rx: mpsc::UnboundedReceiver<PendingReport>, shared: Arc<Shared>) {
    let store = shared.lock().store.clone();
    // One job waits while one runs; a third holds the commits back, so that under full load
    // sled never holds more than a few checkpoints' worth of absorbed items.
    let (archive_tx, archive_rx) = mpsc::channel(1);
    // Aborted with this loop's task when the coordinator stops; a move cut short is finished
    // by the next one (`Store::archive` is idempotent).
    let _archiver = AbortOnDrop(tokio::spawn(archive_loop(
        archive_rx,
        store.clone(),
        shared.watchdog.clone(),
    )));
    while let Some(first) = rx.recv().await {
        let mut pending = vec![first];
        let mut size = pending[0].accepted.len();
        while size < MAX_GROUP {
            match rx.try_recv() {
                Ok(p) => {
                    size += p.accepted.len();
                    pending.push(p);
                }
                Err(_) => break,
            }
        }
        let group: Vec<Accepted> = pending
            .iter_mut()
            .flat_map(|p| std::mem::take(&mut p.accepted))
            .collect();
        let requests: Vec<_> = group.iter().map(|a| a.request.clone()).collect();
        let watch = shared.watchdog.watch(
            "commit group",
            format!("{} results from {} reports", group.len(), pending.len()),
        );
        // The commit and its flush, on a blocking thread: sled's blocking flush, never
        // `flush_async` (see `Store::flush`).
        let commit = {
            let store = store.clone();
            tokio::task::spawn_blocking(move || {
                watch.stage("commit");
                let outcomes = store
                    .commit(&requests)
                    .map_err(|e| format!("commit failed: {e}"))?;
                watch.stage("flush");
                store.flush().map_err(|e| format!("flush failed: {e}"))?;
                Ok::<_, String>((outcomes, watch))
            })
            .await
        };
        let (outcomes, watch) = match commit {
            Ok(Ok(o)) => o,
            Ok(Err(e)) => fatal(&e),
            Err(e) => fatal(&format!("commit task failed: {e}")),
        };
        watch.stage("apply");
        let (fresh, archive_due, flush_due) = {
            let mut state = shared.lock();
            let fresh = state.apply(&group, &outcomes);
            (fresh, state.take_archive_due(), state.take_flush_due())
        };
        // Hand each report its own counts, in the order its results were grouped.
        let mut offset = 0;
        for p in pending {
            let n = p.count;
            let mut ack = ReportAck {
                committed: 0,
                duplicates: p.triage.duplicates,
                released: p.triage.released,
                rejected: p.triage.rejected,
            };
            for (k, is_fresh) in fresh[offset..offset + n].iter().enumerate() {
                match outcomes[offset + k] {
                    prehend_store::CommitOutcome::UnknownItem => ack.rejected += 1,
                    _ if *is_fresh => ack.committed += 1,
                    _ => ack.duplicates += 1,
                }
            }
            offset += n;
            let _ = p.ack.send(Ok(ack));
        }
        if flush_due {
            // An experiment ended: its final record, durable now rather than with the next
            // group (the acks above needed only the group's own flush).
            watch.stage("flush the ends");
            let store = store.clone();
            let flushed = tokio::task::spawn_blocking(move || {
                let _watched = watch;
                store.flush()
            })
            .await;
            match flushed {
                Ok(Ok(())) => {}
                Ok(Err(e)) => fatal(&format!("flush failed: {e}")),
                Err(e) => fatal(&format!("flush task failed: {e}")),
            }
        } else {
            drop(watch);
        }
        for job in archive_due {
            let _ = archive_tx.send(job).await;
        }
    }
}

/// Moves what checkpoints made unnecessary at recovery out of sled, beside the commits, a
/// slice at a time: between slices it takes every job waiting (merged per experiment), so the
/// commit loop, which waits while a job is queued, waits at most one slice (a catch-up of
/// millions of items, after an upgrade say, never stalls commits for long).
async fn archive_loop(
    mut rx: mpsc::Receiver<ArchiveJob>,
    store: Arc<Store>,
    watchdog: Arc<Watchdog>,
) {
    const SLICE: u64 = 131_072;
    let mut due: BTreeMap<String, u64> = BTreeMap::new();
    let take = |job: ArchiveJob, due: &mut BTreeMap<String, u64>| {
        let below = due.entry(job.exp).or_default();
        *below = (*below).max(job.items_below);
    };
    loop {
        if due.is_empty() {
            match rx.recv().await {
                Some(job) => take(job, &mut due),
                None => return,
            }
        }
        while let Ok(job) = rx.try_recv() {
            take(job, &mut due);
        }
        let Some((exp, items_below)) = due.pop_first() else {
            continue;
        };
        let job = ArchiveJob { exp, items_below };
        let started = std::time::Instant::now();
        let watch = watchdog.watch(
            "archive move",
            format!("items of {} below {}", job.exp, job.items_below),
        );
        let moved = {
            let (store, job) = (store.clone(), job.clone());
            tokio::task::spawn_blocking(move || {
                watch.stage("move");
                let moved = job.run(&store, SLICE)?;
                // sled's deletes, made durable now rather than with the next commit.
                watch.stage("flush");
                if let Err(e) = store.flush() {
                    fatal(&format!("flush failed: {e}"));
                }
                Ok::<_, prehend_store::StoreError>(moved)
            })
            .await
        };
        match moved {
            Ok(Ok(moved)) => {
                tracing::debug!(
                    exp = %job.exp,
                    items = moved,
                    ms = started.elapsed().as_millis() as u64,
                    "archived"
                );
                if moved == SLICE {
                    take(job, &mut due); // more to move
                }
            }
            // The items stay in sled, where every read finds them; the next job retries.
            Ok(Err(e)) => tracing::error!(exp = %job.exp, "cannot archive: {e}"),
            Err(e) => tracing::error!(exp = %job.exp, "archive task failed: {e}"),
        }
    }
}

struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// The store is the source of truth: if it cannot commit or flush, acknowledging anything
/// would be a lie. Exit, and let a restart recover from what is on disk.
fn fatal(message: &str) -> ! {
    tracing::error!(
        "{message}; stopping the coordinator so that nothing unflushed is acknowledged"
    );
    eprintln!("prehend coordinator: {message}");
    std::process::exit(70)
}

async fn watch_workers(
    session: zenoh::Session,
    sub: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    shared: Arc<Shared>,
) {
    while let Ok(sample) = sub.recv_async().await {
        let key = sample.key_expr().as_str().to_string();
        let Some(name) = shared.keys.worker_of(&key).map(str::to_string) else {
            continue;
        };
        match sample.kind() {
            SampleKind::Put => {
                tracing::info!(worker = %name, "worker joined");
                shared.lock().workers.insert(name);
            }
            SampleKind::Delete => {
                // A worker that restarted under the same name may have joined before its old
                // process's token expired: its new leases are not the old process's to lose.
                // (The old process's leases then expire by their deadline.)
                if token_alive(&session, &key).await {
                    tracing::info!(
                        worker = %name,
                        "a worker process left, but another one under the same name is alive: its leases stay"
                    );
                    continue;
                }
                let n = shared.lock().worker_lost(&name);
                tracing::info!(worker = %name, reclaimed = n, "worker left");
            }
        }
    }
}

/// Whether some process still holds a liveliness token on exactly `key`. A token on an
/// overlapping wildcard key (`prehend/workers/*`) also answers the query; it does not count.
async fn token_alive(session: &zenoh::Session, key: &str) -> bool {
    let Ok(replies) = session
        .liveliness()
        .get(key)
        .timeout(Duration::from_secs(1))
        .await
    else {
        return false;
    };
    while let Ok(reply) = replies.recv_async().await {
        if reply.result().is_ok_and(|s| s.key_expr().as_str() == key) {
            return true;
        }
    }
    false
}

/// Progress events (on change, at most every 100 ms), lease deadlines, and stats (every second).
async fn publish_loop(session: zenoh::Session, shared: Arc<Shared>) {
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    let mut last_stats = Instant::now();
    let mut last_total = shared.lock().committed_total;
    loop {
        tick.tick().await;
        if let Some(failure) = shared.store.write_failure() {
            // Let the replies already on their way (the request that failed) go out.
            tokio::time::sleep(Duration::from_millis(500)).await;
            fatal(&format!(
                "the store cannot write ({failure}); restart the coordinator once the disk has space"
            ));
        }
        let (events, stats) = {
            let mut state = shared.lock();
            state.reclaim_expired(Instant::now());
            let events = state.take_progress();
            let stats = (last_stats.elapsed() >= Duration::from_secs(1)).then(|| {
                let dt = last_stats.elapsed().as_secs_f64();
                let s = Stats {
                    trials_per_s: (state.committed_total - last_total) as f64 / dt,
                    committed_total: state.committed_total,
                    queued: state.queued(),
                    leased: state.leased(),
                    workers: state.workers.iter().cloned().collect(),
                    oldest_unacked_report_s: None,
                };
                last_total = state.committed_total;
                last_stats = Instant::now();
                s
            });
            (events, stats)
        };
        for ev in events {
            let _ = session
                .put(shared.keys.progress(&ev.id), codec::to_json(&ev))
                .await;
        }
        if let Some(mut s) = stats {
            s.oldest_unacked_report_s = shared.unacked_summary(Instant::now()).1;
            let _ = session.put(shared.keys.stats(), codec::to_json(&s)).await;
        }
    }
}

fn handle_models(shared: &Shared, query: &Query) -> Result<(String, Vec<u8>), ErrorReply> {
    let key = query.key_expr().as_str().to_string();
    let enc = encoding(query)?;
    let mut state = shared.lock();
    match shared
        .keys
        .segments_after(&key, "models")
        .unwrap_or_default()
        .as_slice()
    {
        [id] => {
            let names = served(state.experiment(id)?, Endpoint::Model);
            Ok((key, enc.encode(&names)))
        }
        [id, path @ ..] if !path.is_empty() => {
            // A served name, optionally followed by a path within it (`gmm/<object>/<round>`).
            let model = &path.join("/");
            let exp = state.experiment(id)?;
            let names = served(exp, Endpoint::Model);
            let not_found = || {
                ErrorReply::not_found(format!(
                    "experiment '{id}' has no model '{}'; it has: [{}]",
                    experiment::excerpt(model),
                    names.join(", ")
                ))
            };
            if !names.iter().any(|n| n == path[0]) {
                return Err(not_found());
            }
            let (version, body) = exp.model(model).ok_or_else(not_found)?;
            let snap = ModelSnapshot {
                experiment: id.to_string(),
                model: model.to_string(),
                version,
                log_position: state.log_position(id),
                body,
            };
            Ok((key, enc.encode(&snap)))
        }
        _ => Err(ErrorReply::not_found(format!(
            "no such key: {key}; use <prefix>/models/<id>/<model>"
        ))),
    }
}

/// The names an experiment serves on one endpoint.
fn served(exp: &dyn Experiment, endpoint: Endpoint) -> Vec<String> {
    exp.served()
        .into_iter()
        .filter(|s| s.endpoint == endpoint)
        .map(|s| s.name.to_string())
        .collect()
}

/// A worker fetches one versioned snapshot a work item refers to (postcard). Read from the
/// store: no experiment state is needed, and a version never changes.
fn handle_work_model(shared: &Shared, query: &Query) -> Result<(String, Vec<u8>), ErrorReply> {
    let req: ModelRequest =
        codec::from_postcard(&payload(query, MAX_REQUEST)?).map_err(|e| ErrorReply::from(&e))?;
    let bytes = shared
        .store
        .model(&req.exp, &req.model.name, req.model.version)
        .map_err(|e| ErrorReply::new("internal", e.to_string()))?
        .ok_or_else(|| {
            ErrorReply::not_found(format!(
                "experiment '{}' has no model '{}' version {}",
                experiment::excerpt(&req.exp),
                experiment::excerpt(&req.model.name),
                req.model.version
            ))
        })?;
    Ok((
        shared.keys.work_model(),
        codec::to_postcard(&ModelBlob { bytes }),
    ))
}

fn handle_policies(shared: &Shared, query: &Query) -> Result<(String, Vec<u8>), ErrorReply> {
    let key = query.key_expr().as_str().to_string();
    let mut state = shared.lock();
    match shared
        .keys
        .segments_after(&key, "policies")
        .unwrap_or_default()
        .as_slice()
    {
        [id] => {
            let names = served(state.experiment(id)?, Endpoint::Policy);
            Ok((key, codec::to_json(&names)))
        }
        [id, policy] => {
            let exp = state.experiment(id)?;
            let names = served(exp, Endpoint::Policy);
            if !names.iter().any(|n| n == policy) {
                return Err(ErrorReply::not_found(format!(
                    "experiment '{id}' serves no policy '{}'; it serves: [{}]",
                    experiment::excerpt(policy),
                    names.join(", ")
                )));
            }
            let task = exp.policy_task(policy, payload(query, MAX_REQUEST)?)?;
            // Planning-heavy answers are computed without holding the state.
            drop(state);
            Ok((key, task()?))
        }
        _ => Err(ErrorReply::not_found(format!(
            "no such key: {key}; use <prefix>/policies/<id>/<policy>"
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_replies_quote_a_short_excerpt() {
        let long = format!("bad name 'é{}'", "x".repeat(10 << 20));
        let e = capped(ErrorReply::bad_request(long.clone()));
        assert!(
            e.message.len() < MAX_ERROR_MESSAGE + 64,
            "{}",
            e.message.len()
        );
        assert!(e.message.starts_with("bad name 'é"));
        assert!(
            e.message
                .ends_with(&format!("({} bytes in all)", long.len()))
        );
        let short = capped(ErrorReply::bad_request("no such key"));
        assert_eq!(short.message, "no such key");
    }
}
