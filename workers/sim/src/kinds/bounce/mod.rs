//! The `bounce` kind's drop: a ball released above a floor in rapier, measured up to the apex
//! of its first rebound. Restitution is rapier's (a velocity-level constraint at the contact),
//! so the rebound is e² times the drop height up to the solver's error, which the kind's
//! test bounds.

use prehend_protocol::kinds::bounce::{DropOutcome, DropSpec};
use rapier3d::prelude::*;

use crate::{Models, Simulate, TrialError};

const DT: f32 = 1.0 / 240.0;
const RADIUS: f32 = 0.05;
/// Twenty simulated seconds: a drop from 5 m falls in about one.
const MAX_STEPS: usize = 4800;

impl Simulate for DropSpec {
    fn simulate(&self, _: &dyn Models) -> Result<DropOutcome, TrialError> {
        if !(self.height.is_finite()
            && self.height >= 0.0
            && (0.0..=1.0).contains(&self.restitution))
        {
            return Err(TrialError::InvalidSpec(format!(
                "a drop from {} m with restitution {}",
                self.height, self.restitution
            )));
        }
        let e = self.restitution as f32;
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = DT;
        world.insert_collider(
            ColliderBuilder::cuboid(2.0, 2.0, 0.1)
                .translation(Vector::new(0.0, 0.0, -0.1))
                .restitution(e)
                .restitution_combine_rule(CoefficientCombineRule::Min),
            None,
        );
        let ball = world.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(0.0, 0.0, self.height as f32 + RADIUS))
                .can_sleep(false),
        );
        world.insert_collider(
            ColliderBuilder::ball(RADIUS)
                .restitution(e)
                .restitution_combine_rule(CoefficientCombineRule::Min),
            Some(ball),
        );

        let mut fall_steps = None;
        let mut apex = f32::NEG_INFINITY;
        for step in 1..=MAX_STEPS {
            world.step();
            let rb = &world.bodies[ball];
            let (z, vz) = (rb.translation().z, rb.linvel().z);
            if !z.is_finite() || !vz.is_finite() {
                return Err(TrialError::Diverged(format!("ball at z = {z}, v = {vz}")));
            }
            match fall_steps {
                // Rising after the floor pushed it back: the first bounce.
                None if vz > 0.0 => fall_steps = Some(step),
                None => {}
                Some(_) if vz > 0.0 => apex = apex.max(z),
                Some(_) => {
                    apex = apex.max(z);
                    let fall_time_s = fall_steps.unwrap_or(step) as f64 * f64::from(DT);
                    let rebound = (f64::from(apex) - f64::from(RADIUS)).max(0.0);
                    return Ok(DropOutcome {
                        height: self.height,
                        rebound,
                        fall_time_s,
                    });
                }
            }
        }
        Err(TrialError::Diverged(format!(
            "no rebound apex within {MAX_STEPS} steps"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::NoModels;

    /// Free fall and restitution, in closed form: the ball reaches the floor after √(2h/g) and
    /// rebounds to e²·h.
    #[test]
    fn a_drop_rebounds_to_e_squared_times_its_height() {
        for (h, e) in [(0.2, 0.6), (1.0, 0.6), (0.5, 0.3), (0.8, 0.9)] {
            let o = DropSpec {
                height: h,
                restitution: e,
            }
            .simulate(&NoModels)
            .unwrap();
            let fall = (2.0 * h / 9.81f64).sqrt();
            assert!(
                (o.fall_time_s - fall).abs() < 0.02,
                "h {h}: fell in {} s, not {fall}",
                o.fall_time_s
            );
            let ratio = o.rebound / h;
            assert!(
                (ratio - e * e).abs() < 0.03,
                "h {h}, e {e}: rebound ratio {ratio}, not {}",
                e * e
            );
        }
    }
}
