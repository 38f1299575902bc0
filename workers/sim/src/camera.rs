//! A pinhole camera that renders intensity and depth images of a scene by ray casting through
//! rapier's query pipeline, with a sensor noise model.
//!
//! Camera frame: x right, y down, z forward (optical axis), as in computer vision. Depth is the
//! distance along the optical axis (z), metres; pixels that see nothing hold `f32::INFINITY`
//! and the background's intensity. Intensity is Lambertian under a head light or a fixed
//! directional light plus ambient ([`Lighting`]), with a per-body albedo, in [0, 1].
//! [`Occluder`]s (hand-like shapes, [`hand_occluders`]) are seen by the camera only: they
//! are not in the physics.

use nalgebra::{Isometry3, Point3, Rotation3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::parry::query::RayIntersection;
use rapier3d::parry::shape::SharedShape;
use rapier3d::prelude::{QueryFilter, Ray};

use crate::convert::{from_rapier, pose_to_rapier, to_rapier};
use crate::scene::Scene;
use rapier3d::math::Pose;

#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Camera-to-world pose.
    pub pose: Isometry3<f64>,
    pub width: u32,
    pub height: u32,
    /// Focal lengths and principal point, pixels.
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub max_range: f64,
    pub noise: Noise,
    pub lighting: Lighting,
    pub background: Background,
    pub occluders: Vec<Occluder>,
}

/// Ambient light plus one light source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lighting {
    /// The share of the intensity every lit surface gets whatever its normal, in [0, 1].
    pub ambient: f64,
    pub light: Light,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Light {
    /// At the camera: a surface is brightest facing it.
    Head,
    /// From a fixed direction (world; the direction *towards* the light, any length).
    Directional(Vector3<f64>),
}

impl Lighting {
    pub const HEAD: Lighting = Lighting {
        ambient: 0.15,
        light: Light::Head,
    };
}

/// What pixels that see nothing show.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Background {
    Flat(f32),
    /// From `top` in the first row to `bottom` in the last.
    Ramp {
        top: f32,
        bottom: f32,
    },
}

impl Background {
    fn at(&self, row: u32, height: u32) -> f32 {
        match *self {
            Background::Flat(v) => v,
            Background::Ramp { top, bottom } => {
                let u = row as f32 / (height.max(2) - 1) as f32;
                top + (bottom - top) * u
            }
        }
    }
}

/// A shape only the camera sees (world pose).
#[derive(Debug, Clone, PartialEq)]
pub struct Occluder {
    pub pose: Isometry3<f64>,
    pub shape: OccluderShape,
    pub albedo: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OccluderShape {
    /// Along the pose's z.
    Capsule {
        half_height: f64,
        radius: f64,
    },
    Cuboid {
        half_extents: Vector3<f64>,
    },
}

/// An occluder in rapier's terms, made once per image, with a bounding sphere that most rays
/// miss (testing it costs a few multiplications; a capsule's ray test, many).
struct Prepared {
    centre: Vector3<f64>,
    radius_sq: f64,
    pose: Pose,
    shape: SharedShape,
    albedo: f64,
}

impl Prepared {
    fn new(o: &Occluder) -> Self {
        let (radius, shape) = match o.shape {
            OccluderShape::Capsule {
                half_height,
                radius,
            } => (
                half_height + radius,
                SharedShape::capsule_z(half_height as f32, radius as f32),
            ),
            OccluderShape::Cuboid { half_extents } => {
                let h = half_extents.map(|v| v as f32);
                (half_extents.norm(), SharedShape::cuboid(h.x, h.y, h.z))
            }
        };
        Self {
            centre: o.pose.translation.vector,
            radius_sq: radius * radius * 1.0001,
            pose: pose_to_rapier(&o.pose),
            shape,
            albedo: o.albedo,
        }
    }

    /// Whether the ray from `eye` along the unit `dir` passes within the bounding sphere.
    fn may_hit(&self, eye: &Vector3<f64>, dir: &Vector3<f64>) -> bool {
        let c = self.centre - eye;
        let along = c.dot(dir);
        c.norm_squared() - along * along <= self.radius_sq
    }

