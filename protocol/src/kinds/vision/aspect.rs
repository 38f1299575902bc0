//! Seed 004's aspect recognition (part A): a worker renders an object's data set of
//! image/aspect pairs, learns edgel constellations with small-circle densities on the training
//! images (`services/learn/src/aspect_learning.rs`) and estimates the aspect of the held-out
//! test images, by the filtered, unfiltered and random methods.

use serde::{Deserialize, Serialize};

use crate::grasp::ObjectFamily;

/// The paper's four objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AspectObject {
    Cup,
    Block,
    Mug,
    SprayBottle,
}

/// What turns an object into itself, for the error "modulo symmetry".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Symmetry {
    /// Any turn about the object's z axis (the cup).
    AboutZ,
    /// The half-turns about x, y and z (a block with three different sides).
    Cuboid,
    /// None (the mug's handle, the bottle's nozzle).
    None,
}

impl AspectObject {
    pub const ALL: [AspectObject; 4] = [Self::Cup, Self::Block, Self::Mug, Self::SprayBottle];

    pub fn name(self) -> &'static str {
        self.family().as_str()
    }

    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|o| o.name() == name)
    }

    pub fn family(self) -> ObjectFamily {
        match self {
            Self::Cup => ObjectFamily::Cup,
            Self::Block => ObjectFamily::Block,
            Self::Mug => ObjectFamily::Mug,
            Self::SprayBottle => ObjectFamily::SprayBottle,
        }
    }

    /// One fixed instance of each (the paper uses one object each): a cup of 3.5 cm radius and
    /// 9 cm height, a 6 × 4.5 × 3.5 cm block (three different sides, so that its symmetry is
    /// the cuboid's), the cup with a 2.5 cm handle, and a 14 cm bottle with a 4 cm head.
    pub fn params(self) -> Vec<f64> {
        match self {
            Self::Cup => vec![0.035, 0.09, 0.004],
            Self::Block => vec![0.06, 0.045, 0.035],
            Self::Mug => vec![0.035, 0.09, 0.004, 0.025],
            Self::SprayBottle => vec![0.032, 0.14, 0.04],
        }
    }

    pub fn symmetry(self) -> Symmetry {
        match self {
            Self::Cup => Symmetry::AboutZ,
            Self::Block => Symmetry::Cuboid,
            Self::Mug | Self::SprayBottle => Symmetry::None,
        }
    }
}

/// The learning loop's settings (the paper gives none of them; docs/vision.md says how each
/// was chosen).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AspectLearnParams {
    /// The gradient's scale (pixels) and the least gradient magnitude of an edgel.
    pub edge_sigma: f64,
    pub edge_threshold: f64,
    /// Edgels per constellation.
    pub elements: u32,
    /// A link's length range (pixels).
    pub link_min: f64,
    pub link_max: f64,
    /// Training images whose aspect is within this angle (degrees) of the source image's are
    /// its neighbours (filter 1 and filter 2's first sample).
    pub neighbour_deg: f64,
    /// A constellation is observed in an image when its degree of match is above this and
    /// above the threshold where its KS distance is attained, whichever is higher.
    pub match_level: f64,
    /// Filter 1: the constellation must match (degree above its threshold) at least this
    /// fraction of the neighbours.
    pub robust_fraction: f64,
    /// Filter 2: the least KS distance between the neighbours' and the population's degrees.
    pub min_ksd: f64,
    /// Training images in the population sample that filter 2 and the threshold compare with.
    pub population: u32,
    /// Stop once this fraction of the training images is covered.
    pub coverage: f64,
    /// Constellations sampled at most, and accepted at most.
    pub max_samples: u32,
    pub max_constellations: u32,
    /// Starts of the gradient ascent on S² (Eq. 2).
    pub estimate_starts: u32,
    /// Maxima within this many nats of the best are all estimates (the error is their mean).
    pub tie_nats: f64,
}

impl Default for AspectLearnParams {
    fn default() -> Self {
        Self {
            edge_sigma: 2.0,
            edge_threshold: 0.04,
            elements: 6,
            link_min: 10.0,
            link_max: 45.0,
            neighbour_deg: 15.0,
            match_level: 0.9,
            robust_fraction: 0.5,
            min_ksd: 0.5,
            population: 200,
            coverage: 0.95,
            max_samples: 4000,
            max_constellations: 400,
            estimate_starts: 32,
            tie_nats: 1.0,
        }
    }
}

