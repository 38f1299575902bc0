//! The coordinator's in-memory state: experiments, their items, the work queue and the leases.
//! No networking here; `server` drives it. Every change that must survive a crash goes to the
//! store before it is acknowledged.

use std::collections::{BTreeMap, BTreeSet, HashMap, VecDeque};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use prehend_protocol::ErrorReply;
use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::public::{
    CurvePoint, ExperimentState, ItemDetail, ItemView, ProgressEvent, ResultsPage, Status,
};
use prehend_protocol::trial::{TrialOutcome, TrialSpec};
use prehend_protocol::work::{ItemResult, ItemStatus, LeaseReply, WorkItem};
use prehend_store::{
    CommitOutcome, CommitRequest, ExperimentRecord, ItemRecord, ItemState, Store, StoreError,
    Summary,
};

use crate::experiments::{self, Committed, Effects, Experiment, Plan, PlanCtx};
use crate::watchdog::Watchdog;

mod checkpoint;
pub use checkpoint::ArchiveJob;
mod curves;
mod recover;

use curves::Curves;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SlotState {
    Queued,
    Leased(u64),
    Done,
    Failed,
}

impl From<ItemState> for SlotState {
    /// An item's state as the store has it (a leased item is pending there).
    fn from(state: ItemState) -> Self {
        match state {
            ItemState::Pending => SlotState::Queued,
            ItemState::Done { .. } => SlotState::Done,
            ItemState::Failed { .. } => SlotState::Failed,
        }
    }
}

struct Slot {
    phase: u32,
    spec: TrialSpec,
    state: SlotState,
    attempts: u32,
    /// The absorption stream ([`Experiment::stream`]).
    stream: u32,
}

pub struct ExpRuntime {
    pub rec: ExperimentRecord,
    exp: Box<dyn Experiment>,
    /// Planned items not absorbed yet. An item leaves when it is absorbed: its outcome is in
    /// the trial log and its spec in the store, so memory holds only the work in flight.
    slots: BTreeMap<u64, Slot>,
    /// The number the next planned item gets (= items planned so far).
    next_item: u64,
    queue: VecDeque<u64>,
    pub done: u64,
    pub failed: u64,
    /// Next trial-log position (= outcomes committed so far).
    pub log_position: u64,
    /// Outcomes absorbed so far.
    absorbed: u64,
    /// Per absorption stream, its planned items not absorbed yet, in item order.
    unabsorbed: BTreeMap<u32, VecDeque<u64>>,
    /// Committed outcomes waiting for an earlier item of their stream to be absorbed first,
    /// with their log positions (a checkpoint replays from the lowest).
    held: BTreeMap<u64, (u64, Result<TrialOutcome, String>)>,
    started: Option<Instant>,
    /// Points not yet published.
    points: Vec<CurvePoint>,
    /// The curve history (rebuilt by replay, bounded per series), for late-joining dashboards.
    curves: Curves,
    /// Something a dashboard would plot changed since the last progress event.
    pub dirty: bool,
    /// Outcomes absorbed since the last checkpoint was written.
    since_checkpoint: u64,
    /// What the last checkpoint lets leave sled, until the server takes it.
    archive_due: Option<ArchiveJob>,
    /// A finished experiment recovered without its log replayed: its status comes from the
    /// record's summary, and [`State::wake`] replays it when its learned state is asked for.
    asleep: bool,
}

impl ExpRuntime {
    /// The next item of `stream` to absorb, when its outcome is here.
    fn next_ready(&self, stream: u32) -> Option<u64> {
        let &i = self.unabsorbed.get(&stream)?.front()?;
        self.held.contains_key(&i).then_some(i)
    }

    /// A planned item: its slot, and its place in its absorption stream.
    /// Items are added in item order.
    fn add_slot(
        &mut self,
        item: u64,
        phase: u32,
        spec: TrialSpec,
        state: SlotState,
        attempts: u32,
    ) {
        let stream = self.exp.stream(phase, &spec);
        // Every item waits here until absorbed, committed ones too: at recovery the replay
        // of the log absorbs them.
        self.unabsorbed.entry(stream).or_default().push_back(item);
        self.slots.insert(
            item,
            Slot {
                phase,
                spec,
                state,
                attempts,
                stream,
            },
        );
        self.next_item = self.next_item.max(item + 1);
    }

    /// Whether `item` was planned and has been absorbed (so it is committed).
    fn absorbed_item(&self, item: u64) -> bool {
        item < self.next_item && !self.slots.contains_key(&item)
    }

