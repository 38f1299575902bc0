//! A grasp in progress, one controller segment at a time: [`Session`] builds the scene and
//! places the hand, runs each controller's descent on ε (gain adaptation, back-off to the
//! contacts before a rise, convergence and the probe budget) while an observer watches every
//! trace point, and finally scores the grasp and optionally runs the physical test.

use nalgebra::{Isometry3, Point3, Vector3};
use prehend_protocol::grasp::{
    ContactSubset, ControlLaw, GraspContact, GraspOutcome, GraspSpec, TracePoint,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::prober::Prober;
use super::{
    BACKOFF_RATIO, Flow, GAIN_MAX, GAIN0, GraspRun, MIN_GAIN_FRACTION, Observation, PALM_DEPTH,
    SegmentEnd, Snapshots, scoring, validate,
};
use crate::TrialError;
use crate::hand::Hand;
use crate::object::Object;
use crate::scene::{Scene, SensedContact};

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
        let (mu0, ferrari_canny) =
            scoring::quality_metrics(&learn_contacts, object.material.friction);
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
