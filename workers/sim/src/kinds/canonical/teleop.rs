//! A scripted teleoperator for seed 004's canonical grasps. It explores a handrail or a hammer
//! with the paper's grasp families and records what a teleoperation log holds: the palm's pose
//! in the object's frame and the hand's joint angles, sample by sample. Transition samples,
//! where the hand moves between grasps without holding, are mixed in as outliers.
//!
//! The recording is kinematic, like the paper's log of a teleoperated hand. Each finger closes
//! along its path from the open to the closed posture until its fingertip sphere touches the
//! object's surface (an analytic signed distance), so the joint angles follow the object's
//! shape under the palm. Where the grasp is tried in physics (lift and shake), that is done by
//! rapier trials, not here.
//!
//! Families (object frame: x along the rail or the handle, z up):
//! - rail: overhand and underhand, each at two hand yaws (±90°, the hand across the rail, its
//!   thumb on one side or the other) over two stretches of the rail, and a side grasp. The hand slides along the rail within each stretch. Five Watson
//!   clusters in the paper.
//! - hammer: power grasps around the handle at four stations, with the hand turned anywhere in
//!   ±90° about the handle's axis, and a precision grasp on top of the head, turned anywhere
//!   in ±80° about the vertical. Five girdle clusters in the paper.

use nalgebra::{DMatrix, Isometry3, Translation3, UnitQuaternion, Vector3, Vector4};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;

use crate::hand::Hand;
use prehend_learn::axial::standard_normal;

pub use prehend_protocol::kinds::canonical::DemoObject;
use prehend_protocol::kinds::canonical::{TeleopOutcome, TeleopSpec};

/// The geometry and the grasp families of a demonstration object.
pub trait DemoGeometry {
    fn signed_distance(self, p: &Vector3<f64>) -> f64;
    fn families(self) -> Vec<Family>;
}

impl DemoGeometry for DemoObject {
    /// Signed distance from `p` (object frame) to the surface, m.
    fn signed_distance(self, p: &Vector3<f64>) -> f64 {
        match self {
            DemoObject::Rail => capsule_x(p, RAIL_RADIUS, -RAIL_HALF_LENGTH, RAIL_HALF_LENGTH),
            DemoObject::Hammer => {
                let handle = capsule_x(p, HANDLE_RADIUS, HANDLE_X.0, HANDLE_X.1);
                let head = box_distance(&(p - Vector3::from(HEAD_CENTER)), &HEAD_HALF);
                handle.min(head)
            }
        }
    }

    fn families(self) -> Vec<Family> {
        let yaw = |a: f64| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a);
        let roll = |a: f64| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), a);
        let pi = std::f64::consts::PI;
        match self {
            DemoObject::Rail => {
                let power = RAIL_RADIUS + 0.02;
                let along =
                    |x0: f64, x1: f64| (Vector3::new(x0, 0.0, 0.0), Vector3::new(x1, 0.0, 0.0));
                // The hand turned across the rail (yaw ±π/2: the thumb, at the palm's −x, on the
                // ∓y side), so that thumb and fingers wrap around it.
                let (a, b) = (yaw(pi / 2.0), yaw(-pi / 2.0));
                vec![
                    Family::watson("overhand, thumb −y", along(-0.35, -0.15), a, power),
                    Family::watson("overhand, thumb +y", along(0.15, 0.35), b, power),
                    Family::watson(
                        "underhand, thumb +y",
                        along(-0.25, -0.05),
                        roll(pi) * a,
                        power,
                    ),
                    Family::watson(
                        "underhand, thumb −y",
                        along(0.05, 0.25),
                        roll(pi) * b,
                        power,
                    ),
                    Family::watson("side", along(-0.1, 0.1), roll(-pi / 2.0) * a, power),
                ]
            }
            DemoObject::Hammer => {
                let across = yaw(pi / 2.0);
                let mut out: Vec<Family> = [-0.17, -0.10, -0.03, 0.04]
                    .iter()
                    .map(|&x| Family {
                        name: format!("handle power grasp at x = {x:+.2} m"),
                        stretch: (Vector3::new(x, 0.0, 0.0), Vector3::new(x, 0.0, 0.0)),
                        rotation: across,
                        standoff: HANDLE_RADIUS + 0.02,
                        girdle: Some((Vector3::x(), 90f64.to_radians())),
                        precision: false,
                    })
                    .collect();
                out.push(Family {
                    name: "precision grasp on the head".into(),
                    stretch: (Vector3::from(HEAD_CENTER), Vector3::from(HEAD_CENTER)),
                    rotation: UnitQuaternion::identity(),
                    standoff: HEAD_HALF[2] + 0.07,
                    girdle: Some((Vector3::z(), 80f64.to_radians())),
                    precision: true,
                });
                out
            }
        }
    }
}

