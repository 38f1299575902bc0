//! Getting the data out, whatever happens to sled: `prehend store export` writes a store as JSON
//! lines, `prehend store import` builds a new store from them, and `prehend store check` reads
//! every record and checks the trial logs' invariants.
//!
//! Export format (one JSON object per line, in this order per experiment):
//! `{"export": "prehend-store", "schema": 4}`, then `{"experiment": ExperimentRecord}`, its
//! `{"item": {"exp", "item", "record": ItemRecord}}` in item order, its
//! `{"outcome": {"exp", "seq", "logged": LoggedOutcome}}` in log order, and its
//! `{"model": {"exp", "name", "version", "hex"}}` snapshots. The records are the store's own
//! types in JSON (numbers round-trip exactly), so an import replays to the same results.

use std::io::{BufRead, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::records::{CommitRequest, ExperimentRecord, ItemRecord, ItemState, LoggedOutcome};
use crate::{CommitOutcome, Result, SAME_RECORDS_SINCE, SCHEMA_VERSION, Store, StoreError};

#[derive(Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum Line {
    Export {
        format: String,
        schema: u32,
        /// The store's secret (`Store::secret`), so that an imported store replays what its
        /// experiments drew from it. Absent in exports of earlier builds.
        #[serde(default)]
        secret: Option<u64>,
    },
    Experiment(ExperimentRecord),
    Item {
        exp: String,
        item: u64,
        record: ItemRecord,
    },
    Outcome {
        exp: String,
        seq: u64,
        logged: LoggedOutcome,
    },
    Model {
        exp: String,
        name: String,
        version: u64,
        hex: String,
    },
}

const FORMAT: &str = "prehend-store";

fn bad(line: usize, message: impl std::fmt::Display) -> StoreError {
    StoreError::Corrupt {
        tree: "export",
        message: format!("line {line}: {message}"),
    }
}

/// What an export wrote.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Counts {
    pub experiments: u64,
    pub items: u64,
    pub outcomes: u64,
    pub models: u64,
}

/// Writes every experiment of `store` to `out`.
pub fn export(store: &Store, out: &mut impl Write) -> Result<Counts> {
    let mut n = Counts::default();
    let mut put = |line: &Line| -> Result<()> {
        serde_json::to_writer(&mut *out, line)
            .map_err(|e| StoreError::Export(e.to_string()))
            .and_then(|()| {
                out.write_all(b"\n")
                    .map_err(|e| StoreError::Export(e.to_string()))
            })
    };
    put(&Line::Export {
        format: FORMAT.into(),
        schema: SCHEMA_VERSION,
        secret: Some(store.secret()),
    })?;
    for rec in store.experiments()? {
        let exp = rec.id.clone();
        put(&Line::Experiment(rec))?;
        n.experiments += 1;
        for item in store.items(&exp) {
            let (item, record) = item?;
            put(&Line::Item {
                exp: exp.clone(),
                item,
                record,
            })?;
            n.items += 1;
        }
        for logged in store.log(&exp, 0) {
            let (seq, logged) = logged?;
            put(&Line::Outcome {
                exp: exp.clone(),
                seq,
                logged,
            })?;
            n.outcomes += 1;
        }
        for model in store.models_of(&exp) {
            let (name, version, bytes) = model?;
            put(&Line::Model {
                exp: exp.clone(),
                name,
                version,
                hex: to_hex(&bytes),
            })?;
            n.models += 1;
        }
    }
    Ok(n)
}