    /// Absorbs a committed outcome in item order within its stream: it waits until every
    /// earlier item of the stream has been absorbed, so the experiment's state never depends
    /// on commit timing. Returns what the kind produced (curve points, snapshots to store).
    fn absorb_in_order(
        &mut self,
        item: u64,
        seq: u64,
        result: Result<TrialOutcome, String>,
    ) -> Effects {
        let mut fx = Effects::default();
        let Some(stream) = self.slots.get(&item).map(|s| s.stream) else {
            return fx;
        };
        self.held.insert(item, (seq, result));
        while let Some(i) = self.next_ready(stream) {
            let (Some((_, result)), Some(queue)) =
                (self.held.remove(&i), self.unabsorbed.get_mut(&stream))
            else {
                break;
            };
            queue.pop_front();
            let Some(slot) = self.slots.remove(&i) else {
                break;
            };
            self.exp.absorb(
                &Committed {
                    item: i,
                    phase: slot.phase,
                    spec: &slot.spec,
                    result: &result,
                },
                &mut fx,
            );
            self.absorbed += 1;
            self.since_checkpoint += 1;
        }
        self.curves.extend(&fx.points);
        fx
    }

    /// An experiment with nothing queued or absorbed yet.
    fn new(rec: ExperimentRecord, exp: Box<dyn Experiment>) -> Self {
        Self {
            rec,
            exp,
            slots: BTreeMap::new(),
            next_item: 0,
            queue: VecDeque::new(),
            done: 0,
            failed: 0,
            log_position: 0,
            absorbed: 0,
            unabsorbed: BTreeMap::new(),
            held: BTreeMap::new(),
            started: None,
            points: Vec::new(),
            curves: Curves::default(),
            dirty: true,
            since_checkpoint: 0,
            archive_due: None,
            asleep: false,
        }
    }

    /// A finished experiment as its summary has it, with nothing replayed.
    fn asleep(rec: ExperimentRecord, exp: Box<dyn Experiment>, summary: &Summary) -> Self {
        let mut rt = Self::new(rec, exp);
        rt.done = summary.done;
        rt.failed = summary.failed;
        rt.next_item = summary.planned;
        rt.log_position = summary.log_position;
        rt.absorbed = summary.log_position;
        rt.asleep = true;
        rt
    }

    fn summary(&self) -> Summary {
        Summary {
            done: self.done,
            failed: self.failed,
            planned: self.next_item,
            total: self.total(),
            log_position: self.log_position,
            scores: self.scores(),
        }
    }

    fn phase(&self) -> u32 {
        if self.asleep {
            self.rec.phase
        } else {
            self.exp.phase()
        }
    }

    fn total(&self) -> u64 {
        match (&self.rec.summary, self.asleep) {
            (Some(s), true) => s.total,
            _ => self.exp.total().max(self.next_item),
        }
    }

    fn scores(&self) -> BTreeMap<String, f64> {
        match (&self.rec.summary, self.asleep) {
            (Some(s), true) => s.scores.clone(),
            _ => self.exp.scores(),
        }
    }
}

/// A batch handed to one worker. Its items (with the attempt each was handed out as) stay
/// here until settled, also after a reclaim: a late report under it still counts once, and a
/// report under any other lease, or from any other worker, is rejected.
struct Lease {
    worker: String,
    deadline: Instant,
    items: BTreeMap<(String, u64), u32>,
    /// When the deadline passed or the worker was lost; the items went back to the queue.
    reclaimed: Option<Instant>,
}

/// Items a windowed kind plans per call: small steps keep each store write (and what sled
/// keeps in memory for it) small, and a submit fast.
const PLAN_STEP: u64 = 8192;

/// How long a reclaimed lease still accepts late reports (then its items are forgotten; they
/// were queued again at the reclaim, so nothing is lost).
const LATE_REPORTS: Duration = Duration::from_secs(600);

pub struct State {
    pub store: Arc<Store>,
    exps: BTreeMap<String, ExpRuntime>,
    /// Submission order; leases serve experiments round-robin in this order.
    order: Vec<String>,
    cursor: usize,
    leases: HashMap<u64, Lease>,
    /// Draws lease ids: random, so that ids differ across restarts and cannot be guessed.
    lease_ids: rand_chacha::ChaCha20Rng,
    pub workers: BTreeSet<String>,
    pub limits: Limits,
    pub committed_total: u64,
    /// Watches the store work of the commit loop, the archiver and the flushes of its callers.
    pub watchdog: Arc<Watchdog>,
    /// Something was written that must be flushed before the caller replies (a submission) or
    /// soon (an experiment's end): see [`State::take_flush_due`].
    flush_due: bool,
}

