//! The model the `reactive` kind stores and serves: the motor primitives and fields fitted to
//! the recorded demonstration, with the hand's finger kinematics as the simulator tabulated
//! them, so that the coordinator and any client plan with the hand the trials run.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use prehend_protocol::kinds::reactive::{DemoOutcome, HandTable};
use serde::{Deserialize, Serialize};

use crate::dmp::DmpParams;
use crate::error::LearnError;
use crate::fields::{FingerField, ReachField};
use crate::finger_goal::ContactGoal;
use crate::reach::{HandKinematics, ReachModel};

/// The fields' parameters (docs/reactive.md): the reaching field's scale ρ, distance σ_d and
/// kernel widths, chosen for the ring scene on tuning seeds 5000–5039 with 12 items (σ_d = 3 cm:
/// the kernel's push peaks at σ_d from an edge, so a point near clutter is pushed hardest, not one
/// 5 cm off; ρ from 1 to 8 and σ_d from 3 to 5 cm all gave 17.5–25% contact there); the finger
/// field's ρ, contact-plane σ_c and widths (thin across the finger, long along it) and the finger
/// goals' contact-plane weights and clearance, chosen on seeds 1000–1019 in the earlier scene.
pub fn tuned_fields() -> (ReachField, FingerField, ContactGoal) {
    (
        ReachField {
            rho: 2.0,
            sigma_d: 0.03,
            widths: Vector3::new(0.1, 0.1, 0.1),
        },
        FingerField {
            rho: 100.0,
            sigma_c: 0.15,
            widths: Vector3::new(0.025, 0.13, 0.13),
        },
        ContactGoal {
            sigma: Vector3::new(0.03, 0.03, 0.13),
            // Lift success rises with the preshape's width in this simulation (narrower
            // preshapes' grasps slip in the shake): 30, 40, 50, 60, 75 and 90 mm lifted 40, 45,
            // 40, 60, 90 and 100% on the tuning seeds; 90 mm is the narrowest within one trial
            // of the best tried.
            clearance: 0.09,
            narrowest: 0.0,
        },
    )
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoredReach {
    pub model: ReachModel,
    pub hand: HandTable,
}

impl StoredReach {
    /// Fits the primitives to a recorded demonstration, with the tuned fields.
    pub fn from_demonstration(demo: &DemoOutcome) -> Result<Self, LearnError> {
        let hand: Vec<Vec<f64>> = demo.hand.iter().map(|p| p.to_vec()).collect();
        let (reach, fingers, goal) = tuned_fields();
        let model = ReachModel::from_demonstration(
            DmpParams::default(),
            &demo.t,
            &hand,
            &demo.apertures,
            reach,
            fingers,
            goal,
        )?;
        let stored = Self {
            model,
            hand: demo.table.clone(),
        };
        stored.check()?;
        Ok(stored)
    }

    /// The model whole, and a hand table the model's fingers can use.
    pub fn check(&self) -> Result<(), LearnError> {
        self.model.check()?;
        if self.hand.fingers.len() != self.model.preshape.dims() {
            return Err(LearnError::Dimension {
                what: "fingers in the hand table",
                expected: self.model.preshape.dims(),
                got: self.hand.fingers.len(),
            });
        }
        if self.hand.validate().is_err() {
            return Err(LearnError::InvalidParameter {
                name: "hand table",
                reason: "apertures must be 2 or more and increase, every finger have one finite pose per aperture near the palm, rotations of unit norm",
            });
        }
        Ok(())
    }
}

/// A [`HandKinematics`] read from a [`HandTable`]: linear in the aperture between samples
/// (normalised linear for the frames' rotations), held at the end samples beyond them.
pub struct TabulatedHand<'a>(pub &'a HandTable);

