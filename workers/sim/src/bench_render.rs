//! `prehend bench render`: rendered images per second on one core, beside rapier's raw ray
//! casts of the same rays through the same scene, measured in the same run (a report; nothing
//! asserts a time).

use std::fmt;

use ::nalgebra::Isometry3;
use prehend_protocol::grasp::{ContactSubset, GraspSpec, ObjectFamily};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{QueryFilter, Ray};

use crate::TrialError;
use crate::bench::{median, thread_cpu_s};
use crate::camera::{Background, Camera, Noise, grasp_view, hand_occluders};
use crate::convert::to_rapier;
use crate::hand::Hand;
use crate::object::Object;

#[derive(Debug, Clone, PartialEq)]
pub struct RenderReport {
    pub size: u32,
    pub images: usize,
    pub repeats: usize,
    /// Median over repeats: full images (intensity and depth, shading, noise, a hand-like
    /// occluder) per CPU second of this thread.
    pub images_per_s: f64,
    /// The same, counting only rapier's nearest-hit ray casts of the same rays (no normals,
    /// shading, noise or occluders): the floor a ray-cast renderer stands on.
    pub raw_images_per_s: f64,
    /// Pixels of the benchmark's image that see a surface (object, support or occluder).
    pub surface_pixels: usize,
}

impl fmt::Display for RenderReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "render {s}x{s}, {} images x {} repeats, one core (medians)",
            self.images,
            self.repeats,
            s = self.size
        )?;
        writeln!(
            f,
            "  rendered (intensity + depth, noise, occluder): {:8.1} images/s",
            self.images_per_s
        )?;
        writeln!(
            f,
            "  raw rapier ray casts, same rays:               {:8.1} images/s",
            self.raw_images_per_s
        )?;
        writeln!(
            f,
            "  ratio rendered / raw: {:.2}   ({} of {} pixels see a surface)",
            self.images_per_s / self.raw_images_per_s,
            self.surface_pixels,
            self.size * self.size
        )
    }
}

/// The benchmark's scene, as the vision experiments see one: a seed-000 rectangular prism on
/// the support with the robot's hand not yet in view (placed 2 m up), a hand-like occluder in
/// front, from [`grasp_view`] at `size` × `size`.
fn scene_and_camera(size: u32) -> Result<(crate::scene::Scene, Camera), TrialError> {
    let spec = GraspSpec::seed000(7, ObjectFamily::RectPrism, ContactSubset::T12);
    let object = Object::from_spec(&spec.object, &mut ChaCha8Rng::seed_from_u64(7))?;
    let hand = Hand::builtin(spec.hand).map_err(|e| TrialError::InvalidSpec(e.to_string()))?;
    let away = Isometry3::translation(0.0, 0.0, 2.0);
    let scene = crate::scene::Scene::new(hand, &object, &away)?;
    let mut cam = grasp_view(&scene, size, size);
    cam.noise = Noise::DEFAULT;
    cam.background = Background::Ramp {
        top: 0.1,
        bottom: 0.3,
    };
    let target = scene.object_pose().translation.vector;
    cam.occluders = hand_occluders(&cam, &target, &mut ChaCha8Rng::seed_from_u64(3));
    Ok((scene, cam))
}

pub fn bench_render(size: u32, images: usize, repeats: usize) -> Result<RenderReport, TrialError> {
    let (size, images, repeats) = (size.max(8), images.max(1), repeats.max(1));
    let (scene, cam) = scene_and_camera(size)?;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let first = cam.render(&scene, Some(&mut rng));
    let surface_pixels = first.depth.iter().filter(|d| d.is_finite()).count();

    let mut rendered = Vec::new();
    for _ in 0..repeats {
        let t0 = thread_cpu_s();
        for _ in 0..images {
            std::hint::black_box(cam.render(&scene, Some(&mut rng)));
        }
        rendered.push(images as f64 / (thread_cpu_s() - t0));
    }

    let query = scene
        .world
        .query_pipeline_with_filter(QueryFilter::default().exclude_sensors());
    let eye = to_rapier(&cam.pose.translation.vector);
    let dirs: Vec<_> = (0..size)
        .flat_map(|py| (0..size).map(move |px| (px, py)))
        .map(|(px, py)| to_rapier(&cam.ray_direction(px, py)))
        .collect();
    let mut raw = Vec::new();
    for _ in 0..repeats {
        let t0 = thread_cpu_s();
        for _ in 0..images {
            let mut hits = 0usize;
            for d in &dirs {
                let ray = Ray::new(eye, *d);
                hits += usize::from(query.cast_ray(&ray, cam.max_range as f32, true).is_some());
            }
            std::hint::black_box(hits);
        }
        raw.push(images as f64 / (thread_cpu_s() - t0));
    }
    Ok(RenderReport {
        size,
        images,
        repeats,
        images_per_s: median(&mut rendered),
        raw_images_per_s: median(&mut raw),
        surface_pixels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_benchmark_scene_shows_the_object_and_reports_both_rates() {
        let r = bench_render(32, 2, 1).unwrap();
        assert!(r.surface_pixels > 50, "{r}");
        assert!(r.images_per_s > 0.0 && r.raw_images_per_s > 0.0, "{r}");
        assert!(r.to_string().contains("ratio rendered / raw"));
    }
}
