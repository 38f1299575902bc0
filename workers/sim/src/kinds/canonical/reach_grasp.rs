//! Reach-and-grasp trials of canonical grasps (seed 004, part B), in rapier.
//!
//! The object hangs in a fixture at [`MOUNT`] with a random yaw; the robot believes it a few
//! millimetres and degrees away from where it is ([`POSE_ERROR_M`], [`POSE_ERROR_RAD`]). The
//! hand (jpl3, on a floating wrist) starts near the pre-grasp pose, [`APPROACH_M`] back from
//! the target along the palm's normal, and then:
//! 1. **reach**: a resolved-rate controller drives the wrist, first to the pre-grasp pose and
//!    then straight in to the target (position and orientation in the believed object frame;
//!    for a girdle, the point of its circle nearest the hand's home orientation, palm down), the
//!    fingers held 30% of the way from open to the preshape;
//! 2. **close**: the finger motors drive past the preshape, so the fingers stop on the object;
//! 3. **lift and shake** ([`crate::physical`]): the fixture lets go, the grip presses, the
//!    wrist lifts 10 cm and shakes. Success: the object stays within 1 cm of its place in the
//!    hand.
//!
//! The props are light (plastic). The grip is the finger springs driven past the preshape.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use prehend_learn::axial::standard_normal;
use prehend_learn::kinds::canonical::{palm_position, target_orientation};
use prehend_protocol::grasp::{HandKind, ObjectFamily};
use prehend_protocol::kinds::canonical::{
    DemoObject, ReachGraspOutcome, ReachGraspSpec, ReachTarget,
};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;

use crate::TrialError;
use crate::convert::pose_to_rapier;
use crate::hand::Hand;
use crate::kinds::canonical::teleop::{
    DemoGeometry, HANDLE_RADIUS, HANDLE_X, HEAD_CENTER, HEAD_HALF, RAIL_HALF_LENGTH, RAIL_RADIUS,
    closed_posture,
};
use crate::object::{Geometry, Object, Part};
use crate::physical;
use crate::scene::{DT, Scene};

/// Where the fixture holds the object's frame (well above the support).
pub const MOUNT: [f64; 3] = [0.0, 0.0, 0.35];
/// The believed object pose is off by up to this much per axis (uniform), m.
pub const POSE_ERROR_M: f64 = 0.005;
/// ... and by up to this much in yaw, rad (3°).
pub const POSE_ERROR_RAD: f64 = 0.052;
/// The pre-grasp pose is this far back from the target along the palm's normal, m.
pub const APPROACH_M: f64 = 0.08;
/// The hand starts off the pre-grasp pose by a Gaussian error of this SD per axis, in position
/// (m) and in rotation vector (rad; 0.09 per axis is about 9° of total turn on average).
pub const START_ERROR_M: f64 = 0.01;
pub const START_ERROR_RAD: f64 = 0.09;
/// Resolved-rate gains (1/s) and speed limits (m/s, rad/s).
pub const GAIN: f64 = 5.0;
pub const MAX_SPEED: f64 = 0.25;
pub const MAX_TURN_RATE: f64 = 1.5;
/// A reach leg ends within these tolerances (m, rad), or after [`LEG_S`] seconds.
pub const REACH_TOLERANCE_M: f64 = 0.001;
pub const REACH_TOLERANCE_RAD: f64 = 0.01;
pub const LEG_S: f64 = 1.5;
/// The fingers reach this share of the way from open to the preshape, so that they clear the
/// object on the approach, and close to this share past it.
pub const PRESHAPE_SHARE: f64 = 0.3;
pub const OVERCLOSE_SHARE: f64 = 0.3;
/// Seconds the fingers get to close.
pub const CLOSE_S: f64 = 0.6;
/// The props' masses, kg.
pub const RAIL_MASS_PER_M: f64 = 0.3;
/// The length of rail the lift-and-shake test lifts, m.
pub const RAIL_PIECE_M: f64 = 0.3;
pub const HAMMER_MASS: f64 = 0.2;

