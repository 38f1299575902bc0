//! Seed 000's visual context (Sec. 6.2, Fig. 15–16): from a rendered image of a prism, choose
//! the hand orientation and the grasp type (2- or 3-finger) before the first contact.
//!
//! Two items: a [`ViewGraspsSpec`] draws one prism, renders it from above and runs both grasp
//! types' native controllers from a full turn of wrist yaws (the data: which orientations give
//! good grasps); an [`OrientationLearnSpec`] trains seed 000's orientation learner, one per
//! grasp type, on a fold's training objects (their images rendered again by the worker) and
//! recommends for the held-out fold.

use crate::outcome_check::{ensure, in_range, unit_norm};
use serde::{Deserialize, Serialize};

use crate::grasp::{ContactSubset, ObjectFamily};

/// Seed 000's two grasp types, each one native controller of the 3-finger hand.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GraspType {
    /// The thumb and finger 1 (T1): by the hand's symmetry T2 and 12 are the same grasp turned.
    TwoFinger,
    /// T12.
    ThreeFinger,
}

impl GraspType {
    pub const ALL: [GraspType; 2] = [Self::TwoFinger, Self::ThreeFinger];

    pub fn controller(self) -> ContactSubset {
        match self {
            Self::TwoFinger => ContactSubset::T1,
            Self::ThreeFinger => ContactSubset::T12,
        }
    }

    /// Fingers the grasp uses.
    pub fn fingers(self) -> usize {
        self.controller().fingers().len()
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::TwoFinger => "two-finger",
            Self::ThreeFinger => "three-finger",
        }
    }

    pub fn index(self) -> usize {
        self as usize
    }

    /// The hand's own symmetry order for this grasp: T12's fingers stand 120° apart.
    pub fn hand_symmetry(self) -> u32 {
        match self {
            Self::TwoFinger => 1,
            Self::ThreeFinger => 3,
        }
    }

    /// Wrist yaws this many turns apart give the same grasp of `family`: the least common
    /// multiple of the object's order (rectangles 2, triangles 3: the irregular triangles are
    /// near-equilateral) and the hand's.
    pub fn symmetry(self, family: ObjectFamily) -> u32 {
        let object = object_symmetry(family);
        let hand = self.hand_symmetry();
        object * hand / gcd(object, hand)
    }
}

/// The grasp of `grasp` type on `object` from wrist `yaw`: the seed-000 defaults with the
/// type's native controller (the data items' grid grasps and the test grasps alike).
pub fn grasp_spec(
    seed: u64,
    object: &crate::grasp::ObjectSpec,
    grasp: GraspType,
    yaw: f64,
) -> crate::grasp::GraspSpec {
    let mut g = crate::grasp::GraspSpec::seed000(seed, object.family, grasp.controller());
    g.object = object.clone();
    g.wrist = crate::grasp::WristPose {
        yaw,
        ..crate::grasp::WristPose::default()
    };
    g
}

/// The object's rotational symmetry order as the error "modulo symmetry" takes it.
pub fn object_symmetry(family: ObjectFamily) -> u32 {
    match family {
        ObjectFamily::RectPrism => 2,
        ObjectFamily::TriPrism => 3,
        _ => 1,
    }
}

fn gcd(a: u32, b: u32) -> u32 {
    if b == 0 { a } else { gcd(b, a % b) }
}

/// The families part (a) is for.
pub const FAMILIES: [ObjectFamily; 2] = [ObjectFamily::RectPrism, ObjectFamily::TriPrism];

/// The orientation learner's settings (`services/learn/src/orientation_learning.rs`); the
/// paper leaves every one open (docs/vision.md gives our choices, docs/protocol.md the ranges).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OrientationSettings {
    /// A recommendation is correct within this error modulo symmetry, degrees.
    pub correct_within_deg: f64,
    pub min_support: u32,
    pub max_k: u32,
    pub presence: f64,
    pub discard_every: u32,
    pub max_features: u32,
    /// Extended features' new element lies this far from the last one, pixels.
    pub extend_min: f64,
    pub extend_max: f64,
    pub strong_fraction: f64,
    /// The steerable filters' scales (pixels).
    pub scales: Vec<f64>,
    /// Passes over the training objects.
    pub passes: u32,
}

