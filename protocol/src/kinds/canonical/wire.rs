//! Canonical grasps (seed 004, part B): the teleoperator's demonstration trials, the grasp data
//! set they become, and the (candidate, restart) fit items of the model selection.

use crate::outcome_check::{ensure, in_range, unit_norm};
use serde::{Deserialize, Serialize};

use crate::work::ModelRef;

/// The largest concentration a fit reports (services/learn caps κ here).
pub const KAPPA_MAX: f64 = 1.0e5;

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DemoObject {
    Rail,
    Hammer,
}

impl DemoObject {
    pub const ALL: [DemoObject; 2] = [DemoObject::Rail, DemoObject::Hammer];
    pub fn name(self) -> &'static str {
        match self {
            DemoObject::Rail => "rail",
            DemoObject::Hammer => "hammer",
        }
    }
    pub fn parse(name: &str) -> Option<DemoObject> {
        Self::ALL.into_iter().find(|o| o.name() == name)
    }
}

/// One scripted teleoperation session on one object (run by a worker in `workers/sim`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeleopSpec {
    pub object: DemoObject,
    pub samples_per_family: u32,
    /// Transition samples, as a fraction of the family samples.
    pub transitions: f64,
    pub seed: u64,
    /// How messy the teleoperator is (`workers/sim`'s `Messiness::at`; 0 is the clean script).
    pub difficulty: f64,
}

/// The recorded session: one row per sample, in the order recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeleopOutcome {
    /// The hand's grasp centre (`GRASP_DEPTH` in front of the palm) in the object's frame (m).
    pub positions: Vec<[f64; 3]>,
    /// Palm orientations as unit quaternions (i, j, k, w), w ≥ 0.
    pub orientations: Vec<[f64; 4]>,
    /// Joints per sample; `joints` holds `dofs` angles per sample, row-major.
    pub dofs: u32,
    pub joints: Vec<f64>,
    /// The scripted family of each sample; −1 for a transition sample.
    pub labels: Vec<i32>,
    pub families: Vec<String>,
}

/// The demonstrations split into training (0) and validation sets 1 and 2, with eigengrasp
/// coordinates from the training postures. The coordinator keeps it whole; workers get the
/// training split only (the model `data/<data set>`), so that no fit can be tuned to the sets it
/// is scored on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspDataset {
    pub positions: Vec<[f64; 3]>,
    pub orientations: Vec<[f64; 4]>,
    /// Eigengrasp coordinates per sample; `fingers` holds `finger_dim` values per sample.
    pub finger_dim: u32,
    pub fingers: Vec<f64>,
    /// 0 training, 1 validation set 1, 2 validation set 2.
    pub split: Vec<u8>,
    /// The eigengrasp basis: the mean posture p̄ (one angle per joint) and the kept components
    /// V̂, row-major joints × `finger_dim`, so that a preshape is p̄ + V̂â.
    pub posture_mean: Vec<f64>,
    pub eigengrasps: Vec<f64>,
    /// The scripted family of each sample; −1 for a transition sample. Empty in the training
    /// split workers get.
    pub labels: Vec<i32>,
}

/// One reach-and-grasp trial in rapier: the palm reaches a grasp's position and orientation
/// in the object's frame, preshapes, closes, and lifts and shakes the object
/// (`workers/sim/src/kinds/canonical/reach_grasp.rs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReachGraspSpec {
    pub object: DemoObject,
    pub target: ReachTarget,
    /// Draws the object's mounted yaw, the error of its believed pose, the start pose and a
    /// random target.
    pub seed: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReachTarget {
    /// A canonical grasp: a cluster's mean.
    Cluster {
        /// The grasp centre's target position in the object frame (m); the palm stands
        /// `GRASP_DEPTH` behind it along the target orientation's normal.
        position: [f64; 3],
        /// The orientation target as quaternions (i, j, k, w): one axis (a Watson mean), or
        /// the two axes spanning a girdle's circle, of which the hand reaches the point nearest
        /// its own orientation.
        axes: Vec<[f64; 4]>,
        /// The preshape's joint angles (the cluster's mean eigengrasp posture). `None`: no
        /// finger model; the hand reaches open and closes into a generic power grasp.
        preshape: Option<Vec<f64>>,
    },
    /// A random grasp (the baseline): the palm faces a random point of the object from a
    /// random direction, turned randomly about its normal, open, closing into a power grasp.
    Random,
}

/// Joints and fingers of the hand the reach-and-grasp trials use (jpl3).
pub const REACH_HAND_DOFS: usize = 9;
pub const REACH_HAND_FINGERS: u32 = 3;

