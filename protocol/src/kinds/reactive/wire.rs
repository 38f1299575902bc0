//! Seed 002's reactive reach-and-grasp trials through clutter (`workers/sim/src/kinds/reactive/mod.rs`).

use serde::{Deserialize, Serialize};

use crate::work::ModelRef;

/// How the hand reaches: the motor primitives with the ECVD fields switched on or off one by
/// one (the ablations), or the paper's baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReachCondition {
    /// Both fields and the dynamic preshape: the paper's method.
    Fields,
    /// The reaching field only.
    ReachField,
    /// The finger field only.
    FingerField,
    /// The motor primitives alone (dynamic preshape, no fields).
    NoFields,
    /// The paper's baseline: no fields, the fingers held at a static wide preshape (the
    /// demonstration's widest opening).
    StaticPreshape,
    /// The reaching field with the fingers held at the static wide preshape.
    FieldsStaticPreshape,
    /// No fields, the fingers held at the demonstration's own final aperture.
    StaticFinalPreshape,
}

/// Where a static preshape holds the fingers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StaticAperture {
    /// The demonstration's widest opening.
    Widest,
    /// The demonstration's final aperture (its preshape at contact).
    DemoFinal,
}

impl ReachCondition {
    pub const ALL: [ReachCondition; 7] = [
        Self::Fields,
        Self::ReachField,
        Self::FingerField,
        Self::NoFields,
        Self::StaticPreshape,
        Self::FieldsStaticPreshape,
        Self::StaticFinalPreshape,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Self::Fields => "fields",
            Self::ReachField => "reach-field",
            Self::FingerField => "finger-field",
            Self::NoFields => "no-fields",
            Self::StaticPreshape => "static-preshape",
            Self::FieldsStaticPreshape => "fields-static-preshape",
            Self::StaticFinalPreshape => "static-final-preshape",
        }
    }
    /// Whether the reaching and the finger field act.
    pub fn switches(self) -> (bool, bool) {
        match self {
            Self::Fields => (true, true),
            Self::ReachField | Self::FieldsStaticPreshape => (true, false),
            Self::FingerField => (false, true),
            Self::NoFields | Self::StaticPreshape | Self::StaticFinalPreshape => (false, false),
        }
    }
    /// Where the fingers are held, for the static preshapes (`None`: the preshape primitive
    /// moves them).
    pub fn static_aperture(self) -> Option<StaticAperture> {
        match self {
            Self::StaticPreshape | Self::FieldsStaticPreshape => Some(StaticAperture::Widest),
            Self::StaticFinalPreshape => Some(StaticAperture::DemoFinal),
            _ => None,
        }
    }
}

/// Strictly increasing (NaN fails).
fn increasing(v: &[f64]) -> bool {
    v.windows(2).all(|w| w[1] > w[0])
}

/// The demonstration trial: a worker records the synthetic, human-like reach (seed 002's VICON
/// recording, rebuilt) and tabulates the hand's finger kinematics for the planner; the
/// coordinator fits the motor primitives to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoSpec {
    /// Samples per second of the recording.
    pub rate_hz: u32,
    /// Aperture samples per finger in the kinematic table.
    pub table_samples: u32,
}

/// One finger's kinematics, sampled at [`HandTable::apertures`]: its tip and its frame (origin
/// at the proximal joint, y towards the tip) in the planner's palm frame (x along the approach).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FingerTable {
    pub tips: Vec<[f64; 3]>,
    /// Frame origins.
    pub origins: Vec<[f64; 3]>,
    /// Frame orientations as unit quaternions (i, j, k, w).
    pub rotations: Vec<[f64; 4]>,
}

/// The hand as the planner sees it, tabulated by the simulator (which knows the hand) for the
/// coordinator and clients (which do not).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandTable {
    /// Increasing aperture samples (rad); the planner interpolates linearly and holds the end
    /// values beyond them.
    pub apertures: Vec<f64>,
    pub fingers: Vec<FingerTable>,
}

/// The demonstration the `reactive` kind records: 1 s at 200 Hz (seed 002's VICON rate is not
/// given; 200 Hz resolves a 1-s reach's profile many times over), and the hand's table at 121
/// apertures (its kinematics within 1 mm between samples; `workers/sim` tests it).
pub const DEMO: DemoSpec = DemoSpec {
    rate_hz: 200,
    table_samples: 121,
};

