//! The store watchdog: a commit group, a flush or an archive move that runs longer than its
//! bound stops the coordinator (status 70) with the stage it was stuck in and the timings of
//! the stages before it. Nothing is lost that way: a report is acknowledged only after its
//! flush, so a worker retries whatever was in the stuck group, and a restart (a supervisor's,
//! or `prehend up`'s) recovers from the store. What is running now is also served, so that
//! `prehend status` shows a stall before the watchdog fires.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use prehend_protocol::public::Busy;

/// What a coordinator's store work may take before the watchdog stops it.
pub const DEFAULT_STALL_TIMEOUT: Duration = Duration::from_secs(30);

pub struct Watchdog {
    bound: Duration,
    next: AtomicU64,
    running: Mutex<BTreeMap<u64, Running>>,
    /// `PREHEND_INJECT_STALL`, read once (tests).
    stall: Option<InjectedStall>,
}

struct Running {
    task: &'static str,
    detail: String,
    started: Instant,
    stage: &'static str,
    stage_started: Instant,
    /// The stages this run finished, with how long each took.
    done: Vec<(&'static str, Duration)>,
}

/// One watched run of a task (a commit group, an archive move, a flush), from `watch` until it
/// is dropped. Send it along to the thread that does the work.
pub struct Watched {
    dog: Arc<Watchdog>,
    id: u64,
}

impl Watchdog {
    pub fn new(bound: Duration) -> Arc<Self> {
        Arc::new(Self {
            bound,
            next: AtomicU64::new(0),
            running: Mutex::new(BTreeMap::new()),
            stall: InjectedStall::from_env(),
        })
    }

    pub fn bound(&self) -> Duration {
        self.bound
    }

