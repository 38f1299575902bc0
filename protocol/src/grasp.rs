//! The `grasp` trial kind: a simulated hand probes an object with control-basis grasp
//! controllers (seed 000/001) and reports the final contacts, their quality and the (ε, ε̇) trace.
//!
//! Plain serde types only (no tagged/untagged/flattened enums) so that postcard encodes them.
//! Lengths are metres, angles radians; frames are named in each field's doc.

use serde::{Deserialize, Serialize};

/// One grasp trial. The spec determines the outcome bit for bit on one build.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspSpec {
    /// Seeds everything random in the trial: object geometry and pose when not given, sensor noise.
    pub seed: u64,
    pub hand: HandKind,
    pub object: ObjectSpec,
    /// Controllers run in order; each runs until it converges (|ε̇| < `convergence_delta`) or
    /// the probe budget is spent. A one-element list is a native controller.
    pub controllers: Vec<ContactSubset>,
    /// How each controller turns the potentials into contact displacements.
    pub law: ControlLaw,
    /// Wrist pose relative to the object's resting place: yaw about the vertical and an offset.
    pub wrist: WristPose,
    /// Probe budget for the whole trial (the papers' timeout is 50 contact movements).
    pub max_probes: u32,
    /// Convergence threshold δ on |ε̇| (ε change per probe).
    pub convergence_delta: f64,
    /// Run the physical test (squeeze, lift 10 cm, shake) after the controllers stop.
    pub physical_test: bool,
    /// Resume from a previous trial's final joint angles instead of the open preshape
    /// (lets a learner switch controllers between segments of one grasp).
    pub start_joints: Option<Vec<f64>>,
}

/// A grasp whose single controller stops at the first trace point where every finger it drives
/// touches the object and ε is below `stop_epsilon` (or when it converges, or the budget is
/// spent, as a plain grasp does). The haptic experiment's ε-threshold arm: a non-learned early
/// stop, its threshold chosen on the models phase. The outcome is a [`GraspOutcome`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspUntilSpec {
    pub grasp: GraspSpec,
    /// ε threshold, finite and ≥ 0 (0 never stops early).
    pub stop_epsilon: f64,
}

impl GraspSpec {
    /// The seed-000 defaults: Stanford/JPL-like hand, one controller, 50 probes, δ = 1e-3.
    pub fn seed000(seed: u64, family: ObjectFamily, controller: ContactSubset) -> Self {
        Self {
            seed,
            hand: HandKind::Jpl3,
            object: ObjectSpec {
                family,
                params: None,
                pose: None,
                material: None,
            },
            controllers: vec![controller],
            law: ControlLaw::WrenchDescent,
            wrist: WristPose::default(),
            max_probes: 50,
            convergence_delta: 1e-3,
            physical_test: false,
            start_joints: None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HandKind {
    /// Stanford/JPL-like: fingers T, 1, 2 with 3 DoF each and spherical fingertips.
    Jpl3,
    /// Barrett-like: 3 fingers, two rotating about the palm through the spread joint (seed 002).
    Barrett,
    /// Compliant 3-digit hand with taxels (seed 003).
    Compliant3,
}

impl HandKind {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Jpl3 => "jpl3",
            Self::Barrett => "barrett",
            Self::Compliant3 => "compliant3",
        }
    }
}

/// The control law of a grasp controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControlLaw {
    /// Greedy descent of ε = ρᵀρ (seed 000): Δp = −K ∇ε.
    WrenchDescent,
    /// Seed 001 Eq. 2, φ_kinematic ◁ φ_moment ◁ φ_force: force-residual descent, the moment
    /// residual's step in its null space, kinematic conditioning in the null space of both.
    SubjectTo,
}

/// A grasp controller of seed 000 is bound to a subset of the fingers T, 1, 2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ContactSubset {
    /// (T,1)
    T1,
    /// (T,2)
    T2,
    /// (1,2)
    OneTwo,
    /// (T,1,2)
    T12,
}

impl ContactSubset {
    pub const ALL: [ContactSubset; 4] = [Self::T1, Self::T2, Self::OneTwo, Self::T12];