    fn cast(&self, ray: &Ray, max: f32) -> Option<(RayIntersection, f64)> {
        self.shape
            .cast_ray_and_get_normal(&self.pose, ray, max, true)
            .map(|h| (h, self.albedo))
    }
}

/// A hand-like occluder between `camera` and `target`: a palm (8 × 4 × 1.5 cm) with three
/// fingers (capsules 1 cm thick, 5 cm long) pointing off it, a seeded 50–75% of the way from
/// the camera (in front of objects up to 10 cm across at the distances used here), turned at
/// random about the line of sight and shifted off it by up to 5 cm across, so that it hides a
/// part of the object.
pub fn hand_occluders(
    camera: &Camera,
    target: &Vector3<f64>,
    rng: &mut ChaCha8Rng,
) -> Vec<Occluder> {
    let eye = camera.pose.translation.vector;
    let sight = target - eye;
    let along = rng.random_range(0.5..0.75);
    let roll = rng.random_range(0.0..std::f64::consts::TAU);
    let shift = Vector3::new(
        rng.random_range(-0.05..0.05),
        rng.random_range(-0.05..0.05),
        0.0,
    );
    // A frame facing the camera: z along the line of sight, turned by `roll` about it.
    let facing = camera.pose.rotation * nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, roll);
    let centre = eye + sight * along + camera.pose.rotation * shift;
    let hand = Isometry3::from_parts(centre.into(), facing);
    let skin = 0.7;
    let mut parts = vec![Occluder {
        pose: hand,
        shape: OccluderShape::Cuboid {
            half_extents: Vector3::new(0.04, 0.02, 0.0075),
        },
        albedo: skin,
    }];
    for k in 0..3 {
        // Fingers leave the palm's +y edge, 3 cm apart, bent 17° out of the palm's plane.
        let base = Vector3::new(-0.03 + 0.03 * k as f64, 0.045, 0.0);
        let bend = nalgebra::UnitQuaternion::from_euler_angles(
            -std::f64::consts::FRAC_PI_2 + 0.3,
            0.0,
            0.0,
        );
        parts.push(Occluder {
            pose: hand * Isometry3::from_parts(base.into(), bend),
            shape: OccluderShape::Capsule {
                half_height: 0.02,
                radius: 0.005,
            },
            albedo: skin,
        });
    }
    parts
}

/// Sensor noise: Gaussian depth noise growing with the square of the range (structured-light
/// style, σ = `depth_sigma_1m` · z²), Gaussian intensity noise, and dropout of depth pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    pub depth_sigma_1m: f64,
    pub intensity_sigma: f64,
    pub dropout: f64,
}

impl Noise {
    pub const NONE: Noise = Noise {
        depth_sigma_1m: 0.0,
        intensity_sigma: 0.0,
        dropout: 0.0,
    };
    /// Defaults: 1.5 mm at 1 m, 2 % intensity, 0.5 % dropout.
    pub const DEFAULT: Noise = Noise {
        depth_sigma_1m: 1.5e-3,
        intensity_sigma: 0.02,
        dropout: 0.005,
    };
}

#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    /// Row-major, metres along the optical axis; `INFINITY` where nothing was hit.
    pub depth: Vec<f32>,
    /// Row-major, [0, 1].
    pub intensity: Vec<f32>,
}

impl Image {
    pub fn depth_at(&self, x: u32, y: u32) -> f32 {
        self.depth[(y * self.width + x) as usize]
    }
    pub fn intensity_at(&self, x: u32, y: u32) -> f32 {
        self.intensity[(y * self.width + x) as usize]
    }
}

/// Two independent standard normal draws (Box–Muller, both halves: a pixel's depth and
/// intensity noise share one pair of uniforms).
fn gaussian_pair(rng: &mut ChaCha8Rng) -> (f64, f64) {
    // u1 in (0, 1] so the log is finite.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    let r = (-2.0 * u1.ln()).sqrt();
    let (sin, cos) = (std::f64::consts::TAU * u2).sin_cos();
    (r * cos, r * sin)
}

impl Camera {
    /// A camera at `eye` looking at `target`, with `up` roughly up in the image, vertical field
    /// of view `fov_y` radians.
    pub fn look_at(
        eye: Vector3<f64>,
        target: Vector3<f64>,
        up: Vector3<f64>,
        width: u32,
        height: u32,
        fov_y: f64,
    ) -> Self {
        let z = (target - eye).normalize();
        let mut x = z.cross(&up);
        if x.norm() < 1e-9 {
            x = z.cross(&Vector3::x());
        }
        let x = x.normalize();
        let y = z.cross(&x);
        let rot = Rotation3::from_basis_unchecked(&[x, y, z]);
        let fy = 0.5 * height as f64 / (0.5 * fov_y).tan();
        Self {
            pose: Isometry3::from_parts(eye.into(), rot.into()),
            width,
            height,
            fx: fy,
            fy,
            cx: 0.5 * width as f64,
            cy: 0.5 * height as f64,
            max_range: 3.0,
            noise: Noise::NONE,
            lighting: Lighting::HEAD,
            background: Background::Flat(0.0),
            occluders: Vec::new(),
        }
    }

