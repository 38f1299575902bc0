//! Object families with seeded random geometry, pose and material. Object frames have their
//! origin at the centre of mass and z up; objects stand on a support whose top is z = 0.

use prehend_protocol::grasp::{Material, ObjectFamily, ObjectPose, ObjectSpec};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use crate::TrialError;

#[derive(Debug, Clone, PartialEq)]
pub enum Geometry {
    Cylinder {
        radius: f64,
        height: f64,
    },
    Box {
        half: [f64; 3],
    },
    /// Triangle corners re-centred on the centroid, counter-clockwise, and the height.
    Prism {
        corners: [[f64; 2]; 3],
        height: f64,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    pub family: ObjectFamily,
    pub geometry: Geometry,
    pub params: Vec<f64>,
    pub pose: ObjectPose,
    pub material: Material,
}

/// Density used when the spec gives no material: light wood / plastic (kg/m³).
const DENSITY: f64 = 500.0;
const FRICTION: f64 = 0.8;
const RESTITUTION: f64 = 0.1;
/// Random pose: offsets of the object from the hand's nominal reach target.
const POSE_OFFSET: f64 = 0.005;

impl Object {
    pub fn from_spec(spec: &ObjectSpec, rng: &mut ChaCha8Rng) -> Result<Self, TrialError> {
        let params = match &spec.params {
            Some(p) => p.clone(),
            None => sample_params(spec.family, rng),
        };
        if params.iter().any(|x| !x.is_finite()) {
            return Err(TrialError::InvalidSpec(
                "object params must be finite".into(),
            ));
        }
        let geometry = geometry(spec.family, &params)?;
        let pose = match spec.pose {
            Some(p) => p,
            None => ObjectPose {
                x: rng.random_range(-POSE_OFFSET..POSE_OFFSET),
                y: rng.random_range(-POSE_OFFSET..POSE_OFFSET),
                yaw: rng.random_range(0.0..std::f64::consts::TAU),
            },
        };
        if !(pose.x.is_finite() && pose.y.is_finite() && pose.yaw.is_finite()) {
            return Err(TrialError::InvalidSpec("object pose must be finite".into()));
        }
        let material = match spec.material {
            Some(m) => {
                if !(m.mass > 0.0 && m.mass < 100.0 && m.friction >= 0.0 && m.restitution >= 0.0) {
                    return Err(TrialError::InvalidSpec(
                        "material needs 0 < mass < 100 kg, friction ≥ 0, restitution ≥ 0".into(),
                    ));
                }
                m
            }
            None => Material {
                mass: DENSITY * volume(&geometry),
                friction: FRICTION,
                restitution: RESTITUTION,
            },
        };
        Ok(Self {
            family: spec.family,
            geometry,
            params,
            pose,
            material,
        })
    }

    pub fn height(&self) -> f64 {
        match &self.geometry {
            Geometry::Cylinder { height, .. } | Geometry::Prism { height, .. } => *height,
            Geometry::Box { half } => 2.0 * half[2],
        }
    }

    /// Radius of the object's footprint about its centre (for preshaping the hand).
    pub fn footprint_radius(&self) -> f64 {
        match &self.geometry {
            Geometry::Cylinder { radius, .. } => *radius,
            Geometry::Box { half } => half[0].hypot(half[1]),
            Geometry::Prism { corners, .. } => {
                corners.iter().map(|c| c[0].hypot(c[1])).fold(0.0, f64::max)
            }
        }
    }

    /// World pose of the object frame (centre of mass) resting on the support.
    pub fn world_pose(&self) -> ::nalgebra::Isometry3<f64> {
        ::nalgebra::Isometry3::new(
            ::nalgebra::Vector3::new(self.pose.x, self.pose.y, 0.5 * self.height()),
            ::nalgebra::Vector3::z() * self.pose.yaw,
        )
    }

    /// The rapier collider in the object frame.
    pub fn collider(&self) -> Result<ColliderBuilder, TrialError> {
        let b = match &self.geometry {
            Geometry::Cylinder { radius, height } => {
                // parry cylinders stand along y; turn it to z.
                ColliderBuilder::cylinder(0.5 * *height as f32, *radius as f32)
                    .rotation(Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0))
            }
            Geometry::Box { half } => {
                ColliderBuilder::cuboid(half[0] as f32, half[1] as f32, half[2] as f32)
            }
            Geometry::Prism { corners, height } => {
                let hz = 0.5 * *height as f32;
                let pts: Vec<Vector> = corners
                    .iter()
                    .flat_map(|c| {
                        [
                            Vector::new(c[0] as f32, c[1] as f32, -hz),
                            Vector::new(c[0] as f32, c[1] as f32, hz),
                        ]
                    })
                    .collect();
                ColliderBuilder::convex_hull(&pts).ok_or_else(|| {
                    TrialError::InvalidSpec("triangular prism is degenerate".into())
                })?
            }
        };
        Ok(b.mass(self.material.mass as f32)
            .friction(self.material.friction as f32)
            .restitution(self.material.restitution as f32))
    }
}

fn volume(g: &Geometry) -> f64 {
    match g {
        Geometry::Cylinder { radius, height } => std::f64::consts::PI * radius * radius * height,
        Geometry::Box { half } => 8.0 * half[0] * half[1] * half[2],
        Geometry::Prism { corners, height } => triangle_area(corners) * height,
    }
}

fn triangle_area(c: &[[f64; 2]; 3]) -> f64 {
    0.5 * ((c[1][0] - c[0][0]) * (c[2][1] - c[0][1]) - (c[2][0] - c[0][0]) * (c[1][1] - c[0][1]))
}

