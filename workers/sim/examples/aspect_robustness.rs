//! How robust sampled edgel constellations are to what changes between two images of one
//! aspect: the noise alone, the lamp's jitter, the roll, and all of these with occluders.
//! For 20 image pairs of the cup from one aspect, 20 six-edgel constellations sampled from the
//! first image each; prints how many match the second above 0.9. `cargo run --release -p
//! prehend-sim --example aspect_robustness -- [EDGE_THRESHOLD [EDGE_SIGMA]]`. This chose the
//! lamp fixed beside the camera and σ = 2 (docs/vision.md).
use nalgebra::Vector3;
use prehend_learn::aspect_learning::edge_params;
use prehend_learn::edgel::{EdgelChain, EdgelMap};
use prehend_protocol::kinds::vision::{AspectLearnParams, AspectObject};
use prehend_sim::camera::Noise;
use prehend_sim::kinds::vision::aspect::{AspectCamera, aspect_scene, render_aspect};
use prehend_sim::kinds::vision::aspect_trial::gray;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn main() {
    let object = AspectObject::Cup;
    let mut learn = AspectLearnParams {
        edge_sigma: 1.5,
        elements: 6,
        link_min: 10.0,
        link_max: 45.0,
        ..Default::default()
    };
    if let Some(t) = std::env::args().nth(1) {
        learn.edge_threshold = t.parse().unwrap();
    }
    if let Some(t) = std::env::args().nth(2) {
        learn.edge_sigma = t.parse().unwrap();
    }
    let scene = aspect_scene(object.family(), object.params()).unwrap();
    let a = Vector3::new(0.6, 0.2, 0.5).normalize();
    for (name, cam, same_seed, roll2) in [
        (
            "noise only",
            AspectCamera {
                occluded: 0.0,
                ..Default::default()
            },
            false,
            0.3,
        ),
        (
            "no noise, other light",
            AspectCamera {
                occluded: 0.0,
                noise: Noise::NONE,
                ..Default::default()
            },
            false,
            0.3,
        ),
        (
            "no noise, same light, other roll",
            AspectCamera {
                occluded: 0.0,
                noise: Noise::NONE,
                ..Default::default()
            },
            true,
            1.3,
        ),
        ("default", AspectCamera::default(), false, 1.3),
    ] {
        let mut hits = 0;
        let mut n = 0;
        for k in 0..20u64 {
            let img1 =
                render_aspect(&scene, &cam, &a, 0.3, &mut ChaCha8Rng::seed_from_u64(k)).unwrap();
            let s2 = if same_seed { k } else { k + 1000 };
            let img2 =
                render_aspect(&scene, &cam, &a, roll2, &mut ChaCha8Rng::seed_from_u64(s2)).unwrap();
            let m1 = EdgelMap::new(&gray(&img1).unwrap(), &edge_params(&learn)).unwrap();
            let m2 = EdgelMap::new(&gray(&img2).unwrap(), &edge_params(&learn)).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(k + 7);
            for _ in 0..20 {
                if let Some((c, _)) = EdgelChain::sample(&m1, 6, (10.0, 45.0), &mut rng) {
                    n += 1;
                    if c.degree(&m2).0 > 0.9 {
                        hits += 1;
                    }
                }
            }
        }
        println!("{name}: {hits}/{n}");
    }
}
