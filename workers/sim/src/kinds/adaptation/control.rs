//! Sensing and control of the held object: fingertip pressures and contact normals from the
//! taxels, the blended position/force controller (seed 003 Eq. 8–9) and the force offsets the
//! teacher and the replay use.
//!
//! The hand's joints are position servos with the stiffness of `hands/compliant3.toml` (the
//! passive compliance). Every command is therefore a servo target: position control sets it to
//! θ̂; force control sets it to the current θ plus the offset `K⁻¹ Jᵀ n F` at which the joint
//! springs press the fingertip with force `F` along the contact normal `n`. Eq. 9's blend is
//! `target = (1 − γ) θ̂ + γ (θ + Δ(F))` with `γ = exp(−½ eᵀ Σ̂_θθ⁻¹ e)`, `e = θ − θ̂`, and
//! `F = κ_s ŝ + κ_P (ŝ − s)`. The servo's stiffness and damping play the position gains' part;
//! the paper's gains (for its real hand's motor units) do not transfer. θ̂ is a posture measured
//! in contact, so a servo aimed exactly at it presses with no force; the position branch
//! therefore aims at `θ̂ + Δ(κ_s ŝ)` (the predicted pressure fed forward), which the paper's
//! PID reaches through its integral term.

use nalgebra::{DMatrix, DVector, Vector3};
use prehend_learn::kinds::adaptation::{AdaptPolicy, Prediction, REST_NOISE};
use prehend_protocol::kinds::adaptation::{PRESSURE, THETA, ZETA};
use rand_chacha::ChaCha8Rng;

use super::hold::Hold;
use crate::TrialError;

/// κ_s: newtons of fingertip force per unit of predicted pressure.
pub const KAPPA_S: f64 = 1.0;
/// κ_P: newtons per unit of pressure error.
pub const KAPPA_P: f64 = 0.5;
/// Largest commanded fingertip force, N.
pub const MAX_FORCE: f64 = 4.0;
/// Regularisation of Σ̂_θθ before inverting it (rad²).
const SIGMA_FLOOR: f64 = 1e-4;

/// The 7 actuated angles θ of the 9 joints (distal joints of index and middle are coupled).
pub fn actuated(q: &[f64]) -> [f64; THETA] {
    [q[0], q[1], q[2], q[3], q[4], q[6], q[7]]
}

/// The 9 joint targets of θ (coupled joints follow through `clamp_all`).
pub fn joints(hold: &Hold, theta: &[f64]) -> Vec<f64> {
    let mut q = vec![
        theta[0], theta[1], theta[2], theta[3], theta[4], theta[4], theta[5], theta[6], theta[6],
    ];
    hold.scene.hand.clamp_all(&mut q);
    q
}

/// One tick's tactile reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    pub s: [f64; PRESSURE],
    pub zeta: [f64; ZETA],
}

/// A press on a fingertip that is not the object's (the teacher's finger): direction in the
/// fingertip frame and force.
#[derive(Debug, Clone, Copy)]
pub struct Touch {
    pub dir: Vector3<f64>,
    pub force: f64,
}

/// Reads the taxels: `s_j = Σ ρ`, `ζ_j = Σ nρ / ‖Σ nρ‖` (fingertip frame). A `dead` fingertip
/// reads rest noise only; `touches` add the teacher's presses (they pollute ζ; `s` stays the
/// object's, as the paper records it).
pub fn read(
    hold: &Hold,
    rng: &mut ChaCha8Rng,
    dead: Option<usize>,
    touches: Option<&[Touch; 3]>,
) -> Reading {
    let mut s = [0.0; PRESSURE];
    let mut zeta = [0.0; ZETA];
    for f in 0..3 {
        let finger = &hold.scene.hand.fingers[f];
        let mut rho = hold.scene.taxels(f, REST_NOISE, Some(rng));
        if dead == Some(f) {
            let clean = hold.scene.taxels(f, 0.0, None);
            for (r, c) in rho.iter_mut().zip(clean) {
                *r = (*r - c).max(0.0);
            }
        }
        s[f] = rho.iter().sum();
        if let Some(t) = touches {
            for (r, n) in rho.iter_mut().zip(&finger.taxels) {
                *r += t[f].force * t[f].dir.dot(n).max(0.0).powi(crate::scene::TAXEL_SHARPNESS);
            }
        }
        let r: Vector3<f64> = rho.iter().zip(&finger.taxels).map(|(r, n)| n * *r).sum();
        let len = r.norm();
        if len > 1e-12 {
            for k in 0..3 {
                zeta[3 * f + k] = r[k] / len;
            }
        }
    }
    Reading { s, zeta }
}

