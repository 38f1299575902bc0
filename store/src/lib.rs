//! Prehend's embedded store on sled: experiments, work items, the append-only trial log and
//! versioned model snapshots.
//!
//! sled stays behind this crate's narrow API (DESIGN.md: sled 0.34 has open reports of stores that
//! will not reopen after an abrupt stop). Durability comes only from [`Store::flush`]: callers
//! group many commits per flush and acknowledge nothing before it returns.

mod archive;
pub mod export;
mod keys;
pub mod migrate;
mod records;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use sled::transaction::{ConflictableTransactionError, TransactionError, Transactional};

pub use records::{
    CommitOutcome, CommitRequest, ExperimentRecord, ItemRecord, ItemState, LoggedOutcome,
};

/// sled's page cache, counted as on-disk bytes; what it holds in memory is several times more.
const CACHE_BYTES: u64 = 16 << 20;

/// Bumped whenever a record layout changes; a store written by another schema is refused.
/// Schema 5 added the archive (`archive.rs`) and kept every record of schema 4, so a schema-4
/// store is taken as it is and marked 5 (an older build would miss archived records).
pub const SCHEMA_VERSION: u32 = 5;
/// The oldest schema whose records are this schema's: stores and exports of it are read as
/// they are.
pub const SAME_RECORDS_SINCE: u32 = 4;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error(
        "cannot open the store at {path}: {source}. If a previous run was killed, retry once; if it \
         still fails, move the directory aside and start with a fresh --store"
    )]
    Open { path: PathBuf, source: sled::Error },
    #[error(
        "the store at {path} is in use by another process: a coordinator (or `prehend up`) is \
         running on it. Stop that process first, or use it: point workers and clients at it with \
         --connect. (A second coordinator on another store under the same prefix would split \
         the workers between two experiment lists.)"
    )]
    InUse { path: PathBuf },
    #[error(
        "the store at {path} has schema version {found}, but this build of prehend reads version \
         {expected}; {}", schema_advice(*found)
    )]
    Schema {
        path: PathBuf,
        found: u32,
        expected: u32,
    },
    #[error("store I/O error: {0}")]
    Io(#[from] sled::Error),
    #[error("writing the export: {0}")]
    Export(String),
    #[error("archive: {0}")]
    Archive(String),
    #[error("corrupt record in tree '{tree}': {message}")]
    Corrupt { tree: &'static str, message: String },
}

pub type Result<T> = std::result::Result<T, StoreError>;

fn schema_advice(found: u32) -> String {
    if found == migrate::FROM_SCHEMA {
        "copy it into a new store with `prehend store migrate OLD_DIR NEW_DIR` (smoke, null and \
         grasp-demo experiments are copied whole; haptic experiments are re-queued from their spec), \
         then start the coordinator on NEW_DIR"
            .into()
    } else {
        "use a prehend release that matches it, or a fresh --store".into()
    }
}

/// What one tree (or one model name) holds: see [`Store::usage`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Usage {
    pub what: String,
    pub entries: u64,
    pub bytes: u64,
}

pub struct Store {
    path: PathBuf,
    db: sled::Db,
    meta: sled::Tree,
    experiments: sled::Tree,
    items: sled::Tree,
    outcomes: sled::Tree,
    models: sled::Tree,
    /// Absorbed items and old log entries, out of sled.
    archive: archive::Archive,
    /// Next trial-log position per experiment, recovered from the log on first use.
    next_seq: Mutex<HashMap<String, u64>>,
    /// The first write that failed with an I/O error (a full disk, say): see
    /// [`Store::write_failure`].
    write_failure: Mutex<Option<String>>,
}