impl ReachGraspSpec {
    pub fn validate(&self) -> Result<(), String> {
        let ReachTarget::Cluster {
            position,
            axes,
            preshape,
        } = &self.target
        else {
            return Ok(());
        };
        if position.iter().any(|v| !v.is_finite() || v.abs() > 1.0) {
            return Err("position must be finite and within 1 m of the object".into());
        }
        if axes.is_empty() || axes.len() > 2 {
            return Err("one axis (Watson) or two (girdle)".into());
        }
        for a in axes {
            let n = a.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !n.is_finite() || (n - 1.0).abs() > 1e-6 {
                return Err(format!(
                    "an orientation axis of norm {n}, not a unit quaternion"
                ));
            }
        }
        if let Some(p) = preshape
            && (p.len() != REACH_HAND_DOFS || p.iter().any(|v| !v.is_finite() || v.abs() > 10.0))
        {
            return Err(format!(
                "a preshape has {REACH_HAND_DOFS} finite joint angles"
            ));
        }
        Ok(())
    }
}

/// What a reach-and-grasp trial measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReachGraspOutcome {
    /// The object stayed within 1 cm of its place in the hand through lift and shake.
    pub success: bool,
    pub max_slip_m: f64,
    /// Fingertips touching the object when the hand had closed.
    pub contacts: u32,
    /// The palm's distance from the target when the reach ended (m, rad).
    pub reach_error_m: f64,
    pub reach_error_rad: f64,
    /// The palm pose the hand reached for, object frame (for a girdle, its nearest point).
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

impl ReachGraspOutcome {
    pub fn validate(&self) -> Result<(), String> {
        let n = self.orientation.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !n.is_finite() || (n - 1.0).abs() > 1e-6 {
            return Err(format!("orientation of norm {n}"));
        }
        if self
            .position
            .iter()
            .any(|v| !v.is_finite() || v.abs() > 1.0)
        {
            return Err("a target not finite or more than 1 m from the object".into());
        }
        if !(0.0..=10.0).contains(&self.max_slip_m)
            || !(0.0..=10.0).contains(&self.reach_error_m)
            || !(0.0..=std::f64::consts::PI + 1e-9).contains(&self.reach_error_rad)
            || self.contacts > REACH_HAND_FINGERS
        {
            return Err("slip, reach error or contact count out of range".into());
        }
        Ok(())
    }
}

/// One (candidate, restart) of the model selection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CanonicalFitSpec {
    pub data: ModelRef,
    pub clusters: u32,
    pub girdles: u32,
    pub restart: u32,
    /// The experiment's seed; the restart's own seed derives from it, M, G and the restart.
    pub seed: u64,
    /// Fit the eigengrasp Gaussians (false: the no-finger-model baseline).
    pub fingers: bool,
    pub lambda: f64,
    pub max_iter: u32,
    pub tol: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
/// The fitted mixture. The coordinator scores it on the validation sets itself.
pub struct CanonicalFitOutcome {
    pub clusters: u32,
    pub girdles: u32,
    pub restart: u32,
    pub fingers: bool,
    /// Training log-likelihood.
    pub log_likelihood: f64,
    pub iterations: u32,
    pub converged: bool,
    pub components: Vec<WireComponent>,
}

/// One canonical grasp, in plain numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WireComponent {
    pub weight: f64,
    pub position_mean: [f64; 3],
    /// Row-major 3 × 3.
    pub position_cov: [f64; 9],
    pub girdle: bool,
    /// u (Watson), or u₁ and u₂ (girdle), as quaternions (i, j, k, w).
    pub axes: Vec<[f64; 4]>,
    pub kappa: f64,
    pub finger_mean: Vec<f64>,
    /// Row-major K × K.
    pub finger_cov: Vec<f64>,
}

