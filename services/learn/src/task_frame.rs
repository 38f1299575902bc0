//! Seed 002's task frame ("Generalisation"): one demonstration serves many approach directions
//! because the reach is learned and run in a frame fixed by the approach, not by the world.
//!
//! X_p points along the approach direction; Y_p is perpendicular to it, in the plane of the
//! start s, the goal g and the approach, pointing from s towards g; Z_p = X_p × Y_p. The origin
//! is the start.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::LearnError;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskFrame {
    pub origin: Vector3<f64>,
    /// Columns X_p, Y_p, Z_p, in world coordinates.
    pub axes: Matrix3<f64>,
}

impl TaskFrame {
    /// The frame of a reach from `start` to `goal` along `approach` (the direction the hand
    /// moves in as it closes on the object). When the goal lies straight along the approach,
    /// the plane is undefined and Y_p is the direction perpendicular to X_p nearest the world's
    /// least-aligned axis (a fixed, documented choice).
    pub fn new(
        start: Vector3<f64>,
        goal: Vector3<f64>,
        approach: Vector3<f64>,
    ) -> Result<Self, LearnError> {
        for (what, v) in [("start", start), ("goal", goal), ("approach", approach)] {
            if !v.iter().all(|c| c.is_finite()) {
                return Err(LearnError::NonFinite(what));
            }
        }
        let length = approach.norm();
        if length < 1e-9 {
            return Err(LearnError::InvalidParameter {
                name: "approach",
                reason: "the approach direction has zero length",
            });
        }
        let x = approach / length;
        let across = |v: Vector3<f64>| v - x * x.dot(&v);
        let to_goal = across(goal - start);
        let y = if to_goal.norm() > 1e-9 {
            to_goal.normalize()
        } else {
            let k = x.iamin();
            across(Vector3::ith(k, 1.0)).normalize()
        };
        let z = x.cross(&y);
        Ok(Self {
            origin: start,
            axes: Matrix3::from_columns(&[x, y, z]),
        })
    }

    /// World point → task coordinates.
    pub fn to_task(&self, p: Vector3<f64>) -> Vector3<f64> {
        self.axes.transpose() * (p - self.origin)
    }

    /// Task coordinates → world point.
    pub fn to_world(&self, q: Vector3<f64>) -> Vector3<f64> {
        self.origin + self.axes * q
    }

    /// A world direction in task coordinates (no translation).
    pub fn direction_to_task(&self, d: Vector3<f64>) -> Vector3<f64> {
        self.axes.transpose() * d
    }

    /// A task-frame direction in world coordinates.
    pub fn direction_to_world(&self, d: Vector3<f64>) -> Vector3<f64> {
        self.axes * d
    }

    /// The rotation from the task frame's axes to the world's: the orientation of the
    /// planner's palm, which faces along the approach throughout a reach.
    pub fn orientation(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(self.axes))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_frame_is_orthonormal_and_right_handed_with_axes_as_the_paper_defines() {
        let s = Vector3::new(0.1, 0.2, 0.3);
        let g = Vector3::new(0.6, -0.1, 0.4);
        let a = Vector3::new(1.0, 0.5, -0.2);
        let f = TaskFrame::new(s, g, a).unwrap();
        let r = f.axes;
        assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        assert!((r.column(0) - a.normalize()).norm() < 1e-12);
        // Y_p lies in the plane of s, g and the approach, on the goal's side.
        let n = a.cross(&(g - s));
        assert!(r.column(1).dot(&n).abs() < 1e-12);
        assert!(r.column(1).dot(&(g - s)) > 0.0);
        let q = Vector3::new(0.3, -0.2, 0.7);
        assert!((f.to_world(f.to_task(q)) - q).norm() < 1e-12);
        assert!(f.to_task(s).norm() < 1e-15);
    }

    #[test]
    fn a_goal_straight_ahead_still_gives_a_frame_and_bad_input_is_an_error() {
        let s = Vector3::zeros();
        let f =
            TaskFrame::new(s, Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.0, 0.0, 2.0)).unwrap();
        assert!((f.axes.transpose() * f.axes - Matrix3::identity()).norm() < 1e-12);
        assert!(TaskFrame::new(s, Vector3::x(), Vector3::zeros()).is_err());
        assert!(TaskFrame::new(s, Vector3::x(), Vector3::new(f64::NAN, 0.0, 1.0)).is_err());
    }
}
