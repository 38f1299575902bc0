//! The Barrett-like hand as the reactive reach planner sees it (`prehend_learn::reach`): one
//! aperture per finger, the palm facing along the approach.
//!
//! A finger's aperture is its proximal flexion turned around (aperture = −proximal angle, so
//! larger is more open; the hand's open posture is 0.9); the spread and distal joints stay
//! where the grasp puts them. The planner's palm frame has x along the approach; this hand's
//! palm has its fingers along −z, so the sim palm is the planner's turned by [`planner_to_palm`].
//!
//! A finger's frame (seed 002, "Goals"): origin at its proximal joint, y from there to the
//! fingertip, x along the flexion axis (across the finger's width), z = x × y. The paper puts z
//! normal to the palm, which is this frame when the finger lies open in the palm's plane.

use ::nalgebra::{Isometry3, Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};
use prehend_learn::reach::HandKinematics;

use crate::hand::Hand;

/// The sim palm's axes in the planner's palm frame: x ↦ y, y ↦ −z, z ↦ −x. The fingers point
/// forward (along the approach), and the thumb (at the sim palm's −x) opposes the other two
/// along the task frame's Y, across the approach: an upright object approached from the side
/// is wrapped, not pinched from above and below.
pub fn planner_to_palm() -> UnitQuaternion<f64> {
    let m = Matrix3::from_columns(&[Vector3::y(), -Vector3::z(), -Vector3::x()]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

/// The hand with its spread and distal joints fixed; apertures drive the proximal joints.
pub struct SimHand<'a> {
    pub hand: &'a Hand,
    /// Every joint's angle but the proximal flexions, which the apertures set.
    pub posture: Vec<f64>,
}

impl SimHand<'_> {
    /// The index, within finger `f`'s joints, of its proximal flexion: the first joint not
    /// about the palm's normal (the spread is).
    fn proximal(&self, f: usize) -> usize {
        self.hand.fingers[f]
            .joints
            .iter()
            .position(|j| j.axis.z.abs() < 0.1)
            .expect("every finger of the Barrett-like hand flexes")
    }

    /// The whole hand's joint angles for these apertures (clamped to the joints' limits).
    pub fn joints(&self, apertures: &[f64]) -> Vec<f64> {
        let mut q = self.posture.clone();
        for (f, a) in apertures.iter().enumerate() {
            let finger = &self.hand.fingers[f];
            let j = self.proximal(f);
            q[finger.offset + j] = finger.joints[j].clamp(-a);
        }
        q
    }

    fn finger_q(&self, f: usize, aperture: f64) -> Vec<f64> {
        let mut apertures = vec![0.0; self.hand.fingers.len()];
        apertures[f] = aperture;
        let q = self.joints(&apertures);
        self.hand.finger_q(f, &q).to_vec()
    }

    /// The sim palm's pose for the planner's.
    pub fn palm(planner_palm: &Isometry3<f64>) -> Isometry3<f64> {
        planner_palm * Isometry3::from_parts(Default::default(), planner_to_palm())
    }
}

impl HandKinematics for SimHand<'_> {
    fn fingers(&self) -> usize {
        self.hand.fingers.len()
    }

    fn finger_frame(&self, f: usize, palm: &Isometry3<f64>, aperture: f64) -> Isometry3<f64> {
        let qf = self.finger_q(f, aperture);
        let j = self.proximal(f);
        let links = self.hand.link_poses(f, &qf);
        let base = links[j].translation.vector;
        let tip = self.hand.tip(f, &qf);
        let y = (tip - base).normalize();
        let axis = links[j].rotation * self.hand.fingers[f].joints[j].axis.into_inner();
        let z = axis.cross(&y).normalize();
        let x = y.cross(&z);
        let local = Isometry3::from_parts(
            base.into(),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[x, y, z])),
        );
        Self::palm(palm) * local
    }

    /// Aperture = −proximal angle: every finger's proximal range, turned round.
    fn aperture_range(&self) -> (f64, f64) {
        (0..self.hand.fingers.len())
            .map(|f| &self.hand.fingers[f].joints[self.proximal(f)])
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), j| {
                (lo.min(-j.hi), hi.max(-j.lo))
            })
    }

    fn tip(&self, f: usize, palm: &Isometry3<f64>, aperture: f64) -> Vector3<f64> {
        let qf = self.finger_q(f, aperture);
        (Self::palm(palm) * Point3::from(self.hand.tip(f, &qf))).coords
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::object::{Geometry, Object};
    use crate::scene::Scene;
    use prehend_protocol::grasp::{HandKind, ObjectFamily};

    #[test]
    fn planner_tips_are_where_rapier_puts_the_fingertips() {
        let hand = Hand::builtin(HandKind::Barrett).unwrap();
        let sim = SimHand {
            hand: &hand,
            posture: hand.open_joints(),
        };
        // The planner's palm: at (0.1, 0.2, 0.4), approaching along (1, 0, -1).
        let frame = prehend_learn::task_frame::TaskFrame::new(
            Vector3::new(0.1, 0.2, 0.4),
            Vector3::new(0.4, 0.2, 0.1),
            Vector3::new(1.0, 0.0, -1.0),
        )
        .unwrap();
        let planner_palm = Isometry3::from_parts(frame.origin.into(), frame.orientation());
        // Fingers point along the approach.
        let palm = SimHand::palm(&planner_palm);
        let forward = palm.rotation * -Vector3::z();
        assert!((forward - Vector3::new(1.0, 0.0, -1.0).normalize()).norm() < 1e-12);
        // Out of the hand's way.
        let mut object = Object::standing(
            ObjectFamily::RectPrism,
            Geometry::Box {
                half: [0.02, 0.02, 0.02],
            },
            0.1,
        );
        object.pose.x = -0.5;
        object.pose.y = -0.5;
        let mut scene = Scene::new(hand.clone(), &object, &palm).unwrap();
        let apertures = [0.9, 0.4, 0.1];
        scene.set_joints(&sim.joints(&apertures)).unwrap();
        for (f, a) in apertures.iter().enumerate() {
            let model = sim.tip(f, &planner_palm, *a);
            let rapier = scene.tip_world(f);
            assert!(
                (model - rapier).norm() < 1e-4,
                "finger {f}: {model:?} vs {rapier:?}"
            );
            // The finger frame: origin at the base, y to the tip, orthonormal.
            let frame = sim.finger_frame(f, &planner_palm, *a);
            let r = frame.rotation.to_rotation_matrix().into_inner();
            assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-9);
            let along = frame.inverse_transform_point(&model.into()).coords;
            assert!(along.x.abs() < 1e-9 && along.z.abs() < 1e-9 && along.y > 0.05);
        }
        // A wider aperture puts the tip further from the palm's axis.
        let axis_distance = |a: f64| {
            let t = sim.tip(1, &planner_palm, a) - palm.translation.vector;
            (t - forward * forward.dot(&t)).norm()
        };
        assert!(axis_distance(0.9) > axis_distance(0.2) + 0.02);
    }
}
