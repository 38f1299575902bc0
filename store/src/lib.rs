//! Prehend's embedded store on sled: experiments, work items, the append-only trial log and
//! versioned model snapshots.
//!
//! sled stays behind this crate's narrow API (DESIGN.md: sled 0.34 has open reports of stores that
//! will not reopen after an abrupt stop). Durability comes only from [`Store::flush`]: callers
//! group many commits per flush and acknowledge nothing before it returns.

mod archive;
mod block;
pub mod export;
mod keys;
pub mod migrate;
mod records;

use std::collections::btree_map::Entry as BTreeEntry;
use std::collections::hash_map::Entry;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use sled::transaction::{ConflictableTransactionError, TransactionError};

use block::Block;

pub use records::{
    CommitOutcome, CommitRequest, ExperimentRecord, ItemRecord, ItemState, LoggedOutcome, Summary,
};

/// sled's page cache, counted as on-disk bytes; what it holds in memory is several times more.
const CACHE_BYTES: u64 = 16 << 20;

/// Bumped whenever a record layout changes; a store written by another schema is refused.
/// Schema 5 moved the trial log out of sled into files and added the archive (`archive.rs`);
/// schema 6 keeps items in blocks of 64 per sled key (`block.rs`). Both keep every record of
/// schema 4: an older store is brought up to date on open, and marked 6 (an older build would
/// find no log, or no items).
pub const SCHEMA_VERSION: u32 = 6;
/// The first schema whose trial log is in files.
const LOG_IN_FILES_SINCE: u32 = 5;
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
    #[error(
        "the store at {path} holds experiments drawn with another secret; give no --secret to \
         keep it, or start a fresh --store to use this one"
    )]
    Secret { path: PathBuf },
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
    models: sled::Tree,
    /// The trial logs, and absorbed items moved out of sled.
    archive: archive::Archive,
    /// Held by `commit`, the one writer of trial logs and item states, and by whatever else
    /// rewrites a block of items (`put_items`, `drop_archived_blocks`).
    writer: Mutex<()>,
    /// The first write that failed with an I/O error (a full disk, say): see
    /// [`Store::write_failure`].
    write_failure: Mutex<Option<String>>,
    /// Held through each flush: see [`Store::flush`].
    flusher: Mutex<()>,
    /// See [`Store::secret`].
    secret: std::sync::atomic::AtomicU64,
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
            models: tree("models")?,
            archive: archive::Archive::new(path),
            db,
            writer: Mutex::new(()),
            write_failure: Mutex::new(None),
            flusher: Mutex::new(()),
            secret: Default::default(),
        };
        store.check_schema()?;
        store.load_secret()?;
        for exp in store.archive.experiments()? {
            store.repair_log(&exp)?;
        }
        Ok(store)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The coordinator's secret: seeds that no worker may derive (the canonical kind's
    /// demonstrations and splits) are drawn from it and the experiment's public seed, through a
    /// keyed one-way function. Drawn from the OS the first time this build opens the store,
    /// kept in `meta`, never sent on the network (exports carry it).
    pub fn secret(&self) -> u64 {
        self.secret.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Sets the secret (an operator's `--secret`, to repeat a run). A store that holds
    /// experiments keeps the secret they were drawn with: another one is refused.
    pub fn set_secret(&self, secret: u64) -> Result<()> {
        if secret == self.secret() {
            return Ok(());
        }
        if !self.experiments.is_empty() {
            return Err(StoreError::Secret {
                path: self.path.clone(),
            });
        }
        self.meta.insert(keys::SECRET, &secret.to_be_bytes())?;
        self.db.flush()?;
        self.secret
            .store(secret, std::sync::atomic::Ordering::Relaxed);
        Ok(())
    }

    fn load_secret(&self) -> Result<()> {
        let secret = match self.meta.get(keys::SECRET)? {
            Some(v) => {
                u64::from_be_bytes(v.as_ref().try_into().map_err(|_| StoreError::Corrupt {
                    tree: "meta",
                    message: "the secret is not 8 bytes".into(),
                })?)
            }
            None => {
                // RandomState is seeded from the OS: no random-number crate for one draw.
                use std::hash::{BuildHasher, Hasher};
                let fresh = std::collections::hash_map::RandomState::new()
                    .build_hasher()
                    .finish();
                if !self.experiments.is_empty() {
                    // A store of an earlier build: its canonical experiments drew their
                    // demonstrations without a secret and do not replay (docs/canonical.md).
                    eprintln!(
                        "note: the store at {} had no secret; one is drawn now",
                        self.path.display()
                    );
                }
                self.meta.insert(keys::SECRET, &fresh.to_be_bytes())?;
                self.db.flush()?;
                fresh
            }
        };
        self.secret
            .store(secret, std::sync::atomic::Ordering::Relaxed);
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
        if let Err(e @ (StoreError::Io(_) | StoreError::Archive(_))) = &result {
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

    /// Plans new work items (not yet leased), or overwrites items, atomically. A transaction,
    /// not a `sled::Batch`: sled 0.34 keeps kilobytes per key in memory after large batches
    /// (`examples/sled_memory.rs`).
    pub fn put_items(&self, exp: &str, items: &[(u64, ItemRecord)]) -> Result<()> {
        // A block may hold items being committed: its read-modify-write is the writer's.
        let _writer = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        let mut blocks: BTreeMap<u64, Block> = BTreeMap::new();
        for (item, rec) in items {
            let b = block::of(*item);
            let blk = match blocks.entry(b) {
                BTreeEntry::Occupied(e) => e.into_mut(),
                BTreeEntry::Vacant(e) => e.insert(self.block(exp, b)?.unwrap_or(Block::empty(b))),
            };
            blk.set(*item, records::encode(rec));
        }
        let written = self.write_blocks(blocks.iter().map(|(b, blk)| (exp, *b, blk)), &[]);
        self.written(written)
    }

    /// One block of items, if sled holds it.
    fn block(&self, exp: &str, b: u64) -> Result<Option<Block>> {
        self.items
            .get(keys::item_block(exp, b))?
            .map(|raw| Block::decode(b, &raw))
            .transpose()
    }

    /// Writes blocks of items, and deletes the `items` keys `removed`, in one transaction.
    fn write_blocks<'a>(
        &self,
        blocks: impl Iterator<Item = (&'a str, u64, &'a Block)>,
        removed: &[sled::IVec],
    ) -> Result<()> {
        let encoded: Vec<(Vec<u8>, Vec<u8>)> = blocks
            .map(|(exp, b, blk)| (keys::item_block(exp, b), blk.encode()))
            .collect();
        let result = self.items.transaction(|tx| {
            for (k, v) in &encoded {
                tx.insert(k.as_slice(), v.as_slice())?;
            }
            for k in removed {
                tx.remove(k)?;
            }
            Ok::<_, ConflictableTransactionError<StoreError>>(())
        });
        match result {
            Ok(()) => Ok(()),
            Err(TransactionError::Abort(e)) => Err(e),
            Err(TransactionError::Storage(e)) => Err(StoreError::Io(e)),
        }
    }

    pub fn item(&self, exp: &str, item: u64) -> Result<Option<ItemRecord>> {
        // sled first: a record being archived is in the archive before it leaves sled.
        let b = block::of(item);
        if let Some(raw) = self.items.get(keys::item_block(exp, b))?
            && let Some(v) = Block::find(b, &raw, item)?
        {
            return records::decode("items", v).map(Some);
        }
        self.archive
            .of(exp)?
            .items
            .get(item)?
            .map(|v| records::decode("items", &v))
            .transpose()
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
        Numbered::new(self, exp, from)
    }

    /// Commits a group of outcomes: their entries go to the end of each experiment's trial
    /// log, durably, and then their items are marked committed in one transaction.
    ///
    /// Idempotent on (experiment, item): an item already committed yields
    /// [`CommitOutcome::Duplicate`] and writes nothing. The items' new states are durable only
    /// after [`Store::flush`]; a log entry whose item is still pending after a crash is dropped
    /// when the store is opened again (`repair_log`). After an error, reopen the store.
    pub fn commit(&self, group: &[CommitRequest]) -> Result<Vec<CommitOutcome>> {
        // Only this turns items from pending to committed, so their states read here stay true.
        let _writer = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        let mut results = Vec::with_capacity(group.len());
        // The blocks read, and whether one of their items was marked.
        let mut blocks: HashMap<(&str, u64), (Option<Block>, bool)> = HashMap::new();
        let mut logs: HashMap<&str, (Arc<archive::ExpArchive>, Vec<Vec<u8>>)> = HashMap::new();
        type Pending<'a> = &'a (Arc<archive::ExpArchive>, Vec<Vec<u8>>);
        for req in group {
            if !logs.contains_key(req.exp.as_str()) {
                logs.insert(&req.exp, (self.archive.of(&req.exp)?, Vec::new()));
            }
            let (a, entries) = logs.get_mut(req.exp.as_str()).expect("inserted above");
            let b = block::of(req.item);
            let (blk, marked) = match blocks.entry((req.exp.as_str(), b)) {
                Entry::Occupied(e) => e.into_mut(),
                Entry::Vacant(e) => e.insert((self.block(&req.exp, b)?, false)),
            };
            let Some(raw) = blk.as_ref().and_then(|blk| blk.get(req.item)) else {
                // Only committed items are archived.
                results.push(if req.item < a.items.len() {
                    CommitOutcome::Duplicate
                } else {
                    CommitOutcome::UnknownItem
                });
                continue;
            };
            // A second report of an item in this group finds the first one's mark.
            let mut rec: ItemRecord = records::decode("items", raw)?;
            if rec.state != ItemState::Pending {
                results.push(CommitOutcome::Duplicate);
                continue;
            }
            let seq = a.log.len() + entries.len() as u64;
            rec.state = if req.result.is_ok() {
                ItemState::Done { seq }
            } else {
                ItemState::Failed { seq }
            };
            rec.attempts = rec.attempts.max(req.attempt);
            entries.push(records::encode(&LoggedOutcome {
                item: req.item,
                attempt: req.attempt,
                worker: req.worker.clone(),
                result: req.result.clone(),
            }));
            blk.as_mut()
                .expect("read above")
                .set(req.item, records::encode(&rec));
            *marked = true;
            results.push(CommitOutcome::Committed { seq });
        }
        let logged: Vec<(u64, Pending)> = logs.values().map(|l| (l.0.log.len(), l)).collect();
        let appended = logged
            .iter()
            .try_for_each(|(first, (a, entries))| a.log.append(*first, entries).map(drop));
        if appended.is_err() {
            // Entries whose items will not be marked: take them back (else the next open does).
            for (first, (a, _)) in &logged {
                let _ = a.log.truncate(*first);
            }
        }
        // After a failed transaction some marks may be in sled's memory: the entries stay, and
        // the caller stops (a reopen keeps exactly the entries whose marks reached disk).
        let written = appended.and_then(|()| {
            let marked = blocks.iter().filter_map(|((exp, b), (blk, marked))| {
                Some((*exp, *b, blk.as_ref().filter(|_| *marked)?))
            });
            self.write_blocks(marked, &[])
        });
        self.written(written).map(|()| results)
    }

    /// Closes the files of an experiment nothing writes to any more (a finished one): each open
    /// experiment holds four file descriptors. They open again on the next read.
    pub fn release(&self, exp: &str) {
        self.archive.release(exp);
    }

    /// Number of outcomes in an experiment's trial log.
    pub fn log_len(&self, exp: &str) -> Result<u64> {
        Ok(self.archive.of(exp)?.log.len())
    }

    /// The trial log's entry at position `seq`.
    pub fn outcome(&self, exp: &str, seq: u64) -> Result<Option<LoggedOutcome>> {
        self.archive
            .of(exp)?
            .log
            .get(seq)?
            .map(|v| records::decode("log", &v))
            .transpose()
    }

    /// The trial log of one experiment, in commit order, starting at position `from`.
    pub fn log(
        &self,
        exp: &str,
        from: u64,
    ) -> impl Iterator<Item = Result<(u64, LoggedOutcome)>> + '_ {
        let log = self.archive.of(exp);
        let mut next = from;
        std::iter::from_fn(move || {
            let entry = match &log {
                Ok(a) => a.log.get(next).transpose()?,
                Err(e) => Err(StoreError::Archive(e.to_string())),
            };
            let n = next;
            next = if entry.is_ok() { n + 1 } else { u64::MAX };
            Some(entry.and_then(|v| Ok((n, records::decode("log", &v)?))))
        })
    }

    /// Moves the records of items that will never change again out of sled into the
    /// archive: those numbered below `items_below`, up to the first one not committed yet.
    /// Reads find them in either place throughout; the caller passes a bound below which
    /// nothing is needed at recovery (a durable checkpoint's). Moves at most `max` (so that
    /// one call takes bounded time); returns how many moved.
    pub fn archive(&self, exp: &str, items_below: u64, max: u64) -> Result<u64> {
        const CHUNK: u64 = 4096;
        let a = self.archive.of(exp)?;
        let seg = &a.items;
        let committed = |v: &[u8]| {
            records::decode::<ItemRecord>("items", v).map(|r| r.state != ItemState::Pending)
        };
        let below = items_below.min(seg.len().saturating_add(max));
        // Blocks a crash left in sled after their items reached the archive.
        self.drop_archived_blocks(exp, seg.len().saturating_sub(CHUNK), seg.len())?;
        let mut moved = 0;
        loop {
            let start = seg.len();
            if start >= below {
                return Ok(moved);
            }
            let mut values = Vec::new();
            let mut stopped = false;
            // Scans start at the archive's end, never at 0: sled walks the empty nodes deleted
            // keys leave, so a scan from 0 costs what was ever archived.
            let blocks = self
                .items
                .range(keys::item_block(exp, block::of(start))..keys::exp_end(exp))
                .take((CHUNK / block::ITEMS) as usize);
            'blocks: for kv in blocks {
                let (k, v) = kv?;
                for (n, v) in Block::decode(keys::suffix_u64(&k), &v)?.into_entries() {
                    let next = start + values.len() as u64;
                    if n < next {
                        continue; // archived before, its block kept for later items
                    }
                    if n != next || n >= below || !committed(&v)? {
                        stopped = true;
                        break 'blocks;
                    }
                    values.push(v);
                }
            }
            if values.is_empty() {
                return Ok(moved);
            }
            // The marks read above must be durable before their copies are.
            self.flush()?;
            let end = seg.append(start, &values)?;
            moved += values.len() as u64;
            self.drop_archived_blocks(exp, start, end)?;
            self.flush()?;
            if stopped {
                return Ok(moved);
            }
        }
    }

    /// Deletes from sled the blocks among items `from..end` whose every record is archived
    /// (all below `end`). A block also holding later items stays until they are archived.
    fn drop_archived_blocks(&self, exp: &str, from: u64, end: u64) -> Result<()> {
        if from >= end {
            return Ok(());
        }
        // Under the writer, so that no item is planned into a block being deleted.
        let _writer = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        let mut batch = sled::Batch::default();
        for b in block::of(from)..=block::of(end - 1) {
            let key = keys::item_block(exp, b);
            if let Some(raw) = self.items.get(&key)?
                && Block::last_in(b, &raw)?.is_some_and(|last| last < end)
            {
                batch.remove(key);
            }
        }
        let r = self.items.apply_batch(batch);
        self.written(r.map_err(StoreError::Io))
    }

    /// Drops trial-log entries at the log's end whose items are not marked committed: a
    /// crash came between writing the entries and marking the items (`commit`).
    fn repair_log(&self, exp: &str) -> Result<()> {
        let log = &self.archive.of(exp)?.log;
        let mut n = log.len();
        while n > 0 {
            let entry = log.get(n - 1).and_then(|v| {
                v.map(|v| records::decode::<LoggedOutcome>("log", &v))
                    .transpose()
            });
            let marked = match entry {
                Ok(Some(e)) => self.item(exp, e.item)?.is_some_and(|r| {
                    matches!(r.state, ItemState::Done { seq } | ItemState::Failed { seq } if seq == n - 1)
                }),
                Ok(None) | Err(StoreError::Corrupt { .. }) => false,
                Err(e) => return Err(e),
            };
            if marked {
                break;
            }
            n -= 1;
        }
        if n < log.len() {
            tracing::warn!(
                exp,
                dropped = log.len() - n,
                "dropping trial-log entries of a commit cut short (never acknowledged)"
            );
            log.truncate(n)?;
        }
        Ok(())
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
        for (what, name) in [("log", "log"), ("archive", "items")] {
            let (entries, bytes) = self.archive.usage(name);
            out.push(Usage {
                what: what.into(),
                entries,
                bytes,
            });
        }
        Ok(out)
    }

    /// Makes every write so far durable. Blocks the calling thread (async callers: run it on
    /// a blocking thread); group many commits per call.
    ///
    /// sled's `flush_async` is never used: it runs the flush on sled's own I/O pool, whose
    /// threads then wait for buffer writes queued on that same pool, and with seven flushes
    /// waiting the pool grows no thread to run the writes (sled#1241: a coordinator hung for an
    /// hour so). A blocking flush waits on the caller's thread and leaves sled's pool free.
    /// Flushes take turns: one flusher at a time, and a flush that waited for another still
    /// flushes (what it must make durable may have been written after the other began).
    pub fn flush(&self) -> Result<()> {
        let _turn = self.flusher.lock().unwrap_or_else(|p| p.into_inner());
        self.written(self.db.flush().map(drop).map_err(StoreError::Io))
    }
}

