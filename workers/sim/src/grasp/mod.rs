//! The `grasp` trial: reach, probe with control-basis grasp controllers, score, and optionally
//! test the grasp physically.
//!
//! A *probe* is one displacement of the active subset's contacts plus re-contact: each finger
//! lifts off along its contact normal, moves its fingertip over the displaced contact point,
//! and approaches along the old normal until the narrow phase reports touch (a guarded move,
//! simulated as a sweep of the fingertip ball followed by inverse kinematics and collision
//! detection). The first reach of fingers that are not yet touching also counts as one probe.

mod prober;
mod scoring;
mod session;

use prehend_learn::Contact;
use prehend_protocol::grasp::{ContactSubset, GraspOutcome, GraspSpec, GraspUntilSpec, TracePoint};

use crate::TrialError;
use crate::object::Object;
use crate::scene::Scene;

pub use scoring::virtual_fingers;
pub use session::Session;

/// Largest contact displacement of one probe, m. 20 mm (a third of a typical prism face) lets a
/// finger cross to the next face in one or two probes; the trust region below still limits
/// steps on curved surfaces (docs/haptic.md, "How we got here", measures 6–20 mm).
pub const MAX_STEP: f64 = 0.02;
/// Largest turn of a contact normal per probe that the local model is trusted for, rad.
pub const TURN_PER_PROBE: f64 = 0.25;
/// Initial and largest descent gain K (ε is unitless, positions in `length_scale` units).
pub const GAIN0: f64 = 0.5;
pub const GAIN_MAX: f64 = 1.0;
/// A probe that raises ε by more than this fraction (plus δ), or the second rise in a row, is
/// undone: the fingers return to the contacts before the rise.
pub const BACKOFF_RATIO: f64 = 1.0;
/// The controller gives up descending (converged at its resolution) below this gain fraction.
pub const MIN_GAIN_FRACTION: f64 = 1.0 / 16.0;
/// Lift-off clearance of a re-contact, m.
pub const CLEARANCE: f64 = 0.006;
/// Preshape: fingertips start this far outside the object's footprint circle, m.
pub const PRESHAPE_MARGIN: f64 = 0.015;
/// The reach puts the palm centre this far above the object's centre, m (the fingers are 13 cm
/// long; this depth leaves them room to curl in and to open out).
pub const PALM_DEPTH: f64 = 0.105;
/// Friction-cone edges for the Ferrari–Canny metric.
/// Four edges keep the exact 6-D facet search near 0.1 ms; the pyramid is inscribed in the cone,
/// so the metric is conservative.
pub const CONE_EDGES: usize = 4;
/// Upper bound on a trial's probe budget.
pub const MAX_PROBE_BUDGET: u32 = 1000;

/// Joint configurations worth rendering.
#[derive(Debug, Clone, Default)]
pub struct Snapshots {
    pub start: Vec<f64>,
    pub first_contact: Option<Vec<f64>>,
    pub final_grasp: Vec<f64>,
}

/// A finished trial with its scene kept for rendering.
pub struct GraspRun {
    pub scene: Scene,
    pub object: Object,
    pub outcome: GraspOutcome,
    pub snapshots: Snapshots,
}

pub fn run(spec: &GraspSpec) -> Result<GraspOutcome, TrialError> {
    run_full(spec).map(|r| r.outcome)
}

fn validate(spec: &GraspSpec) -> Result<(), TrialError> {
    let bad = |m: &str| Err(TrialError::InvalidSpec(m.into()));
    if spec.controllers.is_empty() {
        return bad("grasp: at least one controller");
    }
    if spec.controllers.len() > 64 {
        return bad("grasp: at most 64 controllers");
    }
    if spec.max_probes == 0 || spec.max_probes > MAX_PROBE_BUDGET {
        return bad("grasp: max_probes must be 1..=1000");
    }
    if !(spec.convergence_delta.is_finite() && spec.convergence_delta > 0.0) {
        return bad("grasp: convergence_delta must be finite and > 0");
    }
    let w = spec.wrist;
    if !(w.yaw.is_finite() && w.dx.abs() <= 0.05 && w.dy.abs() <= 0.05) {
        return bad("grasp: wrist yaw must be finite and |dx|, |dy| ≤ 5 cm");
    }
    Ok(())
}

/// Runs a grasp stopped by an ε threshold ([`GraspUntilSpec`]): at the first trace point where
/// every finger of the controller touches and ε < `stop_epsilon`, its contacts are scored as
/// they are.
pub fn run_until(spec: &GraspUntilSpec) -> Result<GraspOutcome, TrialError> {
    let tau = spec.stop_epsilon;
    if !(tau.is_finite() && tau >= 0.0) {
        return Err(TrialError::InvalidSpec(
            "grasp-until: stop_epsilon must be finite and >= 0".into(),
        ));
    }
    if spec.grasp.controllers.len() != 1 {
        return Err(TrialError::InvalidSpec(
            "grasp-until: exactly one controller".into(),
        ));
    }
    let mask = spec.grasp.controllers[0]
        .fingers()
        .iter()
        .fold(0u8, |m, f| m | (1 << f));
    run_observed(&spec.grasp, &mut |o| {
        if o.touching & mask == mask && o.point.epsilon < tau {
            Flow::Stop
        } else {
            Flow::Continue
        }
    })
    .map(|r| r.outcome)
}

/// Runs the trial and keeps the scene (and joint snapshots) for rendering.
pub fn run_full(spec: &GraspSpec) -> Result<GraspRun, TrialError> {
    run_observed(spec, &mut |_| Flow::Continue)
}

/// What an observer of a running controller wants after each trace point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Continue,
    /// Stop this controller now (e.g. a policy switches on a new membership pattern).
    Stop,
}

/// What an observer sees after each trace point.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub point: TracePoint,
    /// Fingers touching the object (bit `1 << finger`).
    pub touching: u8,
    /// The running subset's sensed contacts, in the units of the wrench residual (centre of
    /// mass at the origin): what the grasp would be scored on if the trial stopped here.
    pub contacts: Vec<Contact>,
}

/// Runs `spec`'s controllers like [`run_full`], calling `observe` after every trace point; a
/// [`Flow::Stop`] ends the current controller and the trial (its contacts are scored as they
/// are).
pub fn run_observed(
    spec: &GraspSpec,
    observe: &mut dyn FnMut(&Observation) -> Flow,
) -> Result<GraspRun, TrialError> {
    let mut session = Session::start(spec)?;
    for subset in &spec.controllers {
        match session.run_controller(*subset, observe)? {
            SegmentEnd::Converged => {}
            SegmentEnd::Stopped | SegmentEnd::TimedOut => break,
        }
    }
    let last = spec
        .controllers
        .last()
        .copied()
        .unwrap_or(ContactSubset::T12);
    session.finish(last, spec.physical_test)
}

/// Why a controller segment ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SegmentEnd {
    Converged,
    /// The observer stopped it.
    Stopped,
    TimedOut,
}

impl crate::Simulate for GraspSpec {
    fn simulate(&self, _: &dyn crate::Models) -> Result<GraspOutcome, TrialError> {
        run(self)
    }
}

impl crate::Simulate for GraspUntilSpec {
    fn simulate(&self, _: &dyn crate::Models) -> Result<GraspOutcome, TrialError> {
        run_until(self)
    }
}
