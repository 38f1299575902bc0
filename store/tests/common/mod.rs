//! Helpers shared by the store's integration tests.
#![allow(dead_code)]

use prehend_protocol::trial::{TrialOutcome, TrialSpec};
use prehend_store::*;

/// Opens a store, waiting while a `Store` just dropped still holds sled's file lock (sled's
/// flusher thread lets it go a moment after the drop).
pub fn open_store(path: &std::path::Path) -> Store {
    for _ in 0..100 {
        match Store::open(path) {
            Err(StoreError::InUse { .. }) => {
                std::thread::sleep(std::time::Duration::from_millis(50))
            }
            other => return other.unwrap(),
        }
    }
    panic!("{} stayed in use", path.display())
}

pub fn item(phase: u32) -> ItemRecord {
    ItemRecord {
        phase,
        spec: TrialSpec::Null,
        state: ItemState::Pending,
        attempts: 0,
    }
}

pub fn req(exp: &str, item: u64) -> CommitRequest {
    CommitRequest {
        exp: exp.into(),
        item,
        attempt: 1,
        worker: "w".into(),
        result: Ok(TrialOutcome::Null),
    }
}

/// Commits `reqs`, each for the first time, and makes them durable.
pub fn commit_fresh(store: &Store, reqs: &[CommitRequest]) {
    let outcomes = store.commit(reqs).unwrap();
    assert!(
        outcomes
            .iter()
            .all(|o| matches!(o, CommitOutcome::Committed { .. })),
        "{outcomes:?}"
    );
    store.flush().unwrap();
}
