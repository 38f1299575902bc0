//! The rapier scene of a grasp trial: a support, an object, and a hand whose palm is a
//! kinematic body (the 6-DoF wrist, controlled in pose) carrying one multibody of fingers with
//! motorised, limited revolute joints. Contacts are read from rapier's narrow phase.
//!
//! Probing places the fingers kinematically through their joints (joint coordinates are set and
//! forward kinematics run) and then refreshes collision detection only, which is cheap; the
//! physical test steps the full dynamics.

use ::nalgebra::{Isometry3, Point3, Vector3};
use rapier3d::prelude::*;

use crate::TrialError;
use crate::convert::{from_rapier, pose_from_rapier, pose_to_rapier, to_rapier};
use crate::hand::Hand;
use crate::object::Object;

pub const HAND_GROUP: Group = Group::GROUP_1;
pub const OBJECT_GROUP: Group = Group::GROUP_2;
pub const SUPPORT_GROUP: Group = Group::GROUP_3;
pub const CLUTTER_GROUP: Group = Group::GROUP_4;

/// Simulation step of the physical test.
pub const DT: f32 = 1.0 / 240.0;
/// Taxel tuning exponent: a taxel answers within about ±40° of its normal.
pub const TAXEL_SHARPNESS: i32 = 4;
/// A narrow-phase point counts as touching within this gap (m).
pub const TOUCH_GAP: f64 = 5e-4;

/// One fingertip contact as sensed from the narrow phase, world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensedContact {
    pub finger: usize,
    pub point: Vector3<f64>,
    /// Unit normal pointing into the object.
    pub normal: Vector3<f64>,
    /// Separation (negative: penetration).
    pub dist: f64,
    /// Normal force of the last dynamics step, N (0 after collision detection only).
    pub force: f64,
}

pub struct Scene {
    pub world: PhysicsWorld,
    pub hand: Hand,
    /// The kinematic wrist: set its next pose to move the hand.
    pub wrist: RigidBodyHandle,
    pub palm: RigidBodyHandle,
    /// Multibody link ids, flattened in the hand's joint order.
    pub link_ids: Vec<usize>,
    /// Rigid bodies of the links, flattened in the hand's joint order.
    pub link_bodies: Vec<RigidBodyHandle>,
    pub root_joint: MultibodyJointHandle,
    pub tips: Vec<ColliderHandle>,
    pub object_body: RigidBodyHandle,
    pub object_collider: ColliderHandle,
    pub support: ColliderHandle,
    /// Clutter colliders added by [`Scene::add_clutter`].
    pub clutter: Vec<ColliderHandle>,
    pub q: Vec<f64>,
}

impl Scene {
    pub fn new(
        hand: Hand,
        object: &Object,
        palm_pose: &Isometry3<f64>,
    ) -> Result<Self, TrialError> {
        Self::with_object_at(hand, object, &object.world_pose(), palm_pose)
    }

