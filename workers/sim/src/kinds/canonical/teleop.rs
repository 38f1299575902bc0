//! A scripted teleoperator for seed 004's canonical grasps. It explores a handrail or a hammer
//! with the paper's grasp families and records what a teleoperation log holds: the hand's pose
//! in the object's frame (the position of its grasp centre, `GRASP_DEPTH` in front of the
//! palm, and the palm's orientation) and the hand's joint angles, sample by sample. Transition samples,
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
use prehend_learn::kinds::canonical::grasp_centre;

pub use prehend_protocol::kinds::canonical::DemoObject;
use prehend_protocol::kinds::canonical::{TeleopOutcome, TeleopSpec};

/// The geometry and the grasp families of a demonstration object.
pub trait DemoGeometry {
    fn signed_distance(self, p: &Vector3<f64>) -> f64;
    /// The families, with the neighbouring ones `separation` times as far apart as in the
    /// clean script.
    fn families(self, separation: f64) -> Vec<Family>;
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

    fn families(self, separation: f64) -> Vec<Family> {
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
                    Family::watson(
                        "side",
                        along(-0.1, 0.1),
                        roll(-separation * pi / 2.0) * a,
                        power,
                    ),
                ]
            }
            DemoObject::Hammer => {
                let across = yaw(pi / 2.0);
                // Four stations 7 cm apart about x = −6.5 cm in the clean script.
                let mut out: Vec<Family> = [-1.5, -0.5, 0.5, 1.5]
                    .iter()
                    .map(|&k| -0.065 + k * 0.07 * separation)
                    .map(|x| Family {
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

/// The session's size, its messiness and the share of transition samples.
#[derive(Debug, Clone, Copy)]
pub struct Script {
    /// Family samples per family on average (the families share 5 × this).
    pub samples_per_family: usize,
    /// Transition samples, as a fraction of the family samples.
    pub transitions: f64,
    pub mess: Messiness,
    /// Joint-angle noise (rad).
    pub joint_noise: f64,
}

impl Script {
    pub fn at(difficulty: f64) -> Self {
        Script {
            samples_per_family: 200,
            transitions: 0.1,
            mess: Messiness::at(difficulty),
            joint_noise: 0.03,
        }
    }
}

/// How far the teleoperator departs from a clean script, as one number d ≥ 0 (the experiment's
/// `difficulty`) and the parameters it sets. d = 0 is the clean script: independent samples,
/// equal families, 4° and 4 mm of jitter, full turns, transitions with the open hand lifted
/// clear. d = 1 is the paper-like point (docs/canonical.md says why); d = 2 is worse than a
/// careful operator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Messiness {
    /// Orientation jitter about the palm's normal (a grip across the handle at a slant), rad,
    /// standard deviation.
    pub orientation_noise: f64,
    /// Orientation jitter about the palm's two in-plane axes (the palm tilting on the object),
    /// rad, standard deviation of each.
    pub tilt_noise: f64,
    /// Position jitter in the palm's plane (the grip off centre), m per axis.
    pub position_noise: f64,
    /// Position jitter along the palm's normal (the palm pressed in or held off), m.
    pub normal_noise: f64,
    /// Standard deviation of a family's log share of the samples (0: equal families).
    pub size_spread: f64,
    /// Mean samples per visit to a family (1: every sample a fresh grasp).
    pub visit_length: f64,
    /// Sample-to-sample correlation of the jitter within a visit.
    pub jitter_correlation: f64,
    /// Per-sample step of the slide along a stretch and of the turn, as a share of its range.
    pub drift: f64,
    /// Share of a girdle family's turn range that its grasps cover (1: the whole range).
    pub turn_coverage: f64,
    /// Scale of the separation between neighbouring families (1: the clean script's): the
    /// hammer's stations' spacing and the rail's side grasp's roll away from overhand.
    pub separation: f64,
    /// Share of the moves between visits that are regrasps in contact (the rest lift the open
    /// hand clear).
    pub contact_regrasps: f64,
    /// How far a lifted move raises the hand, m (uniform in the range).
    pub lift: (f64, f64),
}

impl Messiness {
    /// The setting at difficulty `d` (clamped at 0): each parameter moves linearly from the
    /// clean script (d = 0) through the paper-like point (d = 1).
    pub fn at(d: f64) -> Self {
        let d = if d.is_finite() { d.max(0.0) } else { 0.0 };
        let up_to_one = d.min(1.0);
        Messiness {
            orientation_noise: (4.0 + 6.0 * d).to_radians(),
            tilt_noise: (4.0 + d).to_radians(),
            position_noise: 0.004 + 0.006 * d,
            normal_noise: 0.004 + 0.001 * d,
            size_spread: 0.5 * d,
            visit_length: 1.0 + 39.0 * d,
            jitter_correlation: 0.9 * up_to_one,
            drift: 0.1,
            turn_coverage: (1.0 - 0.4 * d).max(0.2),
            separation: (1.0 - 0.15 * d).max(0.4),
            contact_regrasps: (0.5 * d).min(1.0),
            lift: (
                0.03 * (1.0 - 0.5 * up_to_one),
                0.08 * (1.0 - 0.5 * up_to_one),
            ),
        }
    }
}

/// The recorded demonstrations: one row per sample.
#[derive(Debug, Clone)]
pub struct Demonstrations {
    /// The hand's grasp centre per sample (`GRASP_DEPTH` in front of the palm), object frame.
    pub positions: Vec<Vector3<f64>>,
    /// Palm orientations as unit quaternions (i, j, k, w), sign-normalised to w ≥ 0.
    pub orientations: Vec<Vector4<f64>>,
    /// Joint angles, one row per sample, in the hand's joint order.
    pub joints: DMatrix<f64>,
    /// The family index of each sample; `None` for a transition sample.
    pub labels: Vec<Option<usize>>,
    pub families: Vec<String>,
}

/// Records a seeded exploration of `object` by `hand`, in the order recorded.
pub fn demonstrate(hand: &Hand, object: DemoObject, script: &Script, seed: u64) -> Demonstrations {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mess = &script.mess;
    let families = object.families(mess.separation);
    let arcs: Vec<(f64, f64)> = families
        .iter()
        .map(|f| covered_arc(f, mess.turn_coverage, &mut rng))
        .collect();
    let counts = family_counts(
        families.len(),
        families.len() * script.samples_per_family,
        mess.size_spread,
        &mut rng,
    );
    let visits = plan_visits(&counts, mess.visit_length, &mut rng);
    let family_total: usize = counts.iter().sum();
    let transitions = (script.transitions * family_total as f64).round() as usize;
    let gaps = visits.len().saturating_sub(1).max(1);
    // Each sample: its palm pose, its label, and how far its fingers close (1 grasps, 0 open).
    let mut samples: Vec<(Isometry3<f64>, Option<usize>, f64)> = Vec::new();
    let mut previous: Option<Isometry3<f64>> = None;
    for (v, &(f, length)) in visits.iter().enumerate() {
        let poses = visit_poses(&families[f], arcs[f], length, mess, &mut rng);
        // The move from the last visit's final pose to this visit's first, in `m` samples.
        let m = (v * transitions / gaps).saturating_sub(((v.max(1) - 1) * transitions) / gaps);
        if let Some(from) = previous.filter(|_| v > 0) {
            let contact = rng.random_bool(mess.contact_regrasps.clamp(0.0, 1.0));
            for k in 0..m {
                let t = (k + 1) as f64 / (m + 1) as f64;
                let pose = move_pose(&from, &poses[0], t, contact, mess, &mut rng);
                samples.push((pose, None, if contact { 0.5 } else { 0.0 }));
            }
        }
        previous = poses.last().copied();
        samples.extend(poses.into_iter().map(|p| (p, Some(f), 1.0)));
    }
    let n = samples.len();
    let mut joints = DMatrix::zeros(n, hand.ndofs);
    let (mut positions, mut orientations, mut labels) = (vec![], vec![], vec![]);
    let open = hand.open_joints();
    for (i, (pose, label, closing)) in samples.iter().enumerate() {
        let precision = label.is_some_and(|f| families[f].precision);
        let q = if *closing > 0.0 {
            let closed = close_on(hand, object, pose, precision).0;
            open.iter()
                .zip(&closed)
                .map(|(o, c)| o + closing * (c - o))
                .collect()
        } else {
            open.clone()
        };
        for (j, v) in q.iter().enumerate() {
            joints[(i, j)] = v + standard_normal(&mut rng) * script.joint_noise;
        }
        positions.push(grasp_centre(&pose.translation.vector, &pose.rotation));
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

/// The part of a girdle family's turn range its grasps cover: `coverage` of the whole, placed
/// at random inside it. A Watson family has no turn.
fn covered_arc(fam: &Family, coverage: f64, rng: &mut ChaCha8Rng) -> (f64, f64) {
    let Some((_, range)) = fam.girdle else {
        return (0.0, 0.0);
    };
    let width = 2.0 * range * coverage.clamp(0.0, 1.0);
    let lo = -range + rng.random::<f64>() * (2.0 * range - width);
    (lo, lo + width)
}

/// How many samples each family gets: shares proportional to exp(spread · z), z standard
/// normal, rounded so that they add up to `total`, each at least one.
fn family_counts(families: usize, total: usize, spread: f64, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let weights: Vec<f64> = (0..families)
        .map(|_| (spread * standard_normal(rng)).exp())
        .collect();
    let sum: f64 = weights.iter().sum();
    let spare = total.saturating_sub(families);
    let mut counts: Vec<usize> = weights
        .iter()
        .map(|w| 1 + (w / sum * spare as f64).floor() as usize)
        .collect();
    // Largest remainders first, so that the counts add up.
    let mut order: Vec<usize> = (0..families).collect();
    let remainder = |i: usize| weights[i] / sum * spare as f64 - (counts[i] - 1) as f64;
    order.sort_by(|&a, &b| remainder(b).total_cmp(&remainder(a)));
    let mut missing = total.saturating_sub(counts.iter().sum());
    for &i in order.iter().cycle() {
        if missing == 0 {
            break;
        }
        counts[i] += 1;
        missing -= 1;
    }
    counts
}

/// The order of visits: (family, samples), until every family has its count. The next family
/// is drawn in proportion to what it has left, never the one just visited while another is
/// left; a visit's length is 1 plus an exponential of mean `mean_length − 1`, rounded down.
fn plan_visits(counts: &[usize], mean_length: f64, rng: &mut ChaCha8Rng) -> Vec<(usize, usize)> {
    let mut left = counts.to_vec();
    let mut visits = Vec::new();
    let mut last: Option<usize> = None;
    loop {
        let open: Vec<usize> = (0..left.len())
            .filter(|&f| {
                left[f] > 0 && (Some(f) != last || left.iter().filter(|&&l| l > 0).count() == 1)
            })
            .collect();
        if open.is_empty() {
            return visits;
        }
        let total: usize = open.iter().map(|&f| left[f]).sum();
        let mut pick = rng.random_range(0..total);
        let f = *open
            .iter()
            .find(|&&f| {
                if pick < left[f] {
                    true
                } else {
                    pick -= left[f];
                    false
                }
            })
            .expect("a pick below the total");
        let extra = -(mean_length - 1.0).max(0.0) * (1.0 - rng.random::<f64>()).ln();
        let length = 1 + (extra.floor() as usize).min(left[f] - 1);
        left[f] -= length;
        visits.push((f, length));
        last = Some(f);
    }
}

/// The palm poses of one visit to `fam`: the grasp starts anywhere on its stretch and in its
/// covered arc, then slides and turns by small reflected steps, and the jitter drifts with
/// the given correlation.
fn visit_poses(
    fam: &Family,
    arc: (f64, f64),
    length: usize,
    mess: &Messiness,
    rng: &mut ChaCha8Rng,
) -> Vec<Isometry3<f64>> {
    let (mut slide, mut turn) = (
        rng.random::<f64>(),
        arc.0 + rng.random::<f64>() * (arc.1 - arc.0),
    );
    let rho = mess.jitter_correlation.clamp(0.0, 0.999);
    let fresh = (1.0 - rho * rho).sqrt();
    let normal3 = |rng: &mut ChaCha8Rng| {
        Vector3::new(
            standard_normal(rng),
            standard_normal(rng),
            standard_normal(rng),
        )
    };
    // Jitter in the palm's frame (x, y in its plane, z its normal), as standard deviations.
    let turn_sd = Vector3::new(mess.tilt_noise, mess.tilt_noise, mess.orientation_noise);
    let shift_sd = Vector3::new(mess.position_noise, mess.position_noise, mess.normal_noise);
    let mut tilt = normal3(rng).component_mul(&turn_sd);
    let mut shift = normal3(rng).component_mul(&shift_sd);
    let mut out = Vec::with_capacity(length);
    for k in 0..length {
        if k > 0 {
            slide = reflect(slide + standard_normal(rng) * mess.drift, 0.0, 1.0);
            turn = reflect(
                turn + standard_normal(rng) * mess.drift * (arc.1 - arc.0),
                arc.0,
                arc.1,
            );
            tilt = tilt * rho + normal3(rng).component_mul(&turn_sd) * fresh;
            shift = shift * rho + normal3(rng).component_mul(&shift_sd) * fresh;
        }
        out.push(family_pose(fam, slide, turn, &tilt, &shift));
    }
    out
}

/// `x` folded back into [lo, hi] at the ends.
fn reflect(x: f64, lo: f64, hi: f64) -> f64 {
    let w = hi - lo;
    if w <= 0.0 {
        return lo;
    }
    let t = (x - lo).rem_euclid(2.0 * w);
    lo + if t > w { 2.0 * w - t } else { t }
}

/// A pose on the move between two grasps, a share `t` of the way. A regrasp in contact keeps
/// the palm at least its grasp's distance from the spine (so a move round the rail goes round,
/// not through it), with the fingers half closed; otherwise the hand is lifted clear, open.
fn move_pose(
    from: &Isometry3<f64>,
    to: &Isometry3<f64>,
    t: f64,
    contact: bool,
    mess: &Messiness,
    rng: &mut ChaCha8Rng,
) -> Isometry3<f64> {
    let rotation = from.rotation.slerp(&to.rotation, t);
    let mut position = from.translation.vector.lerp(&to.translation.vector, t);
    let normal = rotation * Vector3::z();
    if contact {
        let radial = Vector3::new(0.0, position.y, position.z);
        let wanted = radius_of(from).min(radius_of(to));
        if radial.norm() < wanted {
            let out = Vector3::new(0.0, normal.y, normal.z);
            let dir = if radial.norm() > 1e-6 {
                radial.normalize()
            } else if out.norm() > 1e-6 {
                out.normalize()
            } else {
                Vector3::z()
            };
            position.y = dir.y * wanted;
            position.z = dir.z * wanted;
        }
    } else {
        let (lo, hi) = mess.lift;
        position += normal * (lo + rng.random::<f64>() * (hi - lo).max(0.0));
    }
    Isometry3::from_parts(Translation3::from(position), rotation)
}

/// A pose's distance from the x axis (the rail's and the handle's spine).
fn radius_of(pose: &Isometry3<f64>) -> f64 {
    pose.translation.vector.yz().norm()
}

/// Runs a teleoperation trial with the jpl3 hand.
pub fn run(spec: &TeleopSpec) -> Result<TeleopOutcome, crate::TrialError> {
    if !(0.0..=3.0).contains(&spec.difficulty)
        || !(10..=10_000).contains(&spec.samples_per_family)
        || !(0.0..=1.0).contains(&spec.transitions)
    {
        return Err(crate::TrialError::InvalidSpec(format!(
            "difficulty {} (0 to 3), {} samples per family (10 to 10,000), transitions {} (0 to 1)",
            spec.difficulty, spec.samples_per_family, spec.transitions
        )));
    }
    let hand = Hand::builtin(prehend_protocol::grasp::HandKind::Jpl3)
        .map_err(|e| crate::TrialError::InvalidSpec(e.to_string()))?;
    let script = Script {
        samples_per_family: spec.samples_per_family as usize,
        transitions: spec.transitions,
        ..Script::at(spec.difficulty)
    };
    Ok(record(demonstrate(&hand, spec.object, &script, spec.seed)))
}

/// The demonstrations as the trial reports them.
pub fn record(d: Demonstrations) -> TeleopOutcome {
    TeleopOutcome {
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
    }
}

/// A palm pose of a family: the point a share `slide` along its stretch, turned by `turn` about
/// its girdle axis if it has one, then turned by the rotation vector `tilt` and shifted by
/// `shift`, both in the palm's own frame.
fn family_pose(
    fam: &Family,
    slide: f64,
    turn: f64,
    tilt: &Vector3<f64>,
    shift: &Vector3<f64>,
) -> Isometry3<f64> {
    let point = fam.stretch.0.lerp(&fam.stretch.1, slide);
    let turn = match fam.girdle {
        Some((axis, _)) => {
            UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), turn)
        }
        None => UnitQuaternion::identity(),
    };
    let palm = turn * fam.rotation;
    let offset = palm * Vector3::z() * fam.standoff;
    Isometry3::from_parts(
        Translation3::from(point + offset + palm * shift),
        palm * UnitQuaternion::from_scaled_axis(*tilt),
    )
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
            ..Script::at(0.0)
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
                let rotation =
                    UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(d.orientations[i]));
                let at = prehend_learn::kinds::canonical::palm_position(&d.positions[i], &rotation);
                let palm = Isometry3::from_parts(Translation3::from(at), rotation);
                let precision = object.families(1.0)[d.labels[i].unwrap()].precision;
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

    /// The difficulty's parameters, as docs/canonical.md lists them.
    #[test]
    fn messiness_follows_the_difficulty() {
        let clean = Messiness::at(0.0);
        assert!((clean.orientation_noise.to_degrees() - 4.0).abs() < 1e-9);
        assert!((clean.position_noise - 0.004).abs() < 1e-12);
        assert_eq!(
            (
                clean.size_spread,
                clean.visit_length,
                clean.jitter_correlation
            ),
            (0.0, 1.0, 0.0)
        );
        assert_eq!(
            (
                clean.turn_coverage,
                clean.separation,
                clean.contact_regrasps
            ),
            (1.0, 1.0, 0.0)
        );
        let paper = Messiness::at(1.0);
        assert!((paper.orientation_noise.to_degrees() - 10.0).abs() < 1e-9);
        assert!((paper.position_noise - 0.010).abs() < 1e-12);
        assert!((paper.visit_length - 40.0).abs() < 1e-12);
        assert!((paper.turn_coverage - 0.6).abs() < 1e-12);
        assert!((paper.separation - 0.85).abs() < 1e-12);
        assert!((paper.contact_regrasps - 0.5).abs() < 1e-12);
        assert_eq!(Messiness::at(-1.0), clean);
        assert_eq!(Messiness::at(f64::NAN), clean);
    }

    /// Mean length of the runs of one family's samples in the record (transitions skipped).
    fn mean_run(labels: &[Option<usize>]) -> f64 {
        let family: Vec<usize> = labels.iter().flatten().copied().collect();
        let runs = family.windows(2).filter(|w| w[0] != w[1]).count() + 1;
        family.len() as f64 / runs as f64
    }

    /// The clean script draws every sample afresh; a messy session visits one family at a time,
    /// its families differ in size, its turns cover part of a girdle, and some moves between
    /// visits stay on the handle with the fingers half closed.
    #[test]
    fn a_messy_session_has_visits_unequal_families_and_regrasps_in_contact() {
        let hand = Hand::builtin(HandKind::Jpl3).unwrap();
        let at = |d: f64| Script {
            samples_per_family: 100,
            ..Script::at(d)
        };
        let clean = demonstrate(&hand, DemoObject::Hammer, &at(0.0), 5);
        let messy = demonstrate(&hand, DemoObject::Hammer, &at(1.0), 5);
        assert!(mean_run(&clean.labels) < 2.0, "{}", mean_run(&clean.labels));
        assert!(
            mean_run(&messy.labels) > 10.0,
            "{}",
            mean_run(&messy.labels)
        );
        let counts = |d: &Demonstrations| -> Vec<usize> {
            (0..5)
                .map(|f| d.labels.iter().filter(|l| **l == Some(f)).count())
                .collect()
        };
        assert_eq!(counts(&clean), [100; 5]);
        let sizes = counts(&messy);
        assert_eq!(sizes.iter().sum::<usize>(), 500);
        assert!(
            sizes.iter().max().unwrap() * 2 > sizes.iter().min().unwrap() * 3,
            "{sizes:?}"
        );
        assert_eq!(messy.labels.iter().filter(|l| l.is_none()).count(), 50);
        // Regrasps in contact: transition samples with the fingers closed part way, their
        // grasp centre near the handle's axis.
        let open = hand.open_joints();
        let in_contact = (0..messy.labels.len())
            .filter(|&i| messy.labels[i].is_none())
            .filter(|&i| {
                let moved: f64 = (0..open.len())
                    .map(|j| (messy.joints[(i, j)] - open[j]).abs())
                    .sum();
                moved > 0.5 && messy.positions[i].yz().norm() < 0.03
            })
            .count();
        assert!(
            in_contact >= 5,
            "{in_contact} transition samples in contact"
        );
        // A station's turns about the handle span part of the ±90°: the palm normal's angle
        // about x.
        let turns: Vec<f64> = (0..messy.labels.len())
            .filter(|&i| messy.labels[i] == Some(1))
            .map(|i| {
                let q = messy.orientations[i];
                let n =
                    UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(q)) * Vector3::z();
                n.y.atan2(n.z).to_degrees()
            })
            .collect();
        let span = turns.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            - turns.iter().copied().fold(f64::INFINITY, f64::min);
        assert!((60.0..150.0).contains(&span), "a span of {span:.0}°");
    }

    #[test]
    fn a_spec_out_of_range_is_refused() {
        let good = TeleopSpec {
            object: DemoObject::Rail,
            samples_per_family: 10,
            transitions: 0.1,
            seed: 1,
            difficulty: 1.0,
        };
        assert!(run(&good).is_ok());
        for bad in [
            TeleopSpec {
                difficulty: f64::NAN,
                ..good.clone()
            },
            TeleopSpec {
                difficulty: 1e300,
                ..good.clone()
            },
            TeleopSpec {
                samples_per_family: 1_000_000,
                ..good.clone()
            },
            TeleopSpec {
                transitions: -1.0,
                ..good.clone()
            },
        ] {
            assert!(
                matches!(run(&bad), Err(crate::TrialError::InvalidSpec(_))),
                "{bad:?}"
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
