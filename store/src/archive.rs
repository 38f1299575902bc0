//! Append-only files beside sled: every experiment's trial log, and the archive of absorbed
//! items moved out of sled, so that sled holds only the work in flight and the models.
//!
//! sled 0.34 keeps state in memory for every page it has ever written and reads its page table
//! back on open; both grow with what it holds (about 600 MB and 3 s to open after 5·10⁶ null
//! trials), and stay flat when old keys are deleted as new ones come (`churn` in
//! `examples/sled_memory.rs`: 54 MB and 0.08 s after 4·10⁶). Deleting costs sled as much as
//! writing (`examples/archive_speed.rs`), so the log, which never changes, is never put in sled,
//! and an item leaves sled once absorbed.
//!
//! Per experiment, `<store>/archive/<experiment id>/` holds two segments, `log` (the trial log
//! itself, entry n at position n) and `items` (a prefix of the items, from item 0, moved out of
//! sled): `<name>.seg` is the records back to back (`[u32 length][u32 crc32][value]`,
//! little-endian, the value postcard) and `<name>.idx` the byte offset of record n at 8·n. A
//! record is indexed only after the segment holding it is synced, so every indexed record is
//! whole. An item is deleted from sled only after the index is synced, so a crash leaves it in
//! sled, in the archive, or in both (then identical: archived items never change); readers look
//! in sled first and in the archive second, so an item moving between them is always found.

use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use crate::{Result, StoreError};

const HEADER: u64 = 8;

/// The archives of every experiment of one store, opened on first use.
pub(crate) struct Archive {
    dir: PathBuf,
    exps: Mutex<HashMap<String, Arc<ExpArchive>>>,
}

pub(crate) struct ExpArchive {
    pub items: Segment,
    pub log: Segment,
}

/// One append-only segment: records numbered 0..len.
pub(crate) struct Segment {
    tree: &'static str,
    dir: PathBuf,
    name: &'static str,
    files: OnceLock<Files>,
    /// Records indexed and synced; readers see only these.
    len: AtomicU64,
    /// Held by the one appender; holds the segment file's end.
    append: Mutex<u64>,
}

struct Files {
    seg: File,
    idx: File,
}

impl Archive {
    pub fn new(store_dir: &Path) -> Self {
        Self {
            dir: store_dir.join("archive"),
            exps: Mutex::new(HashMap::new()),
        }
    }

    pub fn of(&self, exp: &str) -> Result<Arc<ExpArchive>> {
        let mut exps = self.exps.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(a) = exps.get(exp) {
            return Ok(a.clone());
        }
        let dir = self.dir.join(dir_name(exp));
        let a = Arc::new(ExpArchive {
            items: Segment::open(&dir, "items")?,
            log: Segment::open(&dir, "log")?,
        });
        exps.insert(exp.to_string(), a.clone());
        Ok(a)
    }

    /// Closes an experiment's files until it is used again.
    pub fn release(&self, exp: &str) {
        self.exps
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(exp);
    }

    /// Records and bytes of segment `name` over every experiment (for `prehend store usage`).
    pub fn usage(&self, name: &str) -> (u64, u64) {
        let mut entries = 0;
        let mut bytes = 0;
        for dir in std::fs::read_dir(&self.dir).into_iter().flatten().flatten() {
            let len = |ext: &str| {
                std::fs::metadata(dir.path().join(format!("{name}.{ext}"))).map_or(0, |m| m.len())
            };
            entries += len("idx") / 8;
            bytes += len("seg") + len("idx");
        }
        (entries, bytes)
    }

    /// The experiments with files here.
    pub fn experiments(&self) -> Result<Vec<String>> {
        let entries = match std::fs::read_dir(&self.dir) {
            Ok(d) => d,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(io("reading", &self.dir, e)),
        };
        let mut out = Vec::new();
        for e in entries {
            let e = e.map_err(|e| io("reading", &self.dir, e))?;
            let name = e.file_name().to_string_lossy().into_owned();
            match exp_of_dir(&name) {
                Some(exp) => out.push(exp),
                None => tracing::warn!(name, "ignoring a directory in the archive"),
            }
        }
        Ok(out)
    }
}

/// The inverse of [`dir_name`].
fn exp_of_dir(name: &str) -> Option<String> {
    let Some(hex) = name.strip_prefix('~') else {
        return Some(name.to_string());
    };
    let bytes: Option<Vec<u8>> = (0..hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(hex.get(i..i + 2)?, 16).ok())
        .collect();
    String::from_utf8(bytes?).ok()
}