/// The items of one experiment from number `from` on, in order, decoded: the archived ones,
/// then sled's. Items archived meanwhile leave a gap in sled's blocks, which sends the cursor
/// back to the archive (they reach it before they leave sled).
struct Numbered<'a> {
    store: &'a Store,
    exp: String,
    archive: Option<Arc<archive::ExpArchive>>,
    next: u64,
    /// sled's blocks from the cursor on, and the rest of the last one read.
    sled: Option<sled::Iter>,
    block: VecDeque<(u64, Vec<u8>)>,
    error: Option<StoreError>,
}

impl<'a> Numbered<'a> {
    fn new(store: &'a Store, exp: &str, from: u64) -> Self {
        let (archive, error) = match store.archive.of(exp) {
            Ok(a) => (Some(a), None),
            Err(e) => (None, Some(e)),
        };
        Self {
            store,
            exp: exp.to_string(),
            archive,
            next: from,
            sled: None,
            block: VecDeque::new(),
            error,
        }
    }

    fn archived(&self, n: u64) -> bool {
        self.archive.as_ref().is_some_and(|a| n < a.items.len())
    }

    fn step(&mut self) -> Result<Option<(u64, ItemRecord)>> {
        let tree = &self.store.items;
        loop {
            if self.archived(self.next) {
                self.sled = None;
                self.block.clear();
                let n = self.next;
                let a = self.archive.as_ref().expect("archived");
                let v = a.items.get(n)?;
                let v = v.ok_or_else(|| StoreError::Archive(format!("item {n} vanished")))?;
                self.next += 1;
                return Ok(Some((n, records::decode("items", &v)?)));
            }
            if let Some((n, v)) = self.block.pop_front() {
                if n < self.next || (n > self.next && self.archived(self.next)) {
                    continue;
                }
                self.next = n + 1;
                return Ok(Some((n, records::decode("items", &v)?)));
            }
            let (exp, next) = (&self.exp, self.next);
            let it = self.sled.get_or_insert_with(|| {
                tree.range(keys::item_block(exp, block::of(next))..keys::exp_end(exp))
            });
            match it.next().transpose()? {
                Some((k, v)) => {
                    self.block = Block::decode(keys::suffix_u64(&k), &v)?
                        .into_entries()
                        .into()
                }
                None if self.archived(self.next) => continue,
                None => return Ok(None),
            }
        }
    }
}

impl Iterator for Numbered<'_> {
    type Item = Result<(u64, ItemRecord)>;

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
