//! Hands described as data (TOML, see `workers/sim/hands/*.toml` and docs/simulation.md):
//! serial chains of revolute joints per finger, with limits, motor gains and a spherical
//! fingertip. This module holds the description, forward kinematics, Jacobians and the
//! inverse kinematics of fingertip positions (palm frame, nalgebra f64).

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use prehend_protocol::grasp::HandKind;
use serde::Deserialize;

#[derive(Debug, thiserror::Error)]
pub enum HandError {
    #[error("hand description '{name}': {msg}")]
    Description { name: String, msg: String },
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandDesc {
    pub name: String,
    pub palm_half_extents: [f64; 3],
    pub palm_mass: f64,
    pub fingertip_radius: f64,
    pub link_radius: f64,
    pub length_scale: f64,
    /// Physical test: each contacting finger presses with this force (N) along its normal.
    pub grip_force: f64,
    pub fingers: Vec<FingerDesc>,
    /// Joint couplings `[(finger, driven joint, master joint, ratio)]`: the driven joint follows
    /// `ratio × master` (compliant hand's distal pair).
    #[serde(default)]
    pub couplings: Vec<CouplingDesc>,
    /// Fixed taxel normals per fingertip (fingertip frame); empty for hands without taxels.
    #[serde(default)]
    pub taxel_normals: Vec<[f64; 3]>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FingerDesc {
    pub name: String,
    pub azimuth_deg: f64,
    pub tip: [f64; 3],
    pub joints: Vec<JointDesc>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointDesc {
    pub origin: [f64; 3],
    pub axis: [f64; 3],
    pub limits: [f64; 2],
    pub mass: f64,
    pub stiffness: f64,
    pub damping: f64,
    pub open: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CouplingDesc {
    pub finger: usize,
    pub driven: usize,
    pub master: usize,
    pub ratio: f64,
}

/// A joint resolved into the palm-aligned frame of its finger.
#[derive(Debug, Clone)]
pub struct Joint {
    /// Position in the parent link frame.
    pub origin: Vector3<f64>,
    pub axis: Unit<Vector3<f64>>,
    pub lo: f64,
    pub hi: f64,
    pub mass: f64,
    pub stiffness: f64,
    pub damping: f64,
    pub open: f64,
}

impl Joint {
    pub fn clamp(&self, q: f64) -> f64 {
        q.clamp(self.lo, self.hi)
    }
}

#[derive(Debug, Clone)]
pub struct Finger {
    pub name: String,
    pub joints: Vec<Joint>,
    /// Fingertip centre in the last link's frame.
    pub tip: Vector3<f64>,
    /// Index of this finger's first joint in the hand's joint vector.
    pub offset: usize,
    /// Couplings within this finger: (driven, master, ratio), finger-local joint indices.
    pub couplings: Vec<(usize, usize, f64)>,
    /// Taxel normals in the last link's frame (empty without taxels).
    pub taxels: Vec<Vector3<f64>>,
}

#[derive(Debug, Clone)]
pub struct Hand {
    pub desc: HandDesc,
    pub fingers: Vec<Finger>,
    pub ndofs: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IkError {
    #[error("fingertip target unreachable within joint limits (closest miss {residual:.4} m)")]
    Unreachable { residual: f64 },
}

/// Fingertip positioning tolerance of the inverse kinematics, m.
const IK_TOL: f64 = 5e-5;

const JPL3: &str = include_str!("../hands/jpl3.toml");
const BARRETT: &str = include_str!("../hands/barrett.toml");
const COMPLIANT3: &str = include_str!("../hands/compliant3.toml");

impl Hand {
    pub fn builtin(kind: HandKind) -> Result<Self, HandError> {
        match kind {
            HandKind::Jpl3 => Self::from_toml(JPL3),
            HandKind::Barrett => Self::from_toml(BARRETT),
            HandKind::Compliant3 => Self::from_toml(COMPLIANT3),
        }
    }

    pub fn from_toml(text: &str) -> Result<Self, HandError> {
        let desc: HandDesc = toml::from_str(text).map_err(|e| HandError::Description {
            name: "?".into(),
            msg: e.to_string(),
        })?;
        Self::from_desc(desc)
    }

    pub fn from_desc(desc: HandDesc) -> Result<Self, HandError> {
        let err = |msg: String| HandError::Description {
            name: desc.name.clone(),
            msg,
        };
        if desc.fingers.is_empty() {
            return Err(err("no fingers".into()));
        }
        let positive = desc.fingertip_radius > 0.0 && desc.length_scale > 0.0;
        if !positive {
            return Err(err("fingertip_radius and length_scale must be > 0".into()));
        }
        let mut fingers = Vec::new();
        let mut offset = 0;
        for f in &desc.fingers {
            let rot =
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), f.azimuth_deg.to_radians());
            let mut joints = Vec::new();
            for (k, j) in f.joints.iter().enumerate() {
                let axis = rot * Vector3::from(j.axis);
                if axis.norm() < 1e-9 {
                    return Err(err(format!("finger {} joint {k}: zero axis", f.name)));
                }
                let ordered = j.limits[0] < j.limits[1] && j.mass > 0.0;
                if !ordered {
                    return Err(err(format!(
                        "finger {} joint {k}: need limits[0] < limits[1] and mass > 0",
                        f.name
                    )));
                }
                joints.push(Joint {
                    origin: rot * Vector3::from(j.origin),
                    axis: Unit::new_normalize(axis),
                    lo: j.limits[0],
                    hi: j.limits[1],
                    mass: j.mass,
                    stiffness: j.stiffness,
                    damping: j.damping,
                    open: j.open.clamp(j.limits[0], j.limits[1]),
                });
            }
            if joints.is_empty() {
                return Err(err(format!("finger {} has no joints", f.name)));
            }
            let n = joints.len();
            let fi = fingers.len();
            let mut couplings = Vec::new();
            for c in desc.couplings.iter().filter(|c| c.finger == fi) {
                if c.driven >= n || c.master >= n || c.driven == c.master || !c.ratio.is_finite() {
                    return Err(err(format!("finger {}: bad coupling {c:?}", f.name)));
                }
                couplings.push((c.driven, c.master, c.ratio));
            }
            let taxels = desc
                .taxel_normals
                .iter()
                .map(|t| (rot * Vector3::from(*t)).normalize())
                .collect();
            fingers.push(Finger {
                name: f.name.clone(),
                joints,
                tip: rot * Vector3::from(f.tip),
                offset,
                couplings,
                taxels,
            });
            offset += n;
        }
        Ok(Self {
            desc,
            fingers,
            ndofs: offset,
        })
    }

    /// The open preshape: every joint at its `open` angle.
    pub fn open_joints(&self) -> Vec<f64> {
        self.fingers
            .iter()
            .flat_map(|f| f.joints.iter().map(|j| j.open))
            .collect()
    }

    pub fn finger_q<'a>(&self, f: usize, q: &'a [f64]) -> &'a [f64] {
        let fi = &self.fingers[f];
        &q[fi.offset..fi.offset + fi.joints.len()]
    }

    /// Clamps every joint of `q` into its limits (motor targets must never leave them: rapier
    /// 0.36 multibodies with limits and a position motor produce NaN otherwise).
    pub fn clamp_all(&self, q: &mut [f64]) {
        for f in &self.fingers {
            for (k, j) in f.joints.iter().enumerate() {
                q[f.offset + k] = j.clamp(q[f.offset + k]);
            }
            for &(d, m, r) in &f.couplings {
                q[f.offset + d] = f.joints[d].clamp(r * q[f.offset + m]);
            }
        }
    }

    /// Number of actuated joints (coupled joints follow their master).
    pub fn actuated_dofs(&self) -> usize {
        self.ndofs
            - self
                .fingers
                .iter()
                .map(|f| f.couplings.len())
                .sum::<usize>()
    }

    /// Poses of finger `f`'s links in the palm frame, one per joint.
    pub fn link_poses(&self, f: usize, qf: &[f64]) -> Vec<Isometry3<f64>> {
        let mut pose = Isometry3::identity();
        let mut out = Vec::with_capacity(qf.len());
        for (j, q) in self.fingers[f].joints.iter().zip(qf) {
            pose =
                pose * Translation3::from(j.origin) * UnitQuaternion::from_axis_angle(&j.axis, *q);
            out.push(pose);
        }
        out
    }

    /// Fingertip centre of finger `f`, palm frame.
    pub fn tip(&self, f: usize, qf: &[f64]) -> Vector3<f64> {
        let poses = self.link_poses(f, qf);
        match poses.last() {
            Some(p) => (p * Point3::from(self.fingers[f].tip)).coords,
            None => Vector3::zeros(),
        }
    }

    /// Positional Jacobian (3 × n) of finger `f`'s tip, palm frame.
    pub fn jacobian(&self, f: usize, qf: &[f64]) -> nalgebra::DMatrix<f64> {
        let poses = self.link_poses(f, qf);
        let tip = self.tip(f, qf);
        let mut jac = nalgebra::DMatrix::zeros(3, qf.len());
        for (k, (j, p)) in self.fingers[f].joints.iter().zip(&poses).enumerate() {
            let axis = p.rotation * j.axis.into_inner();
            let col = axis.cross(&(tip - p.translation.vector));
            jac.fixed_view_mut::<3, 1>(0, k).copy_from(&col);
        }
        jac
    }

    /// Joint angles that put finger `f`'s tip centre at `target` (palm frame), within limits.
    /// Damped least squares from `q0`, then from zero, the middle of the limits, the open pose and
    /// a quarter of the way up the limits.
    pub fn ik(&self, f: usize, target: &Vector3<f64>, q0: &[f64]) -> Result<Vec<f64>, IkError> {
        let finger = &self.fingers[f];
        let mid: Vec<f64> = finger.joints.iter().map(|j| 0.5 * (j.lo + j.hi)).collect();
        let open: Vec<f64> = finger.joints.iter().map(|j| j.open).collect();
        let zero: Vec<f64> = finger.joints.iter().map(|j| j.clamp(0.0)).collect();
        let low: Vec<f64> = finger
            .joints
            .iter()
            .map(|j| j.lo + 0.25 * (j.hi - j.lo))
            .collect();
        let mut best = f64::INFINITY;
        for start in [q0, &zero[..], &mid[..], &open[..], &low[..]] {
            let (q, err) = self.ik_closest(f, target, start);
            if err < IK_TOL {
                return Ok(q);
            }
            best = best.min(err);
        }
        Err(IkError::Unreachable { residual: best })
    }

    /// [`Hand::jacobian`] with each coupled joint's column folded into its master's (a coupled
    /// joint moves with its master) and zeroed.
    pub fn folded_jacobian(&self, f: usize, qf: &[f64]) -> nalgebra::DMatrix<f64> {
        let mut jac = self.jacobian(f, qf);
        for &(d, m, r) in &self.fingers[f].couplings {
            let col = jac.column(d) * r;
            let mut mcol = jac.column_mut(m);
            mcol += col;
            jac.column_mut(d).fill(0.0);
        }
        jac
    }

    /// Damped least squares from `start` only: the joint angles (within limits, couplings
    /// kept) that bring finger `f`'s tip closest to `target`, and the remaining distance. For
    /// targets a planar finger can only approach (off its plane of motion).
    pub fn ik_closest(&self, f: usize, target: &Vector3<f64>, start: &[f64]) -> (Vec<f64>, f64) {
        let finger = &self.fingers[f];
        let mut q: Vec<f64> = finger
            .joints
            .iter()
            .zip(start)
            .map(|(j, q)| j.clamp(*q))
            .collect();
        for &(d, m, r) in &finger.couplings {
            q[d] = finger.joints[d].clamp(r * q[m]);
        }
        let mut err = f64::INFINITY;
        for _ in 0..200 {
            let e = target - self.tip(f, &q);
            err = e.norm();
            if err < IK_TOL {
                break;
            }
            let jac = self.folded_jacobian(f, &q);
            let jjt: Matrix3<f64> = (&jac * jac.transpose()).fixed_view::<3, 3>(0, 0).into();
            let damp = 1e-7 + err * err;
            let Some(inv) = (jjt + Matrix3::identity() * damp).try_inverse() else {
                break;
            };
            let dq = jac.transpose() * (inv * e);
            let mut moved = 0.0;
            for (k, j) in finger.joints.iter().enumerate() {
                let step = dq[k].clamp(-0.5, 0.5);
                let new = j.clamp(q[k] + step);
                moved += (new - q[k]).abs();
                q[k] = new;
            }
            for &(d, m, r) in &finger.couplings {
                q[d] = finger.joints[d].clamp(r * q[m]);
            }
            if moved < 1e-10 {
                break;
            }
        }
        (q, err)
    }

    /// Yoshikawa manipulability ellipsoid of finger `f`: the major axis of J Jᵀ (palm frame).
    pub fn velocity_major_axis(&self, f: usize, qf: &[f64]) -> Vector3<f64> {
        let jac = self.jacobian(f, qf);
        let jjt: Matrix3<f64> = (&jac * jac.transpose()).fixed_view::<3, 3>(0, 0).into();
        let eig = jjt.symmetric_eigen();
        let mut best = 0;
        for k in 1..3 {
            if eig.eigenvalues[k] > eig.eigenvalues[best] {
                best = k;
            }
        }
        eig.eigenvectors.column(best).into_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn jpl() -> Hand {
        Hand::builtin(HandKind::Jpl3).unwrap()
    }

    #[test]
    fn jpl3_loads_with_three_fingers_of_three_joints() {
        let h = jpl();
        assert_eq!(h.fingers.len(), 3);
        assert_eq!(h.ndofs, 9);
        assert_eq!(h.fingers[0].name, "T");
    }

    #[test]
    fn straight_finger_tip_is_base_plus_lengths() {
        // All angles zero: the finger hangs straight down from its base (hand computation).
        let h = jpl();
        let tip = h.tip(0, &[0.0, 0.0, 0.0]);
        // T is at azimuth 180°: base (-0.06, 0, -0.012), then 0.07 + 0.06 down.
        assert!(
            (tip - Vector3::new(-0.06, 0.0, -0.142)).norm() < 1e-12,
            "{tip}"
        );
    }

    #[test]
    fn positive_flexion_curls_towards_palm_axis() {
        let h = jpl();
        let tip = h.tip(0, &[0.0, 0.5, 0.0]);
        // Rotating the 0.13 m finger by 0.5 rad about the tangential axis moves it inwards (+x
        // for T at azimuth 180°) by 0.13 sin 0.5.
        assert!(
            (tip.x - (-0.06 + 0.13 * 0.5f64.sin())).abs() < 1e-12,
            "{tip}"
        );
        assert!(
            (tip.z - (-0.012 - 0.13 * 0.5f64.cos())).abs() < 1e-12,
            "{tip}"
        );
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let h = jpl();
        let q = [0.2, 0.4, 0.7];
        let jac = h.jacobian(1, &q);
        for k in 0..3 {
            let mut qp = q;
            qp[k] += 1e-6;
            let d = (h.tip(1, &qp) - h.tip(1, &q)) / 1e-6;
            for r in 0..3 {
                assert!((jac[(r, k)] - d[r]).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn ik_reaches_a_reachable_target_within_limits() {
        let h = jpl();
        let q_true = [0.1, 0.6, 0.9];
        let target = h.tip(2, &q_true);
        let q = h.ik(2, &target, &[0.0, 0.0, 0.0]).unwrap();
        assert!((h.tip(2, &q) - target).norm() < 5e-5);
        for (j, qi) in h.fingers[2].joints.iter().zip(&q) {
            assert!(*qi >= j.lo && *qi <= j.hi);
        }
    }

    #[test]
    fn ik_reports_unreachable_targets() {
        let h = jpl();
        // 0.5 m below the palm is far beyond the 0.13 m finger.
        let far = Vector3::new(0.0, 0.0, -0.5);
        match h.ik(0, &far, &[0.0, 0.0, 0.0]) {
            Err(IkError::Unreachable { residual }) => assert!(residual > 0.2),
            Ok(q) => panic!("reached an impossible target with {q:?}"),
        }
        // Within reach geometrically but only by bending the tip joint past its limit: the
        // finger folded back over the palm.
        let over = Vector3::new(-0.06, 0.0, 0.05);
        assert!(h.ik(0, &over, &[0.0, 0.0, 0.0]).is_err());
    }

    #[test]
    fn barrett_spread_turns_fingers_about_the_palm_normal() {
        let h = Hand::builtin(HandKind::Barrett).unwrap();
        assert_eq!(h.ndofs, 8);
        assert_eq!(h.fingers[0].joints.len(), 2);
        // Spread of finger 1 with the finger bent: the tip turns about the vertical through the
        // finger's base, keeping its height and its distance from that axis.
        let base = h.fingers[1].joints[0].origin;
        let a = h.tip(1, &[0.0, 0.6, 0.4]);
        let b = h.tip(1, &[0.5, 0.6, 0.4]);
        assert!((a.z - b.z).abs() < 1e-12);
        let ra = (a - base).xy().norm();
        let rb = (b - base).xy().norm();
        assert!((ra - rb).abs() < 1e-12);
        let turn = ((a - base).xy().angle(&(b - base).xy()) - 0.5).abs();
        assert!(turn < 1e-9);
    }

    #[test]
    fn compliant_hand_has_seven_actuated_dofs_and_coupled_distal_joints() {
        let h = Hand::builtin(HandKind::Compliant3).unwrap();
        assert_eq!(h.ndofs, 9);
        assert_eq!(h.actuated_dofs(), 7);
        assert!(h.fingers.iter().all(|f| f.taxels.len() == 12));
        // IK on the index finger keeps the distal joint equal to the middle one.
        let mut q_true = vec![0.5, 0.6, 0.6];
        let mut all = h.open_joints();
        all[h.fingers[1].offset..h.fingers[1].offset + 3].copy_from_slice(&q_true);
        h.clamp_all(&mut all);
        q_true.copy_from_slice(&all[h.fingers[1].offset..h.fingers[1].offset + 3]);
        let target = h.tip(1, &q_true);
        let q = h.ik(1, &target, &[0.0, 0.0, 0.0]).unwrap();
        assert!((q[2] - q[1]).abs() < 1e-12, "{q:?}");
        assert!((h.tip(1, &q) - target).norm() < 5e-5);
        // Stiffer proximally.
        let j = &h.fingers[1].joints;
        assert!(j[0].stiffness > j[1].stiffness && j[1].stiffness > j[2].stiffness);
    }

    #[test]
    fn bad_descriptions_are_errors() {
        assert!(Hand::from_toml("name = 'x'").is_err());
        let bad = JPL3.replace("limits = [-0.7, 0.7]", "limits = [0.7, -0.7]");
        assert!(Hand::from_toml(&bad).is_err());
    }
}