/// The coordinator's bounds on memory and restart work.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// How long a worker may hold a lease before its items are reclaimed.
    pub lease_timeout: Duration,
    /// At most this many items of a windowed kind are planned and not absorbed yet.
    pub plan_window: u64,
    /// A checkpoint is written after this many absorbed outcomes (and when an experiment ends).
    pub checkpoint_every: u64,
    /// A commit group, flush or archive move that runs longer than this stops the coordinator
    /// (`watchdog.rs`).
    pub stall_timeout: Duration,
    /// Items one worker name may hold at once over all its leases, so that one worker cannot
    /// take the queue by asking again and again (a worker holds at most about three batches of
    /// 4,096: the one running and two reports in flight).
    pub max_held: u32,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            lease_timeout: Duration::from_secs(30),
            // Room for every worker's batch in flight and a queue behind them: `lease` gives
            // a worker at most its share of what is queued, and the queue is refilled below a
            // quarter of this.
            plan_window: 65_536,
            checkpoint_every: 100_000,
            stall_timeout: crate::watchdog::DEFAULT_STALL_TIMEOUT,
            max_held: 16_384,
        }
    }
}

/// One result accepted for commit, with where its ack goes.
pub struct Accepted {
    pub lease: u64,
    pub request: CommitRequest,
}

#[derive(Debug, Default, Clone, Copy)]
pub struct Triage {
    pub released: u32,
    pub rejected: u32,
    pub duplicates: u32,
}

fn now_unix() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

impl State {
    pub fn submit(&mut self, spec: ExperimentSpec) -> Result<Status, ErrorReply> {
        spec.validate()
            .map_err(|e| ErrorReply::bad_request(e.to_string()))?;
        let exp =
            experiments::create(&spec, self.store.secret()).map_err(ErrorReply::bad_request)?;
        let n = self.store.next_experiment_number().map_err(internal)?;
        let id = format!("{}-{n}", spec.name);
        let rec = ExperimentRecord {
            id: id.clone(),
            spec,
            state: ExperimentState::Queued,
            phase: 0,
            created_unix: now_unix(),
            elapsed_before_s: 0.0,
            error: None,
            summary: None,
        };
        self.store.put_experiment(&rec).map_err(internal)?;
        let rt = ExpRuntime::new(rec, exp);
        self.order.push(id.clone());
        self.exps.insert(id.clone(), rt);
        self.advance_one(&id);
        // The experiment and its first items must be on disk before we say it exists.
        if let Some(f) = self.store.write_failure() {
            return Err(ErrorReply::new(
                "unavailable",
                format!("the store cannot write ({f}); the coordinator restarts"),
            ));
        }
        // The caller flushes (`take_flush_due`) after letting the state go, and replies after
        // the flush: a flush never runs under the state lock, where a stuck one would hold
        // every handler.
        self.flush_due = true;
        tracing::info!(%id, "experiment submitted");
        self.status(&id)
    }

    /// Whether a submission or an experiment's end was written since the last call: the
    /// caller flushes the store (outside the state lock) before it replies.
    pub fn take_flush_due(&mut self) -> bool {
        std::mem::take(&mut self.flush_due)
    }

    /// Plans new items for every experiment whose queue is empty (or, for a windowed kind,
    /// running low), and finishes those that are done.
    pub fn advance(&mut self) {
        let ids: Vec<String> = self.order.clone();
        for id in ids {
            self.advance_one(&id);
        }
    }

    fn advance_one(&mut self, id: &str) {
        let Some(rt) = self.exps.get_mut(id) else {
            return;
        };
        if rt.rec.state.is_final() {
            return;
        }
        let window = self.limits.plan_window.max(1);
        let outstanding = rt.slots.len() as u64;
        let room = window.saturating_sub(outstanding);
        let budget = if rt.exp.windowed() {
            room.min(PLAN_STEP)
        } else {
            u64::MAX
        };
        // Refill a windowed queue before the workers run dry, once there is room for a step.
        let refill = rt.exp.windowed()
            && rt.queue.len() as u64 * 4 < window
            && room >= PLAN_STEP.min(window / 4);
        if !rt.queue.is_empty() && !refill {
            return;
        }
        let ctx = PlanCtx {
            next_item: rt.next_item,
            outstanding,
            budget,
        };
        let mut fx = Effects::default();
        let plan = rt.exp.plan(ctx, &mut fx);
        rt.curves.extend(&fx.points);
        rt.points.extend(std::mem::take(&mut fx.points));
        // Snapshots first: the items about to be stored may refer to them.
        if put_snapshots(&self.store, id, fx).is_err() {
            return;
        }
        match plan {
            Ok(Plan::Items(items)) if !items.is_empty() => {
                let records: Vec<(u64, ItemRecord)> = items
                    .iter()
                    .enumerate()
                    .map(|(k, p)| {
                        let rec = ItemRecord {
                            phase: p.phase,
                            spec: p.spec.clone(),
                            state: ItemState::Pending,
                            attempts: 0,
                        };
                        (ctx.next_item + k as u64, rec)
                    })
                    .collect();
                if let Err(e) = self.store.put_items(id, &records) {
                    tracing::error!(%id, "cannot store planned items: {e}");
                    return;
                }
                for (item, rec) in records {
                    rt.queue.push_back(item);
                    rt.add_slot(item, rec.phase, rec.spec, SlotState::Queued, 0);
                }
                let phase = rt.exp.phase();
                if phase != rt.rec.phase {
                    rt.rec.phase = phase;
                    let _ = self.store.put_experiment(&rt.rec);
                }
                rt.dirty = true;
            }
            Ok(Plan::Items(_)) | Ok(Plan::Wait) => {}
            Ok(Plan::Done) => self.finish(id, ExperimentState::Done, None),
            Err(e) => self.finish(id, ExperimentState::Failed, Some(e)),
        }
    }

