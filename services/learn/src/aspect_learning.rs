//! Seed 004's aspect learning loop (part A, Fig. 5) and the aspect estimate (Eq. 2).
//!
//! Learning: pick an uncovered training image P, sample an edgel constellation from it, and
//! measure its degree of match in P's neighbours (training images seen from within a few
//! degrees of P's aspect) and in a sample of the whole training population. The threshold t
//! that best separates the two (where their KS distance is attained) decides where the
//! constellation counts as observed. The *filtered* method keeps the constellation only if it
//! is locally robust (observed in enough of the neighbours: filter 1) and globally
//! discriminative (KS distance large enough: filter 2); the *unfiltered* method keeps every
//! one. A kept constellation gets the Bingham–Mardia small-circle density fitted to the
//! aspects of the training images it is observed in, and those images are covered. The loop
//! ends when enough of the training images are covered, or the sample budget is spent.
//!
//! Estimation: the aspect maximising the product of the densities of the constellations
//! observed in the image, by gradient ascent on S² from many starts; several maxima of about
//! the same height are all estimates, and the error is their mean (the paper).

use nalgebra::{Matrix3, Vector3};
use prehend_protocol::kinds::vision::{
    AspectLearnParams, AspectModel, AspectObject, ChainModel, MethodResult, Symmetry,
};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::circular::ks_distance;
use crate::constellation::Link;
use crate::edgel::{EdgeParams, EdgelChain, EdgelMap};
use crate::small_circle::{SmallCircle, estimate_aspect};

/// One training or test image: its edgels and the aspect it was seen from.
pub struct AspectImage {
    pub aspect: Vector3<f64>,
    pub edges: EdgelMap,
}

/// A kept constellation.
#[derive(Clone, Debug)]
pub struct Learned {
    pub chain: EdgelChain,
    pub threshold: f64,
    pub density: SmallCircle,
    pub matched: u32,
    pub source: u32,
    /// Where the chain's elements lie in its source image (for drawings).
    pub pixels: Vec<(usize, usize)>,
}

/// What the loop did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LearnStats {
    pub sampled: u32,
    pub refused_robust: u32,
    pub refused_discriminative: u32,
    pub refused_fit: u32,
    pub training_coverage: f64,
}

pub fn edge_params(p: &AspectLearnParams) -> EdgeParams {
    EdgeParams {
        sigma: p.edge_sigma,
        threshold: p.edge_threshold,
    }
}

