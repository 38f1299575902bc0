//! `prehend store migrate OLD NEW`: copies a store of schema 3 (before the kind registry) into a
//! new store of this schema.
//!
//! * `smoke`, `null` and `grasp-demo` experiments are copied whole: spec, items and the trial log
//!   in log order, so the new coordinator replays them to the same results.
//! * `haptic` experiments are re-queued from their spec. Their learning items carried whole
//!   policy snapshots chosen by commit timing, which this schema replaces by versioned snapshots
//!   chosen by episode index; their log cannot be replayed into the same Q-tables. The old store
//!   stays as it was (this command only reads it).

use std::path::Path;

use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::grasp::GraspSpec;
use prehend_protocol::public::ExperimentState;
use prehend_protocol::trial::{SmokeSpec, TrialSpec};
use serde::Deserialize;

use crate::block::{self, Block};
use crate::records::{self, CommitRequest, ExperimentRecord, ItemRecord, ItemState, LoggedOutcome};
use crate::{Result, SAME_RECORDS_SINCE, SCHEMA_VERSION, Store, StoreError, keys};

/// The schema this module reads.
pub const FROM_SCHEMA: u32 = 3;

/// What a migration did, per experiment id.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Migrated {
    /// Copied whole, with the number of logged outcomes.
    pub copied: Vec<(String, u64)>,
    /// Re-queued from their spec.
    pub requeued: Vec<String>,
}

/// Schema 3's trial spec: its haptic episodes carried their policy as bytes.
#[derive(Deserialize)]
enum TrialSpecV3 {
    Null,
    Smoke(SmokeSpec),
    Grasp(GraspSpec),
    Haptic(serde::de::IgnoredAny),
}

#[derive(Deserialize)]
struct ItemRecordV3 {
    phase: u32,
    spec: TrialSpecV3,
    state: ItemState,
    attempts: u32,
}

fn corrupt(tree: &'static str, message: impl Into<String>) -> StoreError {
    StoreError::Corrupt {
        tree,
        message: message.into(),
    }
}

/// Schema 3's JSON spec had `trials` and `haptic` on every kind, null when unused; its
/// grasp-demo ran at least 12 trials whatever `trials` said.
fn spec_v3(mut v: serde_json::Value) -> Result<ExperimentSpec> {
    if let Some(m) = v.as_object_mut() {
        m.retain(|_, x| !x.is_null());
        if m.get("kind").and_then(|k| k.as_str()) == Some("grasp-demo")
            && let Some(t) = m.get("trials").and_then(|t| t.as_u64())
        {
            m.insert("trials".into(), t.max(12).into());
        }
    }
    ExperimentSpec::from_value(v).map_err(|e| corrupt("experiments", e.to_string()))
}

/// Migrates into `NEW.migrating` first and renames it to `new` only when everything was
/// copied, so a failed migration leaves nothing behind.
pub fn migrate(old: &Path, new: &Path) -> Result<Migrated> {
    if new.exists()
        && std::fs::read_dir(new)
            .map(|mut d| d.next().is_some())
            .unwrap_or(true)
    {
        return Err(corrupt(
            "meta",
            format!(
                "{} is not empty; migrate into a new directory",
                new.display()
            ),
        ));
    }
    let mut partial = new.as_os_str().to_owned();
    partial.push(".migrating");
    let partial = std::path::PathBuf::from(partial);
    let _ = std::fs::remove_dir_all(&partial);
    let result = migrate_into(old, &partial);
    let renamed = result.and_then(|m| {
        let _ = std::fs::remove_dir(new);
        std::fs::rename(&partial, new)
            .map_err(|e| corrupt("meta", format!("renaming {}: {e}", partial.display())))?;
        Ok(m)
    });
    if renamed.is_err() {
        let _ = std::fs::remove_dir_all(&partial);
    }
    renamed
}

