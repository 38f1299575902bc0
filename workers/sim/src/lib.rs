//! Prehend's simulated robots: rapier scenes, hands, objects, sensors, controllers and the trial
//! runners that turn a [`TrialSpec`] into a [`TrialOutcome`]. Pure: no network, no disk.

pub mod bench;
pub mod bench_render;
pub mod camera;
pub mod convert;
pub mod grasp;
pub mod hand;
pub mod kinds;
pub mod object;
pub mod physical;
pub mod scene;
pub mod smoke;
#[cfg(test)]
mod tests;

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

use prehend_protocol::trial::{TrialOutcome, TrialSpec, TrialType};
use prehend_protocol::work::ModelRef;

#[derive(Debug, thiserror::Error)]
pub enum TrialError {
    #[error("invalid trial spec: {0}")]
    InvalidSpec(String),
    #[error("simulation diverged: {0}")]
    Diverged(String),
}

/// The versioned model snapshots a trial refers to ([`TrialSpec::model_refs`]), as the worker
/// fetched them.
pub trait Models {
    fn get(&self, r: &ModelRef) -> Option<&[u8]>;
}

/// For trials that refer to no model.
pub struct NoModels;

impl Models for NoModels {
    fn get(&self, _: &ModelRef) -> Option<&[u8]> {
        None
    }
}

impl Models for BTreeMap<ModelRef, Vec<u8>> {
    fn get(&self, r: &ModelRef) -> Option<&[u8]> {
        BTreeMap::get(self, r).map(Vec::as_slice)
    }
}

impl Models for HashMap<ModelRef, Arc<Vec<u8>>> {
    fn get(&self, r: &ModelRef) -> Option<&[u8]> {
        HashMap::get(self, r).map(|b| b.as_slice())
    }
}

/// How the simulator runs one trial type. Every type in the protocol's list of trial types
/// needs an impl (the compiler names a missing one): [`run_trial`] is generated from that list.
pub trait Simulate: TrialType {
    /// Runs the trial to completion on the calling thread. Deterministic: the same spec and
    /// models give a bit-identical outcome on one build.
    fn simulate(&self, models: &dyn Models) -> Result<Self::Outcome, TrialError>;
}

macro_rules! run_trial_over {
    ($( $variant:ident, )*) => {
        /// Runs one simulated trial to completion on the calling thread ([`Simulate`]).
        pub fn run_trial(spec: &TrialSpec, models: &dyn Models) -> Result<TrialOutcome, TrialError> {
            match spec {
                TrialSpec::Null => Ok(TrialOutcome::Null),
                $( TrialSpec::$variant(s) => Simulate::simulate(s, models).map(TrialOutcome::from), )*
            }
        }
    };
}

prehend_protocol::for_each_trial_spec!(run_trial_over);

/// Fit items are not simulations: the worker runs them with `prehend_learn::fit_job`.
impl Simulate for prehend_protocol::fit::FitSpec {
    fn simulate(&self, _: &dyn Models) -> Result<Self::Outcome, TrialError> {
        Err(TrialError::InvalidSpec(
            "a fit item is not a simulation; workers run it with prehend_learn::fit_job".into(),
        ))
    }
}