/// Experiment ids are letters, digits, '-', '_' and '.' (`ExperimentSpec::validate`); anything
/// else is hex-encoded behind a '~', which no id contains.
fn dir_name(exp: &str) -> String {
    let plain = !exp.is_empty()
        && !exp.starts_with('.')
        && exp
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b));
    if plain {
        exp.to_string()
    } else {
        let hex: String = exp.bytes().map(|b| format!("{b:02x}")).collect();
        format!("~{hex}")
    }
}

fn io(what: &str, path: &Path, e: std::io::Error) -> StoreError {
    StoreError::Archive(format!("{what} {}: {e}", path.display()))
}

fn sync_dir(dir: &Path) -> Result<()> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| io("syncing", dir, e))
}

impl Segment {
    /// Opens a segment if its files exist, dropping any record not wholly written and
    /// indexed (an append a crash interrupted).
    fn open(dir: &Path, name: &'static str) -> Result<Self> {
        let tree = if name == "items" { "items" } else { "log" };
        let seg = Self {
            tree,
            dir: dir.to_path_buf(),
            name,
            files: OnceLock::new(),
            len: AtomicU64::new(0),
            append: Mutex::new(0),
        };
        if !seg.path("idx").exists() {
            return Ok(seg);
        }
        let files = seg.open_files()?;
        let idx_len = files
            .idx
            .metadata()
            .map_err(|e| seg.io_err("reading", e))?
            .len();
        let seg_len = files
            .seg
            .metadata()
            .map_err(|e| seg.io_err("reading", e))?
            .len();
        // The index's entries are trusted back to the last one that points at a whole record
        // right after the record before it (a torn index write can leave zeros, and offset 0
        // is record 0, which checks out by itself).
        let mut count = idx_len / 8;
        let whole = |offset: u64| seg.whole_record_end(&files, offset, seg_len);
        while count > 0 {
            let at = seg.offset(&files, count - 1)?;
            let chained = match count - 1 {
                0 => at == 0,
                n => whole(seg.offset(&files, n - 1)?) == Some(at),
            };
            if chained && whole(at).is_some() {
                break;
            }
            count -= 1;
        }
        let mut end = match count {
            0 => 0,
            n => whole(seg.offset(&files, n - 1)?).expect("checked above"),
        };
        // Whole records past the index (the index is written after the records) are indexed
        // again, so nothing whole is ever cut off.
        let indexed = count;
        let mut rebuilt = Vec::new();
        while let Some(next) = whole(end) {
            rebuilt.extend_from_slice(&end.to_le_bytes());
            count += 1;
            end = next;
        }
        if indexed * 8 != idx_len || count != indexed || end != seg_len {
            tracing::warn!(
                path = %seg.path("seg").display(),
                count,
                reindexed = count - indexed,
                "a segment ends in an interrupted append; keeping its whole records"
            );
            let fix = || -> std::io::Result<()> {
                files.idx.set_len(indexed * 8)?;
                files.idx.write_all_at(&rebuilt, indexed * 8)?;
                files.seg.set_len(end)?;
                files.idx.sync_data()?;
                files.seg.sync_data()
            };
            fix().map_err(|e| seg.io_err("repairing", e))?;
        }
        seg.len.store(count, Ordering::Release);
        *seg.append.lock().unwrap_or_else(|p| p.into_inner()) = end;
        let _ = seg.files.set(files);
        Ok(seg)
    }

    fn path(&self, ext: &str) -> PathBuf {
        self.dir.join(format!("{}.{ext}", self.name))
    }

    fn io_err(&self, what: &str, e: std::io::Error) -> StoreError {
        io(what, &self.path("seg"), e)
    }

    fn open_files(&self) -> Result<Files> {
        if !self.dir.exists() {
            std::fs::create_dir_all(&self.dir).map_err(|e| io("creating", &self.dir, e))?;
            // The new directories' entries must outlive a crash like the records in them:
            // `<store>/archive/<exp>` in `archive/`, and `archive` in the store's directory.
            for dir in self.dir.ancestors().skip(1).take(2) {
                sync_dir(dir)?;
            }
        }
        let created = !self.path("idx").exists();
        let open = |ext: &str| {
            let path = self.path(ext);
            OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(|e| io("opening", &path, e))
        };
        let files = Files {
            seg: open("seg")?,
            idx: open("idx")?,
        };
        if created {
            sync_dir(&self.dir)?;
        }
        Ok(files)
    }

    /// Records archived: numbers below this are here.
    pub fn len(&self) -> u64 {
        self.len.load(Ordering::Acquire)
    }

    fn offset(&self, files: &Files, n: u64) -> Result<u64> {
        let mut b = [0u8; 8];
        files
            .idx
            .read_exact_at(&mut b, n * 8)
            .map_err(|e| self.io_err("reading the index of", e))?;
        Ok(u64::from_le_bytes(b))
    }

