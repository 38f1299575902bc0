//! What a worker runs (a [`TrialSpec`]) and what it reports back (a [`TrialOutcome`]).
//!
//! A trial's spec determines its outcome: every spec carries its own seed.
//! New trial kinds are appended at the end of each enum so that postcard indices stay stable.

use serde::{Deserialize, Serialize};

use crate::work::ModelRef;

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
    /// A model-fitting job (run by `services/learn`, not the simulation).
    Fit(crate::fit::FitSpec),
    /// An episode of the grasp-adaptation experiment (seed 003).
    Adapt(crate::adaptation::AdaptEpisodeSpec),
    /// A scripted teleoperation session that records grasps (seed 004, part B).
    Teleop(crate::canonical::TeleopSpec),
    /// A reach-and-grasp trial of a canonical (or random) grasp (seed 004, part B).
    ReachGrasp(crate::canonical::ReachGraspSpec),
    /// The recorded demonstration of a reach (seed 002).
    ReachDemo(crate::reactive::DemoSpec),
    /// A reactive reach-and-grasp through clutter (seed 002).
    Reactive(crate::reactive::ReactiveSpec),
    /// An aspect-recognition run on one split of an object's rendered data set (seed 004,
    /// part A).
    Aspect(crate::vision::AspectSpec),
    /// A grasp stopped early by a fixed ε threshold (the haptic experiment's non-learned
    /// early-stop baseline).
    GraspUntil(crate::grasp::GraspUntilSpec),
    /// A prism's image and its grasps from a turn of wrist yaws (seed 000, Sec. 6.2).
    ViewGrasps(crate::vision_grasp::ViewGraspsSpec),
    /// Seed 000's orientation learner, per grasp type, on one fold's training objects.
    OrientationLearn(crate::vision_grasp::OrientationLearnSpec),
    /// A learned haptic policy's greedy episode on a part (a) prism, blind or primed by vision.
    PolicyGrasp(crate::vision_grasp::PolicyGraspSpec),
    /// The served orientation model's recommendations drawn on sample prism images.
    OrientationDraw(crate::vision_grasp::OrientationDrawSpec),
}

