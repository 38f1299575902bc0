//! Seed 002's reactive reach: the hand's transport and the fingers' preshape, two DMPs on one
//! phase, run in the task frame of a new start, goal and approach, with the ECVD fields pushing
//! the hand away from edges (reaching field, on the task frame's Y) and the fingers open past
//! them (finger field, on each finger's aperture).
//!
//! The fields depend on where the fingertips are, which is the hand's business: a
//! [`HandKinematics`] maps the hand's position and the fingers' apertures to finger frames. The
//! hand keeps one orientation throughout, the palm facing along the approach (the task frame's
//! axes), which is what a floating wrist under a Cartesian controller does in `workers/sim`.

use nalgebra::{Isometry3, Translation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::dmp::{Dmp, RunSpec};
use crate::error::LearnError;
use crate::fields::{Ecvd, FingerField, ReachField, Schedule};
use crate::finger_goal::{ContactGoal, goal_aperture};
use crate::task_frame::TaskFrame;

/// Where a hand's fingers are, given the palm's pose and each finger's aperture (the finger
/// DMP's coordinate: larger is more open).
pub trait HandKinematics {
    fn fingers(&self) -> usize;
    /// Finger `f`'s frame in the world: origin at its base, y along the extended finger, z
    /// normal to the palm.
    fn finger_frame(&self, f: usize, palm: &Isometry3<f64>, aperture: f64) -> Isometry3<f64>;
    /// Finger `f`'s tip in the world.
    fn tip(&self, f: usize, palm: &Isometry3<f64>, aperture: f64) -> Vector3<f64>;
    /// The apertures the fingers can take: (most closed, widest).
    fn aperture_range(&self) -> (f64, f64);
    /// The points of the hand that meet clutter, where the reaching field acts: the palm's
    /// origin, and each finger's base, the middle of its base–tip chord and its tip.
    fn contact_points(&self, palm: &Isometry3<f64>, apertures: &[f64]) -> Vec<Vector3<f64>> {
        let mut points = vec![palm.translation.vector];
        for (f, a) in apertures.iter().enumerate().take(self.fingers()) {
            let base = self.finger_frame(f, palm, *a).translation.vector;
            let tip = self.tip(f, palm, *a);
            points.extend([base, (base + tip) / 2.0, tip]);
        }
        points
    }
}

/// The motor primitives of one demonstrated grasp, and the fields that adapt them: the model
/// the `reactive` kind stores and serves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReachModel {
    /// The hand's position in the demonstration's task frame (3 degrees of freedom).
    pub transport: Dmp,
    /// The fingers' apertures (one degree of freedom each), on the same phase.
    pub preshape: Dmp,
    pub reach_field: ReachField,
    pub finger_field: FingerField,
    pub reach_schedule: Schedule,
    pub finger_schedule: Schedule,
    /// How each finger's preshape goal follows the object's contact plane.
    pub finger_goal: ContactGoal,
}

/// Which fields act (the ablations switch them one by one).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FieldSwitches {
    pub reach: bool,
    pub fingers: bool,
}

/// One reach to plan.
#[derive(Clone, Debug, PartialEq)]
pub struct ReachRequest<'a> {
    pub start: Vector3<f64>,
    pub goal: Vector3<f64>,
    /// The direction the hand moves in as it closes on the object.
    pub approach: Vector3<f64>,
    /// The fingers' apertures at the start, and at the goal: `None` sets each finger's goal
    /// from the object's contact plane ([`crate::finger_goal`]), or the demonstration's goal
    /// for a finger that sees no descriptors.
    pub fingers_start: &'a [f64],
    pub fingers_goal: Option<&'a [f64]>,
    /// Hold the fingers at `fingers_start` throughout (a static preshape): no preshape
    /// primitive and no finger field; the reaching field acts on the hand held so.
    pub static_preshape: bool,
    /// ECV descriptors of obstacles (world coordinates): the reaching field pushes the hand
    /// away from them.
    pub obstacles: &'a [Ecvd],
    /// ECV descriptors of the object to grasp (world coordinates): the finger field opens the
    /// fingers past them. None of either means no fields.
    pub object: &'a [Ecvd],
    pub eta: f64,
    pub switches: FieldSwitches,
    pub dt: f64,
    /// Run time as a multiple of the demonstration's τ (settling takes a little over 1).
    pub duration_taus: f64,
    /// Whether to record the fields' pushes at every set-point (for recordings; it costs as
    /// much again as the fields themselves).
    pub record_pushes: bool,
}