/// The object as rapier bodies for a grasp at `palm` (object frame): its frame is the
/// teleoperator's (x along the rail or the handle). Cylinders stand in for the capsules of the
/// teleoperator's distance function. A handrail is mounted and is never lifted whole: its test
/// lifts the [`RAIL_PIECE_M`] piece of it centred under the palm, whose surface near the hand is
/// the rail's.
pub fn physical_object(object: DemoObject, palm: &Vector3<f64>) -> Object {
    let (parts, mass) = match object {
        DemoObject::Rail => {
            let half = 0.5 * RAIL_PIECE_M;
            let x = palm
                .x
                .clamp(-RAIL_HALF_LENGTH + half, RAIL_HALF_LENGTH - half);
            (
                vec![Part::CylX {
                    center: [x, 0.0, 0.0],
                    radius: RAIL_RADIUS,
                    half_length: half,
                }],
                RAIL_MASS_PER_M * RAIL_PIECE_M,
            )
        }
        DemoObject::Hammer => (
            vec![
                Part::CylX {
                    center: [0.5 * (HANDLE_X.0 + HANDLE_X.1), 0.0, 0.0],
                    radius: HANDLE_RADIUS,
                    half_length: 0.5 * (HANDLE_X.1 - HANDLE_X.0),
                },
                Part::Box {
                    center: HEAD_CENTER,
                    half: HEAD_HALF,
                    yaw: 0.0,
                },
            ],
            HAMMER_MASS,
        ),
    };
    // The family only names how an object is sampled; these props are not sampled.
    let geometry = Geometry::Compound {
        parts,
        height: 2.0 * HEAD_HALF[2],
    };
    Object::standing(ObjectFamily::Box, geometry, mass)
}

/// One resolved-rate step of the wrist toward `goal`: a velocity proportional to the error,
/// capped in speed and turn rate.
fn rate_step(pose: &Isometry3<f64>, goal: &Isometry3<f64>, dt: f64) -> Isometry3<f64> {
    let mut v = (goal.translation.vector - pose.translation.vector) * GAIN;
    if v.norm() > MAX_SPEED {
        v *= MAX_SPEED / v.norm();
    }
    let mut w = (goal.rotation * pose.rotation.inverse()).scaled_axis() * GAIN;
    if w.norm() > MAX_TURN_RATE {
        w *= MAX_TURN_RATE / w.norm();
    }
    Isometry3::from_parts(
        Translation3::from(pose.translation.vector + v * dt),
        UnitQuaternion::from_scaled_axis(w * dt) * pose.rotation,
    )
}

fn errors(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        a.rotation.angle_to(&b.rotation),
    )
}

/// Drives the wrist to `goal` by resolved rate until within tolerance or [`LEG_S`].
fn reach_leg(
    scene: &mut Scene,
    wrist: &mut Isometry3<f64>,
    goal: &Isometry3<f64>,
) -> Result<(), TrialError> {
    let dt = f64::from(DT);
    for _ in 0..(LEG_S / dt).ceil() as usize {
        let (e, r) = errors(wrist, goal);
        if e < REACH_TOLERANCE_M && r < REACH_TOLERANCE_RAD {
            break;
        }
        *wrist = rate_step(wrist, goal, dt);
        scene.world.bodies[scene.wrist].set_next_kinematic_position(pose_to_rapier(wrist));
        scene.world.step();
    }
    if !scene
        .palm_pose()
        .translation
        .vector
        .iter()
        .all(|v| v.is_finite())
    {
        return Err(TrialError::Diverged(
            "the palm left the finite world".into(),
        ));
    }
    Ok(())
}

fn gaussian3(rng: &mut ChaCha8Rng, sd: f64) -> Vector3<f64> {
    Vector3::new(
        standard_normal(rng),
        standard_normal(rng),
        standard_normal(rng),
    ) * sd
}