    /// Renders `scene`. With `rng`, the noise model is applied (seed it from the trial spec).
    pub fn render(&self, scene: &Scene, mut rng: Option<&mut ChaCha8Rng>) -> Image {
        let n = (self.width * self.height) as usize;
        let mut depth = vec![f32::INFINITY; n];
        let mut intensity = vec![0.0f32; n];
        let query = scene
            .world
            .query_pipeline_with_filter(QueryFilter::default().exclude_sensors());
        let eye = self.pose.translation.vector;
        let axis = self.pose.rotation * Vector3::z();
        let toward_light = match self.lighting.light {
            Light::Head => None,
            Light::Directional(d) => Some(d.normalize()),
        };
        let ambient = self.lighting.ambient;
        let occluders: Vec<Prepared> = self.occluders.iter().map(Prepared::new).collect();
        for py in 0..self.height {
            for px in 0..self.width {
                let i = (py * self.width + px) as usize;
                intensity[i] = self.background.at(py, self.height);
                let dir = self.ray_direction(px, py);
                let ray = Ray::new(to_rapier(&eye), to_rapier(&dir));
                let mut nearest = query
                    .cast_ray_and_get_normal(&ray, self.max_range as f32, true)
                    .map(|(handle, hit)| {
                        let albedo = if handle == scene.object_collider {
                            0.85
                        } else if handle == scene.support {
                            0.35
                        } else {
                            0.6
                        };
                        (hit, albedo)
                    });
                for o in occluders.iter().filter(|o| o.may_hit(&eye, &dir)) {
                    let max = nearest.map_or(self.max_range as f32, |(h, _)| h.time_of_impact);
                    if let Some(hit) = o.cast(&ray, max) {
                        nearest = Some(hit);
                    }
                }
                let Some((hit, albedo)) = nearest else {
                    continue;
                };
                let t = hit.time_of_impact as f64;
                let mut z = t * dir.dot(&axis);
                let normal = from_rapier(hit.normal);
                let light = toward_light.unwrap_or(-dir);
                let mut shade = ambient + (1.0 - ambient) * albedo * light.dot(&normal).max(0.0);
                if let Some(r) = rng.as_deref_mut() {
                    if r.random::<f64>() < self.noise.dropout {
                        continue;
                    }
                    let (a, b) = gaussian_pair(r);
                    z += self.noise.depth_sigma_1m * z * z * a;
                    shade += self.noise.intensity_sigma * b;
                }
                depth[i] = z as f32;
                intensity[i] = shade.clamp(0.0, 1.0) as f32;
            }
        }
        Image {
            width: self.width,
            height: self.height,
            depth,
            intensity,
        }
    }

    /// The world direction of the ray through pixel (`px`, `py`)'s centre.
    pub fn ray_direction(&self, px: u32, py: u32) -> Vector3<f64> {
        let dir_cam = Vector3::new(
            (px as f64 + 0.5 - self.cx) / self.fx,
            (py as f64 + 0.5 - self.cy) / self.fy,
            1.0,
        )
        .normalize();
        self.pose.rotation * dir_cam
    }

    /// Projects a world point to pixel coordinates (None behind the camera).
    pub fn project(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        let c = self.pose.inverse() * Point3::from(*p);
        (c.z > 1e-9).then(|| (self.fx * c.x / c.z + self.cx, self.fy * c.y / c.z + self.cy))
    }
}

/// The default view of a grasp scene: from the front-right, above, looking at the object.
pub fn grasp_view(scene: &Scene, width: u32, height: u32) -> Camera {
    let target = scene.object_pose().translation.vector;
    Camera::look_at(
        target + Vector3::new(0.32, -0.26, 0.22),
        target + Vector3::new(0.0, 0.0, 0.02),
        Vector3::z(),
        width,
        height,
        0.75,
    )
}

