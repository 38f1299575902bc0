//! Reactive reach-and-grasp trials through clutter (seed 002), in rapier.
//!
//! The scene: an upright cylinder (r = 3.5 cm, 25 cm tall, 200 g, free to tip: a bottle) on
//! the table, with seeded box and cylinder clutter 10–22 cm tall standing on both sides of the
//! hand's way in ([`place_clutter`]). The paper's object stood on a
//! stand; a tall object grasped high does the same here: it keeps the 12 cm palm and the lower
//! finger off the table. The Barrett-like hand rides a floating wrist (a kinematic
//! body that follows the planned palm poses exactly), so only the hand can touch the clutter:
//! there is no arm to collide with it, which the paper's PA10 could.
//!
//! A trial:
//! 1. **approach**: from a seeded azimuth, descending 5–25°, at a seeded height of 12–18 cm on
//!    the object's axis (near its top, the closing fingers slip over it and flick it away); the
//!    palm stops [`PALM_CLEARANCE_M`] off the surface;
//! 2. **sense**: one or more stereo views ([`crate::kinds::reactive::ecvd`]) give the object's and the
//!    clutter's descriptors (the source collider labels them, as matching the object's model
//!    does in the paper);
//! 3. **reach**: the planned palm poses and finger apertures ([`prehend_learn::reach`]) drive the
//!    wrist and the finger motors; every step's hand–clutter impulse is summed; the static
//!    baseline holds the fingers at the demonstration's widest opening;
//! 4. **close**: every flexion's motor target moves from the reach's posture towards the closed
//!    one at one rate for all (the paper's "close at the same rate"), set so that the joint with
//!    the farthest to go takes [`CLOSE_RAMP_S`]; for [`CLOSE_S`] in all; the fingers' first
//!    contact times are noted;
//! 5. **lift and shake** ([`crate::physical`]), the touching fingers pressing with the hand's
//!    grip force.

pub mod clutter;
pub mod ecvd;
pub mod reach_kinematics;
pub mod reach_timeline;

use ::nalgebra::{Isometry3, Point3, Vector3};
use prehend_learn::kinds::reactive::{StoredReach, TabulatedHand};
use prehend_learn::reach::{DEMO_WIDEST, FieldSwitches, HandKinematics, ReachRequest};
use prehend_learn::task_frame::TaskFrame;
use prehend_protocol::grasp::{HandKind, ObjectFamily};
use prehend_protocol::kinds::reactive::{
    ClutterContact, DEMO, DemoOutcome, DemoSpec, FingerTable, HandTable, PATH_POINTS, REACH_TAUS,
    ReactiveOutcome, ReactiveSpec, StaticAperture,
};
use prehend_protocol::work::ModelRef;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use rapier3d::prelude::RigidBodyType;

use crate::TrialError;
use crate::convert::pose_to_rapier;
use crate::hand::Hand;
use crate::kinds::reactive::ecvd::{EcvdConfig, StereoView, sense, sense_alone};
use crate::kinds::reactive::reach_kinematics::SimHand;
use crate::object::{Geometry, Object};
use crate::physical;
use crate::scene::{DT, Scene};
use reach_timeline::{SetPoint, Timeline};

pub use prehend_protocol::kinds::reactive::OBJECT_RADIUS_M;
pub const OBJECT_HEIGHT_M: f64 = 0.25;
/// Draws of the approach before the roomiest is taken ([`draw_reach`]).
pub const APPROACH_TRIES: usize = 64;
/// The grasp heights on the object's axis.
pub const GRASP_HEIGHT_M: (f64, f64) = (0.12, 0.18);
/// The palm's face stops this far from the object's surface.
pub const PALM_CLEARANCE_M: f64 = 0.015;
/// The reach starts a seeded distance in this range back along the approach (the
/// demonstration's is 30 cm: η decides how the forcing term scales to the others), and this far
/// to the side.
pub const START_BACK_M: (f64, f64) = (0.20, 0.40);
pub const START_SIDE_M: f64 = 0.04;
pub const CLOSE_S: f64 = 0.8;
/// The closing motors' targets move from the reach's posture towards [`CLOSE_SHARE`] of each
/// flexion's way to its limit, all at one rate: the one that takes the farthest this long.
pub const CLOSE_RAMP_S: f64 = 0.6;
pub const CLOSE_SHARE: f64 = 0.85;
/// The hand's total impulse on clutter at or above which a contact is hard, not glancing
/// (N·s): enough to set a 20 g item moving at 0.25 m/s.
pub const HARD_IMPULSE: f64 = 0.005;
/// The object is knocked over when it tilts more than this (rad) or slides more than
/// [`KNOCKED_SLIDE_M`] before the fingers close.
pub const KNOCKED_TILT_RAD: f64 = 0.35;
pub const KNOCKED_SLIDE_M: f64 = 0.03;

