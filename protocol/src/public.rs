//! The public API's messages (JSON by default, postcard on request).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::experiment::ExperimentSpec;
use crate::trial::TrialOutcome;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExperimentState {
    Queued,
    Running,
    Done,
    Failed,
    Cancelled,
}

impl ExperimentState {
    pub fn is_final(self) -> bool {
        matches!(self, Self::Done | Self::Failed | Self::Cancelled)
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Queued => "queued",
            Self::Running => "running",
            Self::Done => "done",
            Self::Failed => "failed",
            Self::Cancelled => "cancelled",
        }
    }
}

/// Reply of `prehend/experiments/<id>`, and one element of the experiment list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub id: String,
    pub name: String,
    pub kind: String,
    pub state: ExperimentState,
    /// The current phase's name (`trials` for single-phase kinds).
    pub phase: String,
    pub phases: Vec<String>,
    /// Trials committed to the trial log (done + failed).
    pub done: u64,
    pub total: u64,
    pub failed: u64,
    /// Workers alive now (liveliness tokens seen by the coordinator).
    pub workers: u32,
    /// Wall-clock seconds since the experiment started running.
    pub elapsed_s: f64,
    /// Headline numbers the experiment reports (mean settle time, success rate, ...).
    pub scores: BTreeMap<String, f64>,
    /// Why the experiment failed, when it did.
    pub error: Option<String>,
    pub spec: ExperimentSpec,
}

/// Published on `prehend/experiments/<id>/progress`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProgressEvent {
    pub id: String,
    pub state: ExperimentState,
    pub phase: String,
    pub done: u64,
    pub total: u64,
    pub failed: u64,
    pub elapsed_s: f64,
    /// Position in the trial log that this event reflects.
    pub log_position: u64,
    pub scores: BTreeMap<String, f64>,
    /// Curve points added since the previous event (learning curves, per-object series, ...).
    pub points: Vec<CurvePoint>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// e.g. `score`, `score/cylinder`, `settle_time_s`.
    pub series: String,
    pub x: f64,
    pub y: f64,
}

/// One element of `prehend/experiments/<id>/results`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ItemView {
    pub item: u64,
    pub phase: String,
    pub attempts: u32,
    /// `pending`, `done` or `failed`.
    pub state: String,
    /// Position in the trial log, once committed.
    pub seq: Option<u64>,
    pub worker: Option<String>,
    pub outcome: Option<TrialOutcome>,
    pub error: Option<String>,
    /// A short category of the outcome (for the distribution a dashboard draws).
    pub category: Option<String>,
}

/// Reply of `prehend/experiments/<id>/items/<item>`: one item with the spec it ran.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ItemDetail {
    pub view: ItemView,
    pub spec: crate::trial::TrialSpec,
}

/// Published on `prehend/stats` about once a second.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Trials committed per second over the last interval.
    pub trials_per_s: f64,
    pub committed_total: u64,
    pub queued: u64,
    pub leased: u64,
    pub workers: Vec<String>,
}

/// A model snapshot as served on `prehend/models/<id>/<model>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelSnapshot {
    pub experiment: String,
    pub model: String,
    pub version: u64,
    /// The trial-log position (count of committed outcomes) this snapshot reflects.
    pub log_position: u64,
    /// The model itself, as JSON text (its shape is documented per model in docs/protocol.md).
    pub body: String,
}