    /// Starts watching a run of `task`, in its first stage.
    pub fn watch(self: &Arc<Self>, task: &'static str, detail: String) -> Watched {
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        let now = Instant::now();
        self.lock().insert(
            id,
            Running {
                task,
                detail,
                started: now,
                stage: "start",
                stage_started: now,
                done: Vec::new(),
            },
        );
        Watched {
            dog: self.clone(),
            id,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, BTreeMap<u64, Running>> {
        self.running.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// What is running now, the longest-running first.
    pub fn busy(&self, now: Instant) -> Vec<Busy> {
        let mut out: Vec<Busy> = self
            .lock()
            .values()
            .map(|r| Busy {
                task: r.task.to_string(),
                stage: r.stage.to_string(),
                detail: r.detail.clone(),
                elapsed_s: now.saturating_duration_since(r.started).as_secs_f64(),
            })
            .collect();
        out.sort_by(|a, b| b.elapsed_s.total_cmp(&a.elapsed_s));
        out
    }

    /// A description of the longest run over the bound, if any.
    pub fn overdue(&self, now: Instant) -> Option<String> {
        let running = self.lock();
        let r = running
            .values()
            .filter(|r| now.saturating_duration_since(r.started) > self.bound)
            .max_by_key(|r| now.saturating_duration_since(r.started))?;
        let ms = |d: Duration| format!("{:.0} ms", d.as_secs_f64() * 1e3);
        let before: Vec<String> = r
            .done
            .iter()
            .map(|(stage, d)| format!("{stage} {}", ms(*d)))
            .collect();
        Some(format!(
            "the {} ({}) has run for {:.1} s, over the watchdog's bound of {:.1} s: stuck in \
             stage '{}' for {:.1} s{}",
            r.task,
            r.detail,
            now.saturating_duration_since(r.started).as_secs_f64(),
            self.bound.as_secs_f64(),
            r.stage,
            now.saturating_duration_since(r.stage_started).as_secs_f64(),
            if before.is_empty() {
                String::new()
            } else {
                format!(" (before it: {})", before.join(", "))
            }
        ))
    }

    /// Checks the running tasks on an OS thread of its own (it must see a stall whatever the
    /// async runtime is doing) and calls `fire` with the description of the first one over
    /// the bound.
    pub fn spawn_monitor(self: &Arc<Self>, fire: fn(&str) -> !) {
        let dog = self.clone();
        let every = (self.bound / 10).clamp(Duration::from_millis(50), Duration::from_secs(1));
        let spawned = std::thread::Builder::new()
            .name("prehend-watchdog".into())
            .spawn(move || {
                loop {
                    std::thread::sleep(every);
                    if let Some(what) = dog.overdue(Instant::now()) {
                        fire(&what);
                    }
                }
            });
        if let Err(e) = spawned {
            tracing::error!("cannot start the store watchdog thread: {e}");
        }
    }
}

impl Watched {
    /// Ends the current stage (its time is kept for the report) and begins `stage`.
    pub fn stage(&self, stage: &'static str) {
        let task = {
            let mut running = self.dog.lock();
            let Some(r) = running.get_mut(&self.id) else {
                return;
            };
            let now = Instant::now();
            if r.stage != "start" {
                r.done.push((r.stage, now - r.stage_started));
            }
            r.stage = stage;
            r.stage_started = now;
            r.task
        };
        if let Some(stall) = &self.dog.stall {
            stall.maybe_block(task, stage);
        }
    }
}

impl Drop for Watched {
    fn drop(&mut self) {
        self.dog.lock().remove(&self.id);
    }
}

/// Fault injection for the tests: `PREHEND_INJECT_STALL=<task>/<stage>:<n>:<marker file>` makes
/// the n-th time `<task>` enters `<stage>` block for ever, once: the marker file records that
/// it happened, so a coordinator restarted with the same environment runs on.
struct InjectedStall {
    task: String,
    stage: String,
    nth: u64,
    marker: std::path::PathBuf,
    seen: AtomicU64,
}

impl InjectedStall {
    fn from_env() -> Option<Self> {
        let spec = std::env::var("PREHEND_INJECT_STALL").ok()?;
        let mut parts = spec.splitn(3, ':');
        let (what, nth, marker) = (parts.next()?, parts.next()?, parts.next()?);
        let (task, stage) = what.split_once('/')?;
        Some(Self {
            task: task.to_string(),
            stage: stage.to_string(),
            nth: nth.parse().ok()?,
            marker: marker.into(),
            seen: AtomicU64::new(0),
        })
    }

    fn maybe_block(&self, task: &str, stage: &str) {
        if task != self.task || stage != self.stage {
            return;
        }
        let n = self.seen.fetch_add(1, Ordering::Relaxed) + 1;
        if n != self.nth || self.marker.exists() {
            return;
        }
        let _ = std::fs::write(&self.marker, b"stalled\n");
        tracing::warn!(task, stage, "injected stall: blocking for ever");
        loop {
            std::thread::sleep(Duration::from_secs(3600));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_over_the_bound_is_named_with_its_stage_and_the_stages_before() {
        // A long bound and made-up instants: nothing here depends on how fast the machine is.
        let dog = Watchdog::new(Duration::from_secs(10));
        let w = dog.watch("commit group", "3 results from 1 report".into());
        w.stage("commit");
        std::thread::sleep(Duration::from_millis(20));
        w.stage("flush");
        let t0 = Instant::now();
        assert_eq!(dog.overdue(t0), None, "within the bound");
        let busy = dog.busy(t0);
        assert_eq!(busy.len(), 1);
        assert_eq!(
            (busy[0].task.as_str(), busy[0].stage.as_str()),
            ("commit group", "flush")
        );
        let late = t0 + Duration::from_secs(11);
        let what = dog.overdue(late).expect("over the bound");
        assert!(
            what.contains("commit group (3 results from 1 report)"),
            "{what}"
        );
        assert!(what.contains("stuck in stage 'flush'"), "{what}");
        assert!(what.contains("(before it: commit "), "{what}");
        drop(w);
        assert_eq!(dog.overdue(late), None, "a finished run is forgotten");
        assert!(dog.busy(late).is_empty());
    }

    #[test]
    fn the_longest_overdue_run_is_reported() {
        let dog = Watchdog::new(Duration::from_secs(10));
        let a = dog.watch("archive move", "a".into());
        a.stage("move");
        std::thread::sleep(Duration::from_millis(30));
        let b = dog.watch("flush", "b".into());
        b.stage("flush");
        let what = dog
            .overdue(Instant::now() + Duration::from_secs(11))
            .unwrap();
        assert!(what.starts_with("the archive move (a)"), "{what}");
    }
}