/// A stereo head 70 cm out and 45 cm up from `centre`, at azimuth `a`, looking at it.
fn head_at(centre: &Vector3<f64>, a: f64) -> StereoView {
    let eye = centre + Vector3::new(0.7 * a.cos(), 0.7 * a.sin(), 0.45);
    StereoView::new(eye, *centre, 0.09, 60f64.to_radians())
}

/// The scene's stereo head, 70° round from where the hand comes in (so that the waiting hand
/// does not hide the scene); further views turn about the object by 45° each, alternating
/// sides.
fn views(centre: &Vector3<f64>, azimuth: f64, n: u32) -> Vec<StereoView> {
    (0..n)
        .map(|k| {
            let turn =
                45f64.to_radians() * (k as f64 / 2.0).ceil() * if k % 2 == 1 { 1.0 } else { -1.0 };
            head_at(
                centre,
                azimuth + std::f64::consts::PI + 70f64.to_radians() + turn,
            )
        })
        .collect()
}

/// Views of the object alone in a ring about it. The paper projects the object's model
/// descriptors, learned beforehand, into the scene at its estimated pose; these views stand in
/// for that model (a cylinder's outline differs from every viewpoint, so one view shows neither
/// of the sides the fingers close on).
pub const MODEL_VIEWS: u32 = 12;

fn model_views(centre: &Vector3<f64>) -> Vec<StereoView> {
    (0..MODEL_VIEWS)
        .map(|k| {
            head_at(
                centre,
                std::f64::consts::TAU * k as f64 / MODEL_VIEWS as f64,
            )
        })
        .collect()
}

/// The object's model descriptors: [`model_views`] of `scene`'s object alone (nothing else
/// hides its edges; with the usual noise).
fn model_ecvds(
    scene: &Scene,
    centre: &Vector3<f64>,
    rng: &mut ChaCha8Rng,
) -> Vec<prehend_learn::fields::Ecvd> {
    sense_alone(
        scene,
        &[scene.object_collider],
        &model_views(centre),
        &EcvdConfig::default(),
        Some(rng),
    )
    .into_iter()
    .map(|s| s.ecvd)
    .collect()
}

fn object() -> Object {
    let geometry = Geometry::Cylinder {
        radius: OBJECT_RADIUS_M,
        height: OBJECT_HEIGHT_M,
    };
    let mut object = Object::standing(ObjectFamily::Cylinder, geometry, 0.2);
    object.params = vec![OBJECT_RADIUS_M, OBJECT_HEIGHT_M];
    object
}

/// Runs one reach with a stored model (its fields, and its hand table for the planner).
pub fn run(spec: &ReactiveSpec, stored: &StoredReach) -> Result<ReactiveOutcome, TrialError> {
    simulate(spec, stored, false).map(|(o, _)| o)
}

/// Runs one reach as [`run`] does, recording it over time for 3D viewers.
pub fn record(
    spec: &ReactiveSpec,
    stored: &StoredReach,
) -> Result<(ReactiveOutcome, Timeline), TrialError> {
    let (outcome, timeline) = simulate(spec, stored, true)?;
    Ok((outcome, timeline.expect("recorded")))
}

