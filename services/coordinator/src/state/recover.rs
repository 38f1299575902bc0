//! Recovery: every experiment is rebuilt from the store before the coordinator answers.
//! From its newest usable checkpoint when there is one (the planned items after it are
//! restored, the unabsorbed ones read back, and only the log's tail replayed), otherwise by
//! replaying its whole log. A finished experiment with a summary is not replayed at all until
//! its learned state is asked for (`State::wake`).

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::Arc;
use std::time::Instant;

use prehend_protocol::public::ExperimentState;
use prehend_store::{ExperimentRecord, Store, StoreError};

use super::{ExpRuntime, Limits, SlotState, State, checkpoint, put_snapshots};
use crate::experiments::{self, Experiment, Planned};
use crate::watchdog::Watchdog;

impl State {
    /// Loads every experiment from the store and brings it to where its log ends.
    pub fn recover(store: Arc<Store>, limits: Limits) -> Result<Self, StoreError> {
        let mut state = Self {
            store: store.clone(),
            exps: BTreeMap::new(),
            order: Vec::new(),
            cursor: 0,
            leases: HashMap::new(),
            lease_ids: rand::SeedableRng::from_os_rng(),
            workers: BTreeSet::new(),
            limits,
            committed_total: 0,
            watchdog: Watchdog::new(limits.stall_timeout),
            flush_due: false,
        };
        let mut records = store.experiments()?;
        records.sort_by_key(|r| (r.created_unix, r.id.clone()));
        for rec in records {
            let rt = match (&rec.summary, rec.state.is_final()) {
                (Some(summary), true) => match experiments::create(&rec.spec, store.secret()) {
                    Ok(exp) => {
                        store.release(&rec.id);
                        ExpRuntime::asleep(rec.clone(), exp, summary)
                    }
                    Err(e) => {
                        tracing::error!(id = %rec.id, "cannot rebuild experiment: {e}");
                        continue;
                    }
                },
                _ => match replayed(&store, rec, &limits)? {
                    Some(rt) => rt,
                    None => continue,
                },
            };
            state.committed_total += rt.done;
            state.order.push(rt.rec.id.clone());
            state.exps.insert(rt.rec.id.clone(), rt);
        }
        state.advance();
        Ok(state)
    }
}

/// Where a replay starts: what the checkpoint (if any) already covers.
#[derive(Default)]
struct Start {
    /// Items below this were planned before the checkpoint (`restore` already saw them).
    next_item: u64,
    /// Of those, the ones not absorbed yet.
    unabsorbed: BTreeSet<u64>,
    /// Log entries below this are counted in the checkpoint.
    log_position: u64,
    replay_from: u64,
    resumed: bool,
}

/// An experiment rebuilt from its newest usable checkpoint and the log after it (or the whole
/// log); `None` when its kind cannot create it.
pub(super) fn replayed(
    store: &Store,
    rec: ExperimentRecord,
    limits: &Limits,
) -> Result<Option<ExpRuntime>, StoreError> {
    let exp = match experiments::create(&rec.spec, store.secret()) {
        Ok(e) => e,
        Err(e) => {
            tracing::error!(id = %rec.id, "cannot rebuild experiment: {e}");
            return Ok(None);
        }
    };
    let id = rec.id.clone();
    let mut rt = ExpRuntime::new(rec.clone(), exp);
    let start = match checkpoint::load(store, &rt)? {
        Some((cp, exp)) => resume(&mut rt, cp, exp),
        None => Start::default(),
    };
    let mut resumed = start.resumed;
    if let Err(e) = rebuild(store, &mut rt, &start) {
        // A checkpoint that names what the store does not hold gives way to the whole log,
        // and is dropped once the whole log has rebuilt the experiment.
        if !(resumed && matches!(e, StoreError::Corrupt { .. })) {
            return Err(e);
        }
        tracing::warn!(%id, "the checkpoint does not match the store ({e}); replaying the whole log");
        let Ok(exp) = experiments::create(&rec.spec, store.secret()) else {
            return Ok(None);
        };
        rt = ExpRuntime::new(rec, exp);
        rebuild(store, &mut rt, &Start::default())?;
        store.keep_latest_models(&id, checkpoint::NAME, 0)?;
        resumed = false;
    }
    let tail = rt.since_checkpoint;
    // Make the next restart short, and a finished experiment's free.
    if tail >= limits.checkpoint_every || (rt.rec.state.is_final() && tail > 0) {
        checkpoint::write(store, &mut rt);
    }
    if rt.rec.state.is_final() && rt.rec.summary.is_none() {
        // Ended before summaries were written: the next restart need not replay it.
        rt.rec.summary = Some(rt.summary());
        store.put_experiment(&rt.rec)?;
    }
    if !rt.rec.state.is_final() {
        rt.queue = rt
            .slots
            .iter()
            .filter(|(_, s)| s.state == SlotState::Queued)
            .map(|(i, _)| *i)
            .collect();
        if rt.rec.state == ExperimentState::Running {
            rt.started = Some(Instant::now());
        }
    }
    tracing::info!(
        %id,
        done = rt.done,
        queued = rt.queue.len(),
        replayed = tail,
        from_checkpoint = resumed,
        "recovered experiment"
    );
    Ok(Some(rt))
}

