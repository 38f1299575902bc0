//! The physical grasp test: close with force, lift 10 cm against gravity, shake.
//!
//! Profile (all wrist motions smooth, see docs/simulation.md):
//! 1. squeeze 0.3 s: the object is released onto its support (dynamic, gravity on) and each
//!    contacting finger's joint-motor targets are offset by `K⁻¹ Jᵀ n F` so that the joint
//!    springs press with `grip_force` along the contact normal; fingers not in the grasp open;
//! 2. lift 0.6 s: the wrist rises 10 cm on a half-cosine;
//! 3. hold 0.2 s;
//! 4. shake: 3 Hz translations of 1.5 cm amplitude along world x, then y, then z, two cycles
//!    each under a sin² envelope (peak acceleration ≈ 0.4 g), then a 2 Hz yaw oscillation of
//!    0.25 rad for two cycles;
//! 5. hold 0.2 s.
//!
//! Success: the object's centre stays within 1 cm of where it sat in the palm frame at the end
//! of the squeeze, throughout phases 2–5.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use prehend_protocol::grasp::ShakeResult;

use crate::TrialError;
use crate::convert::pose_to_rapier;
use crate::object::Object;
use crate::scene::{DT, Scene, SensedContact};

pub const SQUEEZE_S: f64 = 0.3;
pub const LIFT_S: f64 = 0.6;
pub const LIFT_M: f64 = 0.10;
pub const HOLD_S: f64 = 0.2;
pub const SHAKE_AMPLITUDE_M: f64 = 0.015;
pub const SHAKE_HZ: f64 = 3.0;
pub const SHAKE_CYCLES: f64 = 2.0;
pub const YAW_AMPLITUDE: f64 = 0.25;
pub const YAW_HZ: f64 = 2.0;
pub const SUCCESS_SLIP_M: f64 = 0.01;
/// The test stops early once the object has clearly been lost.
const LOST_SLIP_M: f64 = 0.03;

fn envelope(u: f64) -> f64 {
    (std::f64::consts::PI * u).sin().powi(2)
}

/// Wrist offset (translation, yaw) from its grasp pose at time `t` after the squeeze began.
pub fn wrist_offset(t: f64) -> (Vector3<f64>, f64) {
    let tau = std::f64::consts::TAU;
    let mut t = t - SQUEEZE_S;
    if t < 0.0 {
        return (Vector3::zeros(), 0.0);
    }
    let lift = if t < LIFT_S {
        LIFT_M * 0.5 * (1.0 - (std::f64::consts::PI * t / LIFT_S).cos())
    } else {
        LIFT_M
    };
    let up = Vector3::z() * lift;
    t -= LIFT_S + HOLD_S;
    if t < 0.0 {
        return (up, 0.0);
    }
    let seg = SHAKE_CYCLES / SHAKE_HZ;
    for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
        if t < seg {
            let d = SHAKE_AMPLITUDE_M * (tau * SHAKE_HZ * t).sin() * envelope(t / seg);
            return (up + axis * d, 0.0);
        }
        t -= seg;
    }
    let yseg = SHAKE_CYCLES / YAW_HZ;
    if t < yseg {
        let yaw = YAW_AMPLITUDE * (tau * YAW_HZ * t).sin() * envelope(t / yseg);
        return (up, yaw);
    }
    (up, 0.0)
}

pub fn total_duration() -> f64 {
    SQUEEZE_S + LIFT_S + HOLD_S + 3.0 * SHAKE_CYCLES / SHAKE_HZ + SHAKE_CYCLES / YAW_HZ + HOLD_S
}

/// Squeeze targets: for each contacting finger, motor targets offset from the contact
/// configuration by `Δq = K⁻¹ Jᵀ n F`, so that the joint springs press the fingertip with force
/// `F = grip_force` along the contact normal `n` (a joint-space spring displaced along the
/// Cartesian normal would push partly sideways and make the object slide).
fn squeeze_targets(scene: &Scene, contacts: &[SensedContact]) -> Vec<f64> {
    let palm_inv = scene.palm_pose().inverse();
    let force = scene.hand.desc.grip_force;
    let mut q = scene.hand.open_joints();
    for c in contacts {
        let fi = &scene.hand.fingers[c.finger];
        let range = fi.offset..fi.offset + fi.joints.len();
        let current = scene.q[range.clone()].to_vec();
        let jac = scene.hand.jacobian(c.finger, &current);
        let n = palm_inv.rotation * c.normal * force;
        let tau = jac.transpose() * n;
        for (k, j) in fi.joints.iter().enumerate() {
            let stiff = j.stiffness.max(1e-6);
            q[fi.offset + k] = current[k] + tau[k] / stiff;
        }
    }
    // Targets never leave the limits (rapier NaN with limits + motor otherwise).
    scene.hand.clamp_all(&mut q);
    q
}