fn migrate_into(old: &Path, new: &Path) -> Result<Migrated> {
    let db = sled::Config::new()
        .path(old)
        .open()
        .map_err(|source| StoreError::Open {
            path: old.to_path_buf(),
            source,
        })?;
    let found = db
        .open_tree("meta")?
        .get(keys::SCHEMA)?
        .and_then(|v| v.as_ref().try_into().ok().map(u32::from_be_bytes));
    if found != Some(FROM_SCHEMA) {
        return Err(corrupt(
            "meta",
            format!(
                "{} has schema {found:?}; `prehend store migrate` reads schema {FROM_SCHEMA}",
                old.display()
            ),
        ));
    }
    let to = Store::open(new)?;
    let (experiments, items, outcomes) = (
        db.open_tree("experiments")?,
        db.open_tree("items")?,
        db.open_tree("outcomes")?,
    );
    let mut report = Migrated::default();
    let mut numbers = 0u64;
    for kv in experiments.iter() {
        let (_, v) = kv?;
        let mut value: serde_json::Value =
            serde_json::from_slice(&v).map_err(|e| corrupt("experiments", e.to_string()))?;
        let spec = spec_v3(value["spec"].take())?;
        let id = value["id"].as_str().unwrap_or_default().to_string();
        let n = id
            .rsplit('-')
            .next()
            .and_then(|n| n.parse::<u64>().ok())
            .unwrap_or(0);
        numbers = numbers.max(n);
        let state: ExperimentState = serde_json::from_value(value["state"].take())
            .map_err(|e| corrupt("experiments", e.to_string()))?;
        let mut rec = ExperimentRecord {
            id: id.clone(),
            spec,
            state,
            phase: value["phase"].as_u64().unwrap_or(0) as u32,
            created_unix: value["created_unix"].as_u64().unwrap_or(0),
            elapsed_before_s: value["elapsed_before_s"].as_f64().unwrap_or(0.0),
            error: value["error"].as_str().map(str::to_string),
            summary: None,
        };
        if rec.spec.kind() == "haptic" {
            rec.state = ExperimentState::Queued;
            rec.phase = 0;
            rec.elapsed_before_s = 0.0;
            rec.error = None;
            to.put_experiment(&rec)?;
            report.requeued.push(id);
            continue;
        }
        let mut planned = Vec::new();
        for kv in items.scan_prefix(keys::exp_prefix(&id)) {
            let (k, v) = kv?;
            let old: ItemRecordV3 = records::decode("items", &v)?;
            let spec = match old.spec {
                TrialSpecV3::Null => TrialSpec::Null,
                TrialSpecV3::Smoke(s) => TrialSpec::Smoke(s),
                TrialSpecV3::Grasp(g) => TrialSpec::Grasp(g),
                TrialSpecV3::Haptic(_) => {
                    return Err(corrupt("items", format!("a haptic item in '{id}'")));
                }
            };
            let _ = old.state;
            planned.push((
                keys::suffix_u64(&k),
                ItemRecord {
                    phase: old.phase,
                    spec,
                    state: ItemState::Pending,
                    attempts: old.attempts,
                },
            ));
        }
        to.put_experiment(&rec)?;
        to.put_items(&id, &planned)?;
        let mut group = Vec::new();
        for kv in outcomes.scan_prefix(keys::exp_prefix(&id)) {
            let (_, v) = kv?;
            let logged: LoggedOutcome = records::decode("outcomes", &v)?;
            group.push(CommitRequest {
                exp: id.clone(),
                item: logged.item,
                attempt: logged.attempt,
                worker: logged.worker,
                result: logged.result,
            });
        }
        let n = group.len() as u64;
        for chunk in group.chunks(4096) {
            to.commit(chunk)?;
        }
        report.copied.push((id, n));
    }
    // New ids must not reuse the copied ones' numbers.
    while to.next_experiment_number()? <= numbers {}
    to.flush()?;
    drop(to);
    Ok(report)
}

// On-open conversions: a store of schema 4 or 5 holds this schema's records in an older layout,
// and is brought up to date when it is opened (no copy; `Store::open` calls `check_schema`).
impl Store {
    /// Reads the schema version and brings a store of an older schema with the same records
    /// (4 and 5) up to this one; refuses any other.
    pub(crate) fn check_schema(&self) -> Result<()> {
        match self.meta.get(keys::SCHEMA)? {
            Some(v) => {
                let found = v.as_ref().try_into().map(u32::from_be_bytes).map_err(|_| {
                    StoreError::Corrupt {
                        tree: "meta",
                        message: "schema version".into(),
                    }
                })?;
                if (SAME_RECORDS_SINCE..SCHEMA_VERSION).contains(&found) {
                    if found < crate::LOG_IN_FILES_SINCE {
                        tracing::info!(found, "moving the trial log out of sled");
                        self.move_log_out_of_sled()?;
                    }
                    // Marked 6 before any item key changes, so that no older build opens a
                    // store half converted; the flag has the next open finish the job.
                    let mut mark = sled::Batch::default();
                    mark.insert(keys::ITEMS_INTO_BLOCKS, &[]);
                    mark.insert(keys::SCHEMA, &SCHEMA_VERSION.to_be_bytes());
                    self.meta.apply_batch(mark)?;
                    self.db.flush()?;
                }
                if (SAME_RECORDS_SINCE..=SCHEMA_VERSION).contains(&found) {
                    if self.meta.contains_key(keys::ITEMS_INTO_BLOCKS)? {
                        tracing::info!(found, "putting items in blocks (schema {SCHEMA_VERSION})");
                        self.items_into_blocks()?;
                        self.meta.remove(keys::ITEMS_INTO_BLOCKS)?;
                        self.db.flush()?;
                    }
                    // Also after a crash between marking and dropping.
                    if self
                        .db
                        .tree_names()
                        .iter()
                        .any(|n| n.as_ref() == b"outcomes")
                    {
                        self.db.drop_tree("outcomes")?;
                        self.db.flush()?;
                    }
                } else {
                    return Err(StoreError::Schema {
                        path: self.path.clone(),
                        found,
                        expected: SCHEMA_VERSION,
                    });
                }
            }
            None => {
                self.meta
                    .insert(keys::SCHEMA, &SCHEMA_VERSION.to_be_bytes())?;
                self.db.flush()?;
            }
        }
        Ok(())
    }

