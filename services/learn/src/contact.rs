//! Point contacts as sensed by fingertip sensors.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::error::LearnError;

/// A sensed point contact.
///
/// `normal` is a **unit** vector pointing **into** the object (the direction a frictionless
/// fingertip pushes). Any frame may be used, as long as every contact and the `center` passed to
/// the wrench/quality functions share it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Contact {
    pub position: Vector3<f64>,
    pub normal: Vector3<f64>,
}

impl Contact {
    /// A contact with its normal normalised to unit length.
    pub fn new(position: Vector3<f64>, normal: Vector3<f64>) -> Result<Self, LearnError> {
        if !is_finite3(&position) || !is_finite3(&normal) {
            return Err(LearnError::NonFinite("contact position/normal"));
        }
        let len = normal.norm();
        if len < 1e-12 {
            return Err(LearnError::DegenerateNormal(len));
        }
        Ok(Self {
            position,
            normal: normal / len,
        })
    }

    /// True when position and normal are finite.
    pub fn is_finite(&self) -> bool {
        is_finite3(&self.position) && is_finite3(&self.normal)
    }
}

pub(crate) fn is_finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// A deterministic orthonormal tangent basis `(t1, t2)` of the plane orthogonal to `n`, with
/// `t1 × t2 = n̂`.
///
/// Choice: `t1` is `n × e` normalised, where `e` is the coordinate axis least aligned with `n`
/// (ties broken x, then y, then z), so the basis is a pure function of `n` and continuous except
/// where the least-aligned axis switches. Controllers that express contact displacements in
/// tangent coordinates (see [`crate::wrench::epsilon_gradient_tangent`]) use this basis.
pub fn tangent_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let len = n.norm();
    let n = if len > 0.0 { n / len } else { Vector3::z() };
    let a = n.map(f64::abs);
    let e = if a.x <= a.y && a.x <= a.z {
        Vector3::x()
    } else if a.y <= a.z {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let t1 = n.cross(&e).normalize();
    let t2 = n.cross(&t1);
    (t1, t2)
}