pub fn lift_and_shake(
    scene: &mut Scene,
    contacts: &[SensedContact],
    object: &Object,
) -> Result<ShakeResult, TrialError> {
    lift_and_shake_traced(scene, contacts, object, &mut |_, _| {})
}

/// [`lift_and_shake`], calling `observe(t, slip)` after every step past the squeeze.
pub fn lift_and_shake_traced(
    scene: &mut Scene,
    contacts: &[SensedContact],
    _object: &Object,
    observe: &mut dyn FnMut(&Scene, f64),
) -> Result<ShakeResult, TrialError> {
    // Fingers that are not part of the grasp open.
    let mut start = scene.hand.open_joints();
    for c in contacts {
        let fi = &scene.hand.fingers[c.finger];
        let range = fi.offset..fi.offset + fi.joints.len();
        start[range.clone()].copy_from_slice(&scene.q[range]);
    }
    scene.set_joints(&start)?;
    let targets = squeeze_targets(scene, contacts);
    scene.set_motor_targets(&targets)?;
    scene.rebuild_contacts();
    lift_and_shake_as_held(scene, &Vector3::zeros(), observe)
}

/// Releases the object and runs the squeeze, lift and shake profile with the finger motors
/// as they are set (a hand that has closed dynamically already presses with its motors). The
/// slip is that of the object-frame point `anchor` in the palm frame: the object's origin for
/// compact objects, the grasped point for long ones, whose origin would swing far for a tilt of
/// a few degrees about the grasp.
pub fn lift_and_shake_as_held(
    scene: &mut Scene,
    anchor: &Vector3<f64>,
    observe: &mut dyn FnMut(&Scene, f64),
) -> Result<ShakeResult, TrialError> {
    // One Coulomb cone per contact point (rapier's "simplified" model with its per-manifold
    // twist constraint held fewer two-finger cylinder grasps in a 20-seed comparison).
    scene.world.integration_parameters.friction_model = rapier3d::prelude::FrictionModel::Coulomb;
    // Penetration recovery along slightly tilted narrow-phase normals would otherwise push the
    // object down at a steady 2 mm/s with friction switched off in the bias pass.
    scene.world.integration_parameters.friction_in_bias_pass = true;
    let base: Isometry3<f64> = scene.palm_pose();
    {
        // (Setting it again on a body that is dynamic already breaks rapier's islands.)
        let rb = &mut scene.world.bodies[scene.object_body];
        if !rb.is_dynamic() {
            rb.set_body_type(rapier3d::prelude::RigidBodyType::Dynamic, true);
        }
    }

    let steps = (total_duration() / DT as f64).ceil() as usize;
    let mut reference: Option<Vector3<f64>> = None;
    let mut max_slip: f64 = 0.0;
    let mut slip = 0.0;
    let mut failed_at = None;
    for k in 1..=steps {
        let t = k as f64 * DT as f64;
        let (d, yaw) = wrist_offset(t);
        let pose = Isometry3::from_parts(
            (base.translation.vector + d).into(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * base.rotation,
        );
        scene.world.bodies[scene.wrist].set_next_kinematic_position(pose_to_rapier(&pose));
        scene.world.step();
        let point = scene.object_pose() * Point3::from(*anchor);
        if !point.iter().all(|x| x.is_finite()) {
            return Err(TrialError::Diverged("object pose became non-finite".into()));
        }
        let in_palm = (scene.palm_pose().inverse() * point).coords;
        if t < SQUEEZE_S {
            continue;
        }
        let r = *reference.get_or_insert(in_palm);
        slip = (in_palm - r).norm();
        observe(scene, t);
        if slip > max_slip {
            max_slip = slip;
        }
        if slip > SUCCESS_SLIP_M && failed_at.is_none() {
            failed_at = Some(t);
        }
        if slip > LOST_SLIP_M {
            break;
        }
    }
    Ok(ShakeResult {
        success: failed_at.is_none() && reference.is_some(),
        max_slip_m: max_slip,
        final_slip_m: slip,
        failed_at_s: failed_at,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrist_profile_is_continuous_and_returns_to_the_lifted_pose() {
        let mut prev = wrist_offset(0.0);
        let mut t = 0.0;
        while t < total_duration() {
            t += 1e-3;
            let now = wrist_offset(t);
            assert!((now.0 - prev.0).norm() < 2e-3, "jump at {t}");
            assert!((now.1 - prev.1).abs() < 5e-3, "yaw jump at {t}");
            prev = now;
        }
        let (d, yaw) = wrist_offset(total_duration());
        assert!((d - Vector3::z() * LIFT_M).norm() < 1e-12);
        assert_eq!(yaw, 0.0);
    }
}