/// A reach (trial or policy reply) runs this many τ, a little past the demonstration's
/// duration, so that it settles.
pub const REACH_TAUS: f64 = 1.3;

pub const MAX_TABLE_SAMPLES: u32 = 1000;
pub const MAX_DEMO_RATE_HZ: u32 = 2000;
pub const MAX_FINGERS: usize = 8;

impl DemoSpec {
    pub fn validate(&self) -> Result<(), String> {
        if !(10..=MAX_DEMO_RATE_HZ).contains(&self.rate_hz) {
            return Err(format!(
                "rate_hz = {} is outside 10..={MAX_DEMO_RATE_HZ}",
                self.rate_hz
            ));
        }
        if !(2..=MAX_TABLE_SAMPLES).contains(&self.table_samples) {
            return Err(format!(
                "table_samples = {} is outside 2..={MAX_TABLE_SAMPLES}",
                self.table_samples
            ));
        }
        Ok(())
    }
}

/// The recorded demonstration: the hand's position (its own task frame: x along the approach)
/// and each finger's aperture, at times `t`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoOutcome {
    pub t: Vec<f64>,
    pub hand: Vec<[f64; 3]>,
    /// One row of apertures per sample.
    pub apertures: Vec<Vec<f64>>,
    pub table: HandTable,
}

impl HandTable {
    /// Increasing finite apertures (at least 2), 1..=MAX_FINGERS fingers with one finite pose
    /// per aperture within 0.5 m of the palm, unit quaternions.
    pub fn validate(&self) -> Result<(), String> {
        let a = &self.apertures;
        let bounded = |v: &[f64], m: f64| v.iter().all(|x| x.is_finite() && x.abs() <= m);
        if a.len() < 2 || !increasing(a) || !bounded(a, 4.0) {
            return Err(
                "the hand table's apertures must be 2 or more, increasing, within 4 rad".into(),
            );
        }
        if self.fingers.is_empty() || self.fingers.len() > MAX_FINGERS {
            return Err(format!("{} fingers in the hand table", self.fingers.len()));
        }
        for f in &self.fingers {
            if f.tips.len() != a.len() || f.origins.len() != a.len() || f.rotations.len() != a.len()
            {
                return Err("a finger's table has the wrong length".into());
            }
            if f.tips.iter().chain(&f.origins).any(|p| !bounded(p, 0.5)) {
                return Err("a fingertip or finger origin more than 0.5 m from the palm".into());
            }
            if f.rotations.iter().any(|q| {
                let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
                !n.is_finite() || (n - 1.0).abs() > 1e-6
            }) {
                return Err("a finger frame's quaternion is not of unit norm".into());
            }
        }
        Ok(())
    }
}

impl DemoOutcome {
    /// Shapes and ranges, against the spec it answers. The clock is the spec's: 1 s at
    /// `rate_hz`, so that a worker cannot stretch the primitives' τ (and with it every reach
    /// and every policy reply).
    pub fn validate(&self, spec: &DemoSpec) -> Result<(), String> {
        let n = self.t.len();
        if n != spec.rate_hz as usize + 1 {
            return Err(format!(
                "{n} demonstration samples for 1 s at {} Hz",
                spec.rate_hz
            ));
        }
        let rate = f64::from(spec.rate_hz);
        if self
            .t
            .iter()
            .enumerate()
            .any(|(k, t)| (t - k as f64 / rate).abs() > 1e-9)
        {
            return Err("demonstration times must be k / rate_hz".into());
        }
        if self.hand.len() != n || self.apertures.len() != n {
            return Err("hand, apertures and times differ in length".into());
        }
        self.table.validate()?;
        let fingers = self.table.fingers.len();
        if self.table.apertures.len() != spec.table_samples as usize {
            return Err("the hand table has not the spec's number of samples".into());
        }
        if self.apertures.iter().any(|r| r.len() != fingers) {
            return Err(format!(
                "apertures disagree with the table's {fingers} fingers"
            ));
        }
        let bounded = |v: &[f64], m: f64| v.iter().all(|x| x.is_finite() && x.abs() <= m);
        if self.hand.iter().any(|p| !bounded(p, 2.0))
            || self.apertures.iter().any(|r| !bounded(r, 4.0))
        {
            return Err("a hand position beyond 2 m or an aperture beyond 4 rad".into());
        }
        Ok(())
    }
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
    /// The reach model (motor primitives, fields and the hand's table) to run.
    pub model: ModelRef,
}