pub fn run(spec: &ReachGraspSpec) -> Result<ReachGraspOutcome, TrialError> {
    spec.validate().map_err(TrialError::InvalidSpec)?;
    let hand = Hand::builtin(HandKind::Jpl3).map_err(|e| TrialError::InvalidSpec(e.to_string()))?;
    if hand.ndofs != prehend_protocol::kinds::canonical::REACH_HAND_DOFS {
        return Err(TrialError::InvalidSpec(
            "the jpl3 hand changed its joints".into(),
        ));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let yaw = rng.random_range(0.0..std::f64::consts::TAU);
    let truth = Isometry3::new(Vector3::from(MOUNT), Vector3::z() * yaw);
    let error = Isometry3::new(
        Vector3::from_fn(|_, _| rng.random_range(-POSE_ERROR_M..POSE_ERROR_M)),
        Vector3::z() * rng.random_range(-POSE_ERROR_RAD..POSE_ERROR_RAD),
    );
    let believed = truth * error;
    // The start error is drawn before any target, so that trial t of every condition starts
    // with the same error.
    let start_offset = gaussian3(&mut rng, START_ERROR_M);
    let start_turn = UnitQuaternion::from_scaled_axis(gaussian3(&mut rng, START_ERROR_RAD));

    // The hand's home orientation is the identity, palm down (its z axis, which points away
    // from the object, up); a girdle's target is the point of the circle nearest it.
    let home_in_object = believed.rotation.inverse();
    let (in_object, preshape) = match &spec.target {
        ReachTarget::Cluster {
            position,
            axes,
            preshape,
        } => {
            let rotation = target_orientation(axes, &home_in_object);
            let palm = palm_position(&Vector3::from(*position), &rotation);
            (
                Isometry3::from_parts(Translation3::from(palm), rotation),
                preshape.as_deref(),
            )
        }
        ReachTarget::Random => (random_grasp(spec.object, &mut rng), None),
    };
    let target = believed * in_object;
    let pregrasp = Isometry3::from_parts(
        Translation3::from(target.translation.vector + target.rotation * Vector3::z() * APPROACH_M),
        target.rotation,
    );
    let start = Isometry3::from_parts(
        Translation3::from(pregrasp.translation.vector + start_offset),
        start_turn * pregrasp.rotation,
    );

    let open = hand.open_joints();
    let (pre, close) = match preshape {
        Some(p) => (
            blend(&open, p, PRESHAPE_SHARE),
            blend(&open, p, 1.0 + OVERCLOSE_SHARE),
        ),
        None => (open.clone(), closed_posture(&hand, false)),
    };
    let object = physical_object(spec.object, &in_object.translation.vector);
    let mut scene = Scene::with_object_at(hand, &object, &truth, &start)?;
    scene.set_joints(&pre)?;
    scene.rebuild_contacts();

    let mut wrist = start;
    reach_leg(&mut scene, &mut wrist, &pregrasp)?;
    reach_leg(&mut scene, &mut wrist, &target)?;
    let (reach_error_m, reach_error_rad) = errors(&scene.palm_pose(), &target);

    scene.set_motor_targets(&close)?;
    for _ in 0..(CLOSE_S / f64::from(DT)).ceil() as usize {
        scene.world.step();
    }
    scene.q = scene.read_joints();
    if scene.q.iter().any(|v| !v.is_finite()) {
        return Err(TrialError::Diverged(
            "finger joints became non-finite".into(),
        ));
    }
    let contacts: Vec<_> = (0..scene.hand.fingers.len())
        .filter_map(|f| scene.sense_tip(f))
        .collect();
    // The closing motors keep pressing: every finger is part of the grasp, touching at its
    // tip or not (a power grasp holds with its links).
    // The slip is measured at the palm's target point, which a firm grasp keeps at the palm.
    let anchor = grasped_point(spec.object, &in_object.translation.vector);
    let shake = physical::lift_and_shake_as_held(&mut scene, &anchor, &mut |_, _| {})?;
    let c = in_object.rotation.coords;
    let p = in_object.translation.vector;
    Ok(ReachGraspOutcome {
        success: shake.success,
        max_slip_m: shake.max_slip_m.min(10.0),
        contacts: contacts.len() as u32,
        reach_error_m: reach_error_m.min(10.0),
        reach_error_rad,
        position: [p.x, p.y, p.z],
        orientation: [c.x, c.y, c.z, c.w],
    })
}

/// The point of the object's spine (the rail's or the handle's axis, or the head's centre)
/// nearest the palm's target: the object's own rotation about that axis in the hand does not
/// move it.
pub fn grasped_point(object: DemoObject, palm: &Vector3<f64>) -> Vector3<f64> {
    match object {
        DemoObject::Rail => Vector3::x() * palm.x.clamp(-RAIL_HALF_LENGTH, RAIL_HALF_LENGTH),
        DemoObject::Hammer if palm.x > HANDLE_X.1 => Vector3::from(HEAD_CENTER),
        DemoObject::Hammer => Vector3::x() * palm.x.clamp(HANDLE_X.0, HANDLE_X.1),
    }
}

/// A random grasp (object frame): the palm faces a uniformly drawn point of the object's spine
/// from a uniformly drawn direction, 2 cm off the surface, turned uniformly about its normal.
pub fn random_grasp(object: DemoObject, rng: &mut ChaCha8Rng) -> Isometry3<f64> {
    let spine = match object {
        DemoObject::Rail => Vector3::x() * rng.random_range(-0.4..0.4),
        DemoObject::Hammer => {
            let x = rng.random_range(HANDLE_X.0..HEAD_CENTER[0] + HEAD_HALF[0]);
            grasped_point(object, &(Vector3::x() * x))
        }
    };
    let normal = loop {
        let v = gaussian3(rng, 1.0);
        if v.norm() > 1e-6 {
            break v.normalize();
        }
    };
    // Out along the normal to the surface (1 mm steps), then 2 cm clear of it.
    let mut out = 0.0;
    while out < 0.3 && object.signed_distance(&(spine + normal * out)) < 0.0 {
        out += 0.001;
    }
    let facing = UnitQuaternion::rotation_between(&Vector3::z(), &normal).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    let roll = UnitQuaternion::from_axis_angle(
        &Vector3::z_axis(),
        rng.random_range(0.0..std::f64::consts::TAU),
    );
    Isometry3::from_parts(
        Translation3::from(spine + normal * (out + 0.02)),
        facing * roll,
    )
}

/// `a + share (b − a)`, joint by joint.
fn blend(a: &[f64], b: &[f64], share: f64) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x + share * (y - x)).collect()
}

