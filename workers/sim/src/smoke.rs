//! The `smoke` trial: drop a seeded random object onto a table and simulate until it rests.
//!
//! It is a real rapier simulation (contacts from the narrow phase), small enough to run hundreds
//! of times in an integration test. The table top is the plane z = 0; gravity is −z.

use prehend_protocol::trial::{SmokeOutcome, SmokeSpec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use crate::TrialError;

const DT: f32 = 1.0 / 120.0;
/// Ten simulated seconds: a tumbling prism settles in two or three.
const MAX_STEPS: usize = 1200;
/// "At rest": below these speeds for `REST_STEPS` consecutive steps.
const REST_LINVEL: f32 = 2e-3;
const REST_ANGVEL: f32 = 2e-2;
const REST_STEPS: usize = 30;

pub fn run(spec: &SmokeSpec) -> Result<SmokeOutcome, TrialError> {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    world.integration_parameters.dt = DT;

    let table = world.insert_collider(
        ColliderBuilder::cuboid(1.0, 1.0, 0.05)
            .translation(Vector::new(0.0, 0.0, -0.05))
            .friction(0.6),
        None,
    );

    let (shape, collider) = random_object(&mut rng)?;
    let height = rng.random_range(0.15..0.40f32);
    let axis = Vector::new(
        rng.random_range(-1.0..1.0f32),
        rng.random_range(-1.0..1.0f32),
        rng.random_range(-1.0..1.0f32),
    );
    let angle = rng.random_range(0.0..std::f32::consts::PI);
    let scaled_axis = if axis.length() > 1e-3 {
        axis.normalize() * angle
    } else {
        Vector::ZERO
    };
    let body = world.insert_body(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
                height,
            ))
            .rotation(scaled_axis)
            // Rapier has no rolling resistance: without damping a cylinder on its side rolls
            // forever on a flat table. This stands in for it.
            .angular_damping(1.0)
            .can_sleep(false),
    );
    let object = world.insert_collider(collider, Some(body));

    let mut still = 0;
    let mut steps = 0;
    let mut settled = false;
    while steps < MAX_STEPS {
        world.step();
        steps += 1;
        let rb = &world.bodies[body];
        let (v, w) = (rb.linvel(), rb.angvel());
        if !v.is_finite() || !w.is_finite() {
            return Err(TrialError::Diverged(format!(
                "object velocity became {v:?} / {w:?}"
            )));
        }
        if v.length() < REST_LINVEL && w.length() < REST_ANGVEL && in_contact(&world, table, object)
        {
            still += 1;
            if still >= REST_STEPS {
                settled = true;
                break;
            }
        } else {
            still = 0;
        }
    }

    let rb = &world.bodies[body];
    let t = rb.translation();
    let q = rb.rotation();
    let contacts = world
        .contact_pair(table, object)
        .map(|pair| {
            pair.manifolds()
                .iter()
                .flat_map(|m| m.points.iter())
                .filter(|p| p.dist <= 1e-3)
                .count()
        })
        .unwrap_or(0);
    let rest_steps = if settled { steps - REST_STEPS } else { steps };
    Ok(SmokeOutcome {
        shape: shape.to_string(),
        rest_position: [t.x as f64, t.y as f64, t.z as f64],
        rest_rotation: [q.x as f64, q.y as f64, q.z as f64, q.w as f64],
        settle_time_s: rest_steps as f64 * DT as f64,
        contacts: contacts as u32,
        settled,
    })
}

fn in_contact(world: &PhysicsWorld, a: ColliderHandle, b: ColliderHandle) -> bool {
    world
        .contact_pair(a, b)
        .is_some_and(|p| p.has_any_active_contact())
}