impl Store {
    pub fn open(path: &Path) -> Result<Self> {
        let db = sled::Config::new()
            .path(path)
            .mode(sled::Mode::HighThroughput)
            // sled's default page cache is 1 GiB; the coordinator reads the store by key
            // (items in flight, one results page, the log's tail), so a small one serves.
            .cache_capacity(CACHE_BYTES)
            .open()
            .map_err(|source| match &source {
                // sled holds an exclusive file lock while a Db is open (0.34 wraps the
                // WouldBlock in a message).
                sled::Error::Io(e)
                    if e.kind() == std::io::ErrorKind::WouldBlock
                        || e.to_string().contains("could not acquire lock") =>
                {
                    StoreError::InUse {
                        path: path.to_path_buf(),
                    }
                }
                _ => StoreError::Open {
                    path: path.to_path_buf(),
                    source,
                },
            })?;
        let tree = |name: &str| db.open_tree(name).map_err(StoreError::Io);
        let store = Self {
            path: path.to_path_buf(),
            meta: tree("meta")?,
            experiments: tree("experiments")?,
            items: tree("items")?,
            outcomes: tree("outcomes")?,
            models: tree("models")?,
            archive: archive::Archive::new(path),
            db,
            next_seq: Mutex::new(HashMap::new()),
            write_failure: Mutex::new(None),
        };
        store.check_schema()?;
        Ok(store)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn check_schema(&self) -> Result<()> {
        match self.meta.get(keys::SCHEMA)? {
            Some(v) => {
                let found = v.as_ref().try_into().map(u32::from_be_bytes).map_err(|_| {
                    StoreError::Corrupt {
                        tree: "meta",
                        message: "schema version".into(),
                    }
                })?;
                if (SAME_RECORDS_SINCE..SCHEMA_VERSION).contains(&found) {
                    tracing::info!(found, "marking the store schema {SCHEMA_VERSION}");
                    self.meta
                        .insert(keys::SCHEMA, &SCHEMA_VERSION.to_be_bytes())?;
                    self.db.flush()?;
                } else if found != SCHEMA_VERSION {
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

    /// Sets the schema version by hand; for tests of the refusal path.
    #[doc(hidden)]
    pub fn force_schema_version(&self, version: u32) -> Result<()> {
        self.meta.insert(keys::SCHEMA, &version.to_be_bytes())?;
        self.db.flush()?;
        Ok(())
    }

    /// A fresh, never reused experiment number.
    pub fn next_experiment_number(&self) -> Result<u64> {
        let n = self.db.generate_id()? + 1;
        Ok(n)
    }

    /// The first write that failed with an I/O error, if one did. sled accepts no write after
    /// one, so the coordinator stops when it sees this, and a restart (once the disk has
    /// space, say) recovers from what is on disk.
    pub fn write_failure(&self) -> Option<String> {
        self.write_failure
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Passes a write's result through, keeping its I/O error as the first failure.
    fn written<T>(&self, result: Result<T>) -> Result<T> {
        if let Err(e @ StoreError::Io(_)) = &result {
            let mut first = self.write_failure.lock().unwrap_or_else(|p| p.into_inner());
            first.get_or_insert_with(|| e.to_string());
        }
        result
    }

    pub fn put_experiment(&self, rec: &ExperimentRecord) -> Result<()> {
        let r = self
            .experiments
            .insert(rec.id.as_bytes(), records::encode_json(rec));
        self.written(r.map(drop).map_err(StoreError::Io))
    }

    pub fn experiments(&self) -> Result<Vec<ExperimentRecord>> {
        self.experiments
            .iter()
            .map(|kv| records::decode_json("experiments", &kv?.1))
            .collect()
    }

    /// Plans new work items (not yet leased), atomically. A transaction, not a `sled::Batch`:
    /// sled 0.34 keeps kilobytes per key in memory after large batches (1.4 GB after 2^19
    /// items in batches of 4096, 0.1 GB in transactions of the same size: `examples/sled_memory.rs`).
    pub fn put_items(&self, exp: &str, items: &[(u64, ItemRecord)]) -> Result<()> {
        let encoded: Vec<(Vec<u8>, Vec<u8>)> = items
            .iter()
            .map(|(item, rec)| (keys::item(exp, *item), records::encode(rec)))
            .collect();
        let result = self.items.transaction(|tx| {
            for (k, v) in &encoded {
                tx.insert(k.as_slice(), v.as_slice())?;
            }
            Ok::<_, ConflictableTransactionError<StoreError>>(())
        });
        self.written(match result {
            Ok(()) => Ok(()),
            Err(TransactionError::Abort(e)) => Err(e),
            Err(TransactionError::Storage(e)) => Err(StoreError::Io(e)),
        })
    }

    pub fn item(&self, exp: &str, item: u64) -> Result<Option<ItemRecord>> {
        // sled first: a record being archived is in the archive before it leaves sled.
        match self.items.get(keys::item(exp, item))? {
            Some(v) => records::decode("items", &v).map(Some),
            None => self
                .archive
                .of(exp)?
                .items
                .get(item)?
                .map(|v| records::decode("items", &v))
                .transpose(),
        }
    }

    /// Every item of an experiment, in item order.
    pub fn items(&self, exp: &str) -> impl Iterator<Item = Result<(u64, ItemRecord)>> + '_ {
        self.items_from(exp, 0)
    }

    /// The items of an experiment numbered `from` and up, in item order.
    pub fn items_from(
        &self,
        exp: &str,
        from: u64,
    ) -> impl Iterator<Item = Result<(u64, ItemRecord)>> + '_ {
        Numbered::new(self, Tree::Items, exp, from)
    }

    /// Commits a group of outcomes in one transaction over `items` and `outcomes`.
    ///
    /// Idempotent on (experiment, item): an item already committed yields
    /// [`CommitOutcome::Duplicate`] and writes nothing. Nothing is durable until [`Store::flush`].
    pub fn commit(&self, group: &[CommitRequest]) -> Result<Vec<CommitOutcome>> {
        let mut next_seq = self.next_seq.lock().unwrap_or_else(|p| p.into_inner());
        for req in group {
            if !next_seq.contains_key(&req.exp) {
                let n = self.log_len(&req.exp)?;
                next_seq.insert(req.exp.clone(), n);
            }
        }
        let archives = group
            .iter()
            .map(|req| Ok((req.exp.as_str(), self.archive.of(&req.exp)?)))
            .collect::<Result<HashMap<_, _>>>()?;
        let archived_items = |exp: &str| archives.get(exp).map_or(0, |a| a.items.len());
        let result = (&self.items, &self.outcomes).transaction(|(items, outcomes)| {
            let mut seqs = next_seq.clone();
            let mut results = Vec::with_capacity(group.len());
            for req in group {
                let key = keys::item(&req.exp, req.item);
                let Some(raw) = items.get(&key)? else {
                    // Only committed items are archived.
                    let archived = req.item < archived_items(&req.exp);
                    results.push(if archived {
                        CommitOutcome::Duplicate
                    } else {
                        CommitOutcome::UnknownItem
                    });
                    continue;
                };
                let mut rec: ItemRecord =
                    records::decode("items", &raw).map_err(ConflictableTransactionError::Abort)?;
                if rec.state != ItemState::Pending {
                    results.push(CommitOutcome::Duplicate);
                    continue;
                }
                let seq = seqs.get_mut(&req.exp).expect("seeded above");
                let this = *seq;
                *seq += 1;
                rec.state = if req.result.is_ok() {
                    ItemState::Done { seq: this }
                } else {
                    ItemState::Failed { seq: this }
                };
                rec.attempts = rec.attempts.max(req.attempt);
                let logged = LoggedOutcome {
                    item: req.item,
                    attempt: req.attempt,
                    worker: req.worker.clone(),
                    result: req.result.clone(),
                };
                outcomes.insert(keys::item(&req.exp, this), records::encode(&logged))?;
                items.insert(key, records::encode(&rec))?;
                results.push(CommitOutcome::Committed { seq: this });
            }
            Ok((results, seqs))
        });
        self.written(match result {
            Ok((results, seqs)) => {
                *next_seq = seqs;
                Ok(results)
            }
            Err(TransactionError::Abort(e)) => Err(e),
            Err(TransactionError::Storage(e)) => Err(StoreError::Io(e)),
        })
    }

    /// Number of outcomes in an experiment's trial log.
    pub fn log_len(&self, exp: &str) -> Result<u64> {
        let in_sled = match self.outcomes.scan_prefix(keys::exp_prefix(exp)).next_back() {
            Some(kv) => keys::suffix_u64(&kv?.0) + 1,
            None => 0,
        };
        Ok(in_sled.max(self.archive.of(exp)?.log.len()))
    }

    /// The trial log's entry at position `seq`.
    pub fn outcome(&self, exp: &str, seq: u64) -> Result<Option<LoggedOutcome>> {
        match self.outcomes.get(keys::item(exp, seq))? {
            Some(v) => records::decode("outcomes", &v).map(Some),
            None => self
                .archive
                .of(exp)?
                .log
                .get(seq)?
                .map(|v| records::decode("outcomes", &v))
                .transpose(),
        }
    }

    /// Moves records that will never change again out of sled into the archive: the items
    /// numbered below `items_below`, up to the first one not committed yet, and the log
    /// entries before `log_below`. Reads find them in either place throughout; the caller
    /// passes bounds below which nothing is needed at recovery (a durable checkpoint's).
    pub fn archive(&self, exp: &str, items_below: u64, log_below: u64) -> Result<Archived> {
        let a = self.archive.of(exp)?;
        let committed = |v: &[u8]| {
            records::decode::<ItemRecord>("items", v).map(|r| r.state != ItemState::Pending)
        };
        Ok(Archived {
            items: self.move_prefix(&self.items, &a.items, exp, items_below, committed)?,
            log: self.move_prefix(&self.outcomes, &a.log, exp, log_below, |_| Ok(true))?,
        })
    }

    /// Moves `tree`'s records of `exp` numbered below `below` into `seg`, in order, while
    /// `movable` says so; first deleting any left behind by an interrupted move.
    fn move_prefix(
        &self,
        tree: &sled::Tree,
        seg: &archive::Segment,
        exp: &str,
        below: u64,
        movable: impl Fn(&[u8]) -> Result<bool>,
    ) -> Result<u64> {
        const CHUNK: usize = 4096;
        let mut moved = 0;
        loop {
            let chunk: Vec<(u64, sled::IVec)> = tree
                .range(keys::item(exp, 0)..keys::item(exp, below))
                .take(CHUNK)
                .map(|kv| kv.map(|(k, v)| (keys::suffix_u64(&k), v)))
                .collect::<std::result::Result<_, _>>()?;
            let full = chunk.len() == CHUNK;
            let start = seg.len();
            let mut values = Vec::new();
            let mut stopped = false;
            for (n, v) in &chunk {
                if *n < start {
                    continue;
                }
                if *n != start + values.len() as u64 || !movable(v)? {
                    stopped = true;
                    break;
                }
                values.push(v.to_vec());
            }
            let end = seg.append(start, &values)?;
            moved += values.len() as u64;
            for (n, _) in chunk.iter().take_while(|(n, _)| *n < end) {
                let r = tree.remove(keys::item(exp, *n));
                self.written(r.map(drop).map_err(StoreError::Io))?;
            }
            if stopped || !full {
                return Ok(moved);
            }
        }
    }

    /// The trial log of one experiment, in commit order, starting at position `from`.
    pub fn log(
        &self,
        exp: &str,
        from: u64,
    ) -> impl Iterator<Item = Result<(u64, LoggedOutcome)>> + '_ {
        Numbered::new(self, Tree::Log, exp, from)
    }

    /// The model snapshots of `exp` (name, version, bytes), in key order.
    pub fn models_of(
        &self,
        exp: &str,
    ) -> impl Iterator<Item = Result<(String, u64, Vec<u8>)>> + '_ {
        let exp = exp.to_string();
        self.models
            .scan_prefix(keys::exp_prefix(&exp))
            .map(move |kv| {
                let (k, v) = kv?;
                let name = keys::model_name(&exp, &k).ok_or_else(|| StoreError::Corrupt {
                    tree: "models",
                    message: "a model key without a name".into(),
                })?;
                Ok((name, keys::suffix_u64(&k), v.to_vec()))
            })
    }

    pub fn put_model(&self, exp: &str, model: &str, version: u64, body: &[u8]) -> Result<()> {
        let r = self.models.insert(keys::model(exp, model, version), body);
        self.written(r.map(drop).map_err(StoreError::Io))
    }

    /// One version of a model.
    pub fn model(&self, exp: &str, model: &str, version: u64) -> Result<Option<Vec<u8>>> {
        Ok(self
            .models
            .get(keys::model(exp, model, version))?
            .map(|v| v.to_vec()))
    }

    pub fn has_model(&self, exp: &str, model: &str, version: u64) -> Result<bool> {
        Ok(self.models.contains_key(keys::model(exp, model, version))?)
    }

    /// The newest snapshot of a model: (version, body).
    pub fn latest_model(&self, exp: &str, model: &str) -> Result<Option<(u64, Vec<u8>)>> {
        Ok(
            match self
                .models
                .scan_prefix(keys::model_prefix(exp, model))
                .next_back()
            {
                Some(kv) => {
                    let (k, v) = kv?;
                    Some((keys::suffix_u64(&k), v.to_vec()))
                }
                None => None,
            },
        )
    }

    /// The newest `n` snapshots of a model, newest first: (version, body).
    pub fn latest_models(&self, exp: &str, model: &str, n: usize) -> Result<Vec<(u64, Vec<u8>)>> {
        self.models
            .scan_prefix(keys::model_prefix(exp, model))
            .rev()
            .take(n)
            .map(|kv| {
                let (k, v) = kv?;
                Ok((keys::suffix_u64(&k), v.to_vec()))
            })
            .collect()
    }

    /// Deletes one version of a model.
    pub fn remove_model(&self, exp: &str, model: &str, version: u64) -> Result<()> {
        let r = self.models.remove(keys::model(exp, model, version));
        self.written(r.map(drop).map_err(StoreError::Io))
    }

    /// Deletes every snapshot of a model but the newest `keep`.
    pub fn keep_latest_models(&self, exp: &str, model: &str, keep: usize) -> Result<()> {
        let old: Vec<sled::IVec> = self
            .models
            .scan_prefix(keys::model_prefix(exp, model))
            .keys()
            .rev()
            .skip(keep)
            .collect::<std::result::Result<_, _>>()?;
        for k in old {
            let r = self.models.remove(k);
            self.written(r.map(drop).map_err(StoreError::Io))?;
        }
        Ok(())
    }

    /// Entries and bytes (keys and values) per tree; the `models` tree also per model name.
    pub fn usage(&self) -> Result<Vec<Usage>> {
        let mut out = Vec::new();
        for (name, tree) in [
            ("experiments", &self.experiments),
            ("items", &self.items),
            ("outcomes", &self.outcomes),
            ("models", &self.models),
        ] {
            let mut u = Usage {
                what: name.to_string(),
                entries: 0,
                bytes: 0,
            };
            let mut per_model: std::collections::BTreeMap<String, Usage> = Default::default();
            for kv in tree.iter() {
                let (k, v) = kv?;
                u.entries += 1;
                u.bytes += (k.len() + v.len()) as u64;
                if name == "models" {
                    // <exp> 0 <model> 0 <version>: group by model name, versions stripped.
                    let model = k
                        .split(|b| *b == 0)
                        .nth(1)
                        .map(|m| {
                            String::from_utf8_lossy(m)
                                .trim_end_matches(char::is_numeric)
                                .to_string()
                        })
                        .unwrap_or_default();
                    let e = per_model.entry(model.clone()).or_insert(Usage {
                        what: format!("models/{model}"),
                        entries: 0,
                        bytes: 0,
                    });
                    e.entries += 1;
                    e.bytes += (k.len() + v.len()) as u64;
                }
            }
            out.push(u);
            out.extend(per_model.into_values());
        }
        let (entries, bytes) = self.archive.usage();
        out.push(Usage {
            what: "archive".into(),
            entries,
            bytes,
        });
        Ok(out)
    }

    /// Makes every write so far durable. Group many commits per call.
    pub async fn flush(&self) -> Result<()> {
        let r = self.db.flush_async().await;
        self.written(r.map(drop).map_err(StoreError::Io))
    }

    pub fn flush_blocking(&self) -> Result<()> {
        self.written(self.db.flush().map(drop).map_err(StoreError::Io))
    }
}

/// What [`Store::archive`] moved.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Archived {
    pub items: u64,
    pub log: u64,
}

#[derive(Clone, Copy)]
enum Tree {
    Items,
    Log,
}

/// The records of one experiment in `items` or the log from number `from` on, in order,
/// decoded: the archived ones, then sled's. Records archived meanwhile leave a gap in sled's
/// keys, which sends the cursor back to the archive (they reach it before they leave sled).
struct Numbered<'a, T> {
    store: &'a Store,
    tree: Tree,
    exp: String,
    archive: Option<std::sync::Arc<archive::ExpArchive>>,
    next: u64,
    sled: Option<sled::Iter>,
    error: Option<StoreError>,
    _record: std::marker::PhantomData<T>,
}