pub const RAIL_RADIUS: f64 = 0.02;
/// The rail runs along x from −RAIL_HALF_LENGTH to +RAIL_HALF_LENGTH.
pub const RAIL_HALF_LENGTH: f64 = 0.5;
pub const HANDLE_RADIUS: f64 = 0.014;
pub const HANDLE_X: (f64, f64) = (-0.20, 0.10);
pub const HEAD_CENTER: [f64; 3] = [0.12, 0.0, 0.0];
pub const HEAD_HALF: [f64; 3] = [0.02, 0.05, 0.018];

fn capsule_x(p: &Vector3<f64>, radius: f64, x0: f64, x1: f64) -> f64 {
    let x = p.x.clamp(x0, x1);
    (p - Vector3::new(x, 0.0, 0.0)).norm() - radius
}

fn box_distance(p: &Vector3<f64>, half: &[f64; 3]) -> f64 {
    let q = Vector3::new(
        p.x.abs() - half[0],
        p.y.abs() - half[1],
        p.z.abs() - half[2],
    );
    q.map(|v| v.max(0.0)).norm() + q.max().min(0.0)
}

/// One grasp family of the script.
#[derive(Debug, Clone)]
pub struct Family {
    pub name: String,
    /// The grasp point slides along this segment (object frame).
    pub stretch: (Vector3<f64>, Vector3<f64>),
    /// Palm orientation in the object frame; the palm's z axis points away from the object.
    pub rotation: UnitQuaternion<f64>,
    /// Palm centre's distance from the grasp point, along the palm's z axis.
    pub standoff: f64,
    /// For a girdle family: the axis (object frame, through the grasp point) the hand turns
    /// about, and the half-range of the turn.
    pub girdle: Option<(Vector3<f64>, f64)>,
    /// Fingertip (precision) rather than wrap (power) closing.
    pub precision: bool,
}

impl Family {
    fn watson(
        name: &str,
        stretch: (Vector3<f64>, Vector3<f64>),
        rotation: UnitQuaternion<f64>,
        standoff: f64,
    ) -> Family {
        Family {
            name: name.into(),
            stretch,
            rotation,
            standoff,
            girdle: None,
            precision: false,
        }
    }
}

/// The teleoperator's noise and the share of transition samples.
#[derive(Debug, Clone, Copy)]
pub struct Script {
    pub samples_per_family: usize,
    /// Transition samples, as a fraction of the family samples.
    pub transitions: f64,
    /// Orientation jitter (rad, standard deviation of the rotation angle).
    pub orientation_noise: f64,
    /// Position jitter (m, per axis).
    pub position_noise: f64,
    /// Joint-angle noise (rad).
    pub joint_noise: f64,
}

impl Default for Script {
    fn default() -> Self {
        Script {
            samples_per_family: 200,
            transitions: 0.1,
            orientation_noise: 4f64.to_radians(),
            position_noise: 0.004,
            joint_noise: 0.03,
        }
    }
}

/// The recorded demonstrations: one row per sample.
#[derive(Debug, Clone)]
pub struct Demonstrations {
    pub positions: Vec<Vector3<f64>>,
    /// Palm orientations as unit quaternions (i, j, k, w), sign-normalised to w ≥ 0.
    pub orientations: Vec<Vector4<f64>>,
    /// Joint angles, one row per sample, in the hand's joint order.
    pub joints: DMatrix<f64>,
    /// The family index of each sample; `None` for a transition sample.
    pub labels: Vec<Option<usize>>,
    pub families: Vec<String>,
}

