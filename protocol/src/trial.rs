//! What a worker runs (a [`TrialSpec`]) and what it reports back (a [`TrialOutcome`]).
//!
//! A trial's spec determines its outcome: every spec carries its own seed.
//! New trial kinds are appended at the end of each enum so that postcard indices stay stable.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrialSpec {
    /// Returns at once; for dispatch benchmarks.
    Null,
    /// Drop a random object onto a table and simulate until rest.
    Smoke(SmokeSpec),
    /// A simulated hand grasps an object with control-basis controllers.
    Grasp(crate::grasp::GraspSpec),
    /// A policy-driven grasp episode of the haptic experiment.
    Haptic(crate::haptic::HapticEpisodeSpec),
}

impl TrialSpec {
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Null => "null",
            Self::Smoke(_) => "smoke",
            Self::Grasp(_) => "grasp",
            Self::Haptic(_) => "haptic",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SmokeSpec {
    pub seed: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrialOutcome {
    Null,
    Smoke(SmokeOutcome),
    Grasp(crate::grasp::GraspOutcome),
    Haptic(crate::haptic::HapticEpisodeOutcome),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SmokeOutcome {
    /// `box`, `cylinder` or `prism`.
    pub shape: String,
    /// Rest position of the object's centre of mass, metres, table frame (table top at z = 0).
    pub rest_position: [f64; 3],
    /// Rest orientation as a unit quaternion `[x, y, z, w]`.
    pub rest_rotation: [f64; 4],
    /// Simulated seconds from release until the object came to rest.
    pub settle_time_s: f64,
    /// Contact points between object and table at rest.
    pub contacts: u32,
    /// False when the object was still moving at the step limit.
    pub settled: bool,
}