/// The radius of the upright cylinder the trials grasp (m; `workers/sim/src/kinds/reactive/mod.rs`).
pub const OBJECT_RADIUS_M: f64 = 0.035;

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
    /// The palm's path (world, m; the object stands at the origin), at most [`PATH_POINTS`]
    /// points evenly spaced in time, for reports.
    pub palm_path: Vec<[f64; 3]>,
    /// The fingers' mean aperture (rad) at the same instants as `palm_path`.
    pub aperture_path: Vec<f64>,
    /// The clutter's footprints: (x, y, radius of the circle around it), m.
    pub clutter: Vec<[f64; 3]>,
}

pub const PATH_POINTS: usize = 64;

impl ReactiveOutcome {
    pub fn validate(&self, spec: &ReactiveSpec) -> Result<(), String> {
        // The hand spans ~0.3 m; the close lasts under a second.
        let within = |v: f64, hi: f64| v.is_finite() && (0.0..=hi).contains(&v);
        let spread_ok = self.first_contact_spread_s.is_none_or(|s| within(s, 5.0));
        let ok = within(self.clutter_impulse, 1e3)
            && within(self.lift_slip_m, 1.0)
            && within(self.fingertip_gap_m, 0.5)
            && spread_ok;
        if !ok {
            return Err("impulse, slip, gap or contact spread out of range".into());
        }
        if self.lifted && self.knocked_over {
            return Err("lifted an object that was knocked over".into());
        }
        if self.object_ecvds > 100_000 || self.obstacle_ecvds > 100_000 {
            return Err("more descriptors than any view gives".into());
        }
        if self.palm_path.len() != PATH_POINTS
            || self.aperture_path.len() != self.palm_path.len()
            || self
                .aperture_path
                .iter()
                .any(|a| !(a.is_finite() && a.abs() <= 4.0))
        {
            return Err("aperture path out of range, or not one per palm point".into());
        }
        if self.clutter.len() > spec.clutter as usize
            || self
                .palm_path
                .iter()
                .chain(&self.clutter)
                .flatten()
                .any(|v| !(v.is_finite() && v.abs() <= 5.0))
            || self.clutter.iter().any(|c| c[2] < 0.0)
        {
            return Err("palm path or clutter footprints out of range".into());
        }
        Ok(())
    }
}

/// An edge descriptor as clients send it: a short segment at `position` along `direction`
/// (any length but zero; its sign carries no meaning), world coordinates in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EcvdJson {
    pub position: [f64; 3],
    pub direction: [f64; 3],
}

/// A query of the `reach` policy (`prehend/policies/<id>/reach`, JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReachQuery {
    /// The palm's start and goal (m, world).
    pub start: [f64; 3],
    pub goal: [f64; 3],
    /// The direction the hand moves in as it closes on the object (any non-zero length).
    pub approach: [f64; 3],
    /// Descriptors of obstacles (the reaching field pushes the hand away from them) and of the
    /// object (the finger field opens the fingers past them). Empty or absent: no fields.
    #[serde(default)]
    pub obstacles: Vec<EcvdJson>,
    #[serde(default)]
    pub object: Vec<EcvdJson>,
    /// η of the amplitude, in [0, 1]; default 1.
    #[serde(default)]
    pub eta: Option<f64>,
    /// Set-point spacing (s), in [0.001, 0.05]; default 0.01.
    #[serde(default)]
    pub dt: Option<f64>,
}

/// The `reach` policy's answer: set-points over time for the floating wrist (palm poses) and
/// the fingers (apertures, rad: larger is more open).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReachReply {
    pub model: ModelRef,
    /// `active` when descriptors were given for a field; `none` otherwise (then `note` says
    /// why and the reach is the motor primitives alone).
    pub fields: String,
    pub note: Option<String>,
    pub t: Vec<f64>,
    /// The canonical phase x at each set-point (1 at the start, → 0).
    pub phase: Vec<f64>,
    pub palm_position: Vec<[f64; 3]>,
    /// Palm orientations as unit quaternions (i, j, k, w): x along the approach.
    pub palm_rotation: Vec<[f64; 4]>,
    pub apertures: Vec<Vec<f64>>,
    /// Each finger's preshape goal (rad), and where it came from: `contact-plane` (fitted to
    /// the `object` descriptors near the finger) or `demonstration` (no object descriptors
    /// near it: the demonstration's final aperture).
    pub finger_goals: Vec<f64>,
    pub finger_goal_sources: Vec<String>,
}

