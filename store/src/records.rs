//! The records kept in the trees (postcard, internal to the store).

use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::public::ExperimentState;
use prehend_protocol::trial::{TrialOutcome, TrialSpec};
use serde::{Deserialize, Serialize, de::DeserializeOwned};

use crate::StoreError;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentRecord {
    pub id: String,
    pub spec: ExperimentSpec,
    pub state: ExperimentState,
    /// Index of the current phase.
    pub phase: u32,
    pub created_unix: u64,
    /// Wall seconds spent running before the last coordinator restart.
    pub elapsed_before_s: f64,
    pub error: Option<String>,
    /// What a finished experiment's status shows, written when it ends: a restart answers
    /// from it, and replays the log only when the experiment's learned state is asked for.
    #[serde(default)]
    pub summary: Option<Summary>,
}

/// A finished experiment's counts and scores.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub done: u64,
    pub failed: u64,
    /// Items planned (the next item's number).
    pub planned: u64,
    pub total: u64,
    pub log_position: u64,
    pub scores: std::collections::BTreeMap<String, f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ItemRecord {
    pub phase: u32,
    pub spec: TrialSpec,
    pub state: ItemState,
    pub attempts: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ItemState {
    Pending,
    Done { seq: u64 },
    Failed { seq: u64 },
}

/// One entry of the trial log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoggedOutcome {
    pub item: u64,
    pub attempt: u32,
    pub worker: String,
    pub result: Result<TrialOutcome, String>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct CommitRequest {
    pub exp: String,
    pub item: u64,
    pub attempt: u32,
    pub worker: String,
    pub result: Result<TrialOutcome, String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommitOutcome {
    Committed { seq: u64 },
    Duplicate,
    UnknownItem,
}

pub(crate) fn encode<T: Serialize>(value: &T) -> Vec<u8> {
    postcard::to_stdvec(value).expect("postcard encoding of an owned record")
}

pub(crate) fn decode<T: DeserializeOwned>(
    tree: &'static str,
    bytes: &[u8],
) -> Result<T, StoreError> {
    postcard::from_bytes(bytes).map_err(|e| StoreError::Corrupt {
        tree,
        message: e.to_string(),
    })
}

/// Experiment records are few and carry the experiment spec, which grows as kinds are added:
/// JSON keeps old records readable when a spec gains an optional field.
pub(crate) fn encode_json<T: Serialize>(value: &T) -> Vec<u8> {
    serde_json::to_vec(value).expect("JSON encoding of an owned record")
}

pub(crate) fn decode_json<T: DeserializeOwned>(
    tree: &'static str,
    bytes: &[u8],
) -> Result<T, StoreError> {
    serde_json::from_slice(bytes).map_err(|e| StoreError::Corrupt {
        tree,
        message: e.to_string(),
    })
}
