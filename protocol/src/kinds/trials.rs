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

/// `smoke`: `trials` seeded drops (default 200).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SmokeParams {
    #[serde(default = "smoke_default")]
    pub trials: u64,
}

/// `null`: `trials` trials that return at once (default 10,000).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NullParams {
    #[serde(default = "null_default")]
    pub trials: u64,
}

/// `grasp-demo`: `trials` grasps, at least one per family × controller cell (default 120 =
/// 3 families × 4 controllers × 10 seeds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspDemoParams {
    #[serde(default = "grasp_demo_default")]
    pub trials: u64,
}

fn smoke_default() -> u64 {
    200
}
fn null_default() -> u64 {
    10_000
}
fn grasp_demo_default() -> u64 {
    120
}

/// Family × controller cells of `grasp-demo`.
pub const GRASP_DEMO_CELLS: u64 = 12;

impl Params for SmokeParams {
    fn validate(&self) -> Result<(), ProtocolError> {
        check_trials(self.trials, 1)
    }
    fn total(&self) -> u64 {
        self.trials
    }
}

impl Params for NullParams {
    fn validate(&self) -> Result<(), ProtocolError> {
        check_trials(self.trials, 1)
    }
    fn total(&self) -> u64 {
        self.trials
    }
}

impl Params for GraspDemoParams {
    fn validate(&self) -> Result<(), ProtocolError> {
        check_trials(self.trials, GRASP_DEMO_CELLS)
    }
    fn total(&self) -> u64 {
        self.trials
    }
}

pub static SMOKE_BUILTINS: &[Builtin] = &[Builtin {
    name: "smoke",
    doc: "200 trials: a seeded random box, cylinder or triangular prism dropped onto a table",
    params: || {
        KindParams::Smoke(SmokeParams {
            trials: smoke_default(),
        })
    },
}];

pub static NULL_BUILTINS: &[Builtin] = &[Builtin {
    name: "null",
    doc: "10,000 trials that return at once, for dispatch benchmarks",
    params: || {
        KindParams::Null(NullParams {
            trials: null_default(),
        })
    },
}];

pub static GRASP_DEMO_BUILTINS: &[Builtin] = &[Builtin {
    name: "grasp-demo",
    doc: "the four seed-000 grasp controllers on cylinders, rectangular and triangular prisms, with lift/shake",
    params: || {
        KindParams::GraspDemo(GraspDemoParams {
            trials: grasp_demo_default(),
        })
    },
}];