fn simulate(
    spec: &ReactiveSpec,
    stored: &StoredReach,
    recording: bool,
) -> Result<(ReactiveOutcome, Option<Timeline>), TrialError> {
    spec.validate().map_err(TrialError::InvalidSpec)?;
    stored
        .check()
        .map_err(|e| TrialError::InvalidSpec(format!("reach model: {e}")))?;
    let model = &stored.model;
    let hand =
        Hand::builtin(HandKind::Barrett).map_err(|e| TrialError::InvalidSpec(e.to_string()))?;
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);

    let sim_hand = SimHand {
        hand: &hand,
        posture: power_posture(&hand),
    };
    // The clutter first, then a way in to the object between it.
    let items = clutter::draw_ring(&mut rng, spec.clutter as usize, OBJECT_RADIUS_M);
    let Reach {
        azimuth,
        approach,
        centre,
        goal,
        start,
        frame,
    } = draw_reach(&mut rng, &sim_hand, &items)?;

    let first = match spec.condition.static_aperture() {
        Some(StaticAperture::Widest) => DEMO_WIDEST,
        Some(StaticAperture::DemoFinal) => model.preshape.demo_goal[0],
        None => model.preshape.demo_start[0],
    };
    let fingers = hand.fingers.len();
    let fingers_start = vec![first; fingers];

    // The scene, the object free to tip, the clutter around it.
    // The hand waits at the start, facing as the plan will have it (the task frame's axes).
    let start_palm = Isometry3::from_parts(start.into(), frame.orientation());
    let object = object();
    let mut scene = Scene::new(hand.clone(), &object, &SimHand::palm(&start_palm))?;
    let object_ecvds = model_ecvds(&scene, &centre, &mut rng);
    let clutter_footprints = clutter::insert(&mut scene, &items);

    // Sense the clutter.
    let config = EcvdConfig::default();
    let head = views(&centre, azimuth, spec.views);
    let clutter = scene.clutter.clone();
    let obstacle_ecvds: Vec<_> = sense(&scene, &clutter, &head, &config, Some(&mut rng))
        .into_iter()
        .map(|s| s.ecvd)
        .collect();

    // Plan.
    let (reach, fingers_on) = spec.condition.switches();
    let switches = FieldSwitches {
        reach,
        fingers: fingers_on,
    };
    let dt = f64::from(DT);
    let request = ReachRequest {
        start,
        goal,
        approach,
        fingers_start: &fingers_start,
        fingers_goal: None,
        static_preshape: spec.condition.static_aperture().is_some(),
        obstacles: &obstacle_ecvds,
        object: &object_ecvds,
        eta: spec.eta,
        switches,
        dt,
        duration_taus: REACH_TAUS,
        record_pushes: recording,
    };
    let table = TabulatedHand(&stored.hand);
    if table.fingers() != fingers {
        return Err(TrialError::InvalidSpec(format!(
            "the model's hand has {} fingers, this hand {fingers}",
            table.fingers()
        )));
    }
    let plan = model
        .plan(&table, &request)
        .map_err(|e| TrialError::InvalidSpec(format!("cannot plan the reach: {e}")))?;

    let mut timeline = recording.then(|| {
        let mut t = Timeline::new(
            reach_timeline::shape(&scene, scene.object_collider),
            &object_ecvds,
            &obstacle_ecvds,
        );
        t.clutter_shapes = scene
            .clutter
            .iter()
            .map(|c| reach_timeline::shape(&scene, *c))
            .collect();
        t
    });

    // Reach.
    let setpoint = |k: usize| SetPoint {
        phase: plan.phase[k],
        palm: (&plan.palm[k]).into(),
        apertures: plan.apertures[k].clone(),
        reach_push: plan.reach_push[k].map(|u| -u),
        finger_push: plan.finger_push[k].iter().map(|u| -u).collect(),
    };
    scene.world.bodies[scene.wrist]
        .set_next_kinematic_position(pose_to_rapier(&SimHand::palm(&plan.palm[0])));
    scene.set_joints(&sim_hand.joints(&plan.apertures[0]))?;
    scene.rebuild_contacts();
    // Free to tip from now on. Only now: a collision-only update (`set_joints`) with a body
    // turned dynamic but not yet stepped trips rapier's island bookkeeping.
    scene.world.bodies[scene.object_body].set_body_type(RigidBodyType::Dynamic, true);
    let object_home = scene.object_pose();
    let mut clutter_impulse = 0.0;
    let mut touched = false;
    for k in 1..plan.palm.len() {
        let palm = SimHand::palm(&plan.palm[k]);
        scene.world.bodies[scene.wrist].set_next_kinematic_position(pose_to_rapier(&palm));
        scene.set_motor_targets(&sim_hand.joints(&plan.apertures[k]))?;
        scene.world.step();
        clutter_impulse += scene.clutter_impulse();
        let touching = scene.clutter_contacts() > 0;
        touched |= touching;
        if let Some(t) = timeline.as_mut().filter(|_| k % reach_timeline::EVERY == 0) {
            t.record(&scene, k as f64 * dt, "reach", Some(setpoint(k)));
        }
    }
    scene.q = scene.read_joints();
    if scene.q.iter().any(|v| !v.is_finite()) {
        return Err(TrialError::Diverged(
            "finger joints became non-finite".into(),
        ));
    }
    let now = scene.object_pose();
    let tilt = (now.rotation * Vector3::z()).angle(&(object_home.rotation * Vector3::z()));
    let slide = (now.translation.vector - object_home.translation.vector)
        .xy()
        .norm();
    let knocked_over = tilt > KNOCKED_TILT_RAD || slide > KNOCKED_SLIDE_M;
    let fingertip_gap_m = (0..fingers)
        .map(|f| {
            let tip = scene.tip_world(f);
            let local = now.inverse() * Point3::from(tip);
            (local.coords.xy().norm() - OBJECT_RADIUS_M - hand.desc.fingertip_radius).max(0.0)
        })
        .sum::<f64>()
        / fingers as f64;

    // Close, every flexion target moving at one rate (a finger opened wider arrives later),
    // noting when each finger first touches. A ramp, not a step: motors stepped to the closed
    // posture fling a light, free object across the table.
    let opened = scene.q.clone();
    let mut closed = opened.clone();
    for finger in &hand.fingers {
        for (j, joint) in finger.joints.iter().enumerate() {
            if joint.axis.z.abs() < 0.1 {
                closed[finger.offset + j] = joint.open + CLOSE_SHARE * (joint.hi - joint.open);
            }
        }
    }
    let mut first_contact: Vec<Option<f64>> = vec![None; fingers];
    let steps = (CLOSE_S / dt).ceil() as usize;
    // One rate for every joint (seed 002: the fingers close at the same rate), set so that the
    // widest way to go takes CLOSE_RAMP_S.
    let widest = opened
        .iter()
        .zip(&closed)
        .map(|(a, b)| (b - a).abs())
        .fold(0.0, f64::max);
    let rate = widest / CLOSE_RAMP_S;
    for k in 1..=steps {
        let moved = rate * k as f64 * dt;
        let target: Vec<f64> = opened
            .iter()
            .zip(&closed)
            .map(|(a, b)| a + (b - a).clamp(-moved, moved))
            .collect();
        scene.set_motor_targets(&target)?;
        scene.world.step();
        for (f, c) in first_contact.iter_mut().enumerate() {
            if c.is_none() && scene.sense_tip(f).is_some() {
                *c = Some(k as f64 * dt);
            }
        }
        if let Some(t) = timeline.as_mut().filter(|_| k % reach_timeline::EVERY == 0) {
            let reach_end = (plan.palm.len() - 1) as f64 * dt;
            t.record(&scene, reach_end + k as f64 * dt, "close", None);
        }
    }
    scene.q = scene.read_joints();
    let times: Vec<f64> = first_contact.iter().flatten().copied().collect();
    let first_contact_spread_s = (times.len() >= 2).then(|| {
        times.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            - times.iter().copied().fold(f64::INFINITY, f64::min)
    });

    // Lift and shake, the touching fingers pressing with the hand's grip force.
    let contacts: Vec<_> = (0..fingers).filter_map(|f| scene.sense_tip(f)).collect();
    let shake = if knocked_over || contacts.is_empty() {
        None
    } else {
        // Held where the hand has it while the physical test sets the squeeze up (it rebuilds
        // the colliders, as for every other kind's grasps); the test releases it again.
        scene.world.bodies[scene.object_body].set_body_type(RigidBodyType::Fixed, true);
        Some(physical::lift_and_shake(&mut scene, &contacts, &object)?)
    };

    let clutter_contact = if !touched {
        ClutterContact::None
    } else if clutter_impulse < HARD_IMPULSE {
        ClutterContact::Glancing
    } else {
        ClutterContact::Hard
    };
    if let Some(t) = timeline.as_mut() {
        let end = (plan.palm.len() - 1 + steps) as f64 * dt;
        t.record(&scene, end, "lift", None);
    }
    let outcome = ReactiveOutcome {
        clutter_contact,
        clutter_impulse: clutter_impulse.min(1e3),
        knocked_over,
        lifted: shake.is_some_and(|s| s.success),
        lift_slip_m: shake.map_or(0.0, |s| s.max_slip_m.min(1.0)),
        fingertip_gap_m: fingertip_gap_m.min(0.5),
        first_contact_spread_s,
        object_ecvds: object_ecvds.len() as u32,
        obstacle_ecvds: obstacle_ecvds.len() as u32,
        palm_path: path_steps(plan.palm.len())
            .map(|k| plan.palm[k].translation.vector.into())
            .collect(),
        aperture_path: path_steps(plan.palm.len())
            .map(|k| plan.apertures[k].iter().sum::<f64>() / fingers as f64)
            .collect(),
        clutter: clutter_footprints,
    };
    Ok((outcome, timeline))
}