/// The inward normal of fingertip `f`'s contact (world): sensed, or where the layout expects it.
pub fn normal(hold: &Hold, f: usize) -> Vector3<f64> {
    match hold.scene.sense_tip(f) {
        Some(c) => c.normal,
        None => hold.contact_world(f, &hold.scene.object_pose()).1,
    }
}

/// Servo offsets (9 joints) that press each fingertip with `forces[f]` along its normal.
pub fn force_offsets(hold: &Hold, forces: &[f64; 3]) -> Vec<f64> {
    ForcePress::new(hold).offsets(forces)
}

/// Each finger's Jacobian and contact normal (palm frame) at the current joint angles, for
/// servo offsets at several forces without sensing twice.
pub struct ForcePress<'a> {
    hold: &'a Hold,
    fingers: Vec<(nalgebra::DMatrix<f64>, Vector3<f64>)>,
}

impl<'a> ForcePress<'a> {
    pub fn new(hold: &'a Hold) -> Self {
        let scene = &hold.scene;
        let palm_inv = scene.palm_pose().inverse();
        let q = scene.read_joints();
        let fingers = (0..3)
            .map(|f| {
                let fi = &scene.hand.fingers[f];
                let jac = scene
                    .hand
                    .jacobian(f, &q[fi.offset..fi.offset + fi.joints.len()]);
                (jac, palm_inv.rotation * normal(hold, f))
            })
            .collect();
        Self { hold, fingers }
    }

    /// The offsets `K⁻¹ Jᵀ n F`, each force clamped to `[0, MAX_FORCE]`.
    pub fn offsets(&self, forces: &[f64; 3]) -> Vec<f64> {
        let hand = &self.hold.scene.hand;
        let mut dq = vec![0.0; hand.ndofs];
        for (f, ((jac, n), force)) in self.fingers.iter().zip(forces).enumerate() {
            let fi = &hand.fingers[f];
            let tau = jac.transpose() * (n * force.clamp(0.0, MAX_FORCE));
            for (k, j) in fi.joints.iter().enumerate() {
                dq[fi.offset + k] = tau[k] / j.stiffness.max(1e-6);
            }
        }
        dq
    }
}

/// Eq. 9: the blended servo targets (9 joints), the prediction and γ.
pub fn blended(
    hold: &Hold,
    policy: &AdaptPolicy,
    reading: &Reading,
    augmented: bool,
) -> Result<(Vec<f64>, Prediction, f64), TrialError> {
    let p = policy
        .predict(&reading.s, &reading.zeta, augmented)
        .map_err(|e| TrialError::Diverged(format!("GMR: {e}")))?;
    let q = hold.scene.read_joints();
    let theta = DVector::from_column_slice(&actuated(&q));
    let e = &theta - &p.theta;
    let sigma = p.covariance.view((0, 0), (THETA, THETA)).into_owned()
        + DMatrix::identity(THETA, THETA) * SIGMA_FLOOR;
    let m2 = sigma
        .cholesky()
        .map(|c| e.dot(&c.solve(&e)))
        .unwrap_or(f64::INFINITY);
    let gamma = (-0.5 * m2).exp();
    let press = ForcePress::new(hold);
    let feed = actuated(&press.offsets(&[0, 1, 2].map(|f| KAPPA_S * p.s[f])));
    let forces = [0, 1, 2].map(|f| KAPPA_S * p.s[f] + KAPPA_P * (p.s[f] - reading.s[f]));
    let offsets = actuated(&press.offsets(&forces));
    let target: Vec<f64> = (0..THETA)
        .map(|i| (1.0 - gamma) * (p.theta[i] + feed[i]) + gamma * (theta[i] + offsets[i]))
        .collect();
    Ok((joints(hold, &target), p, gamma))
}
