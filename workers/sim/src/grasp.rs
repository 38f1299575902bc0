//! The `grasp` trial: reach, probe with control-basis grasp controllers, score, and optionally
//! test the grasp physically.
//!
//! A *probe* is one displacement of the active subset's contacts plus re-contact: each finger
//! lifts off along its contact normal, moves its fingertip over the displaced contact point,
//! and approaches along the old normal until the narrow phase reports touch (a guarded move,
//! simulated as a sweep of the fingertip ball followed by inverse kinematics and collision
//! detection). The first reach of fingers that are not yet touching also counts as one probe.

use nalgebra::{DVector, Isometry3, Point3, Vector3};
use prehend_learn::Contact;
use prehend_learn::{control, quality, wrench};
use prehend_protocol::grasp::{
    ContactSubset, ControlLaw, GraspContact, GraspOutcome, GraspSpec, TracePoint,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::TrialError;
use crate::hand::Hand;
use crate::object::Object;
use crate::scene::{Scene, SensedContact};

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

/// A grasp in progress: controllers can be run one segment at a time, with an observer that
/// sees every trace point and may stop the segment (for policies that switch controllers).
pub struct Session {
    p: Prober,
    object: Object,
    law: ControlLaw,
    max_probes: u32,
    delta: f64,
    snapshots: Snapshots,
    first_contact_probe: Vec<u32>,
    segments: u8,
    converged: bool,
    timed_out: bool,
}

impl Session {
    /// Builds the scene and places the hand (open preshape, or `start_joints`).
    pub fn start(spec: &GraspSpec) -> Result<Self, TrialError> {
        validate(spec)?;
        let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
        let hand = Hand::builtin(spec.hand).map_err(|e| TrialError::InvalidSpec(e.to_string()))?;
        let object = crate::object::Object::from_spec(&spec.object, &mut rng)?;
        let palm_pose = Isometry3::new(
            Vector3::new(
                spec.wrist.dx,
                spec.wrist.dy,
                0.5 * object.height() + PALM_DEPTH,
            ),
            Vector3::z() * spec.wrist.yaw,
        );
        let nf = hand.fingers.len();
        let scene = Scene::new(hand, &object, &palm_pose)?;
        let mut p = Prober::new(scene, &object, spec);
        if let Some(q) = &spec.start_joints {
            if q.len() != p.scene.hand.ndofs || q.iter().any(|x| !x.is_finite()) {
                return Err(TrialError::InvalidSpec(format!(
                    "start_joints must hold {} finite angles",
                    p.scene.hand.ndofs
                )));
            }
            p.scene.set_joints(q)?;
            for f in 0..nf {
                p.contacts[f] = p.scene.sense_tip(f);
            }
        }
        let snapshots = Snapshots {
            start: p.scene.q.clone(),
            ..Default::default()
        };
        let first_contact_probe = p
            .contacts
            .iter()
            .map(|c| if c.is_some() { 0 } else { u32::MAX })
            .collect();
        Ok(Self {
            p,
            object,
            law: spec.law,
            max_probes: spec.max_probes,
            delta: spec.convergence_delta,
            snapshots,
            first_contact_probe,
            segments: 0,
            converged: false,
            timed_out: false,
        })
    }

    pub fn probes(&self) -> u32 {
        self.p.probes
    }

    pub fn timed_out(&self) -> bool {
        self.timed_out
    }

    /// Fingers touching the object (bit `1 << finger`).
    pub fn touching(&self) -> u8 {
        self.p.touching()
    }

    /// The trace so far.
    pub fn trace(&self) -> &[TracePoint] {
        &self.p.trace
    }

    /// Runs `subset`'s controller until it converges (|ε̇| < δ), the probe budget is spent, or
    /// `observe` returns [`Flow::Stop`]. The segment's trace points carry the segment's
    /// index as `controller`.
    pub fn run_controller(
        &mut self,
        subset: ContactSubset,
        observe: &mut dyn FnMut(&Observation) -> Flow,
    ) -> Result<SegmentEnd, TrialError> {
        let p = &mut self.p;
        let ci = self.segments;
        self.segments = self.segments.saturating_add(1);
        let spec_delta = self.delta;
        let nf = p.contacts.len();
        let fingers = subset.fingers();
        if fingers.iter().any(|f| *f >= nf) {
            return Err(TrialError::InvalidSpec(format!(
                "controller {} needs more fingers than the hand has",
                subset.as_str()
            )));
        }
        self.converged = false;
        if self.timed_out || p.probes >= self.max_probes {
            self.timed_out = true;
            return Ok(SegmentEnd::TimedOut);
        }
        p.retract_others(fingers)?;
        if fingers.iter().any(|f| p.contacts[*f].is_none()) {
            p.reach(fingers)?;
            p.probes += 1;
            for f in fingers {
                if p.contacts[*f].is_some() && self.first_contact_probe[*f] == u32::MAX {
                    self.first_contact_probe[*f] = p.probes;
                    if self.snapshots.first_contact.is_none() {
                        self.snapshots.first_contact = Some(p.scene.q.clone());
                    }
                }
            }
        }
        let mut eps = p.epsilon(fingers);
        let first = TracePoint {
            controller: ci,
            probe: p.probes,
            epsilon: eps,
            epsilon_dot: 0.0,
            converged: false,
        };
        p.trace.push(first);
        if observe(&p.observation(first, fingers)) == Flow::Stop {
            return Ok(SegmentEnd::Stopped);
        }
        let mut gain = GAIN0;
        // Consecutive probes that raised ε: one transient rise (crossing an edge) is allowed.
        let mut rises = 0;
        let mut saved = p.save();
        loop {
            if p.probes >= self.max_probes {
                self.timed_out = true;
                return Ok(SegmentEnd::TimedOut);
            }
            let stationary = gain < GAIN0 * MIN_GAIN_FRACTION;
            let moves = if stationary {
                None
            } else {
                p.plan(fingers, gain, self.law)
            };
            let Some(moves) = moves else {
                // A stationary point of the potential, or every step the local model proposes
                // makes ε worse: a minimum at the controller's resolution.
                self.converged = true;
                if let Some(last) = p.trace.last_mut() {
                    last.converged = true;
                }
                return Ok(SegmentEnd::Converged);
            };
            if rises == 0 {
                saved = p.save();
            }
            p.probe(fingers, &moves)?;
            p.probes += 1;
            let new = p.epsilon(fingers);
            let eps_dot = new - eps;
            let converged = eps_dot.abs() < spec_delta;
            let point = TracePoint {
                controller: ci,
                probe: p.probes,
                epsilon: new,
                epsilon_dot: eps_dot,
                converged,
            };
            p.trace.push(point);
            rises = if eps_dot > spec_delta { rises + 1 } else { 0 };
            if rises >= 2 || eps_dot > BACKOFF_RATIO * eps + spec_delta {
                rises = 0;
                // Back off: the local model over-reached. Return to the remembered contacts
                // (itself a probe) and halve the gain.
                gain *= 0.5;
                if observe(&p.observation(point, fingers)) == Flow::Stop {
                    return Ok(SegmentEnd::Stopped);
                }
                if p.probes >= self.max_probes {
                    self.timed_out = true;
                    return Ok(SegmentEnd::TimedOut);
                }
                p.restore(&saved)?;
                p.probes += 1;
                let back = p.epsilon(fingers);
                let point = TracePoint {
                    controller: ci,
                    probe: p.probes,
                    epsilon: back,
                    epsilon_dot: back - new,
                    converged: false,
                };
                p.trace.push(point);
                eps = back;
                if observe(&p.observation(point, fingers)) == Flow::Stop {
                    return Ok(SegmentEnd::Stopped);
                }
                continue;
            }
            gain = if eps_dot > 0.0 {
                gain * 0.5
            } else {
                (gain * 1.25).min(GAIN_MAX)
            };
            eps = new;
            if converged {
                self.converged = true;
                observe(&p.observation(point, fingers));
                return Ok(SegmentEnd::Converged);
            }
            if observe(&p.observation(point, fingers)) == Flow::Stop {
                return Ok(SegmentEnd::Stopped);
            }
        }
    }

    /// Scores the final contacts of `last` (the subset whose grasp counts) and, if asked,
    /// runs the physical test.
    pub fn finish(self, last: ContactSubset, physical_test: bool) -> Result<GraspRun, TrialError> {
        let Session {
            mut p,
            object,
            mut snapshots,
            first_contact_probe,
            converged,
            timed_out,
            ..
        } = self;
        snapshots.final_grasp = p.scene.q.clone();
        let final_contacts: Vec<SensedContact> = last
            .fingers()
            .iter()
            .filter_map(|f| p.contacts[*f])
            .collect();
        let obj_inv = p.scene.object_pose().inverse();
        let palm_inv = p.scene.palm_pose().inverse();
        let contacts: Vec<GraspContact> = final_contacts
            .iter()
            .map(|c| {
                let po = obj_inv * Point3::from(c.point);
                let no = obj_inv.rotation * c.normal;
                let ph = palm_inv * Point3::from(c.point);
                GraspContact {
                    finger: c.finger as u8,
                    position: [po.x, po.y, po.z],
                    normal: [no.x, no.y, no.z],
                    position_hand: [ph.x, ph.y, ph.z],
                    normal_force: 0.0,
                }
            })
            .collect();
        let learn_contacts = p.learn_contacts(&final_contacts);
        let (mu0, ferrari_canny) = if learn_contacts.len() >= 2 {
            let m = quality::mu0(&learn_contacts, &Vector3::zeros());
            let fc = quality::ferrari_canny(
                &learn_contacts,
                &Vector3::zeros(),
                object.material.friction,
                CONE_EDGES,
            );
            (
                m.is_finite().then_some(m),
                if fc.is_finite() { fc } else { 0.0 },
            )
        } else {
            (None, 0.0)
        };
        let epsilon = p.epsilon(last.fingers());
        let probes = p.probes;
        let trace = std::mem::take(&mut p.trace);
        let mut scene = p.scene;
        let final_joints = scene.q.clone();

        let mut contacts = contacts;
        let shake = if physical_test {
            // Normal forces at the end of the squeeze (the first observation of the test).
            let mut forces: Option<Vec<f64>> = None;
            let fingers: Vec<usize> = contacts.iter().map(|c| c.finger as usize).collect();
            let result = crate::physical::lift_and_shake_traced(
                &mut scene,
                &final_contacts,
                &object,
                &mut |sc, _| {
                    if forces.is_none() {
                        forces = Some(
                            fingers
                                .iter()
                                .map(|f| sc.sense_tip(*f).map(|c| c.force).unwrap_or(0.0))
                                .collect(),
                        );
                    }
                },
            )?;
            for (c, f) in contacts.iter_mut().zip(forces.unwrap_or_default()) {
                c.normal_force = f;
            }
            Some(result)
        } else {
            None
        };

        let outcome = GraspOutcome {
            object_params: object.params.clone(),
            object_pose: object.pose,
            contacts,
            mu0,
            epsilon,
            ferrari_canny,
            probes,
            converged,
            timed_out,
            trace,
            first_contact_probe,
            final_joints,
            shake,
        };
        Ok(GraspRun {
            scene,
            object,
            outcome,
            snapshots,
        })
    }
}

/// One finger's planned contact displacement (world frame).
struct Move {
    finger: usize,
    delta: Vector3<f64>,
}

struct Saved {
    q: Vec<f64>,
    contacts: Vec<Option<SensedContact>>,
    previous: Vec<Option<SensedContact>>,
}

struct Prober {
    scene: Scene,
    contacts: Vec<Option<SensedContact>>,
    /// The contact before the last probe, for the curvature estimate of the local model.
    previous: Vec<Option<SensedContact>>,
    com: Vector3<f64>,
    length: f64,
    footprint: f64,
    probes: u32,
    trace: Vec<TracePoint>,
}

impl Prober {
    fn new(scene: Scene, object: &Object, _spec: &GraspSpec) -> Self {
        let nf = scene.hand.fingers.len();
        // Seed 000 measures ε at the centre of mass (the body origin, except for compounds).
        let com = (scene.object_pose() * Point3::from(object.local_com())).coords;
        let length = scene.hand.desc.length_scale;
        Self {
            scene,
            contacts: vec![None; nf],
            previous: vec![None; nf],
            com,
            length,
            footprint: object.footprint_radius(),
            probes: 0,
            trace: Vec::new(),
        }
    }

    /// Contacts in the units of the wrench residual: positions relative to the centre of mass,
    /// divided by the hand's length scale.
    fn learn_contacts(&self, sensed: &[SensedContact]) -> Vec<Contact> {
        sensed
            .iter()
            .map(|c| Contact {
                position: (c.point - self.com) / self.length,
                normal: c.normal,
            })
            .collect()
    }

    fn subset_contacts(&self, fingers: &[usize]) -> Vec<SensedContact> {
        fingers.iter().filter_map(|f| self.contacts[*f]).collect()
    }

    fn observation(&self, point: TracePoint, fingers: &[usize]) -> Observation {
        Observation {
            point,
            touching: self.touching(),
            contacts: self.learn_contacts(&self.subset_contacts(fingers)),
        }
    }

    fn epsilon(&self, fingers: &[usize]) -> f64 {
        let c = self.learn_contacts(&self.subset_contacts(fingers));
        wrench::epsilon(&c, &Vector3::zeros())
    }

    fn touching(&self) -> u8 {
        self.contacts
            .iter()
            .enumerate()
            .filter(|(_, c)| c.is_some())
            .fold(0, |acc, (f, _)| acc | (1u8 << f))
    }

    fn save(&self) -> Saved {
        Saved {
            q: self.scene.q.clone(),
            contacts: self.contacts.clone(),
            previous: self.previous.clone(),
        }
    }

    /// Returns the fingers to a saved configuration: the same joint angles touch the fixed
    /// object at the same points, which the narrow phase confirms.
    fn restore(&mut self, s: &Saved) -> Result<(), TrialError> {
        self.scene.set_joints(&s.q)?;
        for (f, c) in s.contacts.iter().enumerate() {
            self.contacts[f] = if c.is_some() {
                self.scene.sense_tip(f).or(*c)
            } else {
                None
            };
        }
        self.previous = s.previous.clone();
        Ok(())
    }

    /// Lifts the fingers outside `fingers` back to the open preshape.
    fn retract_others(&mut self, fingers: &[usize]) -> Result<(), TrialError> {
        let open = self.scene.hand.open_joints();
        let mut q = self.scene.q.clone();
        let mut changed = false;
        for f in 0..self.contacts.len() {
            if !fingers.contains(&f) && self.contacts[f].is_some() {
                let fi = &self.scene.hand.fingers[f];
                q[fi.offset..fi.offset + fi.joints.len()]
                    .copy_from_slice(&open[fi.offset..fi.offset + fi.joints.len()]);
                self.contacts[f] = None;
                self.previous[f] = None;
                changed = true;
            }
        }
        if changed {
            self.scene.set_joints(&q)?;
        }
        Ok(())
    }

    /// Brings the fingers of `fingers` that are not touching into contact: preshape outside
    /// the object's footprint at its mid-height, then a guarded move towards the palm axis.
    fn reach(&mut self, fingers: &[usize]) -> Result<(), TrialError> {
        let palm = self.scene.palm_pose();
        let palm_inv = palm.inverse();
        let depth = (palm_inv * Point3::from(self.com)).z;
        let r_tip = self.scene.hand.desc.fingertip_radius;
        let mut q = self.scene.q.clone();
        for &f in fingers {
            if self.contacts[f].is_some() {
                continue;
            }
            let az = self.scene.hand.desc.fingers[f].azimuth_deg.to_radians();
            let u = Vector3::new(az.cos(), az.sin(), 0.0);
            let fi = self.scene.hand.fingers[f].clone();
            let qf = q[fi.offset..fi.offset + fi.joints.len()].to_vec();
            let Some(radius) = [PRESHAPE_MARGIN, 0.5 * PRESHAPE_MARGIN, 0.002]
                .iter()
                .map(|m| self.footprint + r_tip + m)
                .find(|r| {
                    self.scene
                        .hand
                        .ik(f, &(u * *r + Vector3::z() * depth), &qf)
                        .is_ok()
                })
            else {
                tracing::debug!(finger = f, "preshape unreachable");
                continue;
            };
            let start_palm = u * radius + Vector3::z() * depth;
            let start = palm * Point3::from(start_palm);
            let dir = palm.rotation * (-u);
            let Some(hit) = self.scene.sweep_tip(&start.coords, &dir, radius + 0.03) else {
                continue;
            };
            let target = palm_inv * Point3::from(hit + dir * 1e-4);
            match self.scene.hand.ik(f, &target.coords, &qf) {
                Ok(qn) => q[fi.offset..fi.offset + fi.joints.len()].copy_from_slice(&qn),
                Err(e) => tracing::debug!(finger = f, %e, "contact unreachable"),
            }
        }
        self.scene.set_joints(&q)?;
        for &f in fingers {
            self.contacts[f] = self.scene.sense_tip(f);
        }
        Ok(())
    }

    /// Local curvature of finger `f`'s contact, estimated from its last two contacts
    /// (|Δn| / |Δp|, in length-scale units); without history, `prior` (seed 001's sphere model:
    /// the sphere about the centre through the contact).
    fn curvature(&self, f: usize, prior: f64) -> f64 {
        let (Some(c), Some(p)) = (self.contacts[f], self.previous[f]) else {
            return prior;
        };
        let dp = (c.point - p.point).norm();
        if dp < 1e-4 {
            return 0.0;
        }
        let max = self.length / self.scene.hand.desc.fingertip_radius;
        ((c.normal - p.normal).norm() / (dp / self.length)).min(max)
    }

    /// Plans one probe's contact displacements; `None` at a stationary point.
    fn plan(&self, fingers: &[usize], gain: f64, law: ControlLaw) -> Option<Vec<Move>> {
        let active: Vec<usize> = fingers
            .iter()
            .copied()
            .filter(|f| self.contacts[*f].is_some())
            .collect();
        if active.is_empty() {
            return None;
        }
        let sensed: Vec<SensedContact> = active.iter().filter_map(|f| self.contacts[*f]).collect();
        let c = self.learn_contacts(&sensed);
        let prior = wrench::sphere_curvatures(&c, &Vector3::zeros());
        let kappa: Vec<f64> = active
            .iter()
            .zip(&prior)
            .map(|(f, k)| self.curvature(*f, *k))
            .collect();
        let center = Vector3::zeros();
        let step: Vec<Vector3<f64>> = match law {
            ControlLaw::WrenchDescent => {
                let gf = wrench::force_potential_gradient(&c, &kappa);
                let gm = wrench::moment_potential_gradient(&c, &center, &kappa);
                // Diagonal Newton-like scaling: the force residual's curvature along a contact's
                // surface grows with κ², and k contacts moving at once add up.
                let k = c.len() as f64;
                gf.iter()
                    .zip(&gm)
                    .zip(&kappa)
                    .map(|((a, b), kap)| -(a + b) * (gain / (k * (1.0 + kap * kap))))
                    .collect()
            }
            ControlLaw::SubjectTo => {
                let gf = wrench::force_potential_gradient_tangent(&c, &kappa);
                let gm = wrench::moment_potential_gradient_tangent(&c, &center, &kappa);
                let gk = self.kinematic_gradient_tangent(&active, &c);
                let sf = control::descent_step(&gf, gain);
                let sm = control::descent_step(&gm, gain);
                let sk = control::descent_step(&gk, gain);
                let total = control::subject_to3((&gf, &sf), (&gm, &sm), &sk).ok()?;
                wrench::from_tangent(&c, &total)
            }
        };
        let mut moves = Vec::new();
        let mut any = false;
        for ((f, s), k) in active.iter().zip(step).zip(&kappa) {
            let mut d = s * self.length;
            let n = d.norm();
            if !n.is_finite() {
                return None;
            }
            // Trust region: the normal may turn by at most TURN_PER_PROBE radians per probe
            // under the local model (an edge rolled over by the fingertip is very curved).
            let max = MAX_STEP.min(TURN_PER_PROBE * self.length / k.max(1e-9));
            if n > max {
                d *= max / n;
            }
            if n > 1e-5 {
                any = true;
            }
            moves.push(Move {
                finger: *f,
                delta: d,
            });
        }
        any.then_some(moves)
    }

    /// ∂φ_kin/∂(tangent coordinates) by central differences through the inverse kinematics,
    /// with φ_kin = 1 − (n · u)², u the major axis of the finger's velocity ellipsoid (seed 001:
    /// kinematic conditioning converges when that axis lines up with the contact normal).
    fn kinematic_gradient_tangent(&self, active: &[usize], c: &[Contact]) -> DVector<f64> {
        let palm = self.scene.palm_pose();
        let palm_inv = palm.inverse();
        let r_tip = self.scene.hand.desc.fingertip_radius;
        let mut g = DVector::zeros(2 * c.len());
        let h = 1e-3;
        for (i, &f) in active.iter().enumerate() {
            let Some(sc) = self.contacts[f] else { continue };
            let (t1, t2) = prehend_learn::contact::tangent_basis(&sc.normal);
            let fi = &self.scene.hand.fingers[f];
            let q0 = &self.scene.q[fi.offset..fi.offset + fi.joints.len()];
            let phi = |p: Vector3<f64>| -> Option<f64> {
                let tip = palm_inv * Point3::from(p - sc.normal * r_tip);
                let q = self.scene.hand.ik(f, &tip.coords, q0).ok()?;
                let u = self.scene.hand.velocity_major_axis(f, &q);
                let n = palm_inv.rotation * sc.normal;
                Some(1.0 - n.dot(&u).powi(2))
            };
            for (k, t) in [t1, t2].iter().enumerate() {
                if let (Some(a), Some(b)) = (phi(sc.point + t * h), phi(sc.point - t * h)) {
                    // Derivative per length-scale unit, like the wrench gradients.
                    g[2 * i + k] = (a - b) / (2.0 * h / self.length);
                }
            }
        }
        g
    }

    /// Executes one probe: every planned finger lifts off, moves over its displaced contact
    /// point and re-contacts. A finger whose move is unreachable or misses stays where it was.
    fn probe(&mut self, fingers: &[usize], moves: &[Move]) -> Result<(), TrialError> {
        let palm = self.scene.palm_pose();
        let palm_inv = palm.inverse();
        let r_tip = self.scene.hand.desc.fingertip_radius;
        let old_q = self.scene.q.clone();
        let mut q = old_q.clone();
        let centroid = {
            let s = self.subset_contacts(fingers);
            s.iter().map(|c| c.point).sum::<Vector3<f64>>() / s.len().max(1) as f64
        };
        for m in moves {
            let Some(c) = self.contacts[m.finger] else {
                continue;
            };
            let target = c.point + m.delta;
            let start = target - c.normal * (r_tip + CLEARANCE);
            let hit = self
                .scene
                .sweep_tip(&start, &c.normal, CLEARANCE + 0.02)
                .map(|h| (h, c.normal))
                .or_else(|| {
                    let d = centroid - start;
                    self.scene
                        .sweep_tip(&start, &d, d.norm() + 0.02)
                        .map(|h| (h, d.normalize()))
                });
            let Some((hit, dir)) = hit else {
                continue;
            };
            let fi = &self.scene.hand.fingers[m.finger];
            let range = fi.offset..fi.offset + fi.joints.len();
            let tip = palm_inv * Point3::from(hit + dir * 1e-4);
            if let Ok(qn) = self
                .scene
                .hand
                .ik(m.finger, &tip.coords, &old_q[range.clone()])
            {
                q[range].copy_from_slice(&qn);
            }
        }
        self.scene.set_joints(&q)?;
        let mut revert = false;
        for m in moves {
            let sensed = self.scene.sense_tip(m.finger);
            match sensed {
                Some(s) => {
                    if self.contacts[m.finger].is_some_and(|c| (c.point - s.point).norm() > 1e-5) {
                        self.previous[m.finger] = self.contacts[m.finger];
                    }
                    self.contacts[m.finger] = Some(s);
                }
                None => {
                    // Lost touch (e.g. a link hit first): put this finger back.
                    let fi = &self.scene.hand.fingers[m.finger];
                    let range = fi.offset..fi.offset + fi.joints.len();
                    q[range.clone()].copy_from_slice(&old_q[range]);
                    revert = true;
                }
            }
        }
        if revert {
            self.scene.set_joints(&q)?;
        }
        Ok(())
    }
}

/// Seed 001 Eq. 4–5: the outcome's contacts grouped into virtual fingers (each group of finger
/// indices acts as one frictionless contact at the mean position with the normalised mean
/// normal), object frame. Groups with no sensed contact are skipped; a group whose normals
/// cancel gives a NaN normal (see `prehend_learn::control::virtual_finger`).
pub fn virtual_fingers(contacts: &[GraspContact], groups: &[&[u8]]) -> Vec<Contact> {
    groups
        .iter()
        .filter_map(|g| {
            let members: Vec<Contact> = contacts
                .iter()
                .filter(|c| g.contains(&c.finger))
                .map(|c| Contact {
                    position: Vector3::from(c.position),
                    normal: Vector3::from(c.normal),
                })
                .collect();
            (!members.is_empty()).then(|| control::virtual_finger(&members))
        })
        .collect()
}
