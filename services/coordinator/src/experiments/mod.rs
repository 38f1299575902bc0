//! Experiment kinds. Each one plans work items phase by phase and absorbs committed outcomes in
//! commit order. Absorbing is deterministic, so a restart rebuilds an experiment exactly by
//! replaying its trial log.

pub mod grasp_demo;
pub mod haptic;
mod trials;

use std::collections::BTreeMap;

use prehend_protocol::ErrorReply;
use prehend_protocol::experiment::{ExperimentKind, ExperimentSpec};
use prehend_protocol::public::CurvePoint;
use prehend_protocol::trial::{TrialOutcome, TrialSpec};

/// What an experiment wants next.
pub enum Plan {
    /// New items to queue.
    Items(Vec<Planned>),
    /// Nothing new until more outstanding items are committed.
    Wait,
    /// Every phase is complete.
    Done,
}

#[derive(Debug, Clone)]
pub struct Planned {
    pub phase: u32,
    pub spec: TrialSpec,
}

/// A committed outcome, handed to [`Experiment::absorb`] in commit order.
pub struct Committed<'a> {
    pub item: u64,
    pub seq: u64,
    pub phase: u32,
    pub spec: &'a TrialSpec,
    pub result: &'a Result<TrialOutcome, String>,
}

pub trait Experiment: Send {
    /// Names of the phases, in order.
    fn phases(&self) -> Vec<String>;
    /// Index of the phase now running.
    fn phase(&self) -> u32;
    /// Trials the whole experiment will run (for progress bars).
    fn total(&self) -> u64;
    /// Called at recovery for every item already planned, in item order, before the replay.
    fn restore(&mut self, item: u64, planned: &Planned);
    /// Called whenever the experiment has no queued items. `outstanding` counts items planned
    /// but not committed yet.
    fn plan(&mut self, next_item: u64, outstanding: u64) -> Result<Plan, String>;
    /// Absorbs one committed outcome; returns curve points for live progress.
    fn absorb(&mut self, c: &Committed) -> Vec<CurvePoint>;
    /// Headline numbers for status and progress.
    fn scores(&self) -> BTreeMap<String, f64>;
    /// Names of the models this experiment serves on `prehend/models/<id>/<name>`.
    fn model_names(&self) -> Vec<String> {
        Vec::new()
    }
    /// A model's current snapshot as JSON text, with its version.
    fn model(&self, _name: &str) -> Option<(u64, String)> {
        None
    }
    /// Names of the policies this experiment serves on `prehend/policies/<id>/<name>`.
    fn policy_names(&self) -> Vec<String> {
        Vec::new()
    }
    /// Answers `prehend/policies/<id>/<name>`: JSON query in, JSON answer out.
    fn policy(&self, name: &str, _query: &[u8]) -> Result<Vec<u8>, ErrorReply> {
        Err(ErrorReply::not_found(format!(
            "this experiment serves no policy named '{name}'"
        )))
    }
}

/// Planning for single-phase kinds: every item at once, then wait for them, then done.
pub fn plan_single_phase(
    planned: &mut u64,
    total: u64,
    next_item: u64,
    outstanding: u64,
    spec_for: impl Fn(u64) -> TrialSpec,
) -> Plan {
    if *planned < total {
        let items = (next_item..next_item + (total - *planned))
            .map(|i| Planned {
                phase: 0,
                spec: spec_for(i),
            })
            .collect();
        *planned = total;
        return Plan::Items(items);
    }
    if outstanding > 0 {
        Plan::Wait
    } else {
        Plan::Done
    }
}

pub fn create(spec: &ExperimentSpec) -> Result<Box<dyn Experiment>, String> {
    Ok(match spec.kind {
        ExperimentKind::Smoke | ExperimentKind::Null => Box::new(trials::Trials::new(spec)),
        ExperimentKind::Haptic => Box::new(haptic::Haptic::new(spec)?),
        ExperimentKind::GraspDemo => Box::new(grasp_demo::GraspDemo::new(spec)),
    })
}
