//! A pinhole camera that renders intensity and depth images of a scene by ray casting through
//! rapier's query pipeline, with a sensor noise model.
//!
//! Camera frame: x right, y down, z forward (optical axis), as in computer vision. Depth is the
//! distance along the optical axis (z), metres; pixels that see nothing hold `f32::INFINITY`.
//! Intensity is Lambertian under a head light plus ambient, with a per-body albedo, in [0, 1].

use nalgebra::{Isometry3, Point3, Rotation3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{QueryFilter, Ray};

use crate::convert::{from_rapier, to_rapier};
use crate::scene::Scene;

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

const AMBIENT: f64 = 0.15;

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller; u1 in (0, 1] so the log is finite.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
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
        for py in 0..self.height {
            for px in 0..self.width {
                let dir_cam = Vector3::new(
                    (px as f64 + 0.5 - self.cx) / self.fx,
                    (py as f64 + 0.5 - self.cy) / self.fy,
                    1.0,
                )
                .normalize();
                let dir = self.pose.rotation * dir_cam;
                let ray = Ray::new(to_rapier(&eye), to_rapier(&dir));
                let Some((handle, hit)) =
                    query.cast_ray_and_get_normal(&ray, self.max_range as f32, true)
                else {
                    continue;
                };
                let i = (py * self.width + px) as usize;
                let t = hit.time_of_impact as f64;
                let mut z = t * dir.dot(&axis);
                let normal = from_rapier(hit.normal);
                let albedo = if handle == scene.object_collider {
                    0.85
                } else if handle == scene.support {
                    0.35
                } else {
                    0.6
                };
                let mut shade = AMBIENT + (1.0 - AMBIENT) * albedo * (-dir).dot(&normal).max(0.0);
                if let Some(r) = rng.as_deref_mut() {
                    if r.random::<f64>() < self.noise.dropout {
                        continue;
                    }
                    z += self.noise.depth_sigma_1m * z * z * gaussian(r);
                    shade += self.noise.intensity_sigma * gaussian(r);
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