    /// Finger indices (0 = T, 1 = finger 1, 2 = finger 2).
    pub fn fingers(self) -> &'static [usize] {
        match self {
            Self::T1 => &[0, 1],
            Self::T2 => &[0, 2],
            Self::OneTwo => &[1, 2],
            Self::T12 => &[0, 1, 2],
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Self::T1 => "T1",
            Self::T2 => "T2",
            Self::OneTwo => "12",
            Self::T12 => "T12",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObjectFamily {
    /// Upright cylinder; params `[radius, height]`.
    Cylinder,
    /// Upright rectangular prism; params `[x, y, z]` full side lengths.
    RectPrism,
    /// Upright irregular triangular prism; params `[x0, y0, x1, y1, x2, y2, height]`: the
    /// triangle's corners (any frame; re-centred on the centroid).
    TriPrism,
    /// Seed 003: small can, upright cylinder; params `[radius, height]`.
    SmallCan,
    /// Seed 003: big can, upright cylinder; params `[radius, height]`.
    BigCan,
    /// Seed 003: box; params `[x, y, z]`.
    Box,
    /// Seed 003: ruler lying flat; params `[length, width, thickness]`.
    Ruler,
    /// Seed 004: open cup (cylindrical wall and bottom); params `[radius, height, wall]`.
    Cup,
    /// Seed 004: block (near-cube); params `[x, y, z]`.
    Block,
    /// Seed 004: mug, a cup with a handle on its +x side; params `[radius, height, wall, handle]`.
    Mug,
    /// Seed 004: spray bottle, a cylinder body with a head and a nozzle towards +x; params
    /// `[radius, body height, head height]`.
    SprayBottle,
    /// Seed 004: handrail, a horizontal rail along x on two posts; params
    /// `[rail radius, length, height]`.
    Handrail,
    /// Seed 004: hammer lying on the support, handle along x, head at +x; params
    /// `[handle length, handle radius, head length (along y), head width]`.
    Hammer,
    /// Seed 002: a stand (post and top plate) to put objects on; params `[post radius, height,
    /// plate radius]`.
    Stand,
}

impl ObjectFamily {
    pub const SEED000: [ObjectFamily; 3] = [Self::Cylinder, Self::RectPrism, Self::TriPrism];
    pub const ALL: [ObjectFamily; 14] = [
        Self::Cylinder,
        Self::RectPrism,
        Self::TriPrism,
        Self::SmallCan,
        Self::BigCan,
        Self::Box,
        Self::Ruler,
        Self::Cup,
        Self::Block,
        Self::Mug,
        Self::SprayBottle,
        Self::Handrail,
        Self::Hammer,
        Self::Stand,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Self::Cylinder => "cylinder",
            Self::RectPrism => "rect-prism",
            Self::TriPrism => "tri-prism",
            Self::SmallCan => "small-can",
            Self::BigCan => "big-can",
            Self::Box => "box",
            Self::Ruler => "ruler",
            Self::Cup => "cup",
            Self::Block => "block",
            Self::Mug => "mug",
            Self::SprayBottle => "spray-bottle",
            Self::Handrail => "handrail",
            Self::Hammer => "hammer",
            Self::Stand => "stand",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectSpec {
    pub family: ObjectFamily,
    /// Geometry (see [`ObjectFamily`]); `None` draws it from the family's range with the seed.
    pub params: Option<Vec<f64>>,
    /// Pose on the support; `None` draws a random yaw and a small offset with the seed.
    pub pose: Option<ObjectPose>,
    /// `None` uses the family's defaults.
    pub material: Option<Material>,
}

/// Object resting pose: the object stands on its base, centred at `(x, y)`, turned by `yaw`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ObjectPose {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// kg
    pub mass: f64,
    /// Coulomb friction coefficient used by the physical test.
    pub friction: f64,
    pub restitution: f64,
}

/// The hand's reach target relative to the object's nominal place (the origin of the support).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct WristPose {
    /// Rotation of the hand about the vertical (the approach axis), radians.
    pub yaw: f64,
    /// Horizontal offset of the palm centre, metres.
    pub dx: f64,
    pub dy: f64,
}

/// One sensed fingertip contact.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GraspContact {
    /// Finger index (0 = T, 1, 2).
    pub finger: u8,
    /// Contact point, object frame, metres (origin at the centre of mass for the seed-000
    /// families, at the bounding-box centre for compound objects such as mugs).
    pub position: [f64; 3],
    /// Unit normal pointing into the object, object frame.
    pub normal: [f64; 3],
    /// Contact point in the palm frame.
    pub position_hand: [f64; 3],
    /// Normal force in newtons (0 during probing, where the object is held fixed; measured at the
    /// end of the squeeze in the physical test otherwise).
    pub normal_force: f64,
}

/// One controller step of the trace: the state after a probe (or after first contact).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TracePoint {
    /// Index into `GraspSpec::controllers` of the controller that was active.
    pub controller: u8,
    /// Probes spent so far in the trial.
    pub probe: u32,
    /// Squared wrench residual ε = ρᵀρ of the active subset.
    pub epsilon: f64,
    /// ε̇: change of ε per probe (0 at a controller's first point).
    pub epsilon_dot: f64,
    /// The convergence predicate |ε̇| < δ at this point.
    pub converged: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShakeResult {
    /// The object stayed within `max_slip_m` ≤ 1 cm of its grasped place in the hand frame.
    pub success: bool,
    /// Largest displacement of the object's centre in the hand frame during lift and shake.
    pub max_slip_m: f64,
    /// Displacement at the end of the test.
    pub final_slip_m: f64,
    /// Simulated seconds at which the object first left the 1 cm ball, if it did.
    pub failed_at_s: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspOutcome {
    /// The object's geometry parameters that were used (drawn or given).
    pub object_params: Vec<f64>,
    pub object_pose: ObjectPose,
    /// Final contacts of the last controller's subset.
    pub contacts: Vec<GraspContact>,
    /// Minimum friction coefficient for an equilibrium of the final contacts; `None` when there
    /// is none up to the search bound (kept finite-or-absent so JSON can carry it). Reward 1 − μ₀.
    pub mu0: Option<f64>,
    /// Final ε of the last controller.
    pub epsilon: f64,
    /// Ferrari–Canny ε metric at the object's friction (0 when not force closure).
    pub ferrari_canny: f64,
    pub probes: u32,
    /// True when the last controller converged before the probe budget ran out.
    pub converged: bool,
    /// True when the probe budget ran out.
    pub timed_out: bool,
    /// The per-probe (ε, ε̇) trace over all controllers, ready for dynamic-model membership.
    pub trace: Vec<TracePoint>,
    /// Probe index of the first contact of each finger (u32::MAX if it never touched).
    pub first_contact_probe: Vec<u32>,
    /// Final joint angles of the hand (resume a grasp with `GraspSpec::start_joints`).
    pub final_joints: Vec<f64>,
    pub shake: Option<ShakeResult>,
}

impl crate::trial::TrialType for GraspSpec {
    const NAME: &'static str = "grasp";
    type Outcome = GraspOutcome;
    fn check(&self, o: &GraspOutcome) -> Result<(), String> {
        crate::outcome_check::grasp(self, o)
    }
    fn grasp(&self) -> Option<&GraspSpec> {
        Some(self)
    }
}

impl crate::trial::TrialType for GraspUntilSpec {
    const NAME: &'static str = "grasp-until";
    type Outcome = GraspOutcome;
    fn check(&self, o: &GraspOutcome) -> Result<(), String> {
        crate::outcome_check::grasp_until(self, o)
    }
    fn grasp(&self) -> Option<&GraspSpec> {
        Some(&self.grasp)
    }
}

impl crate::trial::TrialResult for GraspOutcome {
    const NAME: &'static str = "grasp";
    fn category(&self) -> String {
        if self.timed_out {
            "grasp timed out"
        } else if self.ferrari_canny > 0.0 {
            "force closure"
        } else if self.converged {
            "converged"
        } else {
            "no closure"
        }
        .into()
    }
    fn trace(&self) -> Option<&[TracePoint]> {
        Some(&self.trace)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trial::{TrialOutcome, TrialSpec};

    fn outcome() -> GraspOutcome {
        GraspOutcome {
            object_params: vec![0.03, 0.08],
            object_pose: ObjectPose {
                x: 0.001,
                y: -0.002,
                yaw: 1.0,
            },
            contacts: vec![GraspContact {
                finger: 0,
                position: [0.03, 0.0, 0.0],
                normal: [-1.0, 0.0, 0.0],
                position_hand: [0.0, 0.0, -0.1],
                normal_force: 0.0,
            }],
            mu0: None,
            epsilon: 0.5,
            ferrari_canny: 0.0,
            probes: 3,
            converged: true,
            timed_out: false,
            trace: vec![TracePoint {
                controller: 0,
                probe: 1,
                epsilon: 0.5,
                epsilon_dot: -0.1,
                converged: false,
            }],
            first_contact_probe: vec![1, u32::MAX, 1],
            final_joints: vec![0.1; 9],
            shake: Some(ShakeResult {
                success: false,
                max_slip_m: 0.03,
                final_slip_m: 0.03,
                failed_at_s: Some(0.5),
            }),
        }
    }

    #[test]
    fn grasp_messages_round_trip_through_postcard_and_json() {
        let mut spec = GraspSpec::seed000(9, ObjectFamily::TriPrism, ContactSubset::T12);
        spec.start_joints = Some(vec![0.0; 9]);
        let s = TrialSpec::Grasp(spec);
        let o = TrialOutcome::Grasp(outcome());
        let bytes = postcard::to_allocvec(&s).unwrap();
        assert_eq!(postcard::from_bytes::<TrialSpec>(&bytes).unwrap(), s);
        let bytes = postcard::to_allocvec(&o).unwrap();
        assert_eq!(postcard::from_bytes::<TrialOutcome>(&bytes).unwrap(), o);
        let json = serde_json::to_string(&o).unwrap();
        assert_eq!(serde_json::from_str::<TrialOutcome>(&json).unwrap(), o);
        assert_eq!(s.kind(), "grasp");
    }
}