impl crate::Simulate for prehend_protocol::kinds::canonical::ReachGraspSpec {
    fn simulate(&self, _: &dyn crate::Models) -> Result<Self::Outcome, crate::TrialError> {
        run(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinds::canonical::teleop::{Messiness, Script, demonstrate};
    use nalgebra::Vector4;

    /// Noise-free demonstrated grasps of every family as reach targets.
    fn demonstrated(object: DemoObject, seed: u64) -> Vec<(usize, ReachGraspSpec)> {
        let hand = Hand::builtin(HandKind::Jpl3).unwrap();
        let script = Script {
            samples_per_family: 3,
            transitions: 0.0,
            mess: Messiness {
                orientation_noise: 0.0,
                tilt_noise: 0.0,
                position_noise: 0.0,
                normal_noise: 0.0,
                ..Messiness::at(0.0)
            },
            joint_noise: 0.0,
        };
        let d = demonstrate(&hand, object, &script, seed);
        (0..d.positions.len())
            .map(|i| {
                let p = d.positions[i];
                let q = d.orientations[i];
                let target = ReachTarget::Cluster {
                    position: [p.x, p.y, p.z],
                    axes: vec![[q.x, q.y, q.z, q.w]],
                    preshape: Some(d.joints.row(i).iter().copied().collect()),
                };
                let seed = seed + i as u64;
                (
                    d.labels[i].unwrap(),
                    ReachGraspSpec {
                        object,
                        target,
                        seed,
                    },
                )
            })
            .collect()
    }

    /// The teleoperator's grasps survive lift and shake (the rail's; the hammer's handle grasps
    /// away from its end) more often than random grasps do. Reaches end on target, except
    /// where the hand meets the object on the way: at the hammer's station next to its head,
    /// a hand turned far about the handle touches the head before it arrives.
    #[test]
    fn demonstrated_grasps_hold_and_random_ones_mostly_do_not() {
        let mut held = [0usize; 2];
        for (o, object) in DemoObject::ALL.into_iter().enumerate() {
            let (mut on_target, mut reaches) = (0, 0);
            for (family, spec) in demonstrated(object, 7) {
                let out = run(&spec).unwrap();
                let arrived = out.reach_error_m < 0.005 && out.reach_error_rad < 0.05;
                let next_to_head = object == DemoObject::Hammer && family == 3;
                assert!(arrived || next_to_head, "{family}: {out:?}");
                on_target += usize::from(arrived);
                reaches += 1;
                if object == DemoObject::Rail || (1..=3).contains(&family) {
                    held[o] += usize::from(out.success);
                }
            }
            assert!(
                on_target + 2 >= reaches,
                "{on_target} of {reaches} on target"
            );
        }
        assert!(held[0] >= 13, "rail: {} of 15 held", held[0]);
        assert!(held[1] >= 5, "hammer handle: {} of 9 held", held[1]);
        let mut random = 0;
        for seed in 0..20 {
            for object in DemoObject::ALL {
                let spec = ReachGraspSpec {
                    object,
                    target: ReachTarget::Random,
                    seed,
                };
                random += usize::from(run(&spec).unwrap().success);
            }
        }
        // A random grasp faces the object and wraps it: thin, light props often stay in the
        // hand (docs/canonical.md measures the rates).
        assert!(random <= 24, "{random} of 40 random grasps held");
    }

    #[test]
    fn the_girdle_target_is_the_circle_point_nearest_the_hand() {
        // The circle of turns about x of the identity; the hand is turned 0.4 rad about x and
        // 0.2 rad about z. The nearest point keeps the turn about x.
        let u1 = [0.0, 0.0, 0.0, 1.0];
        let u2 = [1.0, 0.0, 0.0, 0.0];
        let hand = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.4);
        let t = target_orientation(&[u1, u2], &hand);
        let about_x = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.4);
        assert!(t.angle_to(&about_x) < 0.25, "{t:?}");
        // It is on the circle: no component outside the plane of u1, u2.
        assert!(t.coords.y.abs() < 1e-12 && t.coords.z.abs() < 1e-12);
        let w = target_orientation(&[u2], &hand);
        assert_eq!(w.coords, Vector4::new(1.0, 0.0, 0.0, 0.0));
    }

    #[test]
    fn a_bad_target_is_refused() {
        let spec = |axes: Vec<[f64; 4]>, position| ReachGraspSpec {
            object: DemoObject::Rail,
            target: ReachTarget::Cluster {
                position,
                axes,
                preshape: None,
            },
            seed: 1,
        };
        for bad in [
            spec(vec![[0.0, 0.0, 0.0, 2.0]], [0.0; 3]),
            spec(vec![[f64::NAN, 0.0, 0.0, 1.0]], [0.0; 3]),
            spec(vec![], [0.0; 3]),
            spec(vec![[0.0, 0.0, 0.0, 1.0]], [f64::INFINITY, 0.0, 0.0]),
        ] {
            assert!(
                matches!(run(&bad), Err(TrialError::InvalidSpec(_))),
                "{bad:?}"
            );
        }
    }
}
