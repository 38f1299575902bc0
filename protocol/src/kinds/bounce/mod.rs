//! `bounce`: the example kind of docs/architecture.md, "Adding a kind". A worker drops a ball
//! from a height in rapier and reports the height of its first rebound; the coordinator fits
//! the rebound ratio r = e² (rebound = r · height) by least squares, serves the estimate of
//! the restitution e, and answers the `drop-height` policy: the height to drop from for a
//! wanted rebound.
//!
//! Everything the kind adds to the wire contract is in this folder: its parameters, its one
//! trial type and that type's outcome check.

use serde::{Deserialize, Serialize};

use super::{Builtin, KindParams, Params, check_int, check_real};
use crate::ProtocolError;
use crate::outcome_check::{ensure, in_range};
use crate::trial::{TrialResult, TrialType};

/// The `[bounce]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BounceParams {
    /// Drops in all, each from its own seeded height.
    pub drops: u32,
    /// The coefficient of restitution of the ball and the floor (the value the fit recovers).
    pub restitution: f64,
    /// Drop heights are uniform in `[min_height, max_height]`, metres (of the ball's bottom).
    pub min_height: f64,
    pub max_height: f64,
}

impl Default for BounceParams {
    fn default() -> Self {
        Self {
            drops: 40,
            restitution: 0.6,
            min_height: 0.1,
            max_height: 1.0,
        }
    }
}

/// The kind's parameters as the experiment spec carries them: the `[bounce]` table.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BounceKindParams {
    #[serde(default)]
    pub bounce: BounceParams,
}

impl Params for BounceKindParams {
    fn validate(&self) -> Result<(), ProtocolError> {
        let b = &self.bounce;
        check_int("bounce", "drops", b.drops, 2, 1_000_000)?;
        check_real("bounce", "restitution", b.restitution, 0.05, 0.95, false)?;
        check_real("bounce", "min_height", b.min_height, 0.01, 5.0, false)?;
        check_real(
            "bounce",
            "max_height",
            b.max_height,
            b.min_height,
            5.0,
            false,
        )
    }
    fn total(&self) -> u64 {
        u64::from(self.bounce.drops)
    }
}

pub static BUILTINS: &[Builtin] = &[Builtin {
    name: "bounce-quick",
    doc: "40 drops of a ball with restitution 0.6 from heights of 0.1 to 1 m; the fit recovers e",
    params: || KindParams::Bounce(BounceKindParams::default()),
}];

/// One drop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DropSpec {
    /// Height of the ball's lowest point above the floor at release, metres.
    pub height: f64,
    pub restitution: f64,
}

/// What a drop measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DropOutcome {
    /// The spec's release height, echoed so that a logged outcome reads on its own.
    pub height: f64,
    /// Highest point of the ball's bottom after its first bounce, metres.
    pub rebound: f64,
    /// Simulated seconds from release to the first contact.
    pub fall_time_s: f64,
}

impl TrialType for DropSpec {
    const NAME: &'static str = "drop";
    type Outcome = DropOutcome;
    /// A ball cannot rise above its release height, nor take more than ten seconds to fall.
    fn check(&self, o: &DropOutcome) -> Result<(), String> {
        ensure(o.height == self.height, || {
            format!(
                "a drop from {} m answers one from {} m",
                o.height, self.height
            )
        })?;
        in_range("rebound", o.rebound, 0.0, self.height * 1.01)?;
        in_range("fall_time_s", o.fall_time_s, 0.0, 10.0)?;
        ensure(o.fall_time_s > 0.0 || self.height == 0.0, || {
            "a drop that never fell".into()
        })
    }
}

impl TrialResult for DropOutcome {
    const NAME: &'static str = "drop";
    /// Rebounds in 10 cm bins, for the dashboard's histogram.
    fn category(&self) -> String {
        let bin = (self.rebound * 10.0).floor() / 10.0;
        format!("rebound {bin:.1}–{:.1} m", bin + 0.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trial::{TrialOutcome, TrialSpec};

    #[test]
    fn out_of_range_parameters_are_named() {
        let mut p = BounceKindParams::default();
        p.bounce.restitution = 2.0;
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("[bounce] restitution = 2"), "{e}");
        p.bounce.restitution = 0.5;
        p.bounce.max_height = 0.05;
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("max_height"), "{e}");
    }

    #[test]
    fn a_drop_outcome_must_answer_its_drop() {
        let spec = TrialSpec::from(DropSpec {
            height: 0.5,
            restitution: 0.6,
        });
        let outcome = |height, rebound| {
            TrialOutcome::from(DropOutcome {
                height,
                rebound,
                fall_time_s: 0.32,
            })
        };
        assert_eq!(
            crate::outcome_check::check(&spec, &outcome(0.5, 0.17)),
            Ok(())
        );
        for (o, needle) in [
            (outcome(0.4, 0.17), "answers one from 0.5 m"),
            (outcome(0.5, 0.9), "rebound"),
            (outcome(0.5, f64::NAN), "finite"),
            (
                TrialOutcome::Null,
                "a null outcome does not answer a drop trial",
            ),
        ] {
            let e = crate::outcome_check::check(&spec, &o).unwrap_err();
            assert!(e.contains(needle), "{e}");
        }
    }
}