    /// A scene with the object's frame at `object_pose` (held there until the physical test
    /// makes it dynamic) rather than resting on the support.
    pub fn with_object_at(
        hand: Hand,
        object: &Object,
        object_pose: &Isometry3<f64>,
        palm_pose: &Isometry3<f64>,
    ) -> Result<Self, TrialError> {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = DT;
        // Hand-scale scene: 0.1 m length unit gives 2 mm contact prediction and 0.5 mm slop.
        world.integration_parameters.length_unit = 0.1;
        world.integration_parameters.num_solver_iterations = 4;

        let support = world.insert_collider(
            ColliderBuilder::cuboid(0.3, 0.3, 0.02)
                .translation(Vector::new(0.0, 0.0, -0.02))
                .friction(0.6)
                .collision_groups(InteractionGroups::new(
                    SUPPORT_GROUP,
                    HAND_GROUP | OBJECT_GROUP | CLUTTER_GROUP,
                    InteractionTestMode::And,
                )),
            None,
        );

        // The object is held fixed while it is probed and made dynamic for the physical test.
        let object_body = world.insert_body(
            RigidBodyBuilder::fixed()
                .pose(pose_to_rapier(object_pose))
                .can_sleep(false),
        );
        let object_collider = world.insert_collider(
            object.collider()?.collision_groups(InteractionGroups::new(
                OBJECT_GROUP,
                HAND_GROUP | SUPPORT_GROUP | CLUTTER_GROUP,
                InteractionTestMode::And,
            )),
            Some(object_body),
        );

        let desc = &hand.desc;
        let he = desc.palm_half_extents;
        // The wrist is a kinematic body controlled in pose (6 DoF). rapier writes a multibody
        // root's pose back every step, so a kinematic *root* cannot be driven; instead the palm
        // is the dynamic root of the finger multibody and a fixed impulse joint ties it to the
        // wrist.
        let wrist = world.insert_body(
            RigidBodyBuilder::kinematic_position_based()
                .pose(pose_to_rapier(palm_pose))
                .can_sleep(false),
        );
        let palm = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(pose_to_rapier(palm_pose))
                .can_sleep(false),
        );
        world
            .impulse_joints
            .insert(wrist, palm, FixedJointBuilder::new(), true);
        let hand_groups = InteractionGroups::new(
            HAND_GROUP,
            OBJECT_GROUP | SUPPORT_GROUP | CLUTTER_GROUP,
            InteractionTestMode::And,
        );
        world.insert_collider(
            ColliderBuilder::cuboid(he[0] as f32, he[1] as f32, he[2] as f32)
                .mass(desc.palm_mass as f32)
                .friction(1.0)
                .collision_groups(hand_groups),
            Some(palm),
        );