/// A trial's way in to the object.
struct Reach {
    azimuth: f64,
    approach: Vector3<f64>,
    /// The grasp's centre on the object's axis.
    centre: Vector3<f64>,
    goal: Vector3<f64>,
    start: Vector3<f64>,
    frame: TaskFrame,
}

/// Draws the approach (azimuth, descent 5–25°, grasp height, the start 20–40 cm back) until
/// the hand has room among `items` at its goal and where it waits at the start
/// ([`clutter::grasp_room`]); after
/// [`APPROACH_TRIES`] draws, the roomiest of them.
fn draw_reach(
    rng: &mut ChaCha8Rng,
    hand: &SimHand,
    items: &[clutter::Item],
) -> Result<Reach, TrialError> {
    let [_, palm_width, palm_half] = hand.hand.desc.palm_half_extents;
    let (closed, _) = hand.aperture_range();
    let mut best: Option<(f64, Reach)> = None;
    for _ in 0..APPROACH_TRIES {
        let azimuth = rng.random_range(0.0..std::f64::consts::TAU);
        let descent = rng.random_range(5f64.to_radians()..25f64.to_radians());
        let height = rng.random_range(GRASP_HEIGHT_M.0..GRASP_HEIGHT_M.1);
        let back = rng.random_range(START_BACK_M.0..START_BACK_M.1);
        let approach = Vector3::new(
            descent.cos() * azimuth.cos(),
            descent.cos() * azimuth.sin(),
            -descent.sin(),
        );
        let centre = Vector3::new(0.0, 0.0, height);
        // Back along the approach until the tilted palm's near edge clears the object too.
        let flat = Vector3::new(approach.x, approach.y, 0.0).normalize();
        let stand_off = (OBJECT_RADIUS_M + palm_half + PALM_CLEARANCE_M) / descent.cos()
            + palm_width * descent.tan();
        let goal = centre - approach * stand_off;
        let side = Vector3::new(-flat.y, flat.x, 0.0);
        let start = goal - approach * back + side * START_SIDE_M;
        let frame = TaskFrame::new(start, goal, approach)
            .map_err(|e| TrialError::InvalidSpec(format!("approach: {e}")))?;
        let palm = Isometry3::from_parts(goal.into(), frame.orientation());
        let mut room = clutter::grasp_room(hand, &palm, &approach, (closed, DEMO_WIDEST));
        // And the hand waits in free space at the start.
        let waiting = Isometry3::from_parts(start.into(), frame.orientation());
        room.extend(clutter::grasp_room(
            hand,
            &waiting,
            &approach,
            (closed, DEMO_WIDEST),
        ));
        let clearance = clutter::clearance(&room, items);
        let reach = Reach {
            azimuth,
            approach,
            centre,
            goal,
            start,
            frame,
        };
        if clearance > clutter::ROOM_MARGIN_M {
            return Ok(reach);
        }
        if best.as_ref().is_none_or(|(c, _)| clearance > *c) {
            best = Some((clearance, reach));
        }
    }
    Ok(best.expect("at least one try").1)
}