    fn finish(&mut self, id: &str, state: ExperimentState, error: Option<String>) {
        let Some(rt) = self.exps.get_mut(id) else {
            return;
        };
        rt.rec.elapsed_before_s = elapsed(rt);
        rt.started = None;
        rt.rec.state = state;
        rt.rec.error = error;
        rt.queue.clear();
        // Queued items will never run: forget them (a cancelled windowed experiment would
        // otherwise keep its whole window). Leased ones may still commit.
        rt.slots.retain(|_, s| s.state != SlotState::Queued);
        let slots = &rt.slots;
        for stream in rt.unabsorbed.values_mut() {
            stream.retain(|i| slots.contains_key(i));
        }
        rt.dirty = true;
        rt.rec.summary = Some(rt.summary());
        // Ended: a restart resumes from here and replays nothing.
        checkpoint::write(&self.store, rt);
        // Whatever the kind, nothing below the lowest item in flight changes again (a kind
        // without checkpoints replays its log from the archive when woken).
        rt.archive_due.get_or_insert_with(|| ArchiveJob {
            exp: id.to_string(),
            items_below: rt.slots.keys().next().copied().unwrap_or(rt.next_item),
        });
        if let Err(e) = self.store.put_experiment(&rt.rec) {
            tracing::error!(%id, "cannot store the experiment's final state: {e}");
        }
        // Made durable by the caller once the state is unlocked (`take_flush_due`).
        self.flush_due = true;
        tracing::info!(%id, state = state.as_str(), done = rt.done, failed = rt.failed, "experiment finished");
    }

    pub fn cancel(&mut self, id: &str) -> Result<Status, ErrorReply> {
        let rt = self.exps.get(id).ok_or_else(|| unknown(id))?;
        if !rt.rec.state.is_final() {
            self.finish(id, ExperimentState::Cancelled, None);
        }
        self.status(id)
    }

    /// Hands out up to `max` queued items, round-robin over running experiments.
    pub fn lease(&mut self, worker: &str, max: u32, now: Instant) -> LeaseReply {
        let nothing = LeaseReply {
            lease: 0,
            deadline_ms: 0,
            items: Vec::new(),
        };
        // Work goes only to a name with a live liveliness token: the fair share below counts
        // live workers, and a name nobody holds would escape it (and its loss would never be
        // noticed, so its items would wait for the lease deadline).
        if !self.workers.contains(worker) {
            return nothing;
        }
        let held: usize = self
            .leases
            .values()
            .filter(|l| l.worker == worker && l.reclaimed.is_none())
            .map(|l| l.items.len())
            .sum();
        let room = (self.limits.max_held as usize).saturating_sub(held) as u32;
        if room == 0 {
            return nothing;
        }
        // No worker takes more than its share of what is queued, so one fast worker cannot
        // hoard a short run while the others sleep between polls.
        let live = self.workers.len().max(1) as u64;
        let max = max
            .min(room)
            .min(self.queued().div_ceil(live).max(1) as u32);
        let lease = loop {
            let id = rand::Rng::random::<u64>(&mut self.lease_ids);
            if id != 0 && !self.leases.contains_key(&id) {
                break id;
            }
        };
        let mut items = Vec::new();
        let mut keys = BTreeMap::new();
        let n = self.order.len();
        let mut idle_rounds = 0;
        while items.len() < max as usize && n > 0 && idle_rounds < n {
            self.cursor = (self.cursor + 1) % n;
            let id = &self.order[self.cursor];
            let Some(rt) = self.exps.get_mut(id) else {
                idle_rounds += 1;
                continue;
            };
            let before = items.len();
            // Take a contiguous share from one experiment: cheaper to report and fair enough.
            let share = (max as usize - items.len()).max(1);
            while items.len() - before < share {
                let Some(item) = rt.queue.pop_front() else {
                    break;
                };
                // Committed by a late report while it waited in the queue (and maybe absorbed).
                let Some(slot) = rt
                    .slots
                    .get_mut(&item)
                    .filter(|s| s.state == SlotState::Queued)
                else {
                    continue;
                };
                slot.state = SlotState::Leased(lease);
                slot.attempts += 1;
                items.push(WorkItem {
                    exp: id.clone(),
                    item,
                    attempt: slot.attempts,
                    spec: slot.spec.clone(),
                });
                keys.insert((id.clone(), item), slot.attempts);
            }
            if items.len() > before {
                if rt.rec.state == ExperimentState::Queued {
                    rt.rec.state = ExperimentState::Running;
                    let _ = self.store.put_experiment(&rt.rec);
                    rt.dirty = true;
                }
                if rt.started.is_none() {
                    rt.started = Some(now);
                }
                idle_rounds = 0;
            } else {
                idle_rounds += 1;
            }
        }
        if items.is_empty() {
            return nothing;
        }
        // Slow items (an aspect item learns from a whole data set) extend their lease.
        let timeout = self.limits.lease_timeout
            + items
                .iter()
                .map(|i| i.spec.lease_allowance())
                .sum::<Duration>();
        // Attempts live in memory and reach the store with the commit: writing them at lease
        // time could race a concurrent commit of a reclaimed twin and overwrite its Done record.
        self.leases.insert(
            lease,
            Lease {
                worker: worker.to_string(),
                deadline: now + timeout,
                items: keys,
                reclaimed: None,
            },
        );
        LeaseReply {
            lease,
            deadline_ms: timeout.as_millis() as u64,
            items,
        }
    }

