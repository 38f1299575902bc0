//! The worker loop: lease a batch of trials from the coordinator, run them on `threads` OS
//! threads, and report the outcomes until they are acknowledged.
//!
//! Reports run in the background (at most two outstanding) while the next batch is leased and
//! run, so a worker is never idle waiting for a flush. On shutdown it stops starting trials,
//! reports what it ran and releases what it did not.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use prehend_protocol::codec;
use prehend_protocol::net::{self, NetError};
use prehend_protocol::work::{
    ItemResult, ItemStatus, LeaseReply, LeaseRequest, Report, ReportAck, WorkItem,
};
use prehend_protocol::{Keys, ProtocolError};
use tokio::sync::Semaphore;

#[derive(Debug, Clone)]
pub struct WorkerConfig {
    pub name: String,
    pub threads: usize,
    pub prefix: String,
    /// Target wall time of one leased batch; the batch size adapts to the trials' cost.
    pub batch_target: Duration,
    /// Upper bound on one lease's size.
    pub max_batch: u32,
    /// Sleep this long before each trial: fault-injection tests use it to make runs long
    /// enough to kill something mid-run.
    pub throttle: Duration,
}

impl WorkerConfig {
    pub fn new(name: String, threads: usize) -> Self {
        Self {
            name,
            threads: threads.max(1),
            prefix: prehend_protocol::keys::DEFAULT_PREFIX.into(),
            batch_target: Duration::from_millis(250),
            max_batch: 4096,
            throttle: Duration::ZERO,
        }
    }
}

const QUERY_TIMEOUT: Duration = Duration::from_secs(10);
/// How long a stopping worker keeps retrying unacknowledged reports.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(30);