/// [`PATH_POINTS`] steps of a plan of `n`, evenly spaced from the first to the last.
fn path_steps(n: usize) -> impl Iterator<Item = usize> {
    (0..PATH_POINTS).map(move |i| i * (n - 1) / (PATH_POINTS - 1))
}

/// The open hand with fingers 1 and 2 spread side by side, opposite the thumb (the BH8's
/// cylinder grasp): all three close in parallel planes across the approach and wrap an
/// upright object at two heights, the thumb between.
pub fn power_posture(hand: &Hand) -> Vec<f64> {
    let mut q = hand.open_joints();
    for finger in &hand.fingers {
        if let Some(j) = finger.joints.iter().position(|j| j.axis.z.abs() > 0.9) {
            // Turn each finger towards the side opposite the thumb (azimuth 0).
            let azimuth = finger.joints[j].origin.y.atan2(finger.joints[j].origin.x);
            q[finger.offset + j] = finger.joints[j].clamp(-azimuth);
        }
    }
    q
}

/// The demonstration trial: the synthetic human-like reach, recorded at `rate_hz`, and the
/// Barrett-like hand's finger kinematics tabulated over its apertures' range for the planner.
pub fn demonstrate(spec: &DemoSpec) -> Result<DemoOutcome, TrialError> {
    spec.validate().map_err(TrialError::InvalidSpec)?;
    let hand =
        Hand::builtin(HandKind::Barrett).map_err(|e| TrialError::InvalidSpec(e.to_string()))?;
    let fingers = hand.fingers.len();
    let (t, path, apertures) =
        prehend_learn::reach::human_like_demonstration(fingers, spec.rate_hz);
    Ok(DemoOutcome {
        t,
        hand: path.iter().map(|p| [p[0], p[1], p[2]]).collect(),
        apertures,
        table: hand_table(&hand, spec.table_samples as usize),
    })
}

