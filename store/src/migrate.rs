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

use crate::records::{self, CommitRequest, ExperimentRecord, ItemRecord, ItemState, LoggedOutcome};
use crate::{Result, Store, StoreError, keys};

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
