//! The teacher's perturbations of the held object: a target pose the teacher's hand pulls the
//! object toward through a spring (the object stays dynamic, so the fingers resist or follow).
//!
//! * Training (demonstration, correction, replay): consecutive 2.5 s raised-cosine bumps, each a
//!   rotation about one of the palm's three axes with a random sign and 50–100% of the amplitude.
//! * Held-out evaluation: the sum of two incommensurate sines (0.23 and 0.37 Hz) about two random
//!   unit axes, never used in training.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::TAU;

/// Length of one training bump, s.
const BUMP_S: f64 = 2.5;
/// Teacher spring on the object: translation (N/m, N·s/m) and rotation (N·m/rad, N·m·s/rad).
/// Point contacts cannot resist a turn about the line through them, so a teacher who twisted
/// the object would only spin it between the fingertips; the teacher moves it instead. The
/// translational spring (200 N/m) is a quarter of the position-servoed fingers' stiffness along
/// the grip (about 800 N/m for index and middle together): held in position control the object
/// moves a fifth of the way, and the hand decides how far it goes. The weak rotational spring
/// only keeps the object from spinning away.
pub const K_POS: f64 = 200.0;
pub const C_POS: f64 = 3.0;
pub const K_ROT: f64 = 0.05;
pub const C_ROT: f64 = 0.002;

#[derive(Debug, Clone)]
pub enum Perturbation {
    Bumps(Vec<(Unit<Vector3<f64>>, f64)>),
    Sines {
        axes: [Unit<Vector3<f64>>; 2],
        amplitude: f64,
        phases: [f64; 2],
    },
}

impl Perturbation {
    pub fn training(seed: u64, seconds: f64, amplitude: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7065_7274);
        let n = (seconds / BUMP_S).ceil() as usize;
        let axes = [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()];
        Self::Bumps(
            (0..n)
                .map(|_| {
                    let axis = axes[rng.random_range(0..3)];
                    let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                    (axis, sign * amplitude * rng.random_range(0.5..1.0))
                })
                .collect(),
        )
    }

    pub fn held_out(seed: u64, amplitude: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6865_6c64);
        let mut axis = || {
            let v = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            Unit::new_normalize(v + Vector3::new(0.0, 0.0, 1e-3))
        };
        let axes = [axis(), axis()];
        Self::Sines {
            axes,
            amplitude,
            phases: [rng.random_range(0.0..TAU), rng.random_range(0.0..TAU)],
        }
    }

    /// The rotation of the target pose at time `t` (applied about the object's centre, palm
    /// frame). Starts from the identity with zero velocity.
    pub fn rotation(&self, t: f64) -> UnitQuaternion<f64> {
        let tau = std::f64::consts::TAU;
        match self {
            Self::Bumps(b) => {
                let i = (t / BUMP_S).floor() as usize;
                let Some((axis, amp)) = b.get(i) else {
                    return UnitQuaternion::identity();
                };
                let u = (t - i as f64 * BUMP_S) / BUMP_S;
                UnitQuaternion::from_axis_angle(axis, amp * 0.5 * (1.0 - (tau * u).cos()))
            }
            Self::Sines {
                axes,
                amplitude,
                phases,
            } => {
                // Ramp in over 1 s so the start is smooth.
                let ramp = (t / 1.0).min(1.0);
                let a =
                    0.5 * amplitude * ramp * ((tau * 0.23 * t + phases[0]).sin() - phases[0].sin());
                let b =
                    0.5 * amplitude * ramp * ((tau * 0.37 * t + phases[1]).sin() - phases[1].sin());
                UnitQuaternion::from_axis_angle(&axes[0], a)
                    * UnitQuaternion::from_axis_angle(&axes[1], b)
            }
        }
    }

    /// The teacher's target pose of the object at `t`: the rotation turns the object about a
    /// pivot [`PIVOT_M`] below its centre (palm frame), so the contacts move along the grip and
    /// the fingers must follow; from its rest pose (world) and the palm's orientation.
    pub fn target(
        &self,
        t: f64,
        rest: &Isometry3<f64>,
        palm: &UnitQuaternion<f64>,
    ) -> Isometry3<f64> {
        let r = palm * self.rotation(t) * palm.inverse();
        let pivot = rest.translation.vector - palm * Vector3::new(0.0, 0.0, PIVOT_M);
        let centre = pivot + r * (rest.translation.vector - pivot);
        Isometry3::from_parts(Translation3::from(centre), r * rest.rotation)
    }
}

/// Depth of the perturbations' pivot below the object's centre, m.
pub const PIVOT_M: f64 = 0.06;

/// The spring-damper wrench (force, torque; world) pulling a body at `pose` with velocities
/// `v`, `w` toward `target`.
pub fn spring(
    pose: &Isometry3<f64>,
    v: &Vector3<f64>,
    w: &Vector3<f64>,
    target: &Isometry3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let f = (target.translation.vector - pose.translation.vector) * K_POS - v * C_POS;
    let err = (target.rotation * pose.rotation.inverse()).scaled_axis();
    let tq = err * K_ROT - w * C_ROT;
    (f, tq)
}