/// A planned reach: set-points over time.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReachPlan {
    pub t: Vec<f64>,
    pub phase: Vec<f64>,
    /// Palm poses (world).
    pub palm: Vec<Isometry3<f64>>,
    /// Finger apertures, one row per step.
    pub apertures: Vec<Vec<f64>>,
    /// The reaching field's coupling term u at each step, in world coordinates (0 when the
    /// field is off); the hand is pushed along −u. Empty unless the request records pushes.
    pub reach_push: Vec<[f64; 3]>,
    /// Each finger's coupling term at each step (≤ 0: it opens the finger). Empty unless the
    /// request records pushes.
    pub finger_push: Vec<Vec<f64>>,
    /// Whether any field acted (false with no descriptors for the fields switched on).
    pub fields_active: bool,
    /// Each finger's preshape goal, and whether its contact plane set it (false: given, or
    /// the demonstration's).
    pub finger_goals: Vec<f64>,
    pub contact_goals: Vec<bool>,
}

impl ReachModel {
    pub fn check(&self) -> Result<(), LearnError> {
        if self.transport.dims() != 3 {
            return Err(LearnError::Dimension {
                what: "transport degrees of freedom",
                expected: 3,
                got: self.transport.dims(),
            });
        }
        let n_basis = self.transport.basis.centers.len();
        if self.preshape.dims() == 0
            || self.reach_schedule.weights.len() != n_basis
            || self.finger_schedule.weights.len() != n_basis
        {
            return Err(LearnError::InvalidParameter {
                name: "reach model",
                reason: "no fingers, or schedules not on the DMPs' basis",
            });
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        for dmp in [&self.transport, &self.preshape] {
            let d = dmp.dims();
            if dmp.demo_start.len() != d
                || dmp.demo_goal.len() != d
                || dmp
                    .weights
                    .iter()
                    .any(|w| w.len() != dmp.basis.centers.len())
                || dmp.basis.widths.len() != dmp.basis.centers.len()
            {
                return Err(LearnError::InvalidParameter {
                    name: "reach model",
                    reason: "a DMP's demonstration, weights and basis disagree in length",
                });
            }
            if !(positive(dmp.tau)
                && dmp.weights.iter().all(|w| finite(w))
                && finite(&dmp.demo_start)
                && finite(&dmp.demo_goal)
                && finite(&dmp.basis.centers)
                && dmp.basis.widths.iter().all(|w| positive(*w)))
            {
                return Err(LearnError::InvalidParameter {
                    name: "reach model",
                    reason: "a DMP's τ, weights, basis or demonstration is not finite (or τ ≤ 0)",
                });
            }
        }
        self.finger_goal.check()?;
        let (r, f) = (&self.reach_field, &self.finger_field);
        if !(positive(r.sigma_d)
            && positive(f.sigma_c)
            && r.rho.is_finite()
            && r.rho >= 0.0
            && f.rho.is_finite()
            && f.rho >= 0.0
            && r.widths.iter().chain(f.widths.iter()).all(|w| positive(*w)))
        {
            return Err(LearnError::InvalidParameter {
                name: "fields",
                reason: "scales must be finite and ≥ 0, lengths finite and > 0",
            });
        }
        if (self.transport.tau - self.preshape.tau).abs() > 1e-12
            || self.transport.params != self.preshape.params
        {
            return Err(LearnError::InvalidParameter {
                name: "preshape",
                reason: "the transport and preshape DMPs must share one phase (same τ and α_x)",
            });
        }
        Ok(())
    }

    /// Plans a reach; the hand's palm faces along the approach throughout.
    pub fn plan(
        &self,
        hand: &dyn HandKinematics,
        req: &ReachRequest,
    ) -> Result<ReachPlan, LearnError> {
        self.check()?;
        let n = self.preshape.dims();
        if hand.fingers() != n {
            return Err(LearnError::Dimension {
                what: "fingers",
                expected: n,
                got: hand.fingers(),
            });
        }
        if req.fingers_start.len() != n {
            return Err(LearnError::Dimension {
                what: "fingers' start apertures",
                expected: n,
                got: req.fingers_start.len(),
            });
        }
        let frame = TaskFrame::new(req.start, req.goal, req.approach)?;
        let orientation = frame.orientation();
        let palm_at = |q: &Vector3<f64>| {
            Isometry3::from_parts(Translation3::from(frame.to_world(*q)), orientation)
        };
        if !(req.duration_taus.is_finite() && req.duration_taus > 0.0 && req.duration_taus < 100.0)
        {
            return Err(LearnError::InvalidParameter {
                name: "duration_taus",
                reason: "must be in (0, 100)",
            });
        }
        for e in req.obstacles.iter().chain(req.object) {
            if !(e
                .position
                .iter()
                .chain(e.direction.iter())
                .all(|v| v.is_finite()))
            {
                return Err(LearnError::NonFinite("ECV descriptor"));
            }
            if e.direction.norm() < 1e-9 {
                return Err(LearnError::InvalidParameter {
                    name: "ECV descriptor",
                    reason: "an edge direction of zero length",
                });
            }
        }
        // Unit directions, whatever the caller sent: the fields' offsets assume them.
        let unit = |e: &Ecvd| Ecvd {
            position: e.position,
            direction: e.direction.normalize(),
        };
        let object: Vec<Ecvd> = req.object.iter().map(unit).collect();
        let reach_on = req.switches.reach && !req.obstacles.is_empty();
        let fingers_on = req.switches.fingers && !req.object.is_empty();
        let task_obstacles: Vec<Ecvd> = req
            .obstacles
            .iter()
            .map(|e| Ecvd {
                position: frame.to_task(e.position),
                direction: frame.direction_to_task(e.direction).normalize(),
            })
            .collect();
        let start_q = frame.to_task(req.start);
        let goal_q = frame.to_task(req.goal);
        let duration = req.duration_taus * self.transport.tau;
        let run = |start, goal| RunSpec {
            start,
            goal,
            eta: req.eta,
            dt: req.dt,
            duration,
        };
        let (s, g) = (start_q.as_slice().to_vec(), goal_q.as_slice().to_vec());
        let (finger_goals, contact_goals) = match req.fingers_goal {
            Some(given) => (given.to_vec(), vec![false; n]),
            None => {
                let palm = palm_at(&goal_q);
                (0..n)
                    .map(
                        |f| match goal_aperture(hand, f, &palm, &object, &self.finger_goal) {
                            Some(a) => (a, true),
                            None => (self.preshape.demo_goal[f], false),
                        },
                    )
                    .unzip()
            }
        };
        // The fingers' free preshape (or the static one): where the hand's points are while
        // the reaching field acts. The finger field acts later, in the last 30%, and only
        // opens the fingers, so the transport does not wait for it.
        let free_apertures = match req.static_preshape {
            true => Vec::new(),
            false => {
                self.preshape
                    .rollout_free(&run(req.fingers_start, &finger_goals))?
                    .y
            }
        };
        let apertures_at = |k: usize| -> &[f64] {
            match req.static_preshape {
                true => req.fingers_start,
                false => &free_apertures[k.min(free_apertures.len() - 1)],
            }
        };
        let step_of = |t: f64| (t / req.dt).round() as usize;
        let task_push = |q: &[f64], k: usize, x: f64| -> Vector3<f64> {
            let palm = Isometry3::translation(q[0], q[1], q[2]);
            let points = hand.contact_points(&palm, apertures_at(k));
            self.reach_push(&points, x, &task_obstacles)
        };
        // The transport first: its field depends on where the hand's points are.
        let transport = self
            .transport
            .rollout(&run(&s[..], &g[..]), &mut |t, x, y, _| {
                if !reach_on {
                    return vec![0.0; 3];
                }
                let u = task_push(y, step_of(t), x);
                vec![u.x, u.y, u.z]
            })?;
        // Then the fingers, each pushed open by the edges near its tip, on the same clock.
        let step_of = |t: f64| step_of(t).min(transport.y.len() - 1);
        let palm_of = |k: usize| {
            let q = &transport.y[k];
            palm_at(&Vector3::new(q[0], q[1], q[2]))
        };
        let apertures = match req.static_preshape {
            true => vec![req.fingers_start.to_vec(); transport.y.len()],
            false => {
                self.preshape
                    .rollout(&run(req.fingers_start, &finger_goals), &mut |t, x, y, _| {
                        if !fingers_on {
                            return vec![0.0; n];
                        }
                        let palm = palm_of(step_of(t));
                        (0..n)
                            .map(|f| self.finger_push(hand, &palm, f, y[f], x, &object))
                            .collect()
                    })?
                    .y
            }
        };
        // The pushes at the set-points, for recordings and clients.
        let (mut reach_push, mut finger_push) = (Vec::new(), Vec::new());
        if req.record_pushes {
            for (k, q) in transport.y.iter().enumerate() {
                let x = transport.x[k];
                let u = if reach_on {
                    task_push(q, k, x)
                } else {
                    Vector3::zeros()
                };
                reach_push.push(frame.direction_to_world(u).into());
                let palm = palm_of(k);
                finger_push.push(
                    (0..n)
                        .map(|f| match fingers_on {
                            true => self.finger_push(hand, &palm, f, apertures[k][f], x, &object),
                            false => 0.0,
                        })
                        .collect(),
                );
            }
        }
        Ok(ReachPlan {
            t: transport.t,
            phase: transport.x,
            palm: (0..transport.y.len()).map(palm_of).collect(),
            apertures,
            reach_push,
            finger_push,
            fields_active: reach_on || fingers_on,
            finger_goals,
            contact_goals,
        })
    }

    /// The reaching field's coupling term on the hand whose points meeting clutter are
    /// `points` (task frame) at phase `x`: the term −τ⁻² u is added to the transformation
    /// system, and a push is −u / s(x).
    fn reach_push(&self, points: &[Vector3<f64>], x: f64, task_obstacles: &[Ecvd]) -> Vector3<f64> {
        let k = self.reach_schedule.strength(&self.transport.basis, x);
        // Outside its window the schedule is a Gaussian tail: skip the sum over every point
        // and descriptor where it could not move the hand by a nanometre.
        if k < 1e-9 {
            return Vector3::zeros();
        }
        -k * self.reach_field.hand_push(points, task_obstacles)
    }

    /// The finger field's coupling term of finger `f` at `aperture` (the object's descriptors
    /// in world coordinates, seen from the finger's frame).
    fn finger_push(
        &self,
        hand: &dyn HandKinematics,
        palm: &Isometry3<f64>,
        f: usize,
        aperture: f64,
        x: f64,
        object: &[Ecvd],
    ) -> f64 {
        let k = self.finger_schedule.strength(&self.transport.basis, x);
        let to_finger = hand.finger_frame(f, palm, aperture).inverse();
        let local: Vec<Ecvd> = object.iter().map(|e| e.transformed(&to_finger)).collect();
        let tip = to_finger.transform_point(&hand.tip(f, palm, aperture).into());
        -k * self.finger_field.push(&tip.coords, &local)
    }
}

/// A synthetic, human-like demonstration (seed 002's VICON recording, rebuilt): 1 s at
/// `rate_hz` in its own task frame. The hand travels 30 cm along the approach with a minimum-jerk
/// profile, drifting 4 cm sideways (the task frame's Y) on the way; each of `fingers` apertures
/// opens from 0.2 rad to a peak of about 1.0 at 71% of the reach (humans open widest at 60–70%
/// of a reach) and narrows to the preshape, 0.75, at contact. Hand and fingers come to
/// rest at the end, as a recorded reach does (a demonstration still accelerating at its end
/// leaves a forcing term that lingers).
pub fn human_like_demonstration(
    fingers: usize,
    rate_hz: u32,
) -> (Vec<f64>, Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let t: Vec<f64> = (0..=rate_hz)
        .map(|k| k as f64 / f64::from(rate_hz))
        .collect();
    let mj = |s: f64| 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
    // s⁶(1 − s)³ peaks at s = 2/3 with value (2/3)⁶ (1/3)³.
    let bump = |s: f64| s.powi(6) * (1.0 - s).powi(3) / ((2.0f64 / 3.0).powi(6) / 27.0);
    let hand = t
        .iter()
        .map(|&s| vec![0.30 * mj(s), 0.04 * mj(s), 0.0])
        .collect();
    let apertures = t
        .iter()
        .map(|&s| vec![0.2 + 0.55 * mj(s) + 0.35 * bump(s); fingers])
        .collect();
    (t, hand, apertures)
}

/// The static baseline's aperture: about the widest [`human_like_demonstration`] opens.
pub const DEMO_WIDEST: f64 = 0.98;

impl ReachModel {
    /// Fits the motor primitives to a demonstration (samples `hand[k]`, `apertures[k]` at
    /// `t[k]`), with the fields given and the paper's schedules: reaching strongest in the
    /// first 70% of the motion, fingers in the last 30% (up to 95%, so that the push has faded
    /// when the motion ends).
    pub fn from_demonstration(
        params: crate::dmp::DmpParams,
        t: &[f64],
        hand: &[Vec<f64>],
        apertures: &[Vec<f64>],
        reach_field: ReachField,
        finger_field: FingerField,
        finger_goal: ContactGoal,
    ) -> Result<Self, LearnError> {
        let transport = Dmp::fit(params, t, hand)?;
        let preshape = Dmp::fit(params, t, apertures)?;
        let basis = transport.basis.clone();
        let model = Self {
            transport,
            preshape,
            reach_field,
            finger_field,
            reach_schedule: Schedule::window(&basis, 0.0, 0.7),
            finger_schedule: Schedule::window(&basis, 0.7, 0.95),
            finger_goal,
        };
        model.check()?;
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dmp::DmpParams;
    use crate::test_hand::ToyHand;

    fn model() -> ReachModel {
        let t: Vec<f64> = (0..=200).map(|k| k as f64 / 200.0).collect();
        let mj = |s: f64| 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
        let hand: Vec<Vec<f64>> = t
            .iter()
            .map(|&s| vec![0.3 * mj(s), 0.1 * mj(s), 0.0])
            .collect();
        let fingers: Vec<Vec<f64>> = t
            .iter()
            .map(|&s| {
                // Opens wide on the way and narrows to the preshape; at rest at both ends
                // (a demonstration that ends still accelerating leaves a forcing term that
                // lingers: the last basis function's weight is about f / x(τ)).
                let a = 0.3 + 0.4 * mj(s) + 32.0 * (s * (1.0 - s)).powi(3);
                vec![a, a]
            })
            .collect();
        let p = DmpParams::default();
        let transport = Dmp::fit(p, &t, &hand).unwrap();
        let preshape = Dmp::fit(p, &t, &fingers).unwrap();
        let basis = transport.basis.clone();
        ReachModel {
            transport,
            preshape,
            reach_field: ReachField {
                rho: 2.0,
                sigma_d: 0.03,
                widths: Vector3::new(0.1, 0.1, 0.1),
            },
            finger_field: FingerField {
                rho: 100.0,
                sigma_c: 0.15,
                widths: Vector3::new(0.02, 0.1, 0.1),
            },
            reach_schedule: Schedule::window(&basis, 0.0, 0.7),
            finger_schedule: Schedule::window(&basis, 0.7, 0.95),
            finger_goal: ContactGoal {
                sigma: Vector3::new(0.03, 0.03, 0.1),
                clearance: 0.01,
                narrowest: 0.0,
            },
        }
    }

    const FINGERS_START: [f64; 2] = [0.3, 0.3];
    const FINGERS_GOAL: [f64; 2] = [0.8, 0.8];

    fn request(ecvds: &[Ecvd]) -> ReachRequest<'_> {
        ReachRequest {
            start: Vector3::new(0.0, 0.0, 0.2),
            goal: Vector3::new(0.4, 0.1, 0.2),
            approach: Vector3::new(1.0, 0.0, 0.0),
            fingers_start: &FINGERS_START,
            fingers_goal: Some(&FINGERS_GOAL),
            static_preshape: false,
            // The same edges as obstacles and as the object: the switches pick the field.
            obstacles: ecvds,
            object: ecvds,
            eta: 1.0,
            switches: FieldSwitches {
                reach: true,
                fingers: true,
            },
            dt: 0.002,
            duration_taus: 2.0,
            record_pushes: false,
        }
    }