impl TabulatedHand<'_> {
    /// The segment and the weight of its upper end.
    fn locate(&self, aperture: f64) -> (usize, f64) {
        let a = &self.0.apertures;
        let last = a.len() - 1;
        if last == 0 || aperture.is_nan() || aperture <= a[0] {
            return (0, 0.0);
        }
        if aperture >= a[last] {
            return (last - 1, 1.0);
        }
        let k = a.partition_point(|v| *v <= aperture) - 1;
        (k, (aperture - a[k]) / (a[k + 1] - a[k]))
    }

    fn lerp(p: &[[f64; 3]], k: usize, u: f64) -> Vector3<f64> {
        let upper = (k + 1).min(p.len() - 1);
        Vector3::from(p[k]) * (1.0 - u) + Vector3::from(p[upper]) * u
    }
}

impl HandKinematics for TabulatedHand<'_> {
    fn fingers(&self) -> usize {
        self.0.fingers.len()
    }

    fn finger_frame(&self, f: usize, palm: &Isometry3<f64>, aperture: f64) -> Isometry3<f64> {
        let finger = &self.0.fingers[f];
        let (k, u) = self.locate(aperture);
        let q = |i: usize| {
            let [x, y, z, w] = finger.rotations[i];
            Quaternion::new(w, x, y, z)
        };
        let upper = (k + 1).min(finger.rotations.len() - 1);
        let (q0, mut q1) = (q(k), q(upper));
        if q0.dot(&q1) < 0.0 {
            q1 = -q1;
        }
        let rotation = UnitQuaternion::from_quaternion(q0 * (1.0 - u) + q1 * u);
        let origin = Self::lerp(&finger.origins, k, u);
        palm * Isometry3::from_parts(Translation3::from(origin), rotation)
    }

    fn aperture_range(&self) -> (f64, f64) {
        let a = &self.0.apertures;
        (a[0], a[a.len() - 1])
    }

    fn tip(&self, f: usize, palm: &Isometry3<f64>, aperture: f64) -> Vector3<f64> {
        let (k, u) = self.locate(aperture);
        palm.transform_point(&Self::lerp(&self.0.fingers[f].tips, k, u).into())
            .coords
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prehend_protocol::kinds::reactive::FingerTable;

    /// A finger of 10 cm turning about the palm's z from aperture 0 to 1: the table's tip at
    /// a sample is exact, and halfway between two samples it is the chord's midpoint.
    #[test]
    fn interpolates_between_samples_and_holds_the_ends() {
        let apertures: Vec<f64> = (0..=10).map(|k| k as f64 / 10.0).collect();
        let tip = |a: f64| [0.1 * a.cos(), 0.1 * a.sin(), 0.0];
        let rot = |a: f64| {
            let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a);
            [q.i, q.j, q.k, q.w]
        };
        let table = HandTable {
            fingers: vec![FingerTable {
                tips: apertures.iter().map(|a| tip(*a)).collect(),
                origins: vec![[0.0; 3]; apertures.len()],
                rotations: apertures.iter().map(|a| rot(*a)).collect(),
            }],
            apertures,
        };
        let hand = TabulatedHand(&table);
        let palm = Isometry3::translation(1.0, 2.0, 3.0);
        let at = |a: f64| hand.tip(0, &palm, a) - Vector3::new(1.0, 2.0, 3.0);
        assert!((at(0.3) - Vector3::from(tip(0.3))).norm() < 1e-12);
        let mid = (Vector3::from(tip(0.3)) + Vector3::from(tip(0.4))) / 2.0;
        assert!((at(0.35) - mid).norm() < 1e-12);
        assert!((at(-1.0) - Vector3::from(tip(0.0))).norm() < 1e-12);
        assert!((at(7.0) - Vector3::from(tip(1.0))).norm() < 1e-12);
        // The frame's rotation halfway is the rotation by the mean angle (nlerp of a small arc).
        let frame = hand.finger_frame(0, &palm, 0.35);
        assert!((frame.rotation.angle() - 0.35).abs() < 1e-4);
    }
}
