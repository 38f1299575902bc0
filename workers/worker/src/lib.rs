//! The worker loop: lease a batch of trials from the coordinator, run them on `threads` OS
//! threads, and report the outcomes until they are acknowledged.
//!
//! Reports run in the background (at most two outstanding) while the next batch is leased and
//! run, so a worker is never idle waiting for a flush. On shutdown it stops starting trials,
//! reports what it ran and releases what it did not.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use prehend_protocol::codec;
use prehend_protocol::net::{self, NetError};
use prehend_protocol::trial::{TrialOutcome, TrialSpec};
use prehend_protocol::work::{
    ItemResult, ItemStatus, LeaseReply, LeaseRequest, ModelBlob, ModelRef, ModelRequest, Report,
    ReportAck, WorkItem,
};
use prehend_protocol::{Keys, ProtocolError};
use prehend_sim::Models;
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
/// The longest wait between two lease attempts while no coordinator answers.
pub const MAX_RETRY_GAP: Duration = Duration::from_secs(5);

/// Sleeps `d`, waking early when `stop` is set.
async fn sleep_unless_stopped(d: Duration, stop: &AtomicBool) {
    let end = Instant::now() + d;
    while !stop.load(Ordering::SeqCst) && Instant::now() < end {
        tokio::time::sleep(Duration::from_millis(50).min(end - Instant::now())).await;
    }
}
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
    let mut cache = ModelCache::default();
    let mut batch = (config.threads * 4) as u32;
    let mut idle = Duration::from_millis(20);
    let mut away = Duration::ZERO;
    while !stop.load(Ordering::SeqCst) {
        let lease = match lease(&session, &keys, &config.name, batch).await {
            Ok(l) => {
                away = Duration::ZERO;
                l
            }
            Err(e) => {
                // No coordinator (yet, or restarting): keep trying quietly, say so once, and
                // back off to one attempt every few seconds.
                cache.clear();
                if away.is_zero() {
                    tracing::warn!("{e}; retrying");
                }
                away = (away * 2).clamp(Duration::from_millis(250), MAX_RETRY_GAP);
                sleep_unless_stopped(away, &stop).await;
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
        let fetched = cache.fetch_for(&session, &keys, lease.items, &stop).await;
        let mut results = fetched.released;
        results.extend(
            run_batch(
                fetched.items,
                fetched.models,
                config.threads,
                config.throttle,
                stop.clone(),
            )
            .await?,
        );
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

/// The models of one experiment, by reference.
pub type ModelMap = HashMap<ModelRef, Arc<Vec<u8>>>;

/// Model snapshots fetched from the coordinator, by experiment. A version never changes, so an
/// entry stays valid; the cache forgets the oldest entries past a size bound.
#[derive(Default)]
struct ModelCache {
    models: HashMap<String, ModelMap>,
    order: std::collections::VecDeque<(String, ModelRef)>,
    bytes: usize,
}

/// Upper bounds on the cache.
const CACHE_BYTES: usize = 512 << 20;
const CACHE_ENTRIES: usize = 4096;

/// What one batch runs with: the items ready to run, the models they need (held here, so the
/// cache may forget them meanwhile), and the items released because a model could not be had.
struct Fetched {
    items: Vec<WorkItem>,
    models: Arc<HashMap<String, ModelMap>>,
    released: Vec<ItemResult>,
}

impl ModelCache {
    /// Fetches every model the items need that is not cached yet. Items whose models cannot
    /// be had now are released (back to the queue) rather than failed; a model that failed
    /// once is not asked for again in this batch, and a stopping worker asks for none.
    async fn fetch_for(
        &mut self,
        session: &zenoh::Session,
        keys: &Keys,
        items: Vec<WorkItem>,
        stop: &AtomicBool,
    ) -> Fetched {
        let mut ready = Vec::with_capacity(items.len());
        let mut released = Vec::new();
        let mut models: HashMap<String, ModelMap> = HashMap::new();
        let mut failed: std::collections::HashSet<(String, ModelRef)> = Default::default();
        for item in items {
            let mut ok = true;
            for r in item.spec.model_refs() {
                let key = (item.exp.clone(), r.clone());
                let cached = self.models.get(&item.exp).and_then(|m| m.get(r)).cloned();
                let bytes = match cached {
                    Some(b) => b,
                    None if failed.contains(&key) || stop.load(Ordering::SeqCst) => {
                        ok = false;
                        break;
                    }
                    None => match fetch_model(session, keys, &item.exp, r).await {
                        Ok(bytes) => self.insert(&item.exp, r.clone(), bytes),
                        Err(e) => {
                            tracing::warn!(exp = %item.exp, model = %r.name, version = r.version, "cannot fetch a model: {e}; releasing the items that need it");
                            failed.insert(key);
                            ok = false;
                            break;
                        }
                    },
                };
                models
                    .entry(item.exp.clone())
                    .or_default()
                    .insert(r.clone(), bytes);
            }
            if ok {
                ready.push(item);
            } else {
                released.push(ItemResult {
                    exp: item.exp,
                    item: item.item,
                    attempt: item.attempt,
                    result: ItemStatus::Released,
                });
            }
        }
        Fetched {
            items: ready,
            models: Arc::new(models),
            released,
        }
    }

    /// Caches a fetched model; returns it.
    fn insert(&mut self, exp: &str, r: ModelRef, bytes: Vec<u8>) -> Arc<Vec<u8>> {
        let bytes = Arc::new(bytes);
        self.bytes += bytes.len();
        self.order.push_back((exp.to_string(), r.clone()));
        self.models
            .entry(exp.to_string())
            .or_default()
            .insert(r, bytes.clone());
        while (self.bytes > CACHE_BYTES || self.order.len() > CACHE_ENTRIES) && self.order.len() > 1
        {
            let Some((e, old)) = self.order.pop_front() else {
                break;
            };
            if let Some(m) = self.models.get_mut(&e)
                && let Some(b) = m.remove(&old)
            {
                self.bytes -= b.len();
            }
        }
        bytes
    }

    /// Forgets everything: after losing the coordinator, the one that answers next may serve
    /// another store, where the same experiment id names another experiment.
    fn clear(&mut self) {
        *self = Self::default();
    }
}

async fn fetch_model(
    session: &zenoh::Session,
    keys: &Keys,
    exp: &str,
    model: &ModelRef,
) -> Result<Vec<u8>, NetError> {
    let req = ModelRequest {
        exp: exp.to_string(),
        model: model.clone(),
    };
    let bytes = net::query(
        session,
        &keys.work_model(),
        Some(codec::to_postcard(&req)),
        QUERY_TIMEOUT,
    )
    .await?;
    let blob: ModelBlob =
        codec::from_postcard(&bytes).map_err(|e: ProtocolError| NetError::Zenoh(e.to_string()))?;
    Ok(blob.bytes)
}

/// Runs a batch on `threads` OS threads (trials are CPU-bound and must stay off the runtime).
async fn run_batch(
    items: Vec<WorkItem>,
    models: Arc<HashMap<String, ModelMap>>,
    threads: usize,
    throttle: Duration,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<Vec<ItemResult>> {
    Ok(
        tokio::task::spawn_blocking(move || run_items(&items, &models, threads, throttle, &stop))
            .await?,
    )
}

pub fn run_items(
    items: &[WorkItem],
    models: &HashMap<String, ModelMap>,
    threads: usize,
    throttle: Duration,
    stop: &AtomicBool,
) -> Vec<ItemResult> {
    let none = ModelMap::new();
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
                run_one(item, models.get(&item.exp).unwrap_or(&none))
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

fn run_one(item: &WorkItem, models: &ModelMap) -> ItemStatus {
    // A panicking trial (a simulator bug) is reported as failed rather than killing the worker.
    match std::panic::catch_unwind(|| run_item(&item.spec, models)) {
        Ok(Ok(outcome)) => ItemStatus::Done(outcome),
        Ok(Err(e)) => ItemStatus::Failed(e),
        Err(_) => ItemStatus::Failed(format!("trial panicked ({})", item.spec.kind())),
    }
}

/// Runs one work item: a fit job with `services/learn`, anything else in the simulation.
pub fn run_item(spec: &TrialSpec, models: &dyn Models) -> Result<TrialOutcome, String> {
    match spec {
        TrialSpec::Fit(fit) => {
            let data = fit.data();
            let bytes = models.get(data).ok_or_else(|| {
                format!(
                    "fit: data set '{}' version {} is not available",
                    data.name, data.version
                )
            })?;
            prehend_learn::fit_job::run_fit(fit, bytes).map_err(|e| format!("fit: {e}"))
        }
        _ => prehend_sim::run_trial(spec, models).map_err(|e| e.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prehend_protocol::fit::{Dataset, GmmFitOutcome, GmmFitSpec};

    fn config(threads: usize) -> WorkerConfig {
        WorkerConfig::new("t".into(), threads)
    }

    fn null_item(item: u64) -> WorkItem {
        WorkItem {
            exp: "e".into(),
            item,
            attempt: 1,
            spec: TrialSpec::Null,
        }
    }

    fn model(name: &str, version: u64) -> ModelRef {
        ModelRef {
            name: name.into(),
            version,
        }
    }

    #[test]
    fn a_batch_is_sized_to_the_target_time_within_threads_and_the_bound() {
        let c = config(2);
        // 10 ms an item and a 250 ms target: 25 items.
        assert_eq!(next_batch_size(&c, 10, Duration::from_millis(100)), 25);
        // Slow items: never fewer than one per thread.
        assert_eq!(next_batch_size(&c, 2, Duration::from_secs(4)), 2);
        // Fast items, or a batch that took no measurable time: the bound.
        assert_eq!(next_batch_size(&c, 100, Duration::from_nanos(100)), 4096);
        assert_eq!(next_batch_size(&c, 100, Duration::ZERO), 4096);
    }

    #[test]
    fn the_cache_forgets_its_oldest_entries_past_its_bounds() {
        let mut cache = ModelCache::default();
        for v in 0..CACHE_ENTRIES as u64 + 3 {
            cache.insert("e", model("m", v), vec![0; 8]);
        }
        assert_eq!(cache.order.len(), CACHE_ENTRIES);
        assert_eq!(cache.bytes, CACHE_ENTRIES * 8);
        let m = &cache.models["e"];
        assert!(!m.contains_key(&model("m", 2)), "the oldest are gone");
        assert!(m.contains_key(&model("m", 3)));
        assert!(m.contains_key(&model("m", CACHE_ENTRIES as u64 + 2)));

        // By bytes: a model larger than the bound evicts the rest but is kept itself, so the
        // batch that needs it can run.
        cache.insert("f", model("big", 1), vec![0; CACHE_BYTES + 1]);
        assert_eq!(cache.order.len(), 1);
        assert_eq!(cache.bytes, CACHE_BYTES + 1);
        assert!(cache.models["f"].contains_key(&model("big", 1)));
        assert!(cache.models["e"].is_empty());

        cache.clear();
        assert_eq!((cache.order.len(), cache.bytes), (0, 0));
        assert!(cache.models.is_empty());
    }

    #[test]
    fn items_run_on_every_thread_come_back_in_lease_order() {
        let items: Vec<WorkItem> = (0..50).map(null_item).collect();
        let stop = AtomicBool::new(false);
        let out = run_items(&items, &HashMap::new(), 3, Duration::ZERO, &stop);
        assert_eq!(out.len(), 50);
        for (k, r) in out.iter().enumerate() {
            assert_eq!(r.item, k as u64);
            assert!(
                matches!(r.result, ItemStatus::Done(TrialOutcome::Null)),
                "{r:?}"
            );
        }
    }

    #[test]
    fn a_stopping_worker_releases_what_it_has_not_run() {
        let items: Vec<WorkItem> = (0..5).map(null_item).collect();
        let stop = AtomicBool::new(true);
        let out = run_items(&items, &HashMap::new(), 2, Duration::ZERO, &stop);
        assert!(
            out.iter().all(|r| matches!(r.result, ItemStatus::Released)),
            "{out:?}"
        );
    }

    fn gmm_fit(data: ModelRef) -> TrialSpec {
        GmmFitSpec {
            data,
            k: 1,
            restart: 0,
            seed: 7,
            max_iter: 100,
            tol: 1e-9,
            reg_covar: 1e-6,
        }
        .into()
    }

    #[test]
    fn a_fit_item_runs_on_its_data_set_and_fails_clearly_without_it() {
        // One component on 1-D data: the maximum-likelihood mean and variance in closed form.
        let values = vec![1.0, 2.0, 4.0, 7.0];
        let bytes = codec::to_postcard(&Dataset {
            dim: 1,
            values: values.clone(),
        });
        let data = model("data", 1);
        let mut models = ModelMap::new();
        models.insert(data.clone(), Arc::new(bytes));
        let outcome = run_item(&gmm_fit(data.clone()), &models).expect("the fit runs");
        let fit = outcome
            .view::<GmmFitOutcome>()
            .expect("a GMM fit's outcome");
        let mean = values.iter().sum::<f64>() / 4.0;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 4.0;
        assert!((fit.means[0][0] - mean).abs() < 1e-12, "{fit:?}");
        assert!((fit.weights[0] - 1.0).abs() < 1e-12);
        let ll = -0.5 * 4.0 * ((2.0 * std::f64::consts::PI * (var + 1e-6)).ln())
            - 0.5 * values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (var + 1e-6);
        assert!(
            (fit.log_likelihood - ll).abs() < 1e-9,
            "{} vs {ll}",
            fit.log_likelihood
        );

        let missing = run_item(&gmm_fit(model("data", 2)), &models).unwrap_err();
        assert!(
            missing.contains("data set 'data' version 2 is not available"),
            "{missing}"
        );
        models.insert(model("junk", 1), Arc::new(vec![0xff; 3]));
        let junk = run_item(&gmm_fit(model("junk", 1)), &models).unwrap_err();
        assert!(junk.starts_with("fit: undecodable data set"), "{junk}");
    }
}