impl Default for OrientationSettings {
    fn default() -> Self {
        Self {
            correct_within_deg: 15.0,
            min_support: 3,
            max_k: 3,
            presence: 0.7,
            discard_every: 25,
            max_features: 200,
            extend_min: 5.0,
            extend_max: 16.0,
            strong_fraction: 0.05,
            scales: vec![1.5, 3.0],
            passes: 2,
        }
    }
}

impl OrientationSettings {
    pub fn validate(&self) -> Result<(), String> {
        let ok = self.correct_within_deg > 0.0
            && self.correct_within_deg <= 90.0
            && (1..=100).contains(&self.min_support)
            && (1..=8).contains(&self.max_k)
            && (0.0..1.0).contains(&self.presence)
            && (1..=10_000).contains(&self.discard_every)
            && (2..=2000).contains(&self.max_features)
            && self.extend_min >= 1.0
            && self.extend_max >= self.extend_min
            && self.extend_max <= 128.0
            && self.strong_fraction > 0.0
            && self.strong_fraction <= 1.0
            && !self.scales.is_empty()
            && self.scales.len() <= 4
            && self.scales.iter().all(|s| (0.5..=16.0).contains(s))
            && (1..=10).contains(&self.passes);
        if ok {
            Ok(())
        } else {
            Err(
                "an orientation-learning setting out of range (docs/protocol.md lists the ranges)"
                    .into(),
            )
        }
    }
}

/// One prism grasped from every wrist yaw: the data of part (a) (its image is rendered by
/// the learning items, from the prism the outcome reports).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewGraspsSpec {
    pub family: ObjectFamily,
    /// Draws the prism's geometry and pose, and the grasps' sensor noise.
    pub seed: u64,
    /// Wrist yaws, evenly over a full turn: yaw k is k · 2π / yaws.
    pub yaws: u32,
}

/// A grasp from one wrist yaw.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct YawGrasp {
    /// μ₀ with free contact forces (the haptic experiment's reward) and with every contact
    /// loaded alike (the paper's unit inward forces); `None`: no equilibrium.
    pub mu0: Option<f64>,
    pub mu0_unit: Option<f64>,
    pub probes: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewGraspsOutcome {
    /// The prism drawn: its geometry parameters and its pose on the support.
    pub params: Vec<f64>,
    pub pose: crate::grasp::ObjectPose,
    /// Per grasp type (in [`GraspType::ALL`] order), the grasp from each wrist yaw.
    pub grasps: Vec<Vec<YawGrasp>>,
}

/// A greedy episode of the blind learned haptic policy (the haptic experiment's, learned
/// inside the vision experiment) on a part (a) prism. **Blind** (`first: None`): the policy
/// chooses every controller, from the episode's wrist pose. **Primed by vision**: the grasp
/// type vision chose runs first (`first`), from the wrist yaw vision recommends; the policy
/// takes every decision after it (switch, continue or stop).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyGraspSpec {
    pub episode: crate::kinds::haptic::HapticEpisodeSpec,
    pub first: Option<ContactSubset>,
}

/// The episode, and its final contacts (so that it is graded under both μ₀ readings, as the
/// other arms are).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyGraspOutcome {
    pub episode: crate::kinds::haptic::HapticEpisodeOutcome,
    pub contacts: Vec<crate::grasp::GraspContact>,
}

/// A prism as the learner sees it: enough to render its image again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrismView {
    pub family: ObjectFamily,
    pub params: Vec<f64>,
    pub yaw: f64,
    /// The seed of its image's light and noise.
    pub seed: u64,
}

/// The seed of a prism's image (light and noise), apart from the prism's own draw.
pub fn image_seed(prism_seed: u64) -> u64 {
    prism_seed ^ 0x5eed_1a6e
}

/// A training object: its view, and per grasp type its label (the coordinator's choice of a
/// good wrist yaw: the grid yaw whose neighbourhood scores best) and the
/// μ₀ of the grasp from every wrist yaw of the data's grid (the unit-force reading, clamped
/// to [0, 2]; 2 without equilibrium).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainView {
    pub view: PrismView,
    pub hand: [f64; 2],
    pub mu0: [Vec<f64>; 2],
}