impl<'a, T: serde::de::DeserializeOwned> Numbered<'a, T> {
    fn new(store: &'a Store, tree: Tree, exp: &str, from: u64) -> Self {
        let (archive, error) = match store.archive.of(exp) {
            Ok(a) => (Some(a), None),
            Err(e) => (None, Some(e)),
        };
        Self {
            store,
            tree,
            exp: exp.to_string(),
            archive,
            next: from,
            sled: None,
            error,
            _record: std::marker::PhantomData,
        }
    }

    fn names(&self) -> (&'a sled::Tree, &'static str) {
        match self.tree {
            Tree::Items => (&self.store.items, "items"),
            Tree::Log => (&self.store.outcomes, "outcomes"),
        }
    }

    fn segment(&self) -> Option<&archive::Segment> {
        let a = self.archive.as_deref()?;
        Some(match self.tree {
            Tree::Items => &a.items,
            Tree::Log => &a.log,
        })
    }

    fn archived(&self, n: u64) -> bool {
        self.segment().is_some_and(|s| n < s.len())
    }

    fn step(&mut self) -> Result<Option<(u64, T)>> {
        let (tree, name) = self.names();
        loop {
            if self.archived(self.next) {
                self.sled = None;
                let n = self.next;
                let v = self
                    .segment()
                    .and_then(|s| s.get(n).transpose())
                    .transpose()?;
                let v = v.ok_or_else(|| StoreError::Archive(format!("record {n} vanished")))?;
                self.next += 1;
                return Ok(Some((n, records::decode(name, &v)?)));
            }
            let (exp, next) = (&self.exp, self.next);
            let it = self
                .sled
                .get_or_insert_with(|| tree.range(keys::item(exp, next)..keys::exp_end(exp)));
            match it.next().transpose()? {
                Some((k, v)) => {
                    let n = keys::suffix_u64(&k);
                    if n > self.next && self.archived(self.next) {
                        continue;
                    }
                    self.next = n + 1;
                    return Ok(Some((n, records::decode(name, &v)?)));
                }
                None if self.archived(self.next) => continue,
                None => return Ok(None),
            }
        }
    }
}

impl<T: serde::de::DeserializeOwned> Iterator for Numbered<'_, T> {
    type Item = Result<(u64, T)>;

    fn next(&mut self) -> Option<Self::Item> {
        if let Some(e) = self.error.take() {
            self.next = u64::MAX;
            return Some(Err(e));
        }
        if self.next == u64::MAX {
            return None;
        }
        let r = self.step().transpose();
        if matches!(r, Some(Err(_)) | None) {
            self.next = u64::MAX;
        }
        r
    }
}