/// Runs the loop on the images `train` (indices into `images`); `filtered` chooses the method.
pub fn learn(
    images: &[AspectImage],
    train: &[usize],
    p: &AspectLearnParams,
    filtered: bool,
    seed: u64,
) -> (Vec<Learned>, LearnStats) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut stats = LearnStats::default();
    let mut kept: Vec<Learned> = Vec::new();
    if train.is_empty() {
        return (kept, stats);
    }
    let mut population: Vec<usize> = train.to_vec();
    population.shuffle(&mut rng);
    population.truncate(p.population as usize);
    let near = p.neighbour_deg.to_radians().cos();
    let mut covered = vec![false; train.len()];
    let goal = (p.coverage * train.len() as f64).ceil() as usize;
    let mut n_covered = 0;
    while n_covered < goal
        && stats.sampled < p.max_samples
        && kept.len() < p.max_constellations as usize
    {
        let uncovered: Vec<usize> = (0..train.len()).filter(|&k| !covered[k]).collect();
        let source = train[uncovered[rng.random_range(0..uncovered.len())]];
        stats.sampled += 1;
        let Some((chain, pixels)) = EdgelChain::sample(
            &images[source].edges,
            p.elements as usize,
            (p.link_min, p.link_max),
            &mut rng,
        ) else {
            stats.refused_fit += 1;
            continue;
        };
        let a = images[source].aspect;
        let degree = |i: usize| chain.degree(&images[i].edges).0;
        let neighbours: Vec<f64> = train
            .iter()
            .filter(|&&i| i != source && images[i].aspect.dot(&a) >= near)
            .map(|&i| degree(i))
            .collect();
        // Filter 1 needs the neighbours only: refuse before the population is scanned.
        let observed_in = |degrees: &[f64], t: f64| {
            degrees.iter().filter(|d| **d > t).count() as f64 / degrees.len().max(1) as f64
        };
        if filtered && observed_in(&neighbours, p.match_level) < p.robust_fraction {
            stats.refused_robust += 1;
            continue;
        }
        let sample: Vec<f64> = population.iter().map(|&i| degree(i)).collect();
        let Some((ksd, ks_threshold)) = ks_distance(&neighbours, &sample) else {
            stats.refused_robust += 1;
            continue;
        };
        let threshold = ks_threshold.max(p.match_level);
        let observed = |d: f64| d > threshold;
        if filtered {
            let robust = observed_in(&neighbours, threshold);
            if robust < p.robust_fraction {
                stats.refused_robust += 1;
                continue;
            }
            // Filter 2 wants the neighbours to match *more* than the population.
            if ksd < p.min_ksd || robust <= observed_in(&sample, threshold) {
                stats.refused_discriminative += 1;
                continue;
            }
        }
        let matched: Vec<usize> = (0..train.len())
            .filter(|&k| train[k] == source || observed(degree(train[k])))
            .collect();
        let aspects: Vec<Vector3<f64>> = matched.iter().map(|&k| images[train[k]].aspect).collect();
        let Ok(density) = SmallCircle::fit(&aspects) else {
            stats.refused_fit += 1;
            continue;
        };
        for &k in &matched {
            if !covered[k] {
                covered[k] = true;
                n_covered += 1;
            }
        }
        kept.push(Learned {
            chain,
            threshold,
            density,
            matched: matched.len() as u32,
            source: source as u32,
            pixels,
        });
    }
    stats.training_coverage = n_covered as f64 / train.len() as f64;
    (kept, stats)
}

/// The estimate of an image's aspect: the maxima of the log-density (Eq. 2), best first, and
/// how many constellations were observed.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    pub aspects: Vec<(Vector3<f64>, f64)>,
    pub observed: usize,
}

/// The aspects (several of about the same height) that best explain the constellations
/// observed in `edges`; `None` when none is observed (the image is not covered).
pub fn estimate(model: &[Learned], edges: &EdgelMap, p: &AspectLearnParams) -> Option<Estimate> {
    let observed: Vec<SmallCircle> = model
        .iter()
        .filter(|l| l.chain.degree(edges).0 > l.threshold)
        .map(|l| l.density)
        .collect();
    if observed.is_empty() {
        return None;
    }
    let maxima: Vec<(Vector3<f64>, f64)> =
        estimate_aspect(&observed, p.estimate_starts as usize, 0.05)
            .into_iter()
            .filter(|(a, v)| v.is_finite() && a.iter().all(|x| x.is_finite()))
            .collect();
    // No finite maximum (densities out of their range): no estimate, as if nothing matched.
    let best = maxima.first()?.1;
    Some(Estimate {
        aspects: maxima
            .into_iter()
            .filter(|(_, v)| *v >= best - p.tie_nats)
            .collect(),
        observed: observed.len(),
    })
}

/// The angle between the true and the estimated aspect after the object's symmetry has done
/// its best (radians).
pub fn symmetric_error(symmetry: Symmetry, truth: &Vector3<f64>, estimate: &Vector3<f64>) -> f64 {
    match symmetry {
        // Any turn about z: only the angle from the axis can be told.
        Symmetry::AboutZ => {
            (truth.z.clamp(-1.0, 1.0).acos() - estimate.z.clamp(-1.0, 1.0).acos()).abs()
        }
        Symmetry::Cuboid => [
            Matrix3::identity(),
            Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)),
            Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, -1.0)),
            Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0)),
        ]
        .iter()
        .map(|g| (g * estimate).angle(truth))
        .fold(f64::INFINITY, f64::min),
        Symmetry::None => estimate.angle(truth),
    }
}