/// The planner's view of `hand` (see [`SimHand`]) sampled at `n` apertures spanning the
/// proximal joints' range.
pub fn hand_table(hand: &Hand, n: usize) -> HandTable {
    assert!(n >= 2, "a hand table needs two samples or more");
    let sim_hand = SimHand {
        hand,
        posture: power_posture(hand),
    };
    let (lo, hi) = sim_hand.aperture_range();
    let apertures: Vec<f64> = (0..n)
        .map(|k| lo + (hi - lo) * k as f64 / (n - 1) as f64)
        .collect();
    let palm = Isometry3::identity();
    let fingers = (0..hand.fingers.len())
        .map(|f| {
            let frames: Vec<_> = apertures
                .iter()
                .map(|a| sim_hand.finger_frame(f, &palm, *a))
                .collect();
            FingerTable {
                tips: apertures
                    .iter()
                    .map(|a| sim_hand.tip(f, &palm, *a).into())
                    .collect(),
                origins: frames.iter().map(|p| p.translation.vector.into()).collect(),
                rotations: frames
                    .iter()
                    .map(|p| {
                        let q = p.rotation;
                        [q.i, q.j, q.k, q.w]
                    })
                    .collect(),
            }
        })
        .collect();
    HandTable { apertures, fingers }
}

