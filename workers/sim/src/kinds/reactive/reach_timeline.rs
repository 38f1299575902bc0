//! A reactive reach over time, for 3D viewers: what `prehend trial show ... --rrd FILE` turns
//! into a rerun recording (`dashboards/reach_rrd.py`). The format is JSON, documented in
//! docs/reactive.md ("Recordings"), versioned by [`FORMAT`].

use ::nalgebra::Isometry3;
use prehend_learn::fields::Ecvd;
use serde::Serialize;

use crate::convert::pose_from_rapier;
use crate::scene::Scene;

pub const FORMAT: &str = "prehend-reach-timeline/1";

#[derive(Debug, Clone, Serialize)]
pub struct Pose {
    pub position: [f64; 3],
    /// Unit quaternion (i, j, k, w).
    pub rotation: [f64; 4],
}

impl From<&Isometry3<f64>> for Pose {
    fn from(p: &Isometry3<f64>) -> Self {
        let q = p.rotation;
        Self {
            position: p.translation.vector.into(),
            rotation: [q.i, q.j, q.k, q.w],
        }
    }
}

/// A collider's shape, centred on its pose; a cylinder's axis is the pose's local y (rapier's
/// convention).
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "shape", rename_all = "kebab-case")]
pub enum Shape {
    Box { half_extents: [f64; 3] },
    Cylinder { radius: f64, half_height: f64 },
}

#[derive(Debug, Clone, Serialize)]
pub struct Segment {
    pub position: [f64; 3],
    pub direction: [f64; 3],
}

impl From<&Ecvd> for Segment {
    fn from(e: &Ecvd) -> Self {
        Self {
            position: e.position.into(),
            direction: e.direction.into(),
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Contact {
    pub point: [f64; 3],
    /// Normal impulse in this step (N·s).
    pub impulse: f64,
}

/// The planner's set-point at this instant (during the reach only).
#[derive(Debug, Clone, Serialize)]
pub struct SetPoint {
    pub phase: f64,
    pub palm: Pose,
    pub apertures: Vec<f64>,
    /// The reaching field's push on the hand (world, the −u of docs/reactive.md).
    pub reach_push: [f64; 3],
    /// Each finger's opening push (≥ 0).
    pub finger_push: Vec<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Frame {
    pub t: f64,
    /// `reach`, `close` or `lift`.
    pub stage: &'static str,
    pub palm: Pose,
    pub object: Pose,
    pub clutter: Vec<Pose>,
    pub tips: Vec<[f64; 3]>,
    pub joints: Vec<f64>,
    pub contacts: Vec<Contact>,
    pub setpoint: Option<SetPoint>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Timeline {
    pub format: &'static str,
    pub object_shape: Shape,
    pub clutter_shapes: Vec<Shape>,
    pub object_ecvds: Vec<Segment>,
    pub obstacle_ecvds: Vec<Segment>,
    pub frames: Vec<Frame>,
}

/// Simulation steps between recorded frames.
pub const EVERY: usize = 5;

impl Timeline {
    pub fn new(object_shape: Shape, object: &[Ecvd], obstacles: &[Ecvd]) -> Self {
        Self {
            format: FORMAT,
            object_shape,
            clutter_shapes: Vec::new(),
            object_ecvds: object.iter().map(Segment::from).collect(),
            obstacle_ecvds: obstacles.iter().map(Segment::from).collect(),
            frames: Vec::new(),
        }
    }

    /// Records the scene as it is now.
    pub fn record(
        &mut self,
        scene: &Scene,
        t: f64,
        stage: &'static str,
        setpoint: Option<SetPoint>,
    ) {
        let palm = pose_from_rapier(scene.world.bodies[scene.wrist].position());
        let clutter = scene
            .clutter
            .iter()
            .map(|c| Pose::from(&pose_from_rapier(scene.world.colliders[*c].position())))
            .collect();
        self.frames.push(Frame {
            t,
            stage,
            palm: Pose::from(&palm),
            object: Pose::from(&pose_from_rapier(
                scene.world.colliders[scene.object_collider].position(),
            )),
            clutter,
            tips: (0..scene.hand.fingers.len())
                .map(|f| scene.tip_world(f).into())
                .collect(),
            joints: scene.read_joints(),
            contacts: scene
                .clutter_contact_points()
                .into_iter()
                .map(|(p, impulse)| Contact {
                    point: p.into(),
                    impulse,
                })
                .collect(),
            setpoint,
        });
    }
}

/// The shape of a collider of the scene.
pub fn shape(scene: &Scene, collider: rapier3d::prelude::ColliderHandle) -> Shape {
    let shape = scene.world.colliders[collider].shape();
    if let Some(cy) = shape.as_cylinder() {
        Shape::Cylinder {
            radius: cy.radius as f64,
            half_height: cy.half_height as f64,
        }
    } else if let Some(b) = shape.as_cuboid() {
        Shape::Box {
            half_extents: [
                b.half_extents.x as f64,
                b.half_extents.y as f64,
                b.half_extents.z as f64,
            ],
        }
    } else {
        // Not a shape this scene makes; a point keeps the recording whole.
        Shape::Box {
            half_extents: [0.0; 3],
        }
    }
}