    /// Sorts a report's results: releases go back to the queue at once, already committed
    /// items are answered as duplicates without touching the store, results for items this
    /// worker does not hold under this lease (never handed out, another worker's, a forged
    /// lease) and for cancelled or finished experiments are rejected, and the rest are returned
    /// for commit, with the attempt they were handed out as (not the one reported).
    pub fn triage(
        &mut self,
        worker: &str,
        lease: u64,
        results: Vec<ItemResult>,
    ) -> (Vec<Accepted>, Triage) {
        let mut accepted = Vec::new();
        let mut t = Triage::default();
        let mut held = self.leases.get_mut(&lease).filter(|l| l.worker == worker);
        for r in results {
            let Some(rt) = self.exps.get_mut(&r.exp) else {
                t.rejected += 1;
                continue;
            };
            let key = (r.exp, r.item);
            // An absorbed item has left memory: it is committed, so this is a duplicate.
            if rt.absorbed_item(key.1) {
                if let Some(l) = held.as_mut() {
                    l.items.remove(&key);
                }
                t.duplicates += 1;
                continue;
            }
            let Some(slot) = rt.slots.get_mut(&key.1) else {
                t.rejected += 1;
                continue;
            };
            let attempt = held.as_ref().and_then(|l| l.items.get(&key)).copied();
            match (&r.result, slot.state, attempt) {
                (_, SlotState::Done | SlotState::Failed, _) => {
                    if let Some(l) = held.as_mut() {
                        l.items.remove(&key);
                    }
                    t.duplicates += 1;
                }
                (_, _, None) => t.rejected += 1,
                (ItemStatus::Released, SlotState::Leased(l), Some(_)) if l == lease => {
                    slot.state = SlotState::Queued;
                    slot.attempts = slot.attempts.saturating_sub(1);
                    // A cancelled or finished experiment never leases again.
                    if !rt.rec.state.is_final() {
                        rt.queue.push_front(key.1);
                    }
                    if let Some(l) = held.as_mut() {
                        l.items.remove(&key);
                    }
                    t.released += 1;
                }
                // Released after a reclaim: already back in the queue.
                (ItemStatus::Released, _, Some(_)) => t.released += 1,
                _ if rt.rec.state.is_final() => t.rejected += 1,
                (status, _, Some(attempt)) => {
                    let result = match status {
                        // A NaN or an absurd value would poison every learner downstream: log
                        // the trial as failed, with the reason.
                        ItemStatus::Done(o) => {
                            match prehend_protocol::outcome_check::check(&slot.spec, o) {
                                Ok(()) => Ok(o.clone()),
                                Err(e) => Err(prehend_protocol::work::bounded_failure(&format!(
                                    "worker reported an invalid outcome: {e}"
                                ))),
                            }
                        }
                        ItemStatus::Failed(msg) => {
                            Err(prehend_protocol::work::bounded_failure(msg))
                        }
                        ItemStatus::Released => continue,
                    };
                    let request = CommitRequest {
                        exp: key.0,
                        item: key.1,
                        attempt,
                        worker: worker.into(),
                        result,
                    };
                    accepted.push(Accepted { lease, request });
                }
            }
        }
        if held.is_some_and(|l| l.items.is_empty()) {
            self.leases.remove(&lease);
        }
        (accepted, t)
    }

