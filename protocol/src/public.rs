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

/// A page of `prehend/experiments/<id>/results`: the selector parameters `from=<item>` and
/// `limit=<items>` (e.g. `…/results?from=2000;limit=500`). A page holds the items from `from`
/// on, at most `limit` of them and at most about [`ResultsPage::MAX_BYTES`] of outcomes (at
/// least one item); a client reads on from the last item + 1 until a page comes back empty.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ResultsPage {
    pub from: u64,
    pub limit: u64,
}

impl ResultsPage {
    pub const DEFAULT_LIMIT: u64 = 1000;
    /// A page is read under the coordinator's state lock: kept small enough not to stall leases.
    pub const MAX_LIMIT: u64 = 10_000;
    pub const MAX_BYTES: usize = 4 << 20;

    pub fn from_parameters(params: &str) -> Result<Self, crate::ProtocolError> {
        let mut page = ResultsPage {
            from: 0,
            limit: Self::DEFAULT_LIMIT,
        };
        for pair in params.split(['&', ';']) {
            let (key, value) = pair.split_once('=').unwrap_or((pair, ""));
            let slot = match key {
                "from" => &mut page.from,
                "limit" => &mut page.limit,
                _ => continue,
            };
            *slot = value.parse().map_err(|_| {
                crate::ProtocolError::Invalid(format!(
                    "{key}={} is not a whole number",
                    crate::experiment::excerpt(value)
                ))
            })?;
        }
        if !(1..=Self::MAX_LIMIT).contains(&page.limit) {
            return Err(crate::ProtocolError::Invalid(format!(
                "limit={} is out of range (1..={})",
                page.limit,
                Self::MAX_LIMIT
            )));
        }
        Ok(page)
    }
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
    /// Seconds the oldest report still waiting for its acknowledgement has waited (none when
    /// every report is acknowledged). Absent from older coordinators.
    #[serde(default)]
    pub oldest_unacked_report_s: Option<f64>,
}

/// Reply of `prehend/coordinator`: what the coordinator's store work is doing now, so that a
/// stall shows before the watchdog ends the coordinator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Health {
    /// Reports received and not acknowledged yet (their commit group is still running).
    pub unacked_reports: u64,
    /// Seconds the oldest of them has waited; none when there is none.
    pub oldest_unacked_report_s: Option<f64>,
    /// A commit group, flush or archive move that runs longer than this stops the coordinator
    /// (status 70), to be restarted by its supervisor.
    pub stall_timeout_s: f64,
    /// The store work running now, the longest-running first.
    pub busy: Vec<Busy>,
}

/// One piece of store work in progress.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Busy {
    /// `commit group`, `archive move` or `flush`.
    pub task: String,
    /// The stage it is in: `commit`, `flush`, `apply`, `flush the ends`, `move`.
    pub stage: String,
    pub detail: String,
    pub elapsed_s: f64,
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

#[cfg(test)]
mod page_tests {
    use super::ResultsPage;

    #[test]
    fn page_parameters_parse_and_bad_ones_are_named() {
        let p = ResultsPage::from_parameters("").unwrap();
        assert_eq!((p.from, p.limit), (0, ResultsPage::DEFAULT_LIMIT));
        let p = ResultsPage::from_parameters("enc=json;from=20;limit=5").unwrap();
        assert_eq!((p.from, p.limit), (20, 5));
        for (bad, needle) in [
            ("from=-1", "from=-1"),
            ("limit=abc", "limit=abc"),
            ("limit=0", "out of range"),
            ("limit=100000", "out of range"),
            ("from=", "from="),
        ] {
            let e = ResultsPage::from_parameters(bad).unwrap_err().to_string();
            assert!(e.contains(needle), "{bad}: {e}");
        }
    }
}