/// Takes the checkpoint's counters and curves into `rt`, with the experiment resumed from it.
fn resume(rt: &mut ExpRuntime, cp: checkpoint::Checkpoint, exp: Box<dyn Experiment>) -> Start {
    rt.exp = exp;
    rt.next_item = cp.next_item;
    rt.done = cp.done;
    rt.failed = cp.failed;
    rt.absorbed = cp.absorbed;
    rt.log_position = cp.log_position;
    rt.curves = cp.curves;
    Start {
        next_item: cp.next_item,
        unabsorbed: cp.unabsorbed.into_iter().collect(),
        log_position: cp.log_position,
        replay_from: cp.replay_from,
        resumed: true,
    }
}

/// Reads back the items `start` does not cover and replays the log after it.
fn rebuild(store: &Store, rt: &mut ExpRuntime, start: &Start) -> Result<(), StoreError> {
    let id = rt.rec.id.clone();
    let first = start
        .unabsorbed
        .first()
        .copied()
        .unwrap_or(start.next_item)
        .min(start.next_item);
    for (expected, entry) in (first..).zip(store.items_from(&id, first)) {
        let (item, ir) = entry?;
        if item != expected {
            return Err(StoreError::Corrupt {
                tree: "items",
                message: format!("item {expected} is missing (found {item})"),
            });
        }
        if item < start.next_item {
            if !start.unabsorbed.contains(&item) {
                continue; // absorbed before the checkpoint
            }
        } else {
            rt.exp.restore(
                item,
                &Planned {
                    phase: ir.phase,
                    spec: ir.spec.clone(),
                },
            );
        }
        rt.add_slot(item, ir.phase, ir.spec, ir.state.into(), ir.attempts);
    }
    if let Some(&item) = start.unabsorbed.iter().find(|i| !rt.slots.contains_key(i)) {
        return Err(checkpoint::missing_item(item));
    }
    replay(store, rt, start)
}

/// Replays the log from `start.replay_from`. Entries before the checkpoint's log position are
/// counted in it already: those of items it holds unabsorbed were held, and are held again.
fn replay(store: &Store, rt: &mut ExpRuntime, start: &Start) -> Result<(), StoreError> {
    for entry in store.log(&rt.rec.id, start.replay_from) {
        let (seq, logged) = entry?;
        if logged.item >= rt.next_item {
            return Err(StoreError::Corrupt {
                tree: "outcomes",
                message: format!("unknown item {}", logged.item),
            });
        }
        if seq >= start.log_position {
            rt.done += 1;
            rt.failed += u64::from(logged.result.is_err());
            rt.log_position = seq + 1;
        }
        if rt.absorbed_item(logged.item) {
            continue;
        }
        let fx = rt.absorb_in_order(logged.item, seq, logged.result);
        let _ = put_snapshots(store, &rt.rec.id, fx);
    }
    Ok(())
}