/// A box, a cylinder or a triangular prism with random dimensions (metres) and density.
fn random_object(rng: &mut ChaCha8Rng) -> Result<(&'static str, Collider), TrialError> {
    let density = rng.random_range(300.0..1200.0f32);
    let friction = rng.random_range(0.4..0.9f32);
    let (name, builder) = match rng.random_range(0..3u8) {
        0 => (
            "box",
            ColliderBuilder::cuboid(
                rng.random_range(0.02..0.08),
                rng.random_range(0.02..0.08),
                rng.random_range(0.02..0.08),
            ),
        ),
        1 => {
            // A 24-sided prism: rapier's round cylinder on its side keeps rolling on a flat table
            // (it gains angular speed from the contact solver), so it never comes to rest.
            let (half_len, r) = (
                rng.random_range(0.02..0.08f32),
                rng.random_range(0.02..0.06f32),
            );
            let pts = polygon_prism(&[r; 24], &[0.0; 24], half_len);
            ("cylinder", hull(&pts)?)
        }
        _ => {
            let half_len = rng.random_range(0.02..0.08f32);
            // An irregular triangle: three vertices at random angles and radii around the axis.
            let radii: Vec<f32> = (0..3).map(|_| rng.random_range(0.025..0.06f32)).collect();
            let jitter: Vec<f32> = (0..3).map(|_| rng.random_range(-0.4..0.4f32)).collect();
            ("prism", hull(&polygon_prism(&radii, &jitter, half_len))?)
        }
    };
    Ok((
        name,
        builder
            .density(density)
            .friction(friction)
            .restitution(0.1)
            .build(),
    ))
}

/// Vertices of a prism along z whose cross-section has vertex k at radius `radii[k]` and angle
/// 2πk/n + `jitter[k]`.
fn polygon_prism(radii: &[f32], jitter: &[f32], half_len: f32) -> Vec<Vector> {
    let n = radii.len();
    let mut pts = Vec::with_capacity(2 * n);
    for k in 0..n {
        let a = k as f32 * 2.0 * std::f32::consts::PI / n as f32 + jitter[k];
        for z in [-half_len, half_len] {
            pts.push(Vector::new(radii[k] * a.cos(), radii[k] * a.sin(), z));
        }
    }
    pts
}

fn hull(pts: &[Vector]) -> Result<ColliderBuilder, TrialError> {
    ColliderBuilder::convex_hull(pts)
        .ok_or_else(|| TrialError::InvalidSpec("degenerate convex hull".into()))
}

impl crate::Simulate for prehend_protocol::trial::SmokeSpec {
    fn simulate(&self, _: &dyn crate::Models) -> Result<Self::Outcome, crate::TrialError> {
        run(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn objects_come_to_rest_on_the_table() {
        let mut shapes = std::collections::BTreeSet::new();
        for seed in 0..12 {
            let out = run(&SmokeSpec { seed }).unwrap();
            shapes.insert(out.shape.clone());
            assert!(out.settled, "seed {seed} did not settle: {out:?}");
            // Resting on the table: centre above the top, below the drop height, and touching.
            assert!(
                out.rest_position[2] > 0.0 && out.rest_position[2] < 0.15,
                "{out:?}"
            );
            assert!(out.contacts >= 1, "{out:?}");
            let q = out.rest_rotation;
            let norm = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
            assert!((norm - 1.0).abs() < 1e-4);
        }
        assert_eq!(
            shapes.len(),
            3,
            "all three shapes appear in 12 seeds: {shapes:?}"
        );
    }

    /// A box dropped flat settles at its half height (closed form) with four corner contacts.
    #[test]
    fn flat_box_rests_at_half_height() {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = DT;
        let table = world.insert_collider(
            ColliderBuilder::cuboid(1.0, 1.0, 0.05).translation(Vector::new(0.0, 0.0, -0.05)),
            None,
        );
        let body =
            world.insert_body(RigidBodyBuilder::dynamic().translation(Vector::new(0.0, 0.0, 0.1)));
        let obj = world.insert_collider(ColliderBuilder::cuboid(0.05, 0.04, 0.03), Some(body));
        for _ in 0..600 {
            world.step();
        }
        let z = world.bodies[body].translation().z;
        assert!((z - 0.03).abs() < 2e-3, "z = {z}");
        let n = world
            .contact_pair(table, obj)
            .unwrap()
            .manifolds()
            .iter()
            .map(|m| m.points.len())
            .sum::<usize>();
        assert_eq!(n, 4);
    }

    #[test]
    fn deterministic() {
        for seed in [3, 99] {
            assert_eq!(
                run(&SmokeSpec { seed }).unwrap(),
                run(&SmokeSpec { seed }).unwrap()
            );
        }
    }
}
