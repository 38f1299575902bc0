//! Seed 004's aspect images: an object seen from a viewing direction a ∈ S² (from the object's
//! origin to the camera; the paper's "aspect"), turned about the line of sight by a roll, under
//! a seeded light, with the camera's noise and, at random, a hand-like occluder.
//!
//! The object floats 1 m above the support with no robot hand in view, so that every aspect,
//! from below too, sees the object whole; seen from above, the support far below is the
//! background.

use ::nalgebra::{Isometry3, UnitQuaternion, Vector3};
use prehend_learn::small_circle::fibonacci_point;
use prehend_protocol::grasp::{HandKind, ObjectFamily, ObjectPose, ObjectSpec};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::TrialError;
use crate::camera::{Background, Camera, Image, Light, Lighting, Noise, hand_occluders};
use crate::hand::Hand;
use crate::object::Object;
use crate::scene::Scene;

/// Where the object floats: high enough that the support stays out of the way.
const FLOAT_Z: f64 = 1.0;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AspectCamera {
    pub size: u32,
    /// Distance from the object's origin (m).
    pub distance: f64,
    /// Vertical field of view (rad).
    pub fov: f64,
    pub noise: Noise,
    /// The chance that a hand-like occluder stands in the way.
    pub occluded: f64,
    /// How far the lamp moves from image to image (each coordinate of its direction, uniform
    /// within ±this).
    pub light_jitter: f64,
}

impl Default for AspectCamera {
    /// 128 × 128 at 35 cm with a 40° field of view: the seed-004 objects (9–18 cm) fill about
    /// half the image; a hand in one image of four.
    fn default() -> Self {
        Self {
            size: 128,
            distance: 0.35,
            fov: 40f64.to_radians(),
            noise: Noise::DEFAULT,
            occluded: 0.25,
            light_jitter: 0.1,
        }
    }
}

/// A scene holding one seed-004 object (`params` as its family documents) upright, floating.
pub fn aspect_scene(family: ObjectFamily, params: Vec<f64>) -> Result<Scene, TrialError> {
    floating_scene(family, params, 0.0)
}

/// [`aspect_scene`] with the object turned by `yaw` (rad) about the vertical.
pub fn floating_scene(
    family: ObjectFamily,
    params: Vec<f64>,
    yaw: f64,
) -> Result<Scene, TrialError> {
    let spec = ObjectSpec {
        family,
        params: Some(params),
        pose: Some(ObjectPose::default()),
        material: None,
    };
    let object = Object::from_spec(&spec, &mut rand::SeedableRng::seed_from_u64(0))?;
    let hand =
        Hand::builtin(HandKind::Barrett).map_err(|e| TrialError::InvalidSpec(e.to_string()))?;
    let pose = Isometry3::new(Vector3::new(0.0, 0.0, FLOAT_Z), Vector3::z() * yaw);
    Scene::with_object_at(
        hand,
        &object,
        &pose,
        &Isometry3::translation(0.0, 0.0, FLOAT_Z + 3.0),
    )
}

/// The image's "up" before the roll: the world's z made perpendicular to the line of sight
/// (x when looking along z).
fn unrolled_up(aspect: &Vector3<f64>) -> Vector3<f64> {
    let up = Vector3::z() - aspect * aspect.z;
    if up.norm() < 1e-6 {
        (Vector3::x() - aspect * aspect.x).normalize()
    } else {
        up.normalize()
    }
}

/// The camera for `aspect` (unit, object frame = world axes here) and `roll` (rad, about the
/// line of sight), looking at the object's origin.
pub fn aspect_camera(
    cam: &AspectCamera,
    aspect: &Vector3<f64>,
    roll: f64,
) -> Result<Camera, TrialError> {
    if !(aspect.iter().all(|v| v.is_finite())
        && (aspect.norm() - 1.0).abs() < 1e-6
        && roll.is_finite())
    {
        return Err(TrialError::InvalidSpec(
            "an aspect is a finite unit vector, its roll finite".into(),
        ));
    }
    let target = Vector3::new(0.0, 0.0, FLOAT_Z);
    // "Up" in the image: the world's z made perpendicular to the line of sight (x when
    // looking along z), turned by the roll about it.
    let up = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(*aspect), roll)
        * unrolled_up(aspect);
    let mut c = Camera::look_at(
        target + aspect * cam.distance,
        target,
        up,
        cam.size,
        cam.size,
        cam.fov,
    );
    c.noise = cam.noise;
    // Nothing beyond the object counts: the support, 1 m below, stays out of every image.
    c.max_range = cam.distance + 0.5;
    Ok(c)
}