/// One item: an object's data set, one split of it (`None`: every image trains the model the
/// experiment serves), both learning methods and the random guess.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AspectSpec {
    pub object: AspectObject,
    /// Image/aspect pairs in the data set, and the image side (pixels).
    pub images: u32,
    pub size: u32,
    /// The data set's seed (every split of an object renders the same images).
    pub data_seed: u64,
    pub split: Option<u32>,
    pub test_images: u32,
    /// The split's seed: its test images, and the learners' and the random guess's draws.
    pub seed: u64,
    pub learn: AspectLearnParams,
}

/// A learned constellation: its links (distance px, direction rad, turn rad), the degree
/// above which it counts as observed, and the small-circle density of the aspects it was
/// observed from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChainModel {
    pub links: Vec<[f64; 3]>,
    pub threshold: f64,
    pub mu: [f64; 3],
    pub tau: f64,
    pub nu: f64,
    /// Training images it matched, and the one it was sampled from.
    pub matched: u32,
    pub source: u32,
}

/// An object's aspect model: what the `aspect` policy uses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AspectModel {
    pub object: AspectObject,
    /// The side of the images it was learned on (pixels): the policy takes images of that size.
    pub size: u32,
    pub edge_sigma: f64,
    pub edge_threshold: f64,
    pub chains: Vec<ChainModel>,
}

/// One method's run on one split (the default: not run).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MethodResult {
    /// Per test image, the error modulo symmetry (degrees); `None` when no constellation was
    /// observed in it.
    pub errors: Vec<Option<f64>>,
    pub constellations: u32,
    pub sampled: u32,
    /// Sampled constellations refused by filter 1, by filter 2, and for a density that could
    /// not be fitted.
    pub refused_robust: u32,
    pub refused_discriminative: u32,
    pub refused_fit: u32,
    /// Fraction of the training images covered when learning stopped.
    pub training_coverage: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AspectOutcome {
    pub filtered: MethodResult,
    pub unfiltered: MethodResult,
    /// The random guess's error on every test image (degrees).
    pub random: Vec<f64>,
    /// The filtered model, on the item that trains on every image (`split = None`).
    pub model: Option<AspectModel>,
    /// The first few of its constellations drawn on their source images (model item only).
    pub drawings: Vec<Drawing>,
}

/// A constellation on the edgels of the image it was sampled from, for the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Drawing {
    /// The index of the constellation in the model, and of its source image.
    pub chain: u32,
    pub source: u32,
    pub aspect: [f64; 3],
    pub size: u32,
    /// The image's edgels and the constellation's elements, pixels (x right, y down).
    pub edgels: Vec<[u16; 2]>,
    pub elements: Vec<[u16; 2]>,
}

/// Drawings the model item sends at most, and edgels per drawing.
pub const MAX_DRAWINGS: usize = 8;
pub const MAX_DRAWN_EDGELS: usize = 20_000;

pub(crate) fn check(ok: bool, what: &str) -> Result<(), String> {
    if ok { Ok(()) } else { Err(what.to_string()) }
}

impl MethodResult {
    fn validate(&self, spec: &AspectSpec) -> Result<(), String> {
        check(
            self.errors.len() == expected_tests(spec),
            "an error per test image",
        )?;
        check(
            self.errors
                .iter()
                .flatten()
                .all(|e| (0.0..=180.0).contains(e)),
            "errors are angles in [0°, 180°]",
        )?;
        check(
            self.constellations <= spec.learn.max_constellations
                && self.sampled <= spec.learn.max_samples
                && u64::from(self.refused_robust)
                    + u64::from(self.refused_discriminative)
                    + u64::from(self.refused_fit)
                    <= u64::from(self.sampled),
            "more constellations than sampled or allowed",
        )?;
        check(
            (0.0..=1.0).contains(&self.training_coverage),
            "coverage is a fraction",
        )
    }
}

fn expected_tests(spec: &AspectSpec) -> usize {
    if spec.split.is_some() {
        spec.test_images as usize
    } else {
        0
    }
}

impl AspectOutcome {
    /// Range checks against the spec it answers (the coordinator trusts no worker).
    pub fn validate(&self, spec: &AspectSpec) -> Result<(), String> {
        self.filtered.validate(spec)?;
        self.unfiltered.validate(spec)?;
        check(
            self.random.len() == expected_tests(spec)
                && self.random.iter().all(|e| (0.0..=180.0).contains(e)),
            "a random error in [0°, 180°] per test image",
        )?;
        let chains = self.model.as_ref().map_or(0, |m| m.chains.len());
        check(
            self.drawings.len() <= MAX_DRAWINGS.min(chains)
                && self.drawings.iter().all(|d| {
                    d.size == spec.size
                        && (d.chain as usize) < chains
                        && unit(&d.aspect)
                        && d.edgels.len() <= MAX_DRAWN_EDGELS
                        && d.elements.len() == spec.learn.elements as usize
                        && d.edgels
                            .iter()
                            .chain(&d.elements)
                            .all(|p| u32::from(p[0]) < spec.size && u32::from(p[1]) < spec.size)
                        && d.source < spec.images
                }),
            "drawings out of range (or without the model they draw)",
        )?;
        match (&self.model, spec.split) {
            (None, Some(_)) => Ok(()),
            (Some(m), None) => m.validate(spec),
            _ => Err("a model comes with the item that trains on every image, only".into()),
        }
    }
}