/// Records a seeded exploration of `object` by `hand`. Samples come in a shuffled order, so
/// that any contiguous split mixes every family.
pub fn demonstrate(hand: &Hand, object: DemoObject, script: &Script, seed: u64) -> Demonstrations {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let families = object.families();
    let mut poses: Vec<(Isometry3<f64>, Option<usize>)> = Vec::new();
    for (f, fam) in families.iter().enumerate() {
        for _ in 0..script.samples_per_family {
            poses.push((family_pose(fam, script, &mut rng), Some(f)));
        }
    }
    let transitions = (script.transitions * poses.len() as f64).round() as usize;
    for _ in 0..transitions {
        let a = &families[rng.random_range(0..families.len())];
        let b = &families[rng.random_range(0..families.len())];
        let (pa, pb) = (
            family_pose(a, script, &mut rng),
            family_pose(b, script, &mut rng),
        );
        let t = rng.random_range(0.2..0.8);
        let rotation = pa.rotation.slerp(&pb.rotation, t);
        // Between grasps the hand is lifted clear of the object.
        let lift = rotation * Vector3::z() * rng.random_range(0.03..0.08);
        let translation = pa.translation.vector.lerp(&pb.translation.vector, t) + lift;
        poses.push((
            Isometry3::from_parts(Translation3::from(translation), rotation),
            None,
        ));
    }
    // Fisher–Yates, so splits by position mix families.
    for i in (1..poses.len()).rev() {
        poses.swap(i, rng.random_range(0..=i));
    }
    let n = poses.len();
    let mut joints = DMatrix::zeros(n, hand.ndofs);
    let (mut positions, mut orientations, mut labels) = (vec![], vec![], vec![]);
    for (i, (pose, label)) in poses.iter().enumerate() {
        let precision = label.is_some_and(|f| families[f].precision);
        let q = match label {
            Some(_) => close_on(hand, object, pose, precision).0,
            None => hand.open_joints(),
        };
        for (j, v) in q.iter().enumerate() {
            joints[(i, j)] = v + standard_normal(&mut rng) * script.joint_noise;
        }
        positions.push(pose.translation.vector);
        let c = pose.rotation.coords;
        orientations.push(if c.w < 0.0 { -c } else { c });
        labels.push(*label);
    }
    Demonstrations {
        positions,
        orientations,
        joints,
        labels,
        families: families.iter().map(|f| f.name.clone()).collect(),
    }
}

/// Runs a teleoperation trial with the jpl3 hand.
pub fn run(spec: &TeleopSpec) -> Result<TeleopOutcome, crate::TrialError> {
    let hand = Hand::builtin(prehend_protocol::grasp::HandKind::Jpl3)
        .map_err(|e| crate::TrialError::InvalidSpec(e.to_string()))?;
    let script = Script {
        samples_per_family: spec.samples_per_family as usize,
        transitions: spec.transitions,
        ..Script::default()
    };
    let d = demonstrate(&hand, spec.object, &script, spec.seed);
    Ok(TeleopOutcome {
        positions: d.positions.iter().map(|p| [p.x, p.y, p.z]).collect(),
        orientations: d
            .orientations
            .iter()
            .map(|q| [q.x, q.y, q.z, q.w])
            .collect(),
        dofs: d.joints.ncols() as u32,
        joints: d.joints.transpose().iter().copied().collect(),
        labels: d
            .labels
            .iter()
            .map(|l| l.map_or(-1, |f| f as i32))
            .collect(),
        families: d.families,
    })
}

/// A palm pose of a family: a point on its stretch, turned about its girdle axis if it has one,
/// with jitter.
fn family_pose(fam: &Family, script: &Script, rng: &mut ChaCha8Rng) -> Isometry3<f64> {
    let point = fam.stretch.0.lerp(&fam.stretch.1, rng.random());
    let turn = match fam.girdle {
        Some((axis, range)) => UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(axis),
            rng.random_range(-range..range),
        ),
        None => UnitQuaternion::identity(),
    };
    let jitter = {
        let axis = Vector3::new(
            standard_normal(rng),
            standard_normal(rng),
            standard_normal(rng),
        );
        UnitQuaternion::from_scaled_axis(
            axis.normalize() * standard_normal(rng) * script.orientation_noise,
        )
    };
    let rotation = jitter * turn * fam.rotation;
    let offset = turn * fam.rotation * Vector3::z() * fam.standoff;
    let noise = Vector3::new(
        standard_normal(rng),
        standard_normal(rng),
        standard_normal(rng),
    ) * script.position_noise;
    Isometry3::from_parts(Translation3::from(point + offset + noise), rotation)
}

/// The end of every finger's closing path. Abduction stays put; flexion closes, the distal
/// joints less for a precision grasp, which keeps the fingertips pointing at the object.
pub fn closed_posture(hand: &Hand, precision: bool) -> Vec<f64> {
    hand.fingers
        .iter()
        .flat_map(|finger| {
            finger.joints.iter().enumerate().map(move |(j, joint)| {
                let share = match (j, precision) {
                    (0, _) => 0.0,
                    (_, false) => 0.85,
                    (1, true) => 0.7,
                    (_, true) => 0.35,
                };
                joint.open + share * (joint.hi - joint.open)
            })
        })
        .collect()
}

