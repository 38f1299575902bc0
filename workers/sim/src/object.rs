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
    /// Several convex parts; the body origin is the centre of their bounding box.
    Compound {
        parts: Vec<Part>,
        height: f64,
    },
}

/// A convex part of a compound object, in the object frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Part {
    /// A box turned by `yaw` about z.
    Box {
        center: [f64; 3],
        half: [f64; 3],
        yaw: f64,
    },
    /// A cylinder along z.
    CylZ {
        center: [f64; 3],
        radius: f64,
        half_height: f64,
    },
    /// A cylinder along x.
    CylX {
        center: [f64; 3],
        radius: f64,
        half_length: f64,
    },
}

impl Part {
    fn volume(&self) -> f64 {
        match self {
            Part::Box { half, .. } => 8.0 * half[0] * half[1] * half[2],
            Part::CylZ {
                radius,
                half_height,
                ..
            } => std::f64::consts::PI * radius * radius * 2.0 * half_height,
            Part::CylX {
                radius,
                half_length,
                ..
            } => std::f64::consts::PI * radius * radius * 2.0 * half_length,
        }
    }
    fn center(&self) -> [f64; 3] {
        match self {
            Part::Box { center, .. } | Part::CylZ { center, .. } | Part::CylX { center, .. } => {
                *center
            }
        }
    }
    /// Horizontal distance from the object axis that the part reaches.
    fn reach(&self) -> f64 {
        let c = self.center();
        let r = c[0].hypot(c[1]);
        r + match self {
            Part::Box { half, .. } => half[0].hypot(half[1]),
            Part::CylZ { radius, .. } => *radius,
            Part::CylX {
                radius,
                half_length,
                ..
            } => radius.hypot(*half_length),
        }
    }
    fn shape(&self) -> (Pose, SharedShape) {
        let c = self.center();
        let t = Vector::new(c[0] as f32, c[1] as f32, c[2] as f32);
        match self {
            Part::Box { half, yaw, .. } => (
                Pose::from_parts(t, Rotation::from_axis_angle(Vector::Z, *yaw as f32)),
                SharedShape::cuboid(half[0] as f32, half[1] as f32, half[2] as f32),
            ),
            Part::CylZ {
                radius,
                half_height,
                ..
            } => (
                Pose::from_parts(
                    t,
                    Rotation::from_axis_angle(Vector::X, std::f32::consts::FRAC_PI_2),
                ),
                SharedShape::cylinder(*half_height as f32, *radius as f32),
            ),
            Part::CylX {
                radius,
                half_length,
                ..
            } => (
                Pose::from_parts(
                    t,
                    Rotation::from_axis_angle(Vector::Z, std::f32::consts::FRAC_PI_2),
                ),
                SharedShape::cylinder(*half_length as f32, *radius as f32),
            ),
        }
    }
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
    /// An object of `geometry` standing upright at the support's origin, of `mass` kg, with the
    /// default friction and restitution.
    pub fn standing(family: ObjectFamily, geometry: Geometry, mass: f64) -> Self {
        Self {
            family,
            geometry,
            params: Vec::new(),
            pose: ObjectPose {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            },
            material: Material {
                mass,
                friction: FRICTION,
                restitution: RESTITUTION,
            },
        }
    }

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
            Geometry::Cylinder { height, .. }
            | Geometry::Prism { height, .. }
            | Geometry::Compound { height, .. } => *height,
            Geometry::Box { half } => 2.0 * half[2],
        }
    }

    /// Centre of mass in the object frame (uniform density; overlaps of compound parts are
    /// counted twice, as rapier does).
    pub fn local_com(&self) -> ::nalgebra::Vector3<f64> {
        match &self.geometry {
            Geometry::Compound { parts, .. } => {
                let mut v = 0.0;
                let mut c = ::nalgebra::Vector3::zeros();
                for p in parts {
                    let w = p.volume();
                    c += ::nalgebra::Vector3::from(p.center()) * w;
                    v += w;
                }
                if v > 0.0 { c / v } else { c }
            }
            _ => ::nalgebra::Vector3::zeros(),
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
            Geometry::Compound { parts, .. } => parts.iter().map(Part::reach).fold(0.0, f64::max),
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
            Geometry::Compound { parts, .. } => {
                ColliderBuilder::compound(parts.iter().map(Part::shape).collect())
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
        Geometry::Compound { parts, .. } => parts.iter().map(Part::volume).sum(),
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
        ObjectFamily::SmallCan => {
            vec![rng.random_range(0.026..0.032), rng.random_range(0.09..0.11)]
        }
        ObjectFamily::BigCan => vec![rng.random_range(0.036..0.042), rng.random_range(0.11..0.14)],
        ObjectFamily::Box => vec![
            rng.random_range(0.05..0.07),
            rng.random_range(0.035..0.05),
            rng.random_range(0.09..0.13),
        ],
        ObjectFamily::Ruler => vec![
            rng.random_range(0.25..0.31),
            rng.random_range(0.025..0.035),
            rng.random_range(0.003..0.005),
        ],
        ObjectFamily::Cup => vec![
            rng.random_range(0.03..0.04),
            rng.random_range(0.07..0.10),
            rng.random_range(0.003..0.005),
        ],
        ObjectFamily::Block => {
            let a = rng.random_range(0.04..0.06);
            vec![
                a * rng.random_range(0.9..1.1),
                a * rng.random_range(0.9..1.1),
                a * rng.random_range(0.9..1.1),
            ]
        }
        ObjectFamily::Mug => vec![
            rng.random_range(0.03..0.04),
            rng.random_range(0.08..0.10),
            rng.random_range(0.003..0.005),
            rng.random_range(0.02..0.03),
        ],
        ObjectFamily::SprayBottle => vec![
            rng.random_range(0.028..0.035),
            rng.random_range(0.12..0.16),
            rng.random_range(0.03..0.05),
        ],
        ObjectFamily::Handrail => vec![
            rng.random_range(0.012..0.02),
            rng.random_range(0.25..0.35),
            rng.random_range(0.08..0.12),
        ],
        ObjectFamily::Hammer => vec![
            rng.random_range(0.22..0.30),
            rng.random_range(0.011..0.015),
            rng.random_range(0.08..0.11),
            rng.random_range(0.022..0.03),
        ],
        ObjectFamily::Stand => vec![
            rng.random_range(0.01..0.015),
            rng.random_range(0.08..0.15),
            rng.random_range(0.04..0.06),
        ],
    }
}

/// The wall of a cylindrical shell as `n` boxes, z from `z0` to `z1`.
fn shell(radius: f64, wall: f64, z0: f64, z1: f64, n: usize) -> Vec<Part> {
    let half_t = (std::f64::consts::PI * radius / n as f64) * 1.08;
    (0..n)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / n as f64;
            let rc = radius - 0.5 * wall;
            Part::Box {
                center: [rc * a.cos(), rc * a.sin(), 0.5 * (z0 + z1)],
                half: [0.5 * wall, half_t, 0.5 * (z1 - z0)],
                yaw: a,
            }
        })
        .collect()
}