    /// Applies a durably committed group to memory: experiments absorb in commit order.
    pub fn apply(&mut self, group: &[Accepted], outcomes: &[CommitOutcome]) -> Vec<bool> {
        let mut fresh = Vec::with_capacity(group.len());
        for (acc, outcome) in group.iter().zip(outcomes) {
            let req = &acc.request;
            let CommitOutcome::Committed { seq } = *outcome else {
                fresh.push(false);
                continue;
            };
            fresh.push(true);
            if let Some(lease) = self.leases.get_mut(&acc.lease) {
                lease.items.remove(&(req.exp.clone(), req.item));
                if lease.items.is_empty() {
                    self.leases.remove(&acc.lease);
                }
            }
            let Some(rt) = self.exps.get_mut(&req.exp) else {
                continue;
            };
            // The store committed it, so it was pending: its slot is here.
            if let Some(slot) = rt.slots.get_mut(&req.item) {
                slot.state = if req.result.is_ok() {
                    SlotState::Done
                } else {
                    SlotState::Failed
                };
                slot.attempts = slot.attempts.max(req.attempt);
            }
            rt.done += 1;
            rt.failed += u64::from(req.result.is_err());
            rt.log_position = seq + 1;
            rt.dirty = true;
            self.committed_total += 1;
            let mut fx = rt.absorb_in_order(req.item, seq, req.result.clone());
            rt.points.append(&mut fx.points);
            let _ = put_snapshots(&self.store, &req.exp, fx);
            if rt.since_checkpoint >= self.limits.checkpoint_every {
                checkpoint::write(&self.store, rt);
            }
        }
        self.advance();
        fresh
    }

    /// Archive moves made possible by checkpoints written since the last call; the caller
    /// runs them off the state lock.
    pub fn take_archive_due(&mut self) -> Vec<ArchiveJob> {
        self.exps
            .values_mut()
            .filter_map(|rt| rt.archive_due.take())
            .collect()
    }

    /// Returns the items of expired leases to the front of their queues, and forgets reclaimed
    /// leases whose window for late reports has passed or whose items are all settled.
    pub fn reclaim_expired(&mut self, now: Instant) -> usize {
        let expired: Vec<u64> = self
            .leases
            .iter()
            .filter(|(_, l)| l.reclaimed.is_none() && l.deadline <= now)
            .map(|(id, _)| *id)
            .collect();
        let n = expired
            .into_iter()
            .map(|id| self.reclaim(id, "deadline passed", now))
            .sum();
        let exps = &self.exps;
        self.leases.retain(|_, l| {
            let Some(at) = l.reclaimed else {
                return true;
            };
            l.items.retain(|(exp, item), _| {
                exps.get(exp)
                    .and_then(|rt| rt.slots.get(item))
                    .is_some_and(|s| !matches!(s.state, SlotState::Done | SlotState::Failed))
            });
            !l.items.is_empty() && now.saturating_duration_since(at) < LATE_REPORTS
        });
        n
    }

    /// A worker's liveliness token went away: everything it held goes back to the queue.
    pub fn worker_lost(&mut self, worker: &str) -> usize {
        self.workers.remove(worker);
        let held: Vec<u64> = self
            .leases
            .iter()
            .filter(|(_, l)| l.worker == worker && l.reclaimed.is_none())
            .map(|(id, _)| *id)
            .collect();
        let now = Instant::now();
        held.into_iter()
            .map(|id| self.reclaim(id, "worker lost", now))
            .sum()
    }

    fn reclaim(&mut self, lease: u64, why: &str, now: Instant) -> usize {
        let Some(l) = self.leases.get_mut(&lease) else {
            return 0;
        };
        l.reclaimed = Some(now);
        let mut n = 0;
        for (exp, item) in l.items.keys().rev() {
            let Some(rt) = self.exps.get_mut(exp) else {
                continue;
            };
            let Some(slot) = rt.slots.get_mut(item) else {
                continue; // absorbed
            };
            if slot.state == SlotState::Leased(lease) {
                slot.state = SlotState::Queued;
                if !rt.rec.state.is_final() {
                    rt.queue.push_front(*item);
                }
                n += 1;
            }
        }
        if n > 0 {
            tracing::info!(lease, worker = %l.worker, items = n, "reclaimed lease: {why}");
        }
        n
    }

    pub fn status(&self, id: &str) -> Result<Status, ErrorReply> {
        let rt = self.exps.get(id).ok_or_else(|| unknown(id))?;
        let phases = rt.exp.phases();
        Ok(Status {
            id: rt.rec.id.clone(),
            name: rt.rec.spec.name.clone(),
            kind: rt.rec.spec.kind().to_string(),
            state: rt.rec.state,
            phase: phases.get(rt.phase() as usize).cloned().unwrap_or_default(),
            phases,
            done: rt.done,
            total: rt.total(),
            failed: rt.failed,
            workers: self.workers.len() as u32,
            elapsed_s: elapsed(rt),
            scores: rt.scores(),
            error: rt.rec.error.clone(),
            spec: rt.rec.spec.clone(),
        })
    }