impl CanonicalFitOutcome {
    /// Checks the shape against its spec: the candidate it answers, one component per
    /// cluster with `girdles` girdles, weights that sum to 1, unit and (for a girdle)
    /// orthogonal axes, 0 ≤ κ ≤ [`KAPPA_MAX`], symmetric covariances, and a finger model of the
    /// data set's dimension `finger_dim` (none without the finger model; at most 32).
    pub fn validate(&self, spec: &CanonicalFitSpec, finger_dim: Option<u32>) -> Result<(), String> {
        if (self.clusters, self.girdles, self.restart, self.fingers)
            != (spec.clusters, spec.girdles, spec.restart, spec.fingers)
        {
            return Err("the outcome answers another candidate".into());
        }
        if self.components.len() != spec.clusters as usize
            || self.components.iter().filter(|c| c.girdle).count() != spec.girdles as usize
        {
            return Err("components do not match the candidate".into());
        }
        let total: f64 = self.components.iter().map(|c| c.weight).sum();
        if (total - 1.0).abs() > 1e-6
            || self
                .components
                .iter()
                .any(|c| !(0.0..=1.0).contains(&c.weight))
        {
            return Err(format!("weights sum to {total}"));
        }
        for c in &self.components {
            if c.axes.len() != if c.girdle { 2 } else { 1 } {
                return Err("wrong number of axes".into());
            }
            for a in &c.axes {
                let n = a.iter().map(|v| v * v).sum::<f64>().sqrt();
                if (n - 1.0).abs() > 1e-6 {
                    return Err(format!("an axis of norm {n}"));
                }
            }
            if let [u1, u2] = c.axes.as_slice() {
                let dot: f64 = u1.iter().zip(u2).map(|(a, b)| a * b).sum();
                if dot.abs() > 1e-6 {
                    return Err(format!("girdle axes not orthogonal (dot {dot})"));
                }
            }
            if c.kappa.is_nan() || !(0.0..=KAPPA_MAX).contains(&c.kappa) {
                return Err(format!("kappa {}", c.kappa));
            }
            let k = c.finger_mean.len();
            let want = match (spec.fingers, finger_dim) {
                (false, _) => Some(0),
                (true, d) => d.map(|d| d as usize),
            };
            if k > 32 || c.finger_cov.len() != k * k || want.is_some_and(|w| w != k) {
                return Err("finger model of the wrong size".into());
            }
            let symmetric = |m: &[f64], n: usize| {
                (0..n).all(|i| {
                    (0..n).all(|j| {
                        (m[i * n + j] - m[j * n + i]).abs() <= 1e-9 * (1.0 + m[i * n + j].abs())
                    })
                })
            };
            if !symmetric(&c.position_cov, 3) || !symmetric(&c.finger_cov, k) {
                return Err("a covariance is not symmetric".into());
            }
        }
        Ok(())
    }
}

impl crate::trial::TrialType for TeleopSpec {
    const NAME: &'static str = "teleop";
    type Outcome = TeleopOutcome;
    fn check(&self, o: &TeleopOutcome) -> Result<(), String> {
        check_teleop(self, o)
    }
}

impl crate::trial::TrialResult for TeleopOutcome {
    const NAME: &'static str = "teleop";
    fn category(&self) -> String {
        format!("{} samples", self.labels.len())
    }
}

impl crate::trial::TrialType for ReachGraspSpec {
    const NAME: &'static str = "reach-grasp";
    type Outcome = ReachGraspOutcome;
    fn check(&self, o: &ReachGraspOutcome) -> Result<(), String> {
        o.validate()
    }
}

impl crate::trial::TrialResult for ReachGraspOutcome {
    const NAME: &'static str = "reach-grasp";
    fn category(&self) -> String {
        if self.success { "held" } else { "dropped" }.into()
    }
}

impl crate::trial::TrialType for CanonicalFitSpec {
    const NAME: &'static str = "canonical-fit";
    type Outcome = CanonicalFitOutcome;
    fn check(&self, o: &CanonicalFitOutcome) -> Result<(), String> {
        o.validate(self, None)
    }
    fn model_refs(&self) -> Vec<&ModelRef> {
        vec![&self.data]
    }
}

impl crate::fit::FitType for CanonicalFitSpec {
    fn data(&self) -> &ModelRef {
        &self.data
    }
}

impl crate::trial::TrialResult for CanonicalFitOutcome {
    const NAME: &'static str = "canonical-fit";
    fn category(&self) -> String {
        format!("M = {}, {} girdles", self.clusters, self.girdles)
    }
}

fn check_teleop(t: &TeleopSpec, o: &TeleopOutcome) -> Result<(), String> {
    let n = o.labels.len();
    let most = (f64::from(t.samples_per_family) * 5.0 * (1.0 + t.transitions)).ceil() as usize + 1;
    ensure(n <= most, || {
        format!("{n} samples, more than the script records")
    })?;
    ensure(
        o.positions.len() == n && o.orientations.len() == n && o.dofs <= 32,
        || "sample arrays of different lengths".into(),
    )?;
    ensure(o.joints.len() == n * o.dofs as usize, || {
        "joint rows of the wrong length".into()
    })?;
    ensure(
        o.families.len() <= 16 && o.families.iter().all(|f| f.len() <= 80),
        || "too many or too long family names".into(),
    )?;
    for p in o.positions.iter().flatten() {
        in_range("position", *p, -10.0, 10.0)?;
    }
    for q in &o.orientations {
        unit_norm("orientation's norm", q)?;
    }
    for j in &o.joints {
        in_range("joint angle", *j, -10.0, 10.0)?;
    }
    let families = o.families.len() as i32;
    ensure(
        o.labels.iter().all(|&l| (-1..families).contains(&l)),
        || "a label outside the families".into(),
    )
}