impl TrialSpec {
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Null => "null",
            Self::Smoke(_) => "smoke",
            Self::Grasp(_) => "grasp",
            Self::Haptic(_) => "haptic",
            Self::Fit(_) => "fit",
            Self::Adapt(_) => "adapt",
            Self::Teleop(_) => "teleop",
            Self::ReachGrasp(_) => "reach-grasp",
            Self::ReachDemo(_) => "reach-demo",
            Self::Reactive(_) => "reactive",
            Self::Aspect(_) => "aspect",
            Self::GraspUntil(_) => "grasp-until",
            Self::ViewGrasps(_) => "view-grasps",
            Self::OrientationLearn(_) => "orientation-learn",
            Self::PolicyGrasp(_) => "policy-grasp",
            Self::OrientationDraw(_) => "orientation-draw",
        }
    }

    /// The versioned models of its experiment this item needs (fetched by the worker).
    pub fn model_refs(&self) -> Vec<&ModelRef> {
        match self {
            Self::Haptic(h) => h.policy.refs(),
            Self::PolicyGrasp(p) => p.episode.policy.refs(),
            Self::OrientationDraw(d) => vec![&d.model],
            Self::Fit(f) => vec![f.data()],
            Self::Adapt(a) => a.models(),
            Self::Reactive(r) => vec![&r.model],
            Self::Null
            | Self::ReachDemo(_)
            | Self::Smoke(_)
            | Self::Grasp(_)
            | Self::GraspUntil(_)
            | Self::Teleop(_)
            | Self::ReachGrasp(_)
            | Self::Aspect(_)
            | Self::ViewGrasps(_)
            | Self::OrientationLearn(_) => Vec::new(),
        }
    }

    /// Time a worker may need for this item on top of the coordinator's lease timeout. Most
    /// items take well under a second; an aspect item renders and learns from its object's
    /// whole data set (about a minute for 2,000 images in a release build; a debug build on a
    /// busy machine takes several times longer), so its lease allows half a second per image
    /// of 128 × 128 pixels, more for larger images. A worker that dies is still noticed at
    /// once, when its liveliness token goes.
    pub fn lease_allowance(&self) -> std::time::Duration {
        match self {
            Self::Aspect(a) => {
                let pixels = (f64::from(a.size) / 128.0).powi(2).max(1.0);
                std::time::Duration::from_secs_f64(0.5 * f64::from(a.images) * pixels)
            }
            // Two grasp types' native controllers from every yaw: under a tenth of a second
            // each in a release build.
            Self::ViewGrasps(v) => std::time::Duration::from_secs_f64(0.5 * f64::from(2 * v.yaws)),
            // Learns case by case for each grasp type: every case matches every feature (up to
            // `max_features`) over the image; about 0.3 s per case and type at 64 × 64 with 50
            // features in a release build, so 2 s leaves room for more features, a debug build
            // and a busy machine.
            Self::OrientationLearn(o) => {
                let pixels = (f64::from(o.size) / 64.0).powi(2).max(0.25);
                let cases = (o.train.len() * o.learn.passes as usize + o.test.len()) as f64;
                let types = crate::vision_grasp::GraspType::ALL.len() as f64;
                std::time::Duration::from_secs_f64(2.0 * cases * types * pixels)
            }
            // Renders and matches every feature on each view: 2 s a view is generous.
            Self::OrientationDraw(d) => {
                std::time::Duration::from_secs_f64(2.0 * d.views.len() as f64)
            }
            _ => std::time::Duration::ZERO,
        }
    }

    /// The grasp a simulated trial runs, for renders (`prehend trial show`).
    pub fn grasp(&self) -> Option<&crate::grasp::GraspSpec> {
        match self {
            Self::Grasp(g) => Some(g),
            Self::GraspUntil(g) => Some(&g.grasp),
            Self::Haptic(h) => Some(&h.grasp),
            Self::PolicyGrasp(p) => Some(&p.episode.grasp),
            Self::Null
            | Self::Smoke(_)
            | Self::Fit(_)
            | Self::Adapt(_)
            | Self::Teleop(_)
            | Self::ReachGrasp(_)
            | Self::ReachDemo(_)
            | Self::Reactive(_)
            | Self::Aspect(_)
            | Self::ViewGrasps(_)
            | Self::OrientationLearn(_)
            | Self::OrientationDraw(_) => None,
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
    Fit(crate::fit::FitOutcome),
    Adapt(crate::adaptation::AdaptEpisodeOutcome),
    Teleop(crate::canonical::TeleopOutcome),
    ReachGrasp(crate::canonical::ReachGraspOutcome),
    ReachDemo(crate::reactive::DemoOutcome),
    Reactive(crate::reactive::ReactiveOutcome),
    Aspect(crate::vision::AspectOutcome),
    ViewGrasps(crate::vision_grasp::ViewGraspsOutcome),
    OrientationLearn(crate::vision_grasp::OrientationLearnOutcome),
    PolicyGrasp(Box<crate::vision_grasp::PolicyGraspOutcome>),
    OrientationDraw(crate::vision_grasp::OrientationDrawOutcome),
}

impl TrialOutcome {
    /// The trial kind this outcome answers, named as [`TrialSpec::kind`] names it.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Null => "null",
            Self::Smoke(_) => "smoke",
            Self::Grasp(_) => "grasp",
            Self::Haptic(_) => "haptic",
            Self::Fit(_) => "fit",
            Self::Adapt(_) => "adapt",
            Self::Teleop(_) => "teleop",
            Self::ReachGrasp(_) => "reach-grasp",
            Self::ReachDemo(_) => "reach-demo",
            Self::Reactive(_) => "reactive",
            Self::Aspect(_) => "aspect",
            Self::ViewGrasps(_) => "view-grasps",
            Self::OrientationLearn(_) => "orientation-learn",
            Self::PolicyGrasp(_) => "policy-grasp",
            Self::OrientationDraw(_) => "orientation-draw",
        }
    }

    /// A short category for the distribution of outcomes a dashboard draws.
    pub fn category(&self) -> String {
        match self {
            Self::Null => "null".into(),
            Self::Smoke(o) => format!(
                "{} {}",
                o.shape,
                if o.settled { "settled" } else { "moving" }
            ),
            Self::Grasp(o) if o.timed_out => "grasp timed out".into(),
            Self::Grasp(o) if o.ferrari_canny > 0.0 => "force closure".into(),
            Self::Grasp(o) if o.converged => "converged".into(),
            Self::Grasp(_) => "no closure".into(),
            Self::Haptic(o) if o.timed_out => "timed out".into(),
            Self::Haptic(o) if o.score >= 0.7 => "score ≥ 0.7".into(),
            Self::Haptic(_) => "score < 0.7".into(),
            Self::PolicyGrasp(o) if o.episode.timed_out => "timed out".into(),
            Self::PolicyGrasp(o) if o.episode.score >= 0.7 => "score ≥ 0.7".into(),
            Self::PolicyGrasp(_) => "score < 0.7".into(),
            Self::Fit(crate::fit::FitOutcome::Gmm(o)) => format!("K = {}", o.k),
            Self::Fit(crate::fit::FitOutcome::Canonical(o)) => {
                format!("M = {}, {} girdles", o.clusters, o.girdles)
            }
            Self::Teleop(o) => format!("{} samples", o.labels.len()),
            Self::ReachGrasp(o) if o.success => "held".into(),
            Self::ReachGrasp(_) => "dropped".into(),
            Self::ReachDemo(_) => "demonstration".into(),
            Self::Reactive(o) => {
                use crate::reactive::ClutterContact;
                match o.clutter_contact {
                    ClutterContact::None => "no clutter contact",
                    ClutterContact::Glancing => "glancing contact",
                    ClutterContact::Hard => "hard contact",
                }
                .into()
            }
            Self::Aspect(o) => format!("{} constellations", o.filtered.constellations),
            Self::ViewGrasps(_) => "grasps from every yaw".into(),
            Self::OrientationDraw(o) => format!("{} drawings", o.drawings.len()),
            Self::OrientationLearn(o) => {
                format!("{} features", o.features.iter().sum::<u32>())
            }
            Self::Adapt(o) if o.dropped => "dropped".into(),
            Self::Adapt(o) => match &o.metrics {
                Some(m) if m.force_closure >= 0.9 => "force closure ≥ 90%".into(),
                Some(_) => "force closure < 90%".into(),
                None => "held".into(),
            },
        }
    }

    /// The (ε, ε̇) trace of a grasp trial, for `prehend trial show`.
    pub fn trace(&self) -> Option<&[crate::grasp::TracePoint]> {
        match self {
            Self::Grasp(o) => Some(&o.trace),
            Self::Haptic(o) => Some(&o.trace),
            Self::PolicyGrasp(o) => Some(&o.episode.trace),
            Self::Null
            | Self::Smoke(_)
            | Self::Fit(_)
            | Self::Adapt(_)
            | Self::Teleop(_)
            | Self::ReachGrasp(_)
            | Self::ReachDemo(_)
            | Self::Reactive(_)
            | Self::Aspect(_)
            | Self::ViewGrasps(_)
            | Self::OrientationLearn(_)
            | Self::OrientationDraw(_) => None,
        }
    }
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