/// Trains one learner per grasp type on `train` and recommends for `test`. `fold = None`
/// trains on every object: the served model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrientationLearnSpec {
    pub fold: Option<u32>,
    pub size: u32,
    pub train: Vec<TrainView>,
    pub test: Vec<PrismView>,
    pub learn: OrientationSettings,
    pub seed: u64,
}

/// A grasp type's recommendation for one image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Recommended {
    /// Wrist yaw, rad, in [0, 2π).
    pub yaw: f64,
    /// The recommending feature's response, KSD, its mode's κ, and its expected μ₀.
    pub strength: f64,
    pub ksd: f64,
    pub kappa: f64,
    pub expected_mu0: Option<f64>,
}

/// A learned feature as stored and served: the constellation (primitive kind texel, one
/// pattern per element, links as distance, direction, turn), its offsets (unfolded in part (a)) and their von
/// Mises mixture, its KSD and threshold, and its expected μ₀.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrientationFeature {
    pub patterns: Vec<Vec<f64>>,
    pub links: Vec<[f64; 3]>,
    pub offsets: Vec<f64>,
    /// Mixture components (weight, μ, κ).
    pub mixture: Vec<[f64; 3]>,
    pub ksd: f64,
    pub threshold: f64,
    /// Its responses on the past cases where its recommendation was correct, and wrong.
    pub correct: Vec<f64>,
    pub wrong: Vec<f64>,
    pub expected_mu0: Option<f64>,
}

/// The served model: per grasp type, its learner's features.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrientationModel {
    pub size: u32,
    pub learn: OrientationSettings,
    pub features: Vec<Vec<OrientationFeature>>,
}

/// Part (a)'s report figure: the served model (the experiment's `orientation` snapshot) on
/// sample prism images, each grasp type's recommendation drawn with the feature that made it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrientationDrawSpec {
    pub model: crate::work::ModelRef,
    /// At most [`MAX_DRAWN_VIEWS`].
    pub views: Vec<PrismView>,
}

/// Sample views a drawing item takes at most.
pub const MAX_DRAWN_VIEWS: usize = 8;

/// One grasp type's recommendation on one view: the image's edgels, the recommending
/// feature's elements where it was found (pixels, x right, y down), its orientation θ_f at the
/// first element, and the recommended hand orientation (both rad, in the image's frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrientationDrawing {
    pub grasp: GraspType,
    pub view: u32,
    pub size: u32,
    pub feature: u32,
    pub strength: f64,
    pub theta_f: f64,
    pub hand: f64,
    pub edgels: Vec<[u16; 2]>,
    pub elements: Vec<[u16; 2]>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrientationDrawOutcome {
    /// Per view and grasp type with a recommendation, in that order.
    pub drawings: Vec<OrientationDrawing>,
}

impl OrientationDrawSpec {
    pub fn validate(&self) -> Result<(), String> {
        check(
            !self.views.is_empty()
                && self.views.len() <= MAX_DRAWN_VIEWS
                && self.views.iter().all(PrismView::valid),
            "1 to 8 prism views, in range",
        )
    }
}