    fn ends_at_goal(plan: &ReachPlan, req: &ReachRequest) {
        let end = plan.palm.last().unwrap().translation.vector;
        assert!((end - req.goal).norm() < 1e-3, "ends {end:?}");
        for (a, g) in plan
            .apertures
            .last()
            .unwrap()
            .iter()
            .zip(req.fingers_goal.unwrap())
        {
            assert!((a - g).abs() < 1e-3, "aperture ends at {a}, goal {g}");
        }
    }

    /// A vertical edge at (x, y), 10 to 30 cm high.
    fn post(x: f64, y: f64) -> Vec<Ecvd> {
        (0..10)
            .map(|k| Ecvd {
                position: Vector3::new(x, y, 0.1 + 0.02 * k as f64),
                direction: Vector3::z(),
            })
            .collect()
    }

    /// Clutter beside the path's middle, on the far side from the start (task Y), where the
    /// free hand's opened fingertip passes it by 4 mm.
    const POST: (f64, f64) = (0.2, 0.15);

    /// The closest any of the hand's contact points comes to the post (seen from above).
    fn distance_to_post(plan: &ReachPlan) -> f64 {
        let post = nalgebra::Vector2::new(POST.0, POST.1);
        plan.palm
            .iter()
            .zip(&plan.apertures)
            .flat_map(|(palm, a)| ToyHand.contact_points(palm, a))
            .map(|p| (p.xy() - post).norm())
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn without_descriptors_there_are_no_fields_and_the_goal_is_reached() {
        let m = model();
        let req = request(&[]);
        let plan = m.plan(&ToyHand, &req).unwrap();
        assert!(!plan.fields_active);
        ends_at_goal(&plan, &req);
        // The palm faces along the approach throughout.
        let x = req.approach.normalize();
        for p in &plan.palm {
            assert!((p.rotation * Vector3::x() - x).norm() < 1e-9);
        }
        // Both switches off is the same plan.
        let ecvds = post(POST.0, POST.1);
        let off = ReachRequest {
            switches: FieldSwitches {
                reach: false,
                fingers: false,
            },
            ..request(&ecvds)
        };
        let plan_off = m.plan(&ToyHand, &off).unwrap();
        assert!(!plan_off.fields_active);
        assert_eq!(plan_off.palm, plan.palm);
    }

    #[test]
    fn the_reaching_field_steers_the_hand_away_from_an_edge_and_still_reaches_the_goal() {
        let m = model();
        let ecvds = post(POST.0, POST.1);
        let free = m.plan(&ToyHand, &request(&[])).unwrap();
        let req = ReachRequest {
            switches: FieldSwitches {
                reach: true,
                fingers: false,
            },
            ..request(&ecvds)
        };
        let pushed = m.plan(&ToyHand, &req).unwrap();
        assert!(pushed.fields_active);
        ends_at_goal(&pushed, &req);
        let (d0, d1) = (distance_to_post(&free), distance_to_post(&pushed));
        // Measured: the closest hand point 4 mm from it without the field, 5.1 cm with it.
        assert!(d1 > d0 + 0.03, "free {d0} m, with the field {d1} m");
    }

    #[test]
    fn the_finger_field_only_ever_opens_the_fingers() {
        let m = model();
        // Edges where the open fingertips end up (the palm at the goal, tips 7 cm ahead and
        // 11 cm to either side): the object's sides, say.
        let mut rim = post(0.47, 0.21);
        rim.extend(post(0.47, -0.01));
        let free = m.plan(&ToyHand, &request(&[])).unwrap();
        let req = ReachRequest {
            switches: FieldSwitches {
                reach: false,
                fingers: true,
            },
            ..request(&rim)
        };
        let opened = m.plan(&ToyHand, &req).unwrap();
        ends_at_goal(&opened, &req);
        let mut most: f64 = 0.0;
        for (a, b) in opened.apertures.iter().zip(&free.apertures) {
            for f in 0..2 {
                // A non-negative push into a critically damped system never closes it.
                assert!(a[f] >= b[f] - 1e-12, "{} < {}", a[f], b[f]);
                most = most.max(a[f] - b[f]);
            }
        }
        // Measured: up to 0.09 rad wider.
        assert!(
            most > 0.03,
            "the field opened the fingers by at most {most} rad"
        );
        // The transport is untouched by the finger field.
        assert_eq!(opened.palm, free.palm);
    }

    #[test]
    fn bad_requests_are_errors() {
        let m = model();
        let zero = ReachRequest {
            approach: Vector3::zeros(),
            ..request(&[])
        };
        assert!(m.plan(&ToyHand, &zero).is_err());
        let nan = [Ecvd {
            position: Vector3::new(f64::NAN, 0.0, 0.0),
            direction: Vector3::z(),
        }];
        assert!(matches!(
            m.plan(&ToyHand, &request(&nan)),
            Err(LearnError::NonFinite(_))
        ));
        let one = [0.3];
        let short = ReachRequest {
            fingers_start: &one,
            ..request(&[])
        };
        assert!(m.plan(&ToyHand, &short).is_err());
        let goal_nan = ReachRequest {
            goal: Vector3::new(0.0, f64::NAN, 0.0),
            ..request(&[])
        };
        assert!(m.plan(&ToyHand, &goal_nan).is_err());
    }
}