/// Limits on a `reach` query.
pub const MAX_QUERY_ECVDS: usize = 5_000;
/// The most work one `reach` query may ask for, in set-points × (obstacle descriptors +
/// fingers × object descriptors): about 0.1 s of planning (a policy is answered inline).
pub const MAX_QUERY_WORK: f64 = 5e5;
/// The farthest goal from the start (m): twice the longest reach the trials run (40 cm) and
/// about what a 7-DoF arm like the paper's PA10 spans; beyond it the amplitude is extrapolated
/// far past the demonstration.
pub const MAX_REACH_M: f64 = 0.8;
pub const MIN_REACH_M: f64 = 0.01;

impl crate::trial::TrialType for DemoSpec {
    const NAME: &'static str = "reach-demo";
    type Outcome = DemoOutcome;
    fn check(&self, o: &DemoOutcome) -> Result<(), String> {
        o.validate(self)
    }
}

impl crate::trial::TrialResult for DemoOutcome {
    const NAME: &'static str = "reach-demo";
    fn category(&self) -> String {
        "demonstration".into()
    }
}

impl crate::trial::TrialType for ReactiveSpec {
    const NAME: &'static str = "reactive";
    type Outcome = ReactiveOutcome;
    fn check(&self, o: &ReactiveOutcome) -> Result<(), String> {
        o.validate(self)
    }
    fn model_refs(&self) -> Vec<&ModelRef> {
        vec![&self.model]
    }
}

impl crate::trial::TrialResult for ReactiveOutcome {
    const NAME: &'static str = "reactive";
    fn category(&self) -> String {
        match self.clutter_contact {
            ClutterContact::None => "no clutter contact",
            ClutterContact::Glancing => "glancing contact",
            ClutterContact::Hard => "hard contact",
        }
        .into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demo(spec: &DemoSpec) -> DemoOutcome {
        let n = spec.rate_hz as usize + 1;
        let k = spec.table_samples as usize;
        DemoOutcome {
            t: (0..n).map(|i| i as f64 / f64::from(spec.rate_hz)).collect(),
            hand: vec![[0.0; 3]; n],
            apertures: vec![vec![0.5]; n],
            table: HandTable {
                apertures: (0..k).map(|i| i as f64 * 0.1).collect(),
                fingers: vec![FingerTable {
                    tips: vec![[0.1, 0.0, 0.0]; k],
                    origins: vec![[0.0; 3]; k],
                    rotations: vec![[0.0, 0.0, 0.0, 1.0]; k],
                }],
            },
        }
    }

    /// A worker cannot stretch the demonstration's clock (and with it τ, every reach and every
    /// policy reply), nor send a table the planner cannot use.
    #[test]
    fn demonstrations_are_held_to_the_spec() {
        let spec = DemoSpec {
            rate_hz: 10,
            table_samples: 3,
        };
        demo(&spec).validate(&spec).unwrap();
        let mut slow = demo(&spec);
        slow.t.iter_mut().for_each(|t| *t *= 60.0);
        assert!(slow.validate(&spec).unwrap_err().contains("k / rate_hz"));
        let mut short = demo(&spec);
        short.t.pop();
        assert!(short.validate(&spec).is_err());
        let mut flat = demo(&spec);
        flat.table.apertures = vec![0.1; 3];
        assert!(flat.validate(&spec).unwrap_err().contains("increasing"));
        let mut skew = demo(&spec);
        skew.table.fingers[0].rotations[1] = [0.0, 0.0, 0.0, 2.0];
        assert!(skew.validate(&spec).unwrap_err().contains("unit norm"));
        let mut far = demo(&spec);
        far.hand[3] = [f64::NAN, 0.0, 0.0];
        assert!(far.validate(&spec).is_err());
    }
}