/// Each finger closes from the open posture toward its closed one until its fingertip sphere
/// touches the object (or the path ends). Returns the joints and how many fingers touch.
fn close_on(
    hand: &Hand,
    object: DemoObject,
    palm: &Isometry3<f64>,
    precision: bool,
) -> (Vec<f64>, usize) {
    let open = hand.open_joints();
    let mut q = open.clone();
    let mut touching = 0;
    let radius = hand.desc.fingertip_radius;
    let mut offset = 0;
    let closed_all = closed_posture(hand, precision);
    for (f, finger) in hand.fingers.iter().enumerate() {
        let n = finger.joints.len();
        let closed = &closed_all[offset..offset + n];
        let at = |c: f64| -> Vec<f64> {
            (0..n)
                .map(|j| open[offset + j] + c * (closed[j] - open[offset + j]))
                .collect()
        };
        let gap = |c: f64| {
            object.signed_distance(&(palm * nalgebra::Point3::from(hand.tip(f, &at(c)))).coords)
                - radius
        };
        // The first touch along the path: a scan, then bisection.
        // A finger whose path misses the object stops where it passes closest, as a
        // teleoperator's does when it wraps past a thin handle, rather than curling shut.
        let steps = 60;
        let mut c = 1.0;
        let mut closest = f64::INFINITY;
        if gap(0.0) > 0.0 {
            for s in 1..=steps {
                let t = s as f64 / steps as f64;
                let g = gap(t);
                if g < closest {
                    closest = g;
                    c = t;
                }
                if g <= 0.0 {
                    let (mut lo, mut hi) = ((s - 1) as f64 / steps as f64, t);
                    for _ in 0..30 {
                        let mid = 0.5 * (lo + hi);
                        if gap(mid) <= 0.0 {
                            hi = mid;
                        } else {
                            lo = mid;
                        }
                    }
                    c = hi;
                    touching += 1;
                    break;
                }
            }
        } else {
            c = 0.0;
        }
        q[offset..offset + n].copy_from_slice(&at(c));
        offset += n;
    }
    (q, touching)
}

impl crate::Simulate for prehend_protocol::kinds::canonical::TeleopSpec {
    fn simulate(&self, _: &dyn crate::Models) -> Result<Self::Outcome, crate::TrialError> {
        run(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prehend_protocol::grasp::HandKind;

    #[test]
    fn demonstrations_touch_the_object_and_are_seeded() {
        let hand = Hand::builtin(HandKind::Jpl3).unwrap();
        let script = Script {
            samples_per_family: 20,
            ..Script::default()
        };
        for object in [DemoObject::Rail, DemoObject::Hammer] {
            let d = demonstrate(&hand, object, &script, 3);
            assert_eq!(d.families.len(), 5);
            assert_eq!(d.positions.len(), 110);
            assert_eq!(d.labels.iter().filter(|l| l.is_none()).count(), 10);
            // Grasps close on the object: over half the fingers end touching it (a finger
            // whose curling plane misses a thin rail stops where it passes closest).
            let (mut touching, mut fingers) = (0, 0);
            for i in (0..d.positions.len()).filter(|&i| d.labels[i].is_some()) {
                let palm = Isometry3::from_parts(
                    Translation3::from(d.positions[i]),
                    UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(d.orientations[i])),
                );
                let precision = object.families()[d.labels[i].unwrap()].precision;
                touching += close_on(&hand, object, &palm, precision).1;
                fingers += hand.fingers.len();
            }
            assert!(
                touching * 2 > fingers,
                "{}: {touching} of {fingers} fingers touch",
                object.name()
            );
            let again = demonstrate(&hand, object, &script, 3);
            assert_eq!(d.joints, again.joints);
            assert!(
                d.orientations
                    .iter()
                    .all(|q| (q.norm() - 1.0).abs() < 1e-9 && q.w >= 0.0)
            );
        }
    }

    #[test]
    fn signed_distances() {
        assert!(
            (DemoObject::Rail.signed_distance(&Vector3::new(0.0, 0.0, 0.05)) - 0.03).abs() < 1e-12
        );
        let head_top = Vector3::new(0.12, 0.0, 0.018 + 0.01);
        assert!((DemoObject::Hammer.signed_distance(&head_top) - 0.01).abs() < 1e-12);
        assert!(DemoObject::Hammer.signed_distance(&Vector3::zeros()) < 0.0);
    }
}