/// One aspect image: the object from `aspect` with `roll`, lit from a seeded direction
/// (a lamp fixed beside the camera, jittered), the camera's noise, and an occluder with the configured chance.
pub fn render_aspect(
    scene: &Scene,
    cam: &AspectCamera,
    aspect: &Vector3<f64>,
    roll: f64,
    rng: &mut ChaCha8Rng,
) -> Result<Image, TrialError> {
    let mut c = aspect_camera(cam, aspect, roll)?;
    // The lab's lamp stays where it is while the object turns in front of the camera (the
    // paper's set-up): above and to the right of the camera, about 24° off its axis, moved a
    // little from image to image; the roll turns the object, not the lamp.
    let up = unrolled_up(aspect);
    let right = aspect.cross(&up);
    let jitter = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    ) * cam.light_jitter;
    c.lighting = Lighting {
        ambient: rng.random_range(0.1..0.25),
        light: Light::Directional(aspect + up * 0.35 + right * 0.25 + jitter),
    };
    c.background = Background::Flat(rng.random_range(0.0..0.2));
    if rng.random::<f64>() < cam.occluded {
        let target = Vector3::new(0.0, 0.0, FLOAT_Z);
        c.occluders = hand_occluders(&c, &target, rng);
    }
    Ok(c.render(scene, Some(rng)))
}

/// `n` aspects spread evenly over the sphere (a Fibonacci lattice) with seeded rolls.
pub fn aspects(n: usize, rng: &mut ChaCha8Rng) -> Vec<(Vector3<f64>, f64)> {
    (0..n)
        .map(|k| {
            (
                fibonacci_point(k, n),
                rng.random_range(0.0..std::f64::consts::TAU),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A mug from the side, from above and from below: the object fills the middle of every
    /// image at about the camera's distance, and the handle shows from its side and not from
    /// the opposite one.
    #[test]
    fn every_aspect_sees_the_object_and_the_mugs_handle_is_where_it_should_be() {
        let scene = aspect_scene(ObjectFamily::Mug, vec![0.04, 0.1, 0.005, 0.03]).unwrap();
        let cam = AspectCamera {
            size: 64,
            noise: Noise::NONE,
            occluded: 0.0,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let width_at = |img: &Image| {
            (0..img.width)
                .filter(|x| img.depth_at(*x, img.height / 2).is_finite())
                .count()
        };
        let mut widths = Vec::new();
        for aspect in [
            Vector3::x(),
            -Vector3::x(),
            Vector3::z(),
            -Vector3::z(),
            Vector3::y(),
        ] {
            let img = render_aspect(&scene, &cam, &aspect, 0.3, &mut rng).unwrap();
            let centre = img.depth_at(32, 32) as f64;
            assert!(
                (centre - cam.distance).abs() < 0.1,
                "{aspect:?}: centre depth {centre}"
            );
            widths.push(width_at(&img));
            // Nothing but the object: the support a metre below stays out of range.
            assert!(img.depth_at(0, 0).is_infinite() && img.depth_at(63, 63).is_infinite());
        }
        // From +x the handle sticks out towards the camera and from −x it hides behind the
        // body: the outlines differ little, but from ±y (side on) the handle widens it.
        assert!(widths[4] > widths[0], "{widths:?}");
        assert!(aspect_camera(&cam, &Vector3::new(1.0, 1.0, 0.0), 0.0).is_err());
        let spread = aspects(200, &mut rng);
        let mean: Vector3<f64> = spread.iter().map(|(a, _)| a).sum::<Vector3<f64>>() / 200.0;
        assert!(mean.norm() < 0.01 && spread.iter().all(|(a, _)| (a.norm() - 1.0).abs() < 1e-12));
    }
}