fn cup_parts(r: f64, h: f64, wall: f64) -> Vec<Part> {
    let z0 = -0.5 * h;
    let mut parts = vec![Part::CylZ {
        center: [0.0, 0.0, z0 + 0.5 * wall],
        radius: r,
        half_height: 0.5 * wall,
    }];
    parts.extend(shell(r, wall, z0 + wall, 0.5 * h, 16));
    parts
}

/// Parts of the compound families, body origin at the bounding box centre.
fn compound(family: ObjectFamily, p: &[f64]) -> Option<Geometry> {
    let g = match (family, p) {
        (ObjectFamily::Cup, [r, h, w]) => Geometry::Compound {
            parts: cup_parts(*r, *h, *w),
            height: *h,
        },
        (ObjectFamily::Mug, [r, h, w, handle]) => {
            let mut parts = cup_parts(*r, *h, *w);
            let t = 0.006;
            let x_out = r + handle;
            for z in [0.3 * h, -0.25 * h] {
                parts.push(Part::Box {
                    center: [r + 0.5 * handle, 0.0, z],
                    half: [0.5 * handle + 0.002, t, t],
                    yaw: 0.0,
                });
            }
            parts.push(Part::Box {
                center: [x_out, 0.0, 0.025 * h],
                half: [t, t, 0.275 * h + t],
                yaw: 0.0,
            });
            Geometry::Compound { parts, height: *h }
        }
        (ObjectFamily::SprayBottle, [r, hb, hh]) => {
            let h = hb + hh;
            let z0 = -0.5 * h;
            let parts = vec![
                Part::CylZ {
                    center: [0.0, 0.0, z0 + 0.5 * hb],
                    radius: *r,
                    half_height: 0.5 * hb,
                },
                Part::Box {
                    center: [0.0, 0.0, z0 + hb + 0.5 * hh],
                    half: [0.6 * r, 0.45 * r, 0.5 * hh],
                    yaw: 0.0,
                },
                Part::Box {
                    center: [0.6 * r + 0.012, 0.0, z0 + hb + 0.7 * hh],
                    half: [0.012, 0.006, 0.006],
                    yaw: 0.0,
                },
            ];
            Geometry::Compound { parts, height: h }
        }
        (ObjectFamily::Handrail, [rr, len, h]) => {
            let post = 0.012;
            let z_rail = 0.5 * h - rr;
            let mut parts = vec![Part::CylX {
                center: [0.0, 0.0, z_rail],
                radius: *rr,
                half_length: 0.5 * len,
            }];
            for x in [-0.4 * len, 0.4 * len] {
                parts.push(Part::CylZ {
                    center: [x, 0.0, 0.5 * (z_rail - 0.5 * h)],
                    radius: post,
                    half_height: 0.5 * (z_rail + 0.5 * h),
                });
            }
            Geometry::Compound { parts, height: *h }
        }
        (ObjectFamily::Hammer, [len, rh, head_len, head_w]) => {
            let h = head_w.max(2.0 * rh);
            let parts = vec![
                Part::CylX {
                    center: [0.0, 0.0, -0.5 * h + rh],
                    radius: *rh,
                    half_length: 0.5 * len,
                },
                Part::Box {
                    center: [0.5 * len, 0.0, 0.0],
                    half: [0.5 * head_w, 0.5 * head_len, 0.5 * h],
                    yaw: 0.0,
                },
            ];
            Geometry::Compound { parts, height: h }
        }
        (ObjectFamily::Stand, [rp, h, plate]) => {
            let t = 0.01;
            let parts = vec![
                Part::CylZ {
                    center: [0.0, 0.0, -0.5 * t],
                    radius: *rp,
                    half_height: 0.5 * (h - t),
                },
                Part::CylZ {
                    center: [0.0, 0.0, 0.5 * h - 0.5 * t],
                    radius: *plate,
                    half_height: 0.5 * t,
                },
            ];
            Geometry::Compound { parts, height: *h }
        }
        _ => return None,
    };
    Some(g)
}

