//! Seed 002's reactive reach-and-grasp trials through clutter (`workers/sim/src/reactive.rs`).

use serde::{Deserialize, Serialize};

/// How the hand reaches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReachCondition {
    /// The motor primitives with the ECVD fields switched as given.
    Fields { reach: bool, fingers: bool },
    /// The paper's baseline: the same transport, the fingers held at a static wide preshape.
    StaticPreshape,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReactiveSpec {
    /// Draws the approach direction, the grasp height, the reach's length, the clutter and the
    /// descriptors' noise (the object, a cylinder, has no yaw to draw). Every condition runs on the same seeds.
    pub seed: u64,
    pub condition: ReachCondition,
    /// η of the amplitude: 0 keeps the demonstration's, 1 takes the new reach's.
    pub eta: f64,
    /// Stereo views whose descriptors accumulate (1: the paper's single view).
    pub views: u32,
    /// Clutter items placed around the object.
    pub clutter: u32,
}

pub const MAX_VIEWS: u32 = 8;
pub const MAX_CLUTTER: u32 = 40;

impl ReactiveSpec {
    pub fn validate(&self) -> Result<(), String> {
        if !(0.0..=1.0).contains(&self.eta) {
            return Err(format!("eta = {} is outside [0, 1]", self.eta));
        }
        if !(1..=MAX_VIEWS).contains(&self.views) {
            return Err(format!("views = {} is outside 1..={MAX_VIEWS}", self.views));
        }
        if self.clutter > MAX_CLUTTER {
            return Err(format!(
                "clutter = {} is more than {MAX_CLUTTER}",
                self.clutter
            ));
        }
        Ok(())
    }
}

/// The worst contact of the hand with clutter during the reach.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClutterContact {
    None,
    /// Touched, with a total impulse below the hard threshold.
    Glancing,
    Hard,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReactiveOutcome {
    pub clutter_contact: ClutterContact,
    /// Total impulse the hand gave clutter during the reach (N·s).
    pub clutter_impulse: f64,
    /// The object tipped over or was pushed off its place before the fingers closed.
    pub knocked_over: bool,
    /// The object stayed in the hand through lift and shake.
    pub lifted: bool,
    /// The object's largest slip in the hand during lift and shake (m; 0 when knocked over).
    pub lift_slip_m: f64,
    /// Mean distance from the fingertips to the object's surface at the end of the reach (m).
    pub fingertip_gap_m: f64,
    /// Spread (max − min) of the fingers' first-contact times while closing (s); `None` when
    /// fewer than two fingers touched.
    pub first_contact_spread_s: Option<f64>,
    /// Descriptors sensed (object, obstacles).
    pub object_ecvds: u32,
    pub obstacle_ecvds: u32,
}