impl OrientationDrawOutcome {
    pub fn validate(&self, spec: &OrientationDrawSpec) -> Result<(), String> {
        let most = spec.views.len() * GraspType::ALL.len();
        check(
            self.drawings.len() <= most,
            "at most one drawing per view and grasp type",
        )?;
        for d in &self.drawings {
            let inside = |p: &[u16; 2]| u32::from(p[0]) < d.size && u32::from(p[1]) < d.size;
            check(
                (d.view as usize) < spec.views.len()
                    && (SIZE_RANGE.0..=SIZE_RANGE.1).contains(&d.size)
                    && (0.0..=1.0 + 1e-9).contains(&d.strength)
                    && d.theta_f.is_finite()
                    && d.theta_f.abs() <= 100.0
                    && (0.0..std::f64::consts::TAU + 1e-9).contains(&d.hand)
                    && d.edgels.len() <= crate::kinds::vision::MAX_DRAWN_EDGELS
                    && !d.elements.is_empty()
                    && d.elements.len() <= 64
                    && d.edgels.iter().chain(&d.elements).all(inside),
                "a drawing out of range (its view, size, response, angles or pixels)",
            )?;
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrientationLearnOutcome {
    /// Per test object, per grasp type, its learner's recommendation.
    pub recommended: Vec<Vec<Option<Recommended>>>,
    /// Per grasp type: features kept, and training cases correct at once / corrected / adding.
    pub features: Vec<u32>,
    pub steps: Vec<[u32; 3]>,
    /// The learned features, on the item that trains on every object.
    pub model: Option<OrientationModel>,
}

use crate::kinds::vision::check;

/// Images part (a) renders: 32 to 256 pixels a side.
pub const SIZE_RANGE: (u32, u32) = (32, 256);
/// Training or test objects per learning item at most.
pub const MAX_OBJECTS: usize = 5_000;

impl ViewGraspsSpec {
    pub fn validate(&self) -> Result<(), String> {
        check(
            FAMILIES.contains(&self.family) && (4..=72).contains(&self.yaws),
            "a rect- or tri-prism, 4..=72 yaws",
        )
    }
}

/// A prism the simulator builds: rect sides of 5 mm to 30 cm; a triangle within 30 cm of the
/// centre with at least 0.1 cm² of area; a height of 2 mm to 50 cm.
pub fn prism_ok(family: ObjectFamily, params: &[f64]) -> bool {
    let finite = params.iter().all(|p| p.is_finite());
    match (family, params) {
        (ObjectFamily::RectPrism, [x, y, z]) => {
            finite && [x, y, z].iter().all(|s| (0.005..=0.3).contains(*s))
        }
        (ObjectFamily::TriPrism, [x0, y0, x1, y1, x2, y2, h]) => {
            let area = 0.5 * ((x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)).abs();
            finite
                && params[..6].iter().all(|c| c.abs() <= 0.3)
                && area >= 1e-5
                && (0.002..=0.5).contains(h)
        }
        _ => false,
    }
}

/// A pose on the support as the simulator draws it: within 5 cm of its place.
fn pose_ok(p: &crate::grasp::ObjectPose) -> bool {
    p.x.abs() <= 0.05 && p.y.abs() <= 0.05 && p.yaw.is_finite() && p.yaw.abs() <= 100.0
}

fn mu0_ok(m: Option<f64>) -> bool {
    m.is_none_or(|m| m.is_finite() && m >= 0.0)
}

impl ViewGraspsOutcome {
    pub fn validate(&self, spec: &ViewGraspsSpec) -> Result<(), String> {
        check(
            prism_ok(spec.family, &self.params) && pose_ok(&self.pose),
            "the prism's parameters or pose out of range",
        )?;
        check(
            self.grasps.len() == GraspType::ALL.len()
                && self.grasps.iter().all(|g| {
                    g.len() == spec.yaws as usize
                        && g.iter()
                            .all(|y| mu0_ok(y.mu0) && mu0_ok(y.mu0_unit) && y.probes <= 50)
                }),
            "a grasp per type and yaw, μ₀ finite and ≥ 0, at most 50 probes",
        )
    }
}

impl PrismView {
    fn valid(&self) -> bool {
        prism_ok(self.family, &self.params) && self.yaw.is_finite() && self.yaw.abs() <= 100.0
    }
}

impl OrientationLearnSpec {
    pub fn validate(&self) -> Result<(), String> {
        self.learn.validate()?;
        check(
            (SIZE_RANGE.0..=SIZE_RANGE.1).contains(&self.size)
                && !self.train.is_empty()
                && self.train.len() <= MAX_OBJECTS
                && self.test.len() <= MAX_OBJECTS,
            "an image of 32..=256 pixels, 1 to 5,000 training objects, at most 5,000 test ones",
        )?;
        check(
            self.train.iter().all(|t| {
                t.view.valid()
                    && t.hand.iter().all(|h| h.is_finite())
                    && t.mu0.iter().all(|row| {
                        (4..=72).contains(&row.len()) && row.iter().all(|m| (0.0..=2.0).contains(m))
                    })
            }) && self.test.iter().all(PrismView::valid),
            "a prism view out of range",
        )
    }
}

fn recommended_ok(r: &Recommended) -> bool {
    (0.0..std::f64::consts::TAU + 1e-9).contains(&r.yaw)
        && (0.0..=1.0 + 1e-9).contains(&r.strength)
        && (0.0..=1.0).contains(&r.ksd)
        && r.kappa.is_finite()
        && r.kappa >= 0.0
        && mu0_ok(r.expected_mu0)
}

impl OrientationFeature {
    fn valid(&self, settings: &OrientationSettings) -> bool {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        !self.patterns.is_empty()
            && self.links.len() + 1 == self.patterns.len()
            && self.patterns.iter().all(|p| !p.is_empty() && finite(p))
            && self
                .links
                .iter()
                .all(|l| finite(l) && (0.0..=256.0).contains(&l[0]))
            && finite(&self.offsets)
            && self.mixture.len() <= settings.max_k as usize
            && self
                .mixture
                .iter()
                .all(|c| finite(c) && (0.0..=1.0 + 1e-9).contains(&c[0]) && c[2] >= 0.0)
            && (0.0..=1.0).contains(&self.ksd)
            && self.threshold.is_finite()
            && self
                .correct
                .iter()
                .chain(&self.wrong)
                .all(|s| (0.0..=1.0 + 1e-9).contains(s))
            && mu0_ok(self.expected_mu0)
    }
}

impl OrientationLearnOutcome {
    pub fn validate(&self, spec: &OrientationLearnSpec) -> Result<(), String> {
        let types = GraspType::ALL.len();
        check(
            self.recommended.len() == spec.test.len()
                && self
                    .recommended
                    .iter()
                    .all(|r| r.len() == types && r.iter().flatten().all(recommended_ok)),
            "a recommendation (or none) per test object and grasp type, in range",
        )?;
        let cases = spec.train.len() as u64 * u64::from(spec.learn.passes);
        // The learner enforces `max_features` when it discards (every `discard_every` cases);
        // in between, each case can add two.
        let most = spec.learn.max_features + 2 * spec.learn.discard_every;
        check(
            self.features.len() == types
                && self.features.iter().all(|f| *f <= most)
                && self.steps.len() == types
                && self
                    .steps
                    .iter()
                    .all(|s| s.iter().map(|n| u64::from(*n)).sum::<u64>() == cases),
            "features and steps per grasp type, one step per training case",
        )?;
        match (&self.model, spec.fold) {
            (None, Some(_)) => Ok(()),
            (Some(m), None) => check(
                m.size == spec.size
                    && m.learn == spec.learn
                    && m.features.len() == types
                    && m.features.iter().zip(&self.features).all(|(f, n)| {
                        f.len() == *n as usize && f.iter().all(|f| f.valid(&spec.learn))
                    }),
                "a model of another size or settings, or a feature out of range",
            ),
            _ => Err("a model comes with the item that trains on every object, only".into()),
        }
    }
}

impl crate::trial::TrialType for ViewGraspsSpec {
    const NAME: &'static str = "view-grasps";
    type Outcome = ViewGraspsOutcome;
    fn check(&self, o: &ViewGraspsOutcome) -> Result<(), String> {
        o.validate(self)
    }
    /// Two grasp types' native controllers from every yaw: under a tenth of a second each in a
    /// release build.
    fn lease_allowance(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(0.5 * f64::from(2 * self.yaws))
    }
}

impl crate::trial::TrialResult for ViewGraspsOutcome {
    const NAME: &'static str = "view-grasps";
    fn category(&self) -> String {
        "grasps from every yaw".into()
    }
}

impl crate::trial::TrialType for OrientationLearnSpec {
    const NAME: &'static str = "orientation-learn";
    type Outcome = OrientationLearnOutcome;
    fn check(&self, o: &OrientationLearnOutcome) -> Result<(), String> {
        o.validate(self)
    }
    /// Learns case by case for each grasp type: every case matches every feature (up to
    /// `max_features`) over the image; about 0.3 s per case and type at 64 × 64 with 50
    /// features in a release build, so 2 s leaves room for more features, a debug build and a
    /// busy machine.
    fn lease_allowance(&self) -> std::time::Duration {
        let pixels = (f64::from(self.size) / 64.0).powi(2).max(0.25);
        let cases = (self.train.len() * self.learn.passes as usize + self.test.len()) as f64;
        let types = GraspType::ALL.len() as f64;
        std::time::Duration::from_secs_f64(2.0 * cases * types * pixels)
    }
}

impl crate::trial::TrialResult for OrientationLearnOutcome {
    const NAME: &'static str = "orientation-learn";
    fn category(&self) -> String {
        format!("{} features", self.features.iter().sum::<u32>())
    }
}

impl crate::trial::TrialType for PolicyGraspSpec {
    const NAME: &'static str = "policy-grasp";
    type Outcome = Box<PolicyGraspOutcome>;
    fn check(&self, o: &Box<PolicyGraspOutcome>) -> Result<(), String> {
        check_policy_grasp(self, o)
    }
    fn model_refs(&self) -> Vec<&crate::work::ModelRef> {
        self.episode.policy.refs()
    }
    fn grasp(&self) -> Option<&crate::grasp::GraspSpec> {
        Some(&self.episode.grasp)
    }
}

impl crate::trial::TrialResult for Box<PolicyGraspOutcome> {
    const NAME: &'static str = "policy-grasp";
    fn category(&self) -> String {
        self.episode.category()
    }
    fn trace(&self) -> Option<&[crate::grasp::TracePoint]> {
        Some(&self.episode.trace)
    }
}

impl crate::trial::TrialType for OrientationDrawSpec {
    const NAME: &'static str = "orientation-draw";
    type Outcome = OrientationDrawOutcome;
    fn check(&self, o: &OrientationDrawOutcome) -> Result<(), String> {
        o.validate(self)
    }
    fn model_refs(&self) -> Vec<&crate::work::ModelRef> {
        vec![&self.model]
    }
    /// Renders and matches every feature on each view: 2 s a view is generous.
    fn lease_allowance(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(2.0 * self.views.len() as f64)
    }
}

impl crate::trial::TrialResult for OrientationDrawOutcome {
    const NAME: &'static str = "orientation-draw";
    fn category(&self) -> String {
        format!("{} drawings", self.drawings.len())
    }
}

/// An episode's checks, its first controller the one the spec forces, and final contacts a
/// hand can have: fingers T, 1, 2 once each, unit normals, points within a metre.
fn check_policy_grasp(p: &PolicyGraspSpec, o: &PolicyGraspOutcome) -> Result<(), String> {
    // The episode passes the haptic kind's own check.
    crate::trial::TrialType::check(&p.episode, &o.episode)?;
    if let Some(c) = p.first {
        ensure(
            o.episode.segments.first().map(|s| s.controller) == Some(c),
            || format!("the episode did not start with {}", c.as_str()),
        )?;
    }
    ensure(o.contacts.len() <= 3, || {
        format!("{} final contacts for a 3-finger hand", o.contacts.len())
    })?;
    let mut fingers = 0u8;
    for k in &o.contacts {
        ensure(k.finger < 3 && fingers & (1 << k.finger) == 0, || {
            format!("finger {} twice or out of range", k.finger)
        })?;
        fingers |= 1 << k.finger;
        unit_norm("contact normal's norm", &k.normal)?;
        for v in k.position {
            in_range("contact position", v, -1.0, 1.0)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prisms_the_simulator_would_refuse_are_refused() {
        assert!(prism_ok(ObjectFamily::RectPrism, &[0.05, 0.04, 0.08]));
        assert!(!prism_ok(ObjectFamily::RectPrism, &[0.05, -0.04, 0.08]));
        assert!(!prism_ok(ObjectFamily::RectPrism, &[0.05, 0.04]));
        let tri = [0.03, 0.0, -0.015, 0.026, -0.015, -0.026, 0.07];
        assert!(prism_ok(ObjectFamily::TriPrism, &tri));
        let mut flat = tri;
        flat[4] = 0.03; // the third corner on the first: no area
        flat[5] = 0.0;
        assert!(!prism_ok(ObjectFamily::TriPrism, &flat));
        assert!(!prism_ok(ObjectFamily::Cylinder, &[0.03, 0.08]));
    }

    #[test]
    fn a_grasps_symmetry_combines_the_objects_and_the_hands() {
        assert_eq!(GraspType::TwoFinger.symmetry(ObjectFamily::RectPrism), 2);
        assert_eq!(GraspType::ThreeFinger.symmetry(ObjectFamily::RectPrism), 6);
        assert_eq!(GraspType::TwoFinger.symmetry(ObjectFamily::TriPrism), 3);
        assert_eq!(GraspType::ThreeFinger.symmetry(ObjectFamily::TriPrism), 3);
    }
}
