//! The probing controller: [`Prober`] holds the scene and the sensed contacts and carries out
//! the hand's moves — retracting fingers outside the active subset, the first reach (preshape
//! and guarded move), planning one probe's contact displacements from the wrench (or
//! subject-to) descent law under a trust region, executing the probe as lift-off, move and
//! re-contact, and saving and restoring configurations for back-off — and evaluates ε on the
//! current contacts.

use nalgebra::{DVector, Point3, Vector3};
use prehend_learn::Contact;
use prehend_learn::{control, wrench};
use prehend_protocol::grasp::{ControlLaw, GraspSpec, TracePoint};

use super::{CLEARANCE, MAX_STEP, Observation, PRESHAPE_MARGIN, TURN_PER_PROBE};
use crate::TrialError;
use crate::object::Object;
use crate::scene::{Scene, SensedContact};

/// One finger's planned contact displacement (world frame).
pub(super) struct Move {
    finger: usize,
    delta: Vector3<f64>,
}

pub(super) struct Saved {
    q: Vec<f64>,
    contacts: Vec<Option<SensedContact>>,
    previous: Vec<Option<SensedContact>>,
}

pub(super) struct Prober {
    pub(super) scene: Scene,
    pub(super) contacts: Vec<Option<SensedContact>>,
    /// The contact before the last probe, for the curvature estimate of the local model.
    previous: Vec<Option<SensedContact>>,
    com: Vector3<f64>,
    length: f64,
    footprint: f64,
    pub(super) probes: u32,
    pub(super) trace: Vec<TracePoint>,
}

impl Prober {
    pub(super) fn new(scene: Scene, object: &Object, _spec: &GraspSpec) -> Self {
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
    pub(super) fn learn_contacts(&self, sensed: &[SensedContact]) -> Vec<Contact> {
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

    pub(super) fn observation(&self, point: TracePoint, fingers: &[usize]) -> Observation {
        Observation {
            point,
            touching: self.touching(),
            contacts: self.learn_contacts(&self.subset_contacts(fingers)),
        }
    }

    pub(super) fn epsilon(&self, fingers: &[usize]) -> f64 {
        let c = self.learn_contacts(&self.subset_contacts(fingers));
        wrench::epsilon(&c, &Vector3::zeros())
    }

    pub(super) fn touching(&self) -> u8 {
        self.contacts
            .iter()
            .enumerate()
            .filter(|(_, c)| c.is_some())
            .fold(0, |acc, (f, _)| acc | (1u8 << f))
    }

    pub(super) fn save(&self) -> Saved {
        Saved {
            q: self.scene.q.clone(),
            contacts: self.contacts.clone(),
            previous: self.previous.clone(),
        }
    }

    /// Returns the fingers to a saved configuration: the same joint angles touch the fixed
    /// object at the same points, which the narrow phase confirms.
    pub(super) fn restore(&mut self, s: &Saved) -> Result<(), TrialError> {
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
    pub(super) fn retract_others(&mut self, fingers: &[usize]) -> Result<(), TrialError> {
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
    pub(super) fn reach(&mut self, fingers: &[usize]) -> Result<(), TrialError> {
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
    pub(super) fn plan(&self, fingers: &[usize], gain: f64, law: ControlLaw) -> Option<Vec<Move>> {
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
    pub(super) fn probe(&mut self, fingers: &[usize], moves: &[Move]) -> Result<(), TrialError> {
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