/// Re-runs a grasp trial (deterministic) and renders its start, first contact and final grasp
/// from [`grasp_view`], noise-free. Returns `(name, image)` pairs; the first-contact image is
/// absent when no finger ever touched.
pub fn grasp_snapshots(
    spec: &prehend_protocol::grasp::GraspSpec,
    width: u32,
    height: u32,
) -> Result<Vec<(&'static str, Image)>, crate::TrialError> {
    let mut s = spec.clone();
    s.physical_test = false;
    let mut run = crate::grasp::run_full(&s)?;
    let cam = grasp_view(&run.scene, width, height);
    let mut out = Vec::new();
    let snaps = run.snapshots.clone();
    let mut shots: Vec<(&'static str, Vec<f64>)> = vec![("start", snaps.start)];
    if let Some(q) = snaps.first_contact {
        shots.push(("first-contact", q));
    }
    shots.push(("final", snaps.final_grasp));
    for (name, q) in shots {
        run.scene.set_joints(&q)?;
        out.push((name, cam.render(&run.scene, None)));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::run_full;
    use prehend_protocol::grasp::{ContactSubset, GraspSpec, ObjectFamily, ObjectPose, ObjectSpec};
    use rand::SeedableRng;

    fn box_scene() -> Scene {
        let mut s = GraspSpec::seed000(1, ObjectFamily::RectPrism, ContactSubset::T1);
        s.object = ObjectSpec {
            family: ObjectFamily::RectPrism,
            params: Some(vec![0.06, 0.06, 0.08]),
            pose: Some(ObjectPose::default()),
            material: None,
        };
        run_full(&s).unwrap().scene
    }

    #[test]
    fn depth_from_above_matches_the_box_top_and_the_support() {
        let scene = box_scene();
        // Looking straight down from 0.6 m, beside the hand's palm (which covers the box top).
        let cam = Camera::look_at(
            Vector3::new(0.0, 0.0, 0.6),
            Vector3::zeros(),
            Vector3::y(),
            64,
            48,
            0.6,
        );
        let img = cam.render(&scene, None);
        // The palm (a 2 cm slab centred 0.145 m up) hides the box top: the centre pixel sees the
        // palm's top face at 0.6 − (0.145 + 0.01).
        let centre = img.depth_at(32, 24) as f64;
        assert!(
            (centre - (0.6 - 0.155)).abs() < 2e-3,
            "centre depth {centre}"
        );
        // A corner ray misses the hand and the box and meets the support (z = 0) obliquely:
        // its axial depth is 0.6 m.
        let corner = img.depth_at(0, 0) as f64;
        assert!((corner - 0.6).abs() < 2e-3, "corner depth {corner}");
        // Something brighter than ambient is lit.
        assert!(img.intensity.iter().any(|v| *v > 0.5));
    }

    #[test]
    fn side_view_sees_the_object_at_its_distance() {
        let scene = box_scene();
        // From the −y side at the object's mid-height: the near face is at y = −0.03.
        let cam = Camera::look_at(
            Vector3::new(0.0, -0.5, 0.04),
            Vector3::new(0.0, 0.0, 0.04),
            Vector3::z(),
            40,
            30,
            0.5,
        );
        let img = cam.render(&scene, None);
        let d = img.depth_at(20, 15) as f64;
        assert!((d - 0.47).abs() < 2e-3, "near face depth {d}");
        // The projection of the face centre lands on the image centre.
        let (u, v) = cam.project(&Vector3::new(0.0, -0.03, 0.04)).unwrap();
        assert!((u - 20.0).abs() < 1e-6 && (v - 15.0).abs() < 1e-6);
    }

    /// Looking straight down at the support beside the box: a light from the side leaves the
    /// support's top at the ambient level exactly, one from above gives it its Lambert value;
    /// a capsule held in the way shows at its own depth; rays into the sky show the background.
    #[test]
    fn lighting_occluders_and_background_are_what_they_say() {
        let scene = box_scene();
        let down = |lighting| {
            let mut cam = Camera::look_at(
                Vector3::new(0.15, 0.15, 0.6),
                Vector3::new(0.15, 0.15, 0.0),
                Vector3::y(),
                16,
                16,
                0.3,
            );
            cam.lighting = lighting;
            cam
        };
        let side = Lighting {
            ambient: 0.2,
            light: Light::Directional(Vector3::new(1.0, 0.0, 0.0)),
        };
        let img = down(side).render(&scene, None);
        assert!(
            (img.intensity_at(8, 8) - 0.2).abs() < 1e-6,
            "{}",
            img.intensity_at(8, 8)
        );
        let above = Lighting {
            ambient: 0.2,
            light: Light::Directional(Vector3::new(0.0, 0.0, 3.0)),
        };
        let img = down(above).render(&scene, None);
        // The support's albedo is 0.35: 0.2 + 0.8 · 0.35.
        assert!(
            (img.intensity_at(8, 8) - 0.48).abs() < 1e-5,
            "{}",
            img.intensity_at(8, 8)
        );
        let mut cam = down(Lighting::HEAD);
        cam.occluders.push(Occluder {
            pose: Isometry3::translation(0.15, 0.15, 0.4),
            shape: OccluderShape::Capsule {
                half_height: 0.05,
                radius: 0.01,
            },
            albedo: 0.7,
        });
        let img = cam.render(&scene, None);
        // The capsule stands on end: its top cap is 0.46 up, 0.14 from the camera, facing it
        // (the pixel's ray is a little off the axis: 0.2 mm deeper).
        assert!(
            (img.depth_at(8, 8) - 0.14).abs() < 1e-3,
            "{}",
            img.depth_at(8, 8)
        );
        assert!((img.intensity_at(8, 8) - (0.15 + 0.85 * 0.7)).abs() < 0.02);
        let mut sky = Camera::look_at(
            Vector3::new(0.0, 0.0, 0.5),
            Vector3::new(0.0, 0.0, 2.0),
            Vector3::y(),
            8,
            8,
            0.5,
        );
        sky.background = Background::Ramp {
            top: 0.2,
            bottom: 0.6,
        };
        let img = sky.render(&scene, None);
        assert!(img.depth.iter().all(|d| d.is_infinite()));
        assert!((img.intensity_at(3, 0) - 0.2).abs() < 1e-6);
        assert!((img.intensity_at(3, 7) - 0.6).abs() < 1e-6);
    }

    /// Hand-like occluders stand between the camera and the object: in every seeded image they
    /// hide part of the object (pixels whose ray meets the object without them), never all of
    /// it, and they only ever add nearer surfaces.
    #[test]
    fn hand_occluders_hide_part_of_the_object() {
        let scene = box_scene();
        let clean = grasp_view(&scene, 48, 36);
        let target = scene.object_pose().translation.vector;
        let base = clean.render(&scene, None);
        // The pixels whose ray meets the object first.
        let query = scene
            .world
            .query_pipeline_with_filter(QueryFilter::default().exclude_sensors());
        let eye = to_rapier(&clean.pose.translation.vector);
        let object: Vec<usize> = (0..clean.height)
            .flat_map(|y| (0..clean.width).map(move |x| (x, y)))
            .filter(|(x, y)| {
                let ray = Ray::new(eye, to_rapier(&clean.ray_direction(*x, *y)));
                query
                    .cast_ray(&ray, clean.max_range as f32, true)
                    .is_some_and(|(h, _)| h == scene.object_collider)
            })
            .map(|(x, y)| (y * clean.width + x) as usize)
            .collect();
        assert!(object.len() > 50, "{} object pixels", object.len());
        for seed in 0..12 {
            let mut cam = clean.clone();
            cam.occluders = hand_occluders(&cam, &target, &mut ChaCha8Rng::seed_from_u64(seed));
            let img = cam.render(&scene, None);
            let hidden = object
                .iter()
                .filter(|i| img.depth[**i] < base.depth[**i] - 0.01)
                .count();
            assert!(
                hidden > 0 && hidden < object.len(),
                "seed {seed}: {hidden} of {} object pixels hidden",
                object.len()
            );
            assert!(img.depth.iter().zip(&base.depth).all(|(a, b)| a <= b));
        }
    }

    #[test]
    fn noise_is_seeded_and_bounded() {
        let scene = box_scene();
        let mut cam = grasp_view(&scene, 32, 24);
        cam.noise = Noise::DEFAULT;
        let clean = cam.render(&scene, None);
        let a = cam.render(&scene, Some(&mut ChaCha8Rng::seed_from_u64(4)));
        let b = cam.render(&scene, Some(&mut ChaCha8Rng::seed_from_u64(4)));
        assert_eq!(a, b);
        let mut diffs = 0;
        for (c, n) in clean.depth.iter().zip(&a.depth) {
            if c.is_finite() && n.is_finite() {
                // 6σ at ≤ 0.6 m range.
                assert!((c - n).abs() < 6.0 * 1.5e-3 * 0.36 + 1e-6);
                if c != n {
                    diffs += 1;
                }
            }
        }
        assert!(diffs > 0, "noise changed nothing");
    }
}