/// A direction drawn uniformly on S².
pub fn random_aspect(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    let z: f64 = rng.random_range(-1.0..1.0);
    let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    let r = (1.0 - z * z).sqrt();
    Vector3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Learns by one method on `train` and scores it on `test`: the per-image errors modulo
/// symmetry (degrees; `None` for an image not covered) and the loop's counts.
pub fn run_method(
    images: &[AspectImage],
    (train, test): (&[usize], &[usize]),
    object: AspectObject,
    p: &AspectLearnParams,
    filtered: bool,
    seed: u64,
) -> (Vec<Learned>, MethodResult) {
    let (model, stats) = learn(images, train, p, filtered, seed);
    let errors = test
        .iter()
        .map(|&i| {
            let found = estimate(&model, &images[i].edges, p)?.aspects;
            let sym = object.symmetry();
            let mean = found
                .iter()
                .map(|(e, _)| symmetric_error(sym, &images[i].aspect, e))
                .sum::<f64>()
                / found.len() as f64;
            Some(mean.to_degrees())
        })
        .collect();
    let result = MethodResult {
        errors,
        constellations: model.len() as u32,
        sampled: stats.sampled,
        refused_robust: stats.refused_robust,
        refused_discriminative: stats.refused_discriminative,
        refused_fit: stats.refused_fit,
        training_coverage: stats.training_coverage,
    };
    (model, result)
}

/// The model as the store keeps it.
pub fn to_model(
    object: AspectObject,
    size: u32,
    p: &AspectLearnParams,
    learned: &[Learned],
) -> AspectModel {
    AspectModel {
        object,
        size,
        edge_sigma: p.edge_sigma,
        edge_threshold: p.edge_threshold,
        chains: learned
            .iter()
            .map(|l| ChainModel {
                links: l.chain.links.iter().map(Link::to_array).collect(),
                threshold: l.threshold,
                mu: [l.density.mu.x, l.density.mu.y, l.density.mu.z],
                tau: l.density.tau,
                nu: l.density.nu,
                matched: l.matched,
                source: l.source,
            })
            .collect(),
    }
}

/// The stored model back as constellations (pixels are not stored).
pub fn from_model(m: &AspectModel) -> Vec<Learned> {
    m.chains
        .iter()
        .map(|c| Learned {
            chain: EdgelChain {
                links: c.links.iter().copied().map(Link::from_array).collect(),
            },
            threshold: c.threshold,
            density: SmallCircle {
                mu: Vector3::new(c.mu[0], c.mu[1], c.mu[2]),
                tau: c.tau,
                nu: c.nu,
            },
            matched: c.matched,
            source: c.source,
            pixels: Vec::new(),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::steerable::Gray;

    /// Errors modulo symmetry, worked by hand: about z only the polar angle counts; the
    /// cuboid's half-turns map (x, y, z) to (x, −y, −z) and so on.
    #[test]
    fn errors_modulo_symmetry() {
        let a = Vector3::new(1.0, 0.0, 0.0);
        let b = Vector3::new(0.0, 1.0, 0.0);
        assert!(symmetric_error(Symmetry::AboutZ, &a, &b).abs() < 1e-12);
        assert!(
            (symmetric_error(Symmetry::None, &a, &b) - std::f64::consts::FRAC_PI_2).abs() < 1e-12
        );
        let up = Vector3::z();
        let tilted = Vector3::new(0.5f64.sqrt(), 0.0, 0.5f64.sqrt());
        assert!(
            (symmetric_error(Symmetry::AboutZ, &up, &tilted) - std::f64::consts::FRAC_PI_4).abs()
                < 1e-12
        );
        // −x is x turned half about y or z: no error for the cuboid, π without symmetry.
        assert!(symmetric_error(Symmetry::Cuboid, &a, &-a).abs() < 1e-12);
        assert!((symmetric_error(Symmetry::None, &a, &-a) - std::f64::consts::PI).abs() < 1e-12);
        // (1, 1, 1)/√3 against (1, −1, −1)/√3: the half-turn about x maps one to the other;
        // against (1, 1, −1)/√3 every half-turn leaves acos(1/3) at best.
        let p = Vector3::new(1.0, 1.0, 1.0).normalize();
        let q = Vector3::new(1.0, -1.0, -1.0).normalize();
        assert!(symmetric_error(Symmetry::Cuboid, &p, &q).abs() < 1e-7);
        let r = Vector3::new(1.0, 1.0, -1.0).normalize();
        let third = (1.0f64 / 3.0).acos();
        assert!((symmetric_error(Symmetry::Cuboid, &p, &r) - third).abs() < 1e-12);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mean_z: f64 = (0..4000).map(|_| random_aspect(&mut rng).z).sum::<f64>() / 4000.0;
        assert!(mean_z.abs() < 0.03);
    }

    /// A synthetic object whose look depends on the aspect's polar angle only: a bar whose
    /// length grows with the angle from z, drawn at a random roll. The loop covers the
    /// training images, its constellations' densities are circles about z, and the estimate
    /// recovers the polar angle of held-out images far better than a random guess.
    #[test]
    fn the_loop_learns_a_polar_angle_from_synthetic_images() {
        let size = 64usize;
        let c = (size as f64 - 1.0) / 2.0;
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let n = 600;
        let images: Vec<AspectImage> = (0..n)
            .map(|k| {
                let aspect = crate::small_circle::fibonacci_point(k, n);
                let z = aspect.z;
                let polar = z.acos();
                let roll: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                // Two plates: one as long as the polar angle says, one fixed; their gap
                // grows with it too.
                let len = 4.0 + 8.0 * polar;
                let gap = 3.0 + 3.0 * polar;
                let (s, co) = roll.sin_cos();
                let px = (0..size * size)
                    .map(|i| {
                        let (dx, dy) = ((i % size) as f64 - c, (i / size) as f64 - c);
                        let (u, v) = (co * dx + s * dy, -s * dx + co * dy);
                        let bar = u.abs() < len && v.abs() < 3.0;
                        let block = (u - 0.0).abs() < 5.0 && (v - 3.0 - gap - 4.0).abs() < 4.0;
                        if bar || block { 0.8 } else { 0.1 }
                    })
                    .collect();
                let img = Gray::new(size, size, px).unwrap();
                let p = AspectLearnParams::default();
                AspectImage {
                    aspect,
                    edges: EdgelMap::new(&img, &edge_params(&p)).unwrap(),
                }
            })
            .collect();
        let mut order: Vec<usize> = (0..n).collect();
        order.shuffle(&mut rng);
        let (test, train) = order.split_at(60);
        let p = AspectLearnParams {
            population: 150,
            max_samples: 600,
            ..AspectLearnParams::default()
        };
        let (model, result) = run_method(&images, (train, test), AspectObject::Cup, &p, true, 4);
        assert!(result.training_coverage >= 0.9, "{result:?}");
        assert!(!model.is_empty());
        // Every density is about z (a circle of constant polar angle): |μ_z| near 1.
        let about_z = model.iter().filter(|l| l.density.mu.z.abs() > 0.95).count();
        assert!(
            about_z * 10 >= model.len() * 8,
            "{about_z} of {}",
            model.len()
        );
        let errors: Vec<f64> = result.errors.iter().flatten().copied().collect();
        assert!(errors.len() >= 50, "{} covered", errors.len());
        let mean = errors.iter().sum::<f64>() / errors.len() as f64;
        let random: f64 = test
            .iter()
            .map(|&i| {
                symmetric_error(
                    Symmetry::AboutZ,
                    &images[i].aspect,
                    &random_aspect(&mut rng),
                )
                .to_degrees()
            })
            .sum::<f64>()
            / test.len() as f64;
        assert!(
            mean < 15.0 && mean < random / 2.0,
            "mean {mean}°, random {random}°"
        );
        // The stored form gives the same estimates.
        let back = from_model(&to_model(AspectObject::Cup, 64, &p, &model));
        for &i in test.iter().take(10) {
            assert_eq!(
                estimate(&back, &images[i].edges, &p),
                estimate(&model, &images[i].edges, &p)
            );
        }
    }
}