    /// Rewrites schema 5's one sled key per item as blocks (`block.rs`), a block per
    /// transaction (its records in, the per-item keys out), so a crash in the middle leaves
    /// each item in one layout or the other and the next open finishes.
    fn items_into_blocks(&self) -> Result<()> {
        let corrupt = || StoreError::Corrupt {
            tree: "items",
            message: "a key without an experiment".into(),
        };
        let mut pending: Option<(String, Block, Vec<sled::IVec>)> = None;
        let write = |(exp, fresh, old): (String, Block, Vec<sled::IVec>)| -> Result<()> {
            let b = block::of(fresh.first);
            let mut blk = self.block(&exp, b)?.unwrap_or(Block::empty(b));
            for (n, v) in fresh.into_entries() {
                blk.set(n, v);
            }
            self.write_blocks(std::iter::once((exp.as_str(), b, &blk)), &old)
        };
        for kv in self.items.iter() {
            let (k, v) = kv?;
            if !keys::is_item_key(&k) {
                continue;
            }
            let exp = keys::exp_of_item_key(&k).ok_or_else(corrupt)?;
            let n = keys::suffix_u64(&k);
            let same = |p: &(String, Block, Vec<sled::IVec>)| {
                p.0 == exp && block::of(p.1.first) == block::of(n)
            };
            if !pending.as_ref().is_some_and(same) {
                if let Some(p) = pending.take() {
                    write(p)?;
                }
                pending = Some((exp.to_string(), Block::empty(block::of(n)), Vec::new()));
            }
            let p = pending.as_mut().expect("set above");
            p.1.set(n, v.to_vec());
            p.2.push(k);
        }
        if let Some(p) = pending.take() {
            write(p)?;
        }
        self.db.flush()?;
        Ok(())
    }

    /// Moves a schema-4 store's trial log from sled's `outcomes` tree into the log files, in
    /// one pass in key order (experiment, then position). Idempotent (appends skip what the
    /// files hold), so a crash in the middle is finished by the next open; the tree is
    /// dropped once the store is marked with a newer schema.
    fn move_log_out_of_sled(&self) -> Result<()> {
        let outcomes = self.db.open_tree("outcomes")?;
        let mut pending: Option<(String, u64, Vec<Vec<u8>>)> = None;
        let write = |p: &(String, u64, Vec<Vec<u8>>)| -> Result<()> {
            self.archive.of(&p.0)?.log.append(p.1, &p.2).map(drop)
        };
        for kv in outcomes.iter() {
            let (k, v) = kv?;
            let exp = k
                .iter()
                .position(|b| *b == 0)
                .and_then(|at| String::from_utf8(k[..at].to_vec()).ok())
                .ok_or_else(|| StoreError::Corrupt {
                    tree: "outcomes",
                    message: "a key without an experiment".into(),
                })?;
            let seq = keys::suffix_u64(&k);
            match &mut pending {
                Some((e, first, values))
                    if *e == exp && *first + values.len() as u64 == seq && values.len() < 4096 =>
                {
                    values.push(v.to_vec())
                }
                _ => {
                    if let Some(p) = pending.take() {
                        write(&p)?;
                    }
                    pending = Some((exp, seq, vec![v.to_vec()]));
                }
            }
        }
        if let Some(p) = pending.take() {
            write(&p)?;
        }
        Ok(())
    }
}