    /// Where the record at `offset` ends, if it is whole and its checksum matches.
    fn whole_record_end(&self, files: &Files, offset: u64, seg_len: u64) -> Option<u64> {
        let mut h = [0u8; HEADER as usize];
        files.seg.read_exact_at(&mut h, offset).ok()?;
        let len = u32::from_le_bytes(h[..4].try_into().ok()?) as u64;
        let end = offset + HEADER + len;
        if end > seg_len {
            return None;
        }
        let mut v = vec![0u8; len as usize];
        files.seg.read_exact_at(&mut v, offset + HEADER).ok()?;
        (crc32fast::hash(&v).to_le_bytes() == h[4..]).then_some(end)
    }

    /// Record `n`, if archived.
    pub fn get(&self, n: u64) -> Result<Option<Vec<u8>>> {
        if n >= self.len() {
            return Ok(None);
        }
        let files = self
            .files
            .get()
            .expect("a non-empty segment has its files open");
        let offset = self.offset(files, n)?;
        let mut h = [0u8; HEADER as usize];
        files
            .seg
            .read_exact_at(&mut h, offset)
            .map_err(|e| self.io_err("reading", e))?;
        let len = u32::from_le_bytes(h[..4].try_into().expect("4 bytes"));
        let mut v = vec![0u8; len as usize];
        files
            .seg
            .read_exact_at(&mut v, offset + HEADER)
            .map_err(|e| self.io_err("reading", e))?;
        if crc32fast::hash(&v).to_le_bytes() != h[4..] {
            return Err(StoreError::Corrupt {
                tree: self.tree,
                message: format!(
                    "archived record {n} in {} fails its checksum",
                    self.path("seg").display()
                ),
            });
        }
        Ok(Some(v))
    }

    /// Drops the records numbered `len` and up.
    pub fn truncate(&self, len: u64) -> Result<()> {
        let mut end = self.append.lock().unwrap_or_else(|p| p.into_inner());
        if len >= self.len() {
            return Ok(());
        }
        let files = self
            .files
            .get()
            .expect("a non-empty segment has its files open");
        let new_end = if len == 0 {
            0
        } else {
            self.offset(files, len)?
        };
        self.len.store(len, Ordering::Release);
        files
            .idx
            .set_len(len * 8)
            .map_err(|e| self.io_err("truncating", e))?;
        files
            .seg
            .set_len(new_end)
            .map_err(|e| self.io_err("truncating", e))?;
        files
            .idx
            .sync_data()
            .map_err(|e| self.io_err("syncing", e))?;
        files
            .seg
            .sync_data()
            .map_err(|e| self.io_err("syncing", e))?;
        *end = new_end;
        Ok(())
    }

    /// Appends records `first..first + values.len()`, durably, and returns the new length.
    /// Records already archived are skipped; a gap is an error.
    pub fn append(&self, first: u64, values: &[Vec<u8>]) -> Result<u64> {
        let mut end = self.append.lock().unwrap_or_else(|p| p.into_inner());
        let len = self.len();
        if first > len {
            return Err(StoreError::Archive(format!(
                "appending record {first} to {}, which ends at {len}",
                self.path("seg").display()
            )));
        }
        let skip = ((len - first) as usize).min(values.len());
        let values = &values[skip..];
        if values.is_empty() {
            return Ok(len);
        }
        if self.files.get().is_none() {
            let files = self.open_files()?;
            let _ = self.files.set(files);
        }
        let files = self.files.get().expect("set above");
        let mut body = Vec::with_capacity(values.iter().map(|v| v.len() + 8).sum());
        let mut index = Vec::with_capacity(values.len() * 8);
        for v in values {
            index.extend_from_slice(&(*end + body.len() as u64).to_le_bytes());
            let len = u32::try_from(v.len())
                .map_err(|_| StoreError::Archive("a record over 4 GiB".into()))?;
            body.extend_from_slice(&len.to_le_bytes());
            body.extend_from_slice(&crc32fast::hash(v).to_le_bytes());
            body.extend_from_slice(v);
        }
        let write = |file: &File, bytes: &[u8], at: u64| -> std::io::Result<()> {
            file.write_all_at(bytes, at)?;
            file.sync_data()
        };
        write(&files.seg, &body, *end).map_err(|e| self.io_err("writing", e))?;
        write(&files.idx, &index, len * 8).map_err(|e| self.io_err("writing the index of", e))?;
        *end += body.len() as u64;
        let new_len = len + values.len() as u64;
        self.len.store(new_len, Ordering::Release);
        Ok(new_len)
    }
}
