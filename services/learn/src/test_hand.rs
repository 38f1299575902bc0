//! A hand for the planner's tests, whose kinematics are easy to work out by hand.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::reach::HandKinematics;

/// Two straight fingers of 10 cm, based 4 cm either side of the palm's centre, opening
/// sideways from the palm's normal (aperture 0: straight ahead).
pub struct ToyHand;

impl ToyHand {
    pub fn direction(f: usize, a: f64) -> Vector3<f64> {
        let side = if f == 0 { 1.0 } else { -1.0 };
        Vector3::new(a.cos(), side * a.sin(), 0.0)
    }
}

impl HandKinematics for ToyHand {
    fn fingers(&self) -> usize {
        2
    }
    fn finger_frame(&self, f: usize, palm: &Isometry3<f64>, a: f64) -> Isometry3<f64> {
        let base = Vector3::new(0.0, if f == 0 { 0.04 } else { -0.04 }, 0.0);
        let y = Self::direction(f, a);
        let z = Vector3::z();
        let x = y.cross(&z);
        let r = Rotation3::from_basis_unchecked(&[x, y, z]);
        palm * Isometry3::from_parts(Translation3::from(base), UnitQuaternion::from(r))
    }
    fn aperture_range(&self) -> (f64, f64) {
        (-0.5, 1.5)
    }
    fn tip(&self, f: usize, palm: &Isometry3<f64>, a: f64) -> Vector3<f64> {
        let frame = self.finger_frame(f, palm, a);
        frame
            .transform_point(&Vector3::new(0.0, 0.1, 0.0).into())
            .coords
    }
}