/// Builds a new store at `dir` (which must not exist, or be empty) from an export. The log is
/// committed in its order, so every outcome gets its old log position (checked).
pub fn import(input: impl BufRead, dir: &Path) -> Result<Counts> {
    if dir.exists()
        && std::fs::read_dir(dir)
            .map(|mut d| d.next().is_some())
            .unwrap_or(true)
    {
        return Err(bad(0, format!("{} exists and is not empty", dir.display())));
    }
    let store = Store::open(dir)?;
    let mut n = Counts::default();
    for (i, line) in input.lines().enumerate() {
        let at = i + 1;
        let line = line.map_err(|e| bad(at, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let parsed: Line = serde_json::from_str(&line).map_err(|e| bad(at, e))?;
        match parsed {
            Line::Export {
                format,
                schema,
                secret,
            } => {
                if format != FORMAT || !(SAME_RECORDS_SINCE..=SCHEMA_VERSION).contains(&schema) {
                    return Err(bad(
                        at,
                        format!(
                            "a {format} export of schema {schema}; this build reads {FORMAT} \
                             schemas {SAME_RECORDS_SINCE} to {SCHEMA_VERSION}"
                        ),
                    ));
                }
                if let Some(s) = secret {
                    store.set_secret(s)?;
                }
            }
            Line::Experiment(rec) => {
                store.put_experiment(&rec)?;
                n.experiments += 1;
            }
            Line::Item {
                exp,
                item,
                mut record,
            } => {
                // Pending until its logged outcome is committed below.
                record.state = ItemState::Pending;
                store.put_items(&exp, &[(item, record)])?;
                n.items += 1;
            }
            Line::Outcome { exp, seq, logged } => {
                let request = CommitRequest {
                    exp,
                    item: logged.item,
                    attempt: logged.attempt,
                    worker: logged.worker,
                    result: logged.result,
                };
                match store.commit(std::slice::from_ref(&request))?[..] {
                    [CommitOutcome::Committed { seq: got }] if got == seq => n.outcomes += 1,
                    [other] => {
                        return Err(bad(
                            at,
                            format!("outcome {seq} of {} committed as {other:?}", request.exp),
                        ));
                    }
                    _ => unreachable!("one request, one outcome"),
                }
            }
            Line::Model {
                exp,
                name,
                version,
                hex,
            } => {
                let bytes = from_hex(&hex).ok_or_else(|| bad(at, "a model's hex is not hex"))?;
                store.put_model(&exp, &name, version, &bytes)?;
                n.models += 1;
            }
        }
    }
    store.flush()?;
    Ok(n)
}

fn to_hex(bytes: &[u8]) -> String {
    use std::fmt::Write as _;
    let mut hex = String::with_capacity(2 * bytes.len());
    for b in bytes {
        let _ = write!(hex, "{b:02x}");
    }
    hex
}

fn from_hex(hex: &str) -> Option<Vec<u8>> {
    if !hex.len().is_multiple_of(2) {
        return None;
    }
    (0..hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(hex.get(i..i + 2)?, 16).ok())
        .collect()
}

/// One experiment's check.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Checked {
    pub id: String,
    pub items: u64,
    pub done: u64,
    pub failed: u64,
    pub pending: u64,
    pub outcomes: u64,
    /// What is wrong (empty: nothing).
    pub problems: Vec<String>,
}

/// Reads every record of every experiment and checks that each trial log is 0..n without gaps,
/// that each logged outcome's item records it at that position, and that every item marked
/// committed is in the log. Each side is checked by looking the other up, so memory stays
/// bounded whatever the experiment's size.
pub fn check(store: &Store) -> Result<Vec<Checked>> {
    let mut out = Vec::new();
    for rec in store.experiments()? {
        let id = rec.id.as_str();
        let mut c = Checked {
            id: rec.id.clone(),
            items: 0,
            done: 0,
            failed: 0,
            pending: 0,
            outcomes: 0,
            problems: Vec::new(),
        };
        for item in store.items(id) {
            let (n, r) = match item {
                Ok(i) => i,
                Err(e) => {
                    c.problems.push(format!("an unreadable item: {e}"));
                    continue;
                }
            };
            c.items += 1;
            let seq = match r.state {
                ItemState::Pending => {
                    c.pending += 1;
                    continue;
                }
                ItemState::Done { seq } => {
                    c.done += 1;
                    seq
                }
                ItemState::Failed { seq } => {
                    c.failed += 1;
                    seq
                }
            };
            if !matches!(store.log(id, seq).next(), Some(Ok((s, l))) if s == seq && l.item == n) {
                c.problems.push(format!(
                    "item {n} is committed at log position {seq}, which the log lacks"
                ));
            }
        }
        for (expected, logged) in store.log(id, 0).enumerate() {
            let (seq, l) = match logged {
                Ok(entry) => entry,
                Err(e) => {
                    c.problems.push(format!("an unreadable outcome: {e}"));
                    continue;
                }
            };
            c.outcomes += 1;
            if seq != expected as u64 {
                c.problems
                    .push(format!("log position {seq} where {expected} was due"));
            }
            let recorded = match store.item(id, l.item) {
                Ok(Some(r)) => r.state,
                _ => ItemState::Pending,
            };
            if !matches!(recorded, ItemState::Done { seq: s } | ItemState::Failed { seq: s } if s == seq)
            {
                c.problems.push(format!(
                    "log position {seq} holds item {}, whose record does not say so",
                    l.item
                ));
            }
        }
        out.push(c);
    }
    Ok(out)
}