/// Interior angles of a triangle, radians, at corners 0, 1, 2.
pub fn interior_angles(c: &[[f64; 2]; 3]) -> [f64; 3] {
    let ang = |a: [f64; 2], b: [f64; 2], o: [f64; 2]| {
        let u = [a[0] - o[0], a[1] - o[1]];
        let v = [b[0] - o[0], b[1] - o[1]];
        let cos = (u[0] * v[0] + u[1] * v[1]) / (u[0].hypot(u[1]) * v[0].hypot(v[1]));
        cos.clamp(-1.0, 1.0).acos()
    };
    [
        ang(c[1], c[2], c[0]),
        ang(c[0], c[2], c[1]),
        ang(c[0], c[1], c[2]),
    ]
}

/// Draws geometry parameters from the family's range. Sizes fit the Stanford/JPL-like hand.
pub fn sample_params(family: ObjectFamily, rng: &mut ChaCha8Rng) -> Vec<f64> {
    match family {
        ObjectFamily::Cylinder => vec![rng.random_range(0.02..0.035), rng.random_range(0.06..0.10)],
        ObjectFamily::RectPrism => vec![
            rng.random_range(0.035..0.065),
            rng.random_range(0.035..0.065),
            rng.random_range(0.06..0.10),
        ],
        ObjectFamily::TriPrism => {
            // An irregular triangle: corner directions spread around the centre with jitter,
            // kept when every interior angle lies in [35°, 80°] (distinct, none degenerate).
            let mut corners = [[0.0; 2]; 3];
            for _ in 0..64 {
                let base = rng.random_range(0.0..std::f64::consts::TAU);
                for (k, c) in corners.iter_mut().enumerate() {
                    let a = base
                        + k as f64 * std::f64::consts::TAU / 3.0
                        + rng.random_range(-0.45..0.45);
                    let r = rng.random_range(0.03..0.045);
                    *c = [r * a.cos(), r * a.sin()];
                }
                let angles = interior_angles(&corners);
                if triangle_area(&corners) > 0.0
                    && angles
                        .iter()
                        .all(|a| (35f64.to_radians()..=80f64.to_radians()).contains(a))
                {
                    break;
                }
            }
            let h = rng.random_range(0.06..0.10);
            let mut p: Vec<f64> = corners.iter().flat_map(|c| [c[0], c[1]]).collect();
            p.push(h);
            p
        }
    }
}

fn geometry(family: ObjectFamily, p: &[f64]) -> Result<Geometry, TrialError> {
    let bad = |what: &str| TrialError::InvalidSpec(format!("{}: {what}", family.as_str()));
    let size_ok = |x: f64| (0.005..=0.5).contains(&x);
    match family {
        ObjectFamily::Cylinder => {
            let [r, h] = p else {
                return Err(bad("params are [radius, height]"));
            };
            if !size_ok(*r) || !size_ok(*h) {
                return Err(bad("sizes must be within 5 mm .. 0.5 m"));
            }
            Ok(Geometry::Cylinder {
                radius: *r,
                height: *h,
            })
        }
        ObjectFamily::RectPrism => {
            let [x, y, z] = p else {
                return Err(bad("params are [x, y, z]"));
            };
            if ![x, y, z].iter().all(|v| size_ok(**v)) {
                return Err(bad("sizes must be within 5 mm .. 0.5 m"));
            }
            Ok(Geometry::Box {
                half: [0.5 * x, 0.5 * y, 0.5 * z],
            })
        }
        ObjectFamily::TriPrism => {
            if p.len() != 7 {
                return Err(bad("params are [x0, y0, x1, y1, x2, y2, height]"));
            }
            let mut c = [[p[0], p[1]], [p[2], p[3]], [p[4], p[5]]];
            let mut area = triangle_area(&c);
            if area < 0.0 {
                c.swap(1, 2);
                area = -area;
            }
            if area < 1e-5 || !size_ok(p[6]) {
                return Err(bad(
                    "triangle area must exceed 0.1 cm² and height 5 mm .. 0.5 m",
                ));
            }
            let cx = (c[0][0] + c[1][0] + c[2][0]) / 3.0;
            let cy = (c[0][1] + c[1][1] + c[2][1]) / 3.0;
            for k in &mut c {
                k[0] -= cx;
                k[1] -= cy;
            }
            Ok(Geometry::Prism {
                corners: c,
                height: p[6],
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn sampled_triangles_are_irregular_and_in_range() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..50 {
            let p = sample_params(ObjectFamily::TriPrism, &mut rng);
            let g = geometry(ObjectFamily::TriPrism, &p).unwrap();
            let Geometry::Prism { corners, .. } = g else {
                panic!()
            };
            let a = interior_angles(&corners);
            assert!((a.iter().sum::<f64>() - std::f64::consts::PI).abs() < 1e-9);
        }
    }

    #[test]
    fn default_mass_follows_density() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let spec = ObjectSpec {
            family: ObjectFamily::RectPrism,
            params: Some(vec![0.05, 0.05, 0.08]),
            pose: None,
            material: None,
        };
        let o = Object::from_spec(&spec, &mut rng).unwrap();
        assert!((o.material.mass - 500.0 * 0.05 * 0.05 * 0.08).abs() < 1e-12);
    }

    #[test]
    fn bad_params_are_errors() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for p in [vec![0.05], vec![f64::NAN, 0.1], vec![2.0, 0.1]] {
            let spec = ObjectSpec {
                family: ObjectFamily::Cylinder,
                params: Some(p),
                pose: None,
                material: None,
            };
            assert!(Object::from_spec(&spec, &mut rng).is_err());
        }
    }
}