/// The model the `reactive` kind fits to [`DEMO`], for tests and examples outside the service.
pub fn demonstrated_model() -> StoredReach {
    let demo = demonstrate(&DEMO).expect("the built-in demonstration runs");
    StoredReach::from_demonstration(&demo).expect("the built-in demonstration fits")
}

/// Resolves a trial's model from the fetched snapshots.
pub fn resolve(r: &ModelRef, models: &dyn crate::Models) -> Result<StoredReach, TrialError> {
    let bytes = models.get(r).ok_or_else(|| {
        TrialError::InvalidSpec(format!("model {} v{} is missing", r.name, r.version))
    })?;
    let stored: StoredReach = prehend_protocol::codec::from_postcard(bytes)
        .map_err(|e| TrialError::InvalidSpec(format!("model {}: {e}", r.name)))?;
    stored
        .check()
        .map_err(|e| TrialError::InvalidSpec(format!("model {}: {e}", r.name)))?;
    Ok(stored)
}

impl crate::Simulate for prehend_protocol::kinds::reactive::DemoSpec {
    fn simulate(&self, _: &dyn crate::Models) -> Result<Self::Outcome, crate::TrialError> {
        demonstrate(self)
    }
}

impl crate::Simulate for prehend_protocol::kinds::reactive::ReactiveSpec {
    fn simulate(&self, models: &dyn crate::Models) -> Result<Self::Outcome, crate::TrialError> {
        let stored = resolve(&self.model, models)?;
        run(self, &stored)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::nalgebra::UnitQuaternion;
    use prehend_protocol::kinds::reactive::ReachCondition;

    fn spec(seed: u64, condition: ReachCondition) -> ReactiveSpec {
        ReactiveSpec {
            seed,
            condition,
            eta: 1.0,
            views: 1,
            clutter: 8,
            model: ModelRef {
                name: "reach".into(),
                version: 0,
            },
        }
    }

    /// The tabulated hand the planner uses is the simulated hand's kinematics to within 1 mm
    /// between the table's samples (checked midway between them, where interpolation is worst).
    #[test]
    fn the_hand_table_matches_the_simulated_hand() {
        let hand = Hand::builtin(HandKind::Barrett).unwrap();
        let table = hand_table(&hand, DEMO.table_samples as usize);
        let sim = SimHand {
            hand: &hand,
            posture: power_posture(&hand),
        };
        let tab = TabulatedHand(&table);
        let palm = Isometry3::translation(0.3, -0.2, 0.1)
            * UnitQuaternion::from_euler_angles(0.3, -0.5, 1.1);
        let a = &table.apertures;
        let mut worst: f64 = 0.0;
        for f in 0..hand.fingers.len() {
            for w in a.windows(2) {
                let mid = (w[0] + w[1]) / 2.0;
                worst = worst.max((tab.tip(f, &palm, mid) - sim.tip(f, &palm, mid)).norm());
                let (ft, fs) = (
                    tab.finger_frame(f, &palm, mid),
                    sim.finger_frame(f, &palm, mid),
                );
                worst = worst.max((ft.translation.vector - fs.translation.vector).norm());
                assert!(
                    ft.rotation.angle_to(&fs.rotation) < 0.01,
                    "finger {f} at {mid}"
                );
            }
        }
        assert!(worst < 1e-3, "{worst} m");
        let demo = demonstrate(&DEMO).unwrap();
        assert_eq!(demo.t.len(), 201);
        demo.validate(&DEMO).unwrap();
    }

    /// The finger goals rest on contact lines along the cylinder's sides: fitted to the model
    /// descriptors (noisy, from the ring of views) in each finger's frame, every finger's line
    /// runs along the axis and lies on its side of it, no farther out than the tangent plane
    /// (r from the axis, across the approach: a weighted mean of points on the surface cannot
    /// be) and at most 2 cm inside it (measured: 8 mm for the thumb, 14 mm for the fingers,
    /// whose bases face the object's front, whose edges the paper's weights about the base let
    /// in); and the goals open every fingertip clear of the object.
    #[test]
    fn contact_lines_lie_along_the_cylinders_sides_and_the_goals_clear_it() {
        use prehend_learn::finger_goal::{finger_contact_line, goal_aperture};
        let stored = demonstrated_model();
        let hand = Hand::builtin(HandKind::Barrett).unwrap();
        let table = TabulatedHand(&stored.hand);
        let goal = &stored.model.finger_goal;
        for (seed, azimuth) in [(1u64, 0.3f64), (2, 2.0), (3, 4.4)] {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let centre = Vector3::new(0.0, 0.0, 0.15);
            let approach = Vector3::new(azimuth.cos(), azimuth.sin(), 0.0);
            let palm_position = centre - approach * 0.075;
            // Started to one side, as the trials are: the task frame's Y is across the approach.
            let side = Vector3::new(-approach.y, approach.x, 0.0);
            let start = palm_position - approach * 0.3 + side * START_SIDE_M;
            let frame = TaskFrame::new(start, palm_position, approach).unwrap();
            let palm = Isometry3::from_parts(palm_position.into(), frame.orientation());
            let far = Isometry3::translation(0.0, 0.0, 2.0);
            let scene = Scene::new(hand.clone(), &object(), &far).unwrap();
            let model = model_ecvds(&scene, &centre, &mut rng);
            for f in 0..table.fingers() {
                let (fframe, line) = finger_contact_line(&table, f, &palm, &model, goal).unwrap();
                let y = fframe.rotation * Vector3::y();
                let on_line = fframe * Point3::new(0.0, line.offset, 0.0);
                // The line's point, outward from the axis across the approach.
                let out = (on_line.coords - centre).dot(&y);
                assert!(
                    out > OBJECT_RADIUS_M - 0.02 && out < OBJECT_RADIUS_M + 0.003,
                    "seed {seed} finger {f}: the line is {out} m from the axis"
                );
                assert!(line.angle.abs() < 0.1, "finger {f}: φ = {}", line.angle);
                let a = goal_aperture(&table, f, &palm, &model, goal).unwrap();
                let tip = table.tip(f, &palm, a);
                let off_axis = (tip - centre).xy().norm();
                assert!(
                    off_axis > OBJECT_RADIUS_M + 0.01,
                    "finger {f}: tip {off_axis} m"
                );
            }
        }
    }

    #[test]
    fn a_trial_runs_the_same_twice_and_reports_sane_numbers() {
        let model = demonstrated_model();
        let fields = ReachCondition::Fields;
        let a = run(&spec(3, fields), &model).unwrap();
        let b = run(&spec(3, fields), &model).unwrap();
        assert_eq!(a, b);
        assert!(a.object_ecvds > 10 && a.obstacle_ecvds > 10, "{a:?}");
        assert!(a.clutter_impulse >= 0.0 && a.fingertip_gap_m < 0.2, "{a:?}");
        let bad = ReactiveSpec {
            views: 0,
            ..spec(3, fields)
        };
        assert!(matches!(run(&bad, &model), Err(TrialError::InvalidSpec(_))));
    }

    /// In the ring of clutter the bare primitive's own path meets clutter, and the reaching
    /// field is what keeps the hand off it (tuning seeds 5000–5009, 12 items, measured: no
    /// fields 8 of 10, fields 2, the static wide preshape 10; docs/reactive.md reports other
    /// seeds).
    #[test]
    fn without_fields_the_hand_meets_the_clutter_ring_and_the_fields_keep_it_off() {
        let model = demonstrated_model();
        let hits = |condition| {
            (5000..5010)
                .filter(|seed| {
                    let o = run(
                        &ReactiveSpec {
                            clutter: 12,
                            ..spec(*seed, condition)
                        },
                        &model,
                    )
                    .unwrap();
                    o.clutter_contact != ClutterContact::None
                })
                .count()
        };
        let (bare, fields) = (hits(ReachCondition::NoFields), hits(ReachCondition::Fields));
        assert!(
            bare >= 6 && fields <= 3,
            "no fields {bare}, fields {fields} of 10"
        );
    }
}