/// Runs until `stop` is set, then drains: what was leased is either reported or released.
pub async fn run(
    config: WorkerConfig,
    session: zenoh::Session,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<()> {
    let keys = Keys::new(&config.prefix);
    let _token = session
        .liveliness()
        .declare_token(keys.worker(&config.name))
        .await
        .map_err(|e| anyhow::anyhow!("cannot declare the liveliness token: {e}"))?;
    tracing::info!(worker = %config.name, threads = config.threads, "worker started");

    let reports = Arc::new(Semaphore::new(2));
    let mut batch = (config.threads * 4) as u32;
    let mut idle = Duration::from_millis(20);
    let mut warned = false;
    while !stop.load(Ordering::SeqCst) {
        let lease = match lease(&session, &keys, &config.name, batch).await {
            Ok(l) => {
                warned = false;
                l
            }
            Err(e) => {
                // No coordinator (yet, or restarting): keep trying, say so once.
                if !warned {
                    tracing::warn!("{e}; retrying");
                    warned = true;
                }
                tokio::time::sleep(Duration::from_millis(250)).await;
                continue;
            }
        };
        if lease.items.is_empty() {
            tokio::time::sleep(idle).await;
            idle = (idle * 2).min(Duration::from_millis(200));
            continue;
        }
        idle = Duration::from_millis(20);
        let started = Instant::now();
        let n = lease.items.len();
        let results = run_batch(lease.items, config.threads, config.throttle, stop.clone()).await?;
        batch = next_batch_size(&config, n, started.elapsed());

        let permit = reports.clone().acquire_owned().await?;
        let report = Report {
            worker: config.name.clone(),
            lease: lease.lease,
            results,
        };
        let (session, keys) = (session.clone(), keys.clone());
        tokio::spawn(async move {
            report_until_acked(&session, &keys, &report).await;
            drop(permit);
        });
    }
    // Wait for outstanding reports before the token goes away, but not for ever: with no
    // coordinator to ack them, the coordinator that comes back reclaims those items anyway.
    if tokio::time::timeout(SHUTDOWN_GRACE, reports.acquire_many(2))
        .await
        .is_err()
    {
        tracing::warn!(worker = %config.name, "reports still unacknowledged after {SHUTDOWN_GRACE:?}; their items will be re-run");
    }
    tracing::info!(worker = %config.name, "worker stopped");
    Ok(())
}

fn next_batch_size(config: &WorkerConfig, n: usize, took: Duration) -> u32 {
    let per_item = took.as_secs_f64() / n as f64;
    let want = if per_item > 0.0 {
        config.batch_target.as_secs_f64() / per_item
    } else {
        f64::INFINITY
    };
    want.clamp(config.threads as f64, config.max_batch as f64) as u32
}

async fn lease(
    session: &zenoh::Session,
    keys: &Keys,
    worker: &str,
    max: u32,
) -> Result<LeaseReply, NetError> {
    let req = LeaseRequest {
        worker: worker.to_string(),
        max,
    };
    let bytes = net::query(
        session,
        &keys.lease(),
        Some(codec::to_postcard(&req)),
        QUERY_TIMEOUT,
    )
    .await?;
    codec::from_postcard(&bytes).map_err(|e: ProtocolError| NetError::Zenoh(e.to_string()))
}

/// Retries with backoff until the coordinator acknowledges (it only does so after flushing).
async fn report_until_acked(session: &zenoh::Session, keys: &Keys, report: &Report) -> ReportAck {
    let payload = codec::to_postcard(report);
    let mut backoff = Duration::from_millis(50);
    loop {
        match net::query(
            session,
            &keys.report(),
            Some(payload.clone()),
            QUERY_TIMEOUT,
        )
        .await
        {
            Ok(bytes) => match codec::from_postcard::<ReportAck>(&bytes) {
                Ok(ack) => {
                    tracing::debug!(lease = report.lease, ?ack, "report acknowledged");
                    return ack;
                }
                Err(e) => tracing::warn!("undecodable report ack: {e}; retrying"),
            },
            Err(e) => tracing::warn!(
                lease = report.lease,
                "report not acknowledged: {e}; retrying"
            ),
        }
        tokio::time::sleep(backoff).await;
        backoff = (backoff * 2).min(Duration::from_secs(1));
    }
}

/// Runs a batch on `threads` OS threads (trials are CPU-bound and must stay off the runtime).
async fn run_batch(
    items: Vec<WorkItem>,
    threads: usize,
    throttle: Duration,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<Vec<ItemResult>> {
    Ok(tokio::task::spawn_blocking(move || run_items(&items, threads, throttle, &stop)).await?)
}

pub fn run_items(
    items: &[WorkItem],
    threads: usize,
    throttle: Duration,
    stop: &AtomicBool,
) -> Vec<ItemResult> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let run_share = || {
        let mut out = Vec::new();
        loop {
            let k = next.fetch_add(1, Ordering::Relaxed);
            let Some(item) = items.get(k) else { break };
            if !throttle.is_zero() {
                std::thread::sleep(throttle);
            }
            let status = if stop.load(Ordering::SeqCst) {
                ItemStatus::Released
            } else {
                run_one(item)
            };
            out.push((
                k,
                ItemResult {
                    exp: item.exp.clone(),
                    item: item.item,
                    attempt: item.attempt,
                    result: status,
                },
            ));
        }
        out
    };
    let mut results: Vec<(usize, ItemResult)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads.min(items.len()))
            .map(|_| scope.spawn(run_share))
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_default())
            .collect()
    });
    results.sort_by_key(|(k, _)| *k);
    results.into_iter().map(|(_, r)| r).collect()
}

fn run_one(item: &WorkItem) -> ItemStatus {
    // A panicking trial (a simulator bug) is reported as failed rather than killing the worker.
    match std::panic::catch_unwind(|| prehend_sim::run_trial(&item.spec)) {
        Ok(Ok(outcome)) => ItemStatus::Done(outcome),
        Ok(Err(e)) => ItemStatus::Failed(e.to_string()),
        Err(_) => ItemStatus::Failed(format!("trial panicked ({})", item.spec.kind())),
    }
}