fn unit(v: &[f64; 3]) -> bool {
    let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    (n - 1.0).abs() < 1e-6
}

/// The small circle's concentration range the learner keeps τ in (services/learn's
/// `small_circle::TAU_RANGE`) and its bound on |ν|.
pub const TAU_RANGE: (f64, f64) = (1e-3, 1e5);
pub const NU_MAX: f64 = 5.0;

impl AspectModel {
    /// Everything the policy and the served model rely on, against the spec that learned it:
    /// the spec's edge settings and image size, and per chain finite links within the spec's
    /// link range, a threshold in [match_level, 1], and a density within the learner's bounds.
    pub fn validate(&self, spec: &AspectSpec) -> Result<(), String> {
        let l = &spec.learn;
        check(
            self.object == spec.object
                && self.size == spec.size
                && self.edge_sigma == l.edge_sigma
                && self.edge_threshold == l.edge_threshold,
            "a model of another object, image size or edge setting",
        )?;
        check(
            self.chains.len() <= l.max_constellations as usize,
            "more chains than allowed",
        )?;
        let slack = 1e-9;
        for c in &self.chains {
            check(
                c.links.len() + 1 == l.elements as usize
                    && c.links.iter().all(|k| {
                        k.iter().all(|v| v.is_finite())
                            && k[0] >= l.link_min - slack
                            && k[0] <= l.link_max + slack
                    })
                    && c.threshold >= l.match_level
                    && c.threshold <= 1.0
                    && unit(&c.mu)
                    && c.tau >= TAU_RANGE.0 * (1.0 - slack)
                    && c.tau <= TAU_RANGE.1 * (1.0 + slack)
                    && c.nu.abs() <= NU_MAX
                    && c.matched >= 1
                    && c.matched <= spec.images
                    && c.source < spec.images,
                "a chain out of range",
            )?;
        }
        Ok(())
    }
}

impl AspectSpec {
    pub fn validate(&self) -> Result<(), String> {
        let l = &self.learn;
        check(
            (100..=20_000).contains(&self.images)
                && (32..=512).contains(&self.size)
                && self.test_images >= 1
                && u64::from(self.test_images) * 2 <= u64::from(self.images),
            "images 100..=20000, size 32..=512, test images 1 to half the data set",
        )?;
        check(
            (0.5..=8.0).contains(&l.edge_sigma)
                && l.edge_threshold > 0.0
                && l.edge_threshold <= 1.0
                && (2..=12).contains(&l.elements)
                && l.link_min >= 1.0
                && l.link_max >= l.link_min
                && l.link_max <= 256.0
                && l.neighbour_deg > 0.0
                && l.neighbour_deg <= 90.0
                && (0.0..1.0).contains(&l.match_level)
                && (0.0..=1.0).contains(&l.robust_fraction)
                && (0.0..=1.0).contains(&l.min_ksd)
                && (10..=20_000).contains(&l.population)
                && l.coverage > 0.0
                && l.coverage <= 1.0
                && (1..=100_000).contains(&l.max_samples)
                && (1..=10_000).contains(&l.max_constellations)
                && (1..=1000).contains(&l.estimate_starts)
                && l.tie_nats >= 0.0
                && l.tie_nats <= 100.0,
            "a learning setting out of range (docs/vision.md lists the ranges)",
        )
    }
}

impl crate::trial::TrialType for AspectSpec {
    const NAME: &'static str = "aspect";
    type Outcome = AspectOutcome;
    fn check(&self, o: &AspectOutcome) -> Result<(), String> {
        o.validate(self)
    }
    /// An aspect item renders and learns from its object's whole data set (about a minute for
    /// 2,000 images in a release build; a debug build on a busy machine takes several times
    /// longer), so its lease allows half a second per image of 128 × 128 pixels, more for
    /// larger images.
    fn lease_allowance(&self) -> std::time::Duration {
        let pixels = (f64::from(self.size) / 128.0).powi(2).max(1.0);
        std::time::Duration::from_secs_f64(0.5 * f64::from(self.images) * pixels)
    }
}

impl crate::trial::TrialResult for AspectOutcome {
    const NAME: &'static str = "aspect";
    fn category(&self) -> String {
        format!("{} constellations", self.filtered.constellations)
    }
}
