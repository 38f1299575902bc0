//! Checkpoints: an experiment's counters, its unabsorbed items and its kind's learned state at
//! one log position, stored in the `models` tree under a reserved name, so that a restart
//! replays only the log's tail instead of the whole log.
//!
//! A checkpoint is written after a group's flush, so the log it covers is already durable; it
//! becomes durable itself with the next flush, and until then the previous one stands.

use prehend_store::{Result, Store, StoreError};
use serde::{Deserialize, Serialize};

use super::{Curves, ExpRuntime};
use crate::experiments::{self, Experiment};

/// The reserved model name. It is not listed or served on `prehend/models` (served names come
/// from [`Experiment::served`]); `prehend/work/model` returns it like any stored snapshot.
pub const NAME: &str = "_checkpoint";
/// Bumped when [`Checkpoint`]'s layout changes: a checkpoint of another format is passed over,
/// and the log replayed whole.
const FORMAT: u32 = 2;
/// Checkpoints kept per experiment: the newest, and one to fall back on.
const KEEP: usize = 2;

#[derive(Debug, Serialize, Deserialize)]
pub(super) struct Checkpoint {
    format: u32,
    /// The state covers log entries `0..log_position`.
    pub log_position: u64,
    /// The lowest log position of an outcome committed but not absorbed yet (held for an
    /// earlier item of its stream): the replay starts here.
    pub replay_from: u64,
    pub next_item: u64,
    pub done: u64,
    pub failed: u64,
    pub absorbed: u64,
    /// Planned items not absorbed yet, in item order.
    pub unabsorbed: Vec<u64>,
    pub curves: Curves,
    kind: Vec<u8>,
}

/// Writes a checkpoint of `rt` if its kind can resume from one. A failed write is logged (and
/// kept by the store, which stops the coordinator); the previous checkpoint stays valid.
pub(super) fn write(store: &Store, rt: &mut ExpRuntime) {
    let Some(kind) = rt.exp.checkpoint() else {
        return;
    };
    rt.since_checkpoint = 0;
    let cp = Checkpoint {
        format: FORMAT,
        log_position: rt.log_position,
        replay_from: rt
            .held
            .values()
            .map(|(seq, _)| *seq)
            .min()
            .unwrap_or(rt.log_position),
        next_item: rt.next_item,
        done: rt.done,
        failed: rt.failed,
        absorbed: rt.absorbed,
        unabsorbed: rt.slots.keys().copied().collect(),
        curves: rt.curves.clone(),
        kind,
    };
    let id = &rt.rec.id;
    let bytes = prehend_protocol::codec::to_postcard(&cp);
    if let Err(e) = store
        .put_model(id, NAME, cp.log_position, &bytes)
        .and_then(|_| store.keep_latest_models(id, NAME, KEEP))
    {
        tracing::error!(%id, "cannot store a checkpoint: {e}");
        return;
    }
    // A restart from here reads no item below the lowest unabsorbed one: those can leave sled.
    rt.archive_due = Some(ArchiveJob {
        exp: id.clone(),
        items_below: cp.unabsorbed.first().copied().unwrap_or(cp.next_item),
    });
}

/// Items a checkpoint made unnecessary at recovery: see [`Store::archive`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ArchiveJob {
    pub exp: String,
    pub items_below: u64,
}

impl ArchiveJob {
    /// Moves at most `max` of the items; returns how many moved.
    pub fn run(&self, store: &Store, max: u64) -> Result<u64> {
        store.archive(&self.exp, self.items_below, max)
    }
}

/// The newest usable checkpoint of `rt`'s experiment, with a fresh experiment resumed from it.
pub(super) fn load(
    store: &Store,
    rt: &ExpRuntime,
) -> Result<Option<(Checkpoint, Box<dyn Experiment>)>> {
    let id = &rt.rec.id;
    for (version, bytes) in store.latest_models(id, NAME, KEEP)? {
        match usable(store, rt, version, &bytes)? {
            Ok(found) => return Ok(Some(found)),
            Err(why) => {
                // Dropped, so that it can never be taken later (once the log has grown past
                // it, say) nor push a good one out of the newest two.
                tracing::warn!(%id, version, "dropping an unusable checkpoint: {why}");
                store.remove_model(id, NAME, version)?;
            }
        }
    }
    Ok(None)
}

/// A checkpoint is usable when the store holds everything it refers to (its log entries and
/// its planned items: after a crash the newest may be ahead of them) and the kind takes back
/// its state. The inner error says why one is not.
#[allow(clippy::type_complexity)]
fn usable(
    store: &Store,
    rt: &ExpRuntime,
    version: u64,
    bytes: &[u8],
) -> Result<std::result::Result<(Checkpoint, Box<dyn Experiment>), String>> {
    let id = &rt.rec.id;
    let cp: Checkpoint = match prehend_protocol::codec::from_postcard(bytes) {
        Ok(cp) => cp,
        Err(e) => return Ok(Err(e.to_string())),
    };
    if cp.format != FORMAT {
        return Ok(Err(format!(
            "format {} (this build writes {FORMAT})",
            cp.format
        )));
    }
    if cp.log_position != version || cp.replay_from > cp.log_position {
        return Ok(Err("inconsistent log positions".into()));
    }
    if store.log_len(id)? < cp.log_position {
        return Ok(Err("the log is shorter than the checkpoint".into()));
    }
    if let Some(last) = cp.next_item.checked_sub(1)
        && store.item(id, last)?.is_none()
    {
        return Ok(Err("its planned items are not in the store".into()));
    }
    let mut exp = match experiments::create(&rt.rec.spec, store.secret()) {
        Ok(e) => e,
        Err(e) => return Ok(Err(e)),
    };
    Ok(exp.resume(&cp.kind).map(|()| (cp, exp)))
}

/// A checkpoint that names an item the store does not hold.
pub(super) fn missing_item(item: u64) -> StoreError {
    StoreError::Corrupt {
        tree: "items",
        message: format!("a checkpoint names item {item}, which is not in the store"),
    }
}