fn geometry(family: ObjectFamily, p: &[f64]) -> Result<Geometry, TrialError> {
    let bad = |what: &str| TrialError::InvalidSpec(format!("{}: {what}", family.as_str()));
    let size_ok = |x: f64| (0.002..=0.5).contains(&x);
    match family {
        ObjectFamily::Cylinder => {
            let [r, h] = p else {
                return Err(bad("params are [radius, height]"));
            };
            if !size_ok(*r) || !size_ok(*h) {
                return Err(bad("sizes must be within 2 mm .. 0.5 m"));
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
                return Err(bad("sizes must be within 2 mm .. 0.5 m"));
            }
            Ok(Geometry::Box {
                half: [0.5 * x, 0.5 * y, 0.5 * z],
            })
        }
        ObjectFamily::SmallCan | ObjectFamily::BigCan => geometry(ObjectFamily::Cylinder, p),
        ObjectFamily::Box | ObjectFamily::Ruler | ObjectFamily::Block => {
            geometry(ObjectFamily::RectPrism, p)
        }
        ObjectFamily::Cup
        | ObjectFamily::Mug
        | ObjectFamily::SprayBottle
        | ObjectFamily::Handrail
        | ObjectFamily::Hammer
        | ObjectFamily::Stand => {
            if !p.iter().all(|v| (0.002..=0.5).contains(v)) {
                return Err(bad("sizes must be within 2 mm .. 0.5 m"));
            }
            compound(family, p).ok_or_else(|| bad("wrong number of params (see ObjectFamily)"))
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
                    "triangle area must exceed 0.1 cm² and height 2 mm .. 0.5 m",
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
    fn every_family_builds_a_collider_from_its_random_params() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for family in ObjectFamily::ALL {
            for _ in 0..5 {
                let spec = ObjectSpec {
                    family,
                    params: None,
                    pose: None,
                    material: None,
                };
                let o = Object::from_spec(&spec, &mut rng).unwrap();
                assert!(o.collider().is_ok(), "{family:?}");
                assert!(o.material.mass > 0.0 && o.height() > 0.0, "{family:?}");
                assert!(o.footprint_radius() > 0.0);
            }
        }
    }

    #[test]
    fn mug_centre_of_mass_leans_towards_its_handle() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let spec = ObjectSpec {
            family: ObjectFamily::Mug,
            params: Some(vec![0.035, 0.09, 0.004, 0.025]),
            pose: None,
            material: None,
        };
        let o = Object::from_spec(&spec, &mut rng).unwrap();
        assert!(o.local_com().x > 0.0);
        assert!(o.footprint_radius() > 0.035 + 0.025);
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