    pub fn list(&self) -> Vec<Status> {
        self.order
            .iter()
            .filter_map(|id| self.status(id).ok())
            .collect()
    }

    /// Progress events for experiments that changed since the last call.
    pub fn take_progress(&mut self) -> Vec<ProgressEvent> {
        let mut events = Vec::new();
        for id in &self.order {
            let Some(rt) = self.exps.get_mut(id) else {
                continue;
            };
            if !rt.dirty {
                continue;
            }
            rt.dirty = false;
            let phases = rt.exp.phases();
            events.push(ProgressEvent {
                id: id.clone(),
                state: rt.rec.state,
                phase: phases.get(rt.phase() as usize).cloned().unwrap_or_default(),
                done: rt.done,
                total: rt.total(),
                failed: rt.failed,
                elapsed_s: elapsed(rt),
                log_position: rt.log_position,
                scores: rt.scores(),
                points: std::mem::take(&mut rt.points),
            });
        }
        events
    }

    /// One item with its spec (`prehend trial show` re-runs it from the spec).
    pub fn item(&self, id: &str, item: &str) -> Result<ItemDetail, ErrorReply> {
        let rt = self.exps.get(id).ok_or_else(|| unknown(id))?;
        let n: u64 = item
            .parse()
            .map_err(|_| ErrorReply::bad_request(format!("item '{item}' is not a number")))?;
        let not_found = || {
            ErrorReply::not_found(format!(
                "experiment '{id}' has items 0..{}, not {n}",
                rt.next_item
            ))
        };
        if n >= rt.next_item {
            return Err(not_found());
        }
        let in_flight = rt.slots.get(&n).map(|s| (s.phase, s.attempts, s.state));
        let (view, spec) =
            item_view(&self.store, id, &rt.exp.phases(), n, in_flight)?.ok_or_else(not_found)?;
        Ok(ItemDetail { view, spec })
    }

    /// One page of the experiment's items (see [`ResultsPage`]): what memory knows about them,
    /// for [`ResultsRead::read`] to read the rest from the store outside the state lock (so a
    /// page never stalls commits). Each item is read by its number and its log entry by its
    /// position, so a page costs what it returns.
    pub fn results_read(&self, id: &str, page: ResultsPage) -> Result<ResultsRead, ErrorReply> {
        let rt = self.exps.get(id).ok_or_else(|| unknown(id))?;
        let end = page.from.saturating_add(page.limit).min(rt.next_item);
        let items = page.from.min(end)..end;
        Ok(ResultsRead {
            id: id.to_string(),
            phases: rt.exp.phases(),
            in_flight: rt
                .slots
                .range(items.clone())
                .map(|(i, s)| (*i, (s.phase, s.attempts, s.state)))
                .collect(),
            items,
        })
    }

    /// The experiment's curve history: every point, or for a long series an evenly thinned
    /// set of them ([`Curves`]).
    pub fn curves(&mut self, id: &str) -> Result<Vec<CurvePoint>, ErrorReply> {
        Ok(self.wake(id)?.curves.points())
    }

    /// The experiment's learned state (its models, policies and report).
    pub fn experiment(&mut self, id: &str) -> Result<&dyn Experiment, ErrorReply> {
        Ok(self.wake(id)?.exp.as_ref())
    }

    /// The experiment's report; a run of a `-quick` built-in's parameters says first that it
    /// is one, in the report and in the summary `prehend up` prints.
    pub fn report(&mut self, id: &str) -> Result<prehend_protocol::report::Document, ErrorReply> {
        let rt = self.wake(id)?;
        let mut doc = rt.exp.document();
        if let Some(note) = prehend_protocol::experiment::quick_note(&rt.rec.spec) {
            if let Some(summary) = doc.summary.as_mut() {
                summary.caption = Some(match summary.caption.take() {
                    Some(c) => format!("A quick run (pipeline-sized, not a comparison). {c}"),
                    None => "A quick run (pipeline-sized, not a comparison).".into(),
                });
            }
            doc.blocks
                .insert(0, prehend_protocol::report::Block::Text(note));
        }
        Ok(doc)
    }

