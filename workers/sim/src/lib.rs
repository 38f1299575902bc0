//! Prehend's simulated robots: rapier scenes, hands, objects, sensors, controllers and the trial
//! runners that turn a [`TrialSpec`] into a [`TrialOutcome`]. Pure: no network, no disk.

pub mod bench;
pub mod camera;
pub mod convert;
pub mod episode;
pub mod grasp;
pub mod hand;
pub mod object;
pub mod physical;
pub mod scene;
pub mod smoke;
#[cfg(test)]
mod tests;

use prehend_protocol::trial::{TrialOutcome, TrialSpec};

#[derive(Debug, thiserror::Error)]
pub enum TrialError {
    #[error("invalid trial spec: {0}")]
    InvalidSpec(String),
    #[error("simulation diverged: {0}")]
    Diverged(String),
}

/// Runs one trial to completion on the calling thread. Deterministic: the same spec gives a
/// bit-identical outcome on one build.
pub fn run_trial(spec: &TrialSpec) -> Result<TrialOutcome, TrialError> {
    match spec {
        TrialSpec::Null => Ok(TrialOutcome::Null),
        TrialSpec::Smoke(s) => smoke::run(s).map(TrialOutcome::Smoke),
        TrialSpec::Grasp(g) => grasp::run(g).map(TrialOutcome::Grasp),
        TrialSpec::Haptic(h) => episode::run(h).map(TrialOutcome::Haptic),
    }
}
