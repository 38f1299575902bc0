//! Single-phase kinds whose only key is `trials`: `smoke`, `null` and `grasp-demo`.

use serde::{Deserialize, Serialize};

use super::{Builtin, KindParams, Params};
use crate::ProtocolError;
use crate::experiment::MAX_TRIALS;

fn check_trials(trials: u64, min: u64) -> Result<(), ProtocolError> {
    if trials < min || trials > MAX_TRIALS {
        return Err(ProtocolError::Spec(format!(
            "trials = {trials} is out of range ({min}..={MAX_TRIALS})"
        )));
    }
    Ok(())
}

/// The only key of a single-phase kind: `trials`, between `MIN` and [`MAX_TRIALS`], `DEFAULT`
/// when absent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialCount<const DEFAULT: u64, const MIN: u64> {
    #[serde(default = "TrialCount::<DEFAULT, MIN>::default_trials")]
    pub trials: u64,
}

impl<const DEFAULT: u64, const MIN: u64> TrialCount<DEFAULT, MIN> {
    fn default_trials() -> u64 {
        DEFAULT
    }
}

impl<const DEFAULT: u64, const MIN: u64> Default for TrialCount<DEFAULT, MIN> {
    fn default() -> Self {
        Self { trials: DEFAULT }
    }
}

impl<const DEFAULT: u64, const MIN: u64> Params for TrialCount<DEFAULT, MIN> {
    fn validate(&self) -> Result<(), ProtocolError> {
        check_trials(self.trials, MIN)
    }
    fn total(&self) -> u64 {
        self.trials
    }
}

/// Family × controller cells of `grasp-demo`.
pub const GRASP_DEMO_CELLS: u64 = 12;

/// `smoke`: `trials` seeded drops (default 200).
pub type SmokeParams = TrialCount<200, 1>;
/// `null`: `trials` trials that return at once (default 10,000).
pub type NullParams = TrialCount<10_000, 1>;
/// `grasp-demo`: `trials` grasps, at least one per family × controller cell (default 120 =
/// 3 families × 4 controllers × 10 seeds).
pub type GraspDemoParams = TrialCount<120, GRASP_DEMO_CELLS>;

pub static SMOKE_BUILTINS: &[Builtin] = &[Builtin {
    name: "smoke",
    doc: "200 trials: a seeded random box, cylinder or triangular prism dropped onto a table",
    params: || KindParams::Smoke(SmokeParams::default()),
}];

pub static NULL_BUILTINS: &[Builtin] = &[Builtin {
    name: "null",
    doc: "10,000 trials that return at once, for dispatch benchmarks",
    params: || KindParams::Null(NullParams::default()),
}];

pub static GRASP_DEMO_BUILTINS: &[Builtin] = &[Builtin {
    name: "grasp-demo",
    doc: "the four seed-000 grasp controllers on cylinders, rectangular and triangular prisms, with lift/shake",
    params: || KindParams::GraspDemo(GraspDemoParams::default()),
}];