    /// The experiment, with its log replayed if recovery left it asleep. Under the state
    /// lock, once per finished experiment and process.
    fn wake(&mut self, id: &str) -> Result<&ExpRuntime, ErrorReply> {
        let rt = self.exps.get(id).ok_or_else(|| unknown(id))?;
        if rt.asleep {
            let started = Instant::now();
            let awake = recover::replayed(&self.store, rt.rec.clone(), &self.limits)
                .map_err(internal)?
                .ok_or_else(|| {
                    ErrorReply::new("internal", format!("experiment '{id}' cannot be rebuilt"))
                })?;
            tracing::info!(%id, ms = started.elapsed().as_millis() as u64, "replayed on first use");
            self.exps.insert(id.to_string(), awake);
        }
        Ok(&self.exps[id])
    }

    pub fn log_position(&self, id: &str) -> u64 {
        self.exps.get(id).map_or(0, |rt| rt.log_position)
    }

    pub fn queued(&self) -> u64 {
        self.exps.values().map(|rt| rt.queue.len() as u64).sum()
    }

    pub fn leased(&self) -> u64 {
        self.leases
            .values()
            .filter(|l| l.reclaimed.is_none())
            .map(|l| l.items.len() as u64)
            .sum()
    }
}

/// A results page's items in flight: (phase, attempts, state) as memory has them.
pub struct ResultsRead {
    id: String,
    phases: Vec<String>,
    items: std::ops::Range<u64>,
    in_flight: BTreeMap<u64, (u32, u32, SlotState)>,
}

impl ResultsRead {
    pub fn read(&self, store: &Store) -> Result<Vec<ItemView>, ErrorReply> {
        let mut views = Vec::new();
        let mut bytes = 0usize;
        for i in self.items.clone() {
            let in_flight = self.in_flight.get(&i).copied();
            let Some((v, _)) = item_view(store, &self.id, &self.phases, i, in_flight)? else {
                continue;
            };
            // The reply is JSON: count what this item adds to it.
            bytes += serde_json::to_vec(&v).map_or(0, |b| b.len());
            views.push(v);
            if bytes > ResultsPage::MAX_BYTES {
                break;
            }
        }
        Ok(views)
    }
}

/// An item as the store has it, with its spec. In flight, the state is memory's: an outcome
/// committed but not yet flushed and applied is not shown.
fn item_view(
    store: &Store,
    id: &str,
    phases: &[String],
    i: u64,
    in_flight: Option<(u32, u32, SlotState)>,
) -> Result<Option<(ItemView, TrialSpec)>, ErrorReply> {
    let Some(rec) = store.item(id, i).map_err(internal)? else {
        return Ok(None);
    };
    let (phase, attempts, state) = in_flight.unwrap_or((rec.phase, rec.attempts, rec.state.into()));
    let mut v = ItemView {
        item: i,
        phase: phases.get(phase as usize).cloned().unwrap_or_default(),
        attempts,
        state: match state {
            SlotState::Done => "done",
            SlotState::Failed => "failed",
            _ => "pending",
        }
        .into(),
        seq: None,
        worker: None,
        outcome: None,
        error: None,
        category: None,
    };
    let seq = match rec.state {
        ItemState::Done { seq } | ItemState::Failed { seq } if v.state != "pending" => Some(seq),
        _ => None,
    };
    if let Some(logged) = seq
        .map(|seq| store.outcome(id, seq))
        .transpose()
        .map_err(internal)?
        .flatten()
    {
        v.seq = seq;
        v.worker = Some(logged.worker);
        match logged.result {
            Ok(o) => {
                v.category = Some(o.category());
                v.outcome = Some(o);
            }
            Err(e) => v.error = Some(e),
        }
    }
    Ok(Some((v, rec.spec)))
}

/// Writes a kind's snapshots to the `models` tree (made durable by the next flush). A version
/// already there is left alone: it is the same pure function of the log. A failed write is
/// logged here and kept by the store ([`Store::write_failure`]), which stops the coordinator.
fn put_snapshots(store: &Store, exp: &str, fx: Effects) -> Result<(), StoreError> {
    for s in fx.snapshots {
        let written = store.has_model(exp, &s.name, s.version).and_then(|there| {
            if there {
                Ok(())
            } else {
                store.put_model(exp, &s.name, s.version, &s.bytes)
            }
        });
        if let Err(e) = written {
            tracing::error!(%exp, model = %s.name, version = s.version, "cannot store a model snapshot: {e}");
            return Err(e);
        }
    }
    Ok(())
}

fn elapsed(rt: &ExpRuntime) -> f64 {
    rt.rec.elapsed_before_s + rt.started.map_or(0.0, |s| s.elapsed().as_secs_f64())
}

fn unknown(id: &str) -> ErrorReply {
    ErrorReply::not_found(format!("no experiment with id '{id}'"))
}

fn internal(e: StoreError) -> ErrorReply {
    ErrorReply::new("internal", e.to_string())
}

#[cfg(test)]
mod scale_tests;
#[cfg(test)]
mod tests;