        let q = hand.open_joints();
        let mut link_bodies = Vec::new();
        let mut joint_handles = Vec::new();
        let mut tips = Vec::new();
        for (fi, finger) in hand.fingers.iter().enumerate() {
            let poses = hand.link_poses(fi, hand.finger_q(fi, &q));
            let mut parent = palm;
            for (k, j) in finger.joints.iter().enumerate() {
                let world_pose = palm_pose * poses[k];
                let body = world.insert_body(
                    RigidBodyBuilder::dynamic()
                        .pose(pose_to_rapier(&world_pose))
                        .can_sleep(false)
                        .additional_mass_properties(MassProperties::new(
                            Vector::ZERO,
                            j.mass as f32,
                            // Radius of gyration 2 cm: a finger segment of a few centimetres.
                            Vector::splat(j.mass as f32 * 4e-4),
                        )),
                );
                // The link's segment runs from this joint to the next joint (or the tip).
                let end = finger
                    .joints
                    .get(k + 1)
                    .map(|n| n.origin)
                    .unwrap_or(finger.tip);
                if end.norm() > 1e-6 {
                    world.insert_collider(
                        ColliderBuilder::capsule_from_endpoints(
                            Vector::ZERO,
                            to_rapier(&end),
                            desc.link_radius as f32,
                        )
                        .density(0.0)
                        .friction(1.0)
                        .collision_groups(hand_groups),
                        Some(body),
                    );
                }
                if k + 1 == finger.joints.len() {
                    let tip = world.insert_collider(
                        ColliderBuilder::ball(desc.fingertip_radius as f32)
                            .translation(to_rapier(&finger.tip))
                            .density(0.0)
                            .friction(1.0)
                            .collision_groups(hand_groups),
                        Some(body),
                    );
                    tips.push(tip);
                }
                let joint = RevoluteJointBuilder::new(to_rapier(&j.axis))
                    .local_anchor1(to_rapier(&j.origin))
                    .local_anchor2(Vector::ZERO)
                    .limits([j.lo as f32, j.hi as f32])
                    .motor_model(MotorModel::ForceBased)
                    .motor_position(
                        j.clamp(q[finger.offset + k]) as f32,
                        j.stiffness as f32,
                        j.damping as f32,
                    );
                let h = world
                    .multibody_joints
                    .insert(parent, body, joint, true)
                    .ok_or_else(|| TrialError::InvalidSpec("hand is not a tree".into()))?;
                joint_handles.push(h);
                link_bodies.push(body);
                parent = body;
            }
        }
        let mut link_ids = Vec::new();
        for h in &joint_handles {
            let (_, id) = world
                .multibody_joints
                .get(*h)
                .ok_or_else(|| TrialError::Diverged("multibody joint vanished".into()))?;
            link_ids.push(id);
        }
        let root_joint = joint_handles[0];
        let mut scene = Self {
            world,
            hand,
            wrist,
            palm,
            link_ids,
            link_bodies,
            root_joint,
            tips,
            object_body,
            object_collider,
            support,
            clutter: Vec::new(),
            q,
        };
        // One dynamics step registers every body with the island manager; the collision-only
        // updates of probing never do, and a later dynamics step would then find dynamic bodies
        // outside any island.
        let g = scene.world.gravity;
        scene.world.gravity = Vector::ZERO;
        scene.world.step();
        scene.world.gravity = g;
        let q0 = scene.q.clone();
        scene.set_joints(&q0)?;
        Ok(scene)
    }

    pub fn palm_pose(&self) -> Isometry3<f64> {
        pose_from_rapier(self.world.bodies[self.palm].position())
    }

    pub fn object_pose(&self) -> Isometry3<f64> {
        pose_from_rapier(self.world.bodies[self.object_body].position())
    }

    /// Places the fingers at joint angles `q` (clamped to the limits) kinematically, sets the
    /// motor targets there, and refreshes the narrow phase.
    pub fn set_joints(&mut self, q: &[f64]) -> Result<(), TrialError> {
        let mut q = q.to_vec();
        self.hand.clamp_all(&mut q);
        let mb = hand_multibody(&mut self.world.multibody_joints, self.root_joint)?;
        let mut disp = vec![0.0f32; mb.ndofs()];
        for (k, id) in self.link_ids.iter().enumerate() {
            let link = mb
                .link_mut(*id)
                .ok_or_else(|| TrialError::Diverged("hand link vanished".into()))?;
            let current = link.joint.coords()[3];
            disp[link.assembly_id()] = q[k] as f32 - current;
        }
        mb.apply_displacements(&disp);
        mb.generalized_velocity_mut().fill(0.0);
        mb.forward_kinematics(&self.world.bodies, true);
        // `update_rigid_bodies` moves the bodies but does not flag their colliders for the
        // collision pipeline; setting each pose through the public setter does.
        let poses: Vec<(RigidBodyHandle, Pose)> = self
            .link_ids
            .iter()
            .filter_map(|id| {
                mb.link(*id)
                    .map(|l| (l.rigid_body_handle(), *l.local_to_world()))
            })
            .collect();
        for (h, pose) in poses {
            if let Some(rb) = self.world.bodies.get_mut(h) {
                rb.set_position(pose, false);
            }
        }
        self.q = q;
        self.set_motor_targets(&self.q.clone())?;
        self.world.detect_collisions(&(), &());
        Ok(())
    }

    /// Sets the joint position-motor targets, clamped to the limits (see [`Hand::clamp_all`]).
    pub fn set_motor_targets(&mut self, q: &[f64]) -> Result<(), TrialError> {
        let mut q = q.to_vec();
        self.hand.clamp_all(&mut q);
        let mb = hand_multibody(&mut self.world.multibody_joints, self.root_joint)?;
        let mut k = 0;
        for f in &self.hand.fingers {
            for j in &f.joints {
                if let Some(link) = mb.link_mut(self.link_ids[k]) {
                    link.joint.data.set_motor_position(
                        JointAxis::AngX,
                        q[k] as f32,
                        j.stiffness as f32,
                        j.damping as f32,
                    );
                }
                k += 1;
            }
        }
        Ok(())
    }

    /// Joint angles as the encoders read them.
    pub fn read_joints(&self) -> Vec<f64> {
        let Some((mb, _)) = self.world.multibody_joints.get(self.root_joint) else {
            return self.q.clone();
        };
        self.link_ids
            .iter()
            .map(|id| {
                mb.link(*id)
                    .map(|l| l.joint.coords()[3] as f64)
                    .unwrap_or(0.0)
            })
            .collect()
    }

    /// World position of finger `f`'s fingertip centre as rapier has it.
    pub fn tip_world(&self, f: usize) -> Vector3<f64> {
        let c = &self.world.colliders[self.tips[f]];
        from_rapier(c.position().translation)
    }

    /// The fingertip contact of finger `f` with the object, from the narrow phase.
    pub fn sense_tip(&self, f: usize) -> Option<SensedContact> {
        let pair = self
            .world
            .narrow_phase
            .contact_pair(self.tips[f], self.object_collider)?;
        let object_is_1 = pair.collider1 == self.object_collider;
        let co_obj = &self.world.colliders[self.object_collider];
        let obj_pose = pose_from_rapier(co_obj.position());
        let dt = self.world.integration_parameters.dt as f64;
        let mut best: Option<SensedContact> = None;
        for m in pair.manifolds() {
            let n_local = if object_is_1 { m.local_n1 } else { m.local_n2 };
            // Outward normal of the object → inward contact normal.
            let normal = -(obj_pose.rotation * from_rapier(n_local));
            for p in &m.points {
                let dist = p.dist as f64;
                if dist > TOUCH_GAP {
                    continue;
                }
                let local = if object_is_1 { p.local_p1 } else { p.local_p2 };
                let point = (obj_pose * Point3::from(from_rapier(local))).coords;
                let force = p.data.impulse as f64 / dt;
                if best.is_none_or(|b| dist < b.dist) {
                    best = Some(SensedContact {
                        finger: f,
                        point,
                        normal: normal.normalize(),
                        dist,
                        force,
                    });
                }
            }
        }
        best
    }

    /// Re-creates every collider so that the next dynamics step builds all contact pairs
    /// itself. Pairs made by collision-only updates (probing, `set_joints`) are not linked into
    /// rapier's persistent islands, and rapier 0.36's debug check panics on them ("touching pair
    /// not linked in the persistent islands") once the dynamics run. Handles are remapped.
    pub fn rebuild_contacts(&mut self) {
        let handles: Vec<ColliderHandle> = self.world.colliders.iter().map(|(h, _)| h).collect();
        let mut map: Vec<(ColliderHandle, ColliderHandle)> = Vec::with_capacity(handles.len());
        for h in handles {
            let parent = self.world.colliders.get(h).and_then(|c| c.parent());
            if let Some(co) = self.world.remove_collider(h) {
                let new = self.world.insert_collider(co, parent);
                map.push((h, new));
            }
        }
        let remap = |h: ColliderHandle| {
            map.iter()
                .find(|(old, _)| *old == h)
                .map(|(_, new)| *new)
                .unwrap_or(h)
        };
        for t in &mut self.tips {
            *t = remap(*t);
        }
        for c in &mut self.clutter {
            *c = remap(*c);
        }
        self.object_collider = remap(self.object_collider);
        self.support = remap(self.support);
    }

    /// Adds seeded clutter (seed 002): `n` small boxes and cylinders (2–4 cm across, of heights
    /// drawn from `heights`) standing on the support in the annulus from `inner` to `outer`
    /// metres around the object's centre, not overlapping each other (footprint circles),
    /// dynamic. Returns how many were placed (fewer than `n` when the annulus is full after 50
    /// tries per item).
    pub fn add_clutter(
        &mut self,
        rng: &mut rand_chacha::ChaCha8Rng,
        n: usize,
        inner: f64,
        outer: f64,
        heights: std::ops::Range<f64>,
    ) -> usize {
        use rand::Rng;
        let centre = self.object_pose().translation.vector;
        let mut placed: Vec<(f64, f64, f64)> = Vec::new();
        for _ in 0..n {
            for _ in 0..50 {
                let a = rng.random_range(0.0..std::f64::consts::TAU);
                let r = rng.random_range(inner..outer.max(inner + 1e-3));
                let size = rng.random_range(0.02..0.04);
                let height = rng.random_range(heights.clone());
                let (x, y) = (centre.x + r * a.cos(), centre.y + r * a.sin());
                let rad = 0.75 * size;
                if placed
                    .iter()
                    .any(|(px, py, pr)| (px - x).hypot(py - y) < pr + rad + 0.005)
                {
                    continue;
                }
                let cylinder = rng.random_bool(0.5);
                let yaw = rng.random_range(0.0..std::f64::consts::TAU);
                self.insert_clutter_item(x, y, yaw, size, height, cylinder);
                placed.push((x, y, rad));
                break;
            }
        }
        self.register_clutter();
        placed.len()
    }

    /// Registers clutter inserted with [`Scene::insert_clutter_item`] with the island manager (a
    /// collision-only update would not; see `Scene::new`), then puts the fingers back exactly
    /// where they were.
    pub fn register_clutter(&mut self) {
        let g = self.world.gravity;
        self.world.gravity = Vector::ZERO;
        self.world.step();
        self.world.gravity = g;
        let q = self.q.clone();
        if self.set_joints(&q).is_err() {
            tracing::warn!("hand multibody vanished while adding clutter");
        }
    }

    /// One clutter item standing on the support at `(x, y)`: a box (`size` × `size` ×
    /// `height`) or a cylinder (diameter `size`). Call [`Scene::add_clutter`] (or step the
    /// world, or call [`Scene::register_clutter`]) before collision-only updates so the body joins
    /// the island manager.
    pub fn insert_clutter_item(
        &mut self,
        x: f64,
        y: f64,
        yaw: f64,
        size: f64,
        height: f64,
        cylinder: bool,
    ) -> ColliderHandle {
        let body = self.world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(pose_to_rapier(&Isometry3::new(
                    Vector3::new(x, y, 0.5 * height),
                    Vector3::z() * yaw,
                )))
                .can_sleep(false),
        );
        let shape =
            if cylinder {
                ColliderBuilder::cylinder(0.5 * height as f32, 0.5 * size as f32)
                    .rotation(Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0))
            } else {
                ColliderBuilder::cuboid(0.5 * size as f32, 0.5 * size as f32, 0.5 * height as f32)
            };
        let h = self.world.insert_collider(
            shape
                .density(500.0)
                .friction(0.6)
                .collision_groups(InteractionGroups::new(
                    CLUTTER_GROUP,
                    HAND_GROUP | OBJECT_GROUP | SUPPORT_GROUP | CLUTTER_GROUP,
                    InteractionTestMode::And,
                )),
            Some(body),
        );
        self.clutter.push(h);
        h
    }

    /// The contact pairs between the hand and clutter.
    fn hand_clutter_pairs(&self) -> impl Iterator<Item = &ContactPair> + '_ {
        self.clutter.iter().flat_map(move |c| {
            self.world
                .narrow_phase
                .contact_pairs_with(*c)
                .filter(move |p| {
                    let other = if p.collider1 == *c {
                        p.collider2
                    } else {
                        p.collider1
                    };
                    self.world
                        .colliders
                        .get(other)
                        .is_some_and(|co| co.collision_groups().memberships.contains(HAND_GROUP))
                })
        })
    }

    /// Hand colliders touching clutter now (seed 002's clutter-contact metric).
    pub fn clutter_contacts(&self) -> usize {
        self.hand_clutter_pairs()
            .filter(|p| p.has_any_active_contact())
            .count()
    }

    /// The hand–clutter contact points of the last step (world) with their normal impulses
    /// (N·s), for recordings.
    pub fn clutter_contact_points(&self) -> Vec<(Vector3<f64>, f64)> {
        let mut out = Vec::new();
        for pair in self.hand_clutter_pairs() {
            let pose = pose_from_rapier(self.world.colliders[pair.collider1].position());
            for m in pair.manifolds() {
                for p in m.points.iter().filter(|p| p.dist as f64 <= TOUCH_GAP) {
                    let point = (pose * Point3::from(from_rapier(p.local_p1))).coords;
                    out.push((point, p.data.impulse as f64));
                }
            }
        }
        out
    }

    /// The impulse the hand gave clutter in the last step (N·s, summed over contacts).
    pub fn clutter_impulse(&self) -> f64 {
        self.hand_clutter_pairs()
            .map(|p| p.total_impulse_magnitude() as f64)
            .sum()
    }

    /// Taxel responses of finger `f` (one per taxel normal of its fingertip): the contact's
    /// normal force `F` tuned by `max(0, d · n_i)^TAXEL_SHARPNESS`, `d` the direction of the
    /// contact on the fingertip (the object's inward normal in the last link's frame), plus
    /// non-negative rest noise `|N(0, rest_sigma)|` when `rng` is given. Zero force (probing, or
    /// no contact) gives noise only.
    pub fn taxels(
        &self,
        f: usize,
        rest_sigma: f64,
        rng: Option<&mut rand_chacha::ChaCha8Rng>,
    ) -> Vec<f64> {
        let finger = &self.hand.fingers[f];
        let mut out = vec![0.0; finger.taxels.len()];
        if let Some(c) = self.sense_tip(f) {
            let last = self.link_bodies[finger.offset + finger.joints.len() - 1];
            let pose = pose_from_rapier(self.world.bodies[last].position());
            let d = pose.rotation.inverse() * c.normal;
            for (o, n) in out.iter_mut().zip(&finger.taxels) {
                *o = c.force.max(0.0) * d.dot(n).max(0.0).powi(TAXEL_SHARPNESS);
            }
        }
        if let Some(rng) = rng {
            use rand::Rng;
            for o in &mut out {
                let u1: f64 = 1.0 - rng.random::<f64>();
                let u2: f64 = rng.random();
                let g = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                *o += (g * rest_sigma).abs();
            }
        }
        out
    }

    /// Sweeps finger `f`'s fingertip ball from `from` (world) along `dir` up to `max_dist` and
    /// returns the fingertip centre at first touch of the object.
    pub fn sweep_tip(
        &self,
        from: &Vector3<f64>,
        dir: &Vector3<f64>,
        max_dist: f64,
    ) -> Option<Vector3<f64>> {
        let n = dir.norm();
        if n < 1e-12 {
            return None;
        }
        let d = dir / n;
        let ball = Ball::new(self.hand.desc.fingertip_radius as f32);
        let obj = self.object_collider;
        let only_object = move |h: ColliderHandle, _: &Collider| h == obj;
        let filter = QueryFilter::default().predicate(&only_object);
        let pose = Pose::from_translation(to_rapier(from));
        let hit = self.world.cast_shape(
            &pose,
            to_rapier(&d),
            &ball,
            rapier3d::parry::query::ShapeCastOptions {
                max_time_of_impact: max_dist as f32,
                target_distance: 0.0,
                stop_at_penetration: true,
                compute_impact_geometry_on_penetration: true,
            },
            filter,
        );
        if let Some((_, h)) = hit {
            return Some(from + d * h.time_of_impact as f64);
        }
        // parry's ball-vs-cylinder cast occasionally misses a head-on approach; fall back to a
        // ray along the motion and stop the ball where it touches the plane of the hit.
        let only_object = move |h: ColliderHandle, _: &Collider| h == obj;
        let filter = QueryFilter::default().predicate(&only_object);
        let ray = Ray::new(to_rapier(from), to_rapier(&d));
        let (_, ri) = self
            .world
            .cast_ray_and_get_normal(&ray, max_dist as f32, true, filter)?;
        let cos = d.dot(&from_rapier(ri.normal)).abs().max(0.2);
        let t = ri.time_of_impact as f64 - self.hand.desc.fingertip_radius / cos;
        (t > 0.0).then(|| from + d * t)
    }
}

/// The hand's multibody (the tree rooted at `root`).
fn hand_multibody(
    joints: &mut MultibodyJointSet,
    root: MultibodyJointHandle,
) -> Result<&mut Multibody, TrialError> {
    joints
        .get_mut(root)
        .map(|(mb, _)| mb)
        .ok_or_else(|| TrialError::Diverged("hand multibody vanished".into()))
}
