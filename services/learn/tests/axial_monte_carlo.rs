//! The orientation densities against things they did not compute: Monte Carlo integration over
//! S³ with uniform points drawn here (normalised Gaussian 4-vectors), and maximum likelihood on
//! samples from a rejection sampler written here (uniform proposals, accepted with probability
//! exp(κ (t − 1)), t the density's squared projection), not the library's exact samplers.

use nalgebra::Vector4;
use prehend_learn::axial::{Girdle, Watson, scatter};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn uniform_s3(rng: &mut ChaCha8Rng) -> Vector4<f64> {
    loop {
        // Box–Muller, written out here so that nothing of the library draws the points.
        let mut g = [0.0; 4];
        for pair in g.chunks_mut(2) {
            let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
            let r = (-2.0 * u1.ln()).sqrt();
            pair[0] = r * (std::f64::consts::TAU * u2).cos();
            pair[1] = r * (std::f64::consts::TAU * u2).sin();
        }
        let v = Vector4::from(g);
        if v.norm() > 1e-9 {
            return v.normalize();
        }
    }
}

fn area_s3() -> f64 {
    2.0 * std::f64::consts::PI * std::f64::consts::PI
}

/// ∫ f over S³ by the mean of f at uniform points times the area, with its standard error.
fn integrate(f: impl Fn(&Vector4<f64>) -> f64, n: usize, seed: u64) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut sum, mut sq) = (0.0, 0.0);
    for _ in 0..n {
        let v = f(&uniform_s3(&mut rng));
        sum += v;
        sq += v * v;
    }
    let mean = sum / n as f64;
    let sd = (sq / n as f64 - mean * mean).max(0.0).sqrt();
    (area_s3() * mean, area_s3() * sd / (n as f64).sqrt())
}

#[test]
fn each_density_integrates_to_one_over_s3() {
    let u = Vector4::new(0.5, -0.5, 0.5, 0.5);
    let (u1, u2) = (
        Vector4::new(1.0, 0.0, 0.0, 0.0),
        Vector4::new(0.0, 0.0, 0.6, 0.8),
    );
    for (i, kappa) in [0.5, 3.0, 12.0].into_iter().enumerate() {
        let w = Watson { u, kappa };
        let (total, se) = integrate(|q| w.ln_density(q).exp(), 400_000, i as u64);
        assert!(
            (total - 1.0).abs() < 4.0 * se + 1e-3,
            "Watson κ = {kappa}: {total} ± {se}"
        );
        let g = Girdle { u1, u2, kappa };
        let (total, se) = integrate(|q| g.ln_density(q).exp(), 400_000, 10 + i as u64);
        assert!(
            (total - 1.0).abs() < 4.0 * se + 1e-3,
            "girdle κ = {kappa}: {total} ± {se}"
        );
    }
}

/// Rejection sampling: uniform proposals, kept with probability exp(κ (t(q) − 1)).
fn rejection(
    t: impl Fn(&Vector4<f64>) -> f64,
    kappa: f64,
    n: usize,
    seed: u64,
) -> Vec<Vector4<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let q = uniform_s3(&mut rng);
        if rng.random::<f64>() < (kappa * (t(&q) - 1.0)).exp() {
            out.push(q);
        }
    }
    out
}

#[test]
fn maximum_likelihood_recovers_kappa_from_rejection_samples() {
    let u = Vector4::new(0.0, 0.6, 0.0, 0.8);
    let qs = rejection(|q| q.dot(&u).powi(2), 15.0, 3000, 1);
    let fit = Watson::fit(&scatter(&qs, &vec![1.0; qs.len()]).unwrap());
    assert!(fit.u.dot(&u).abs() > 0.995, "{:?}", fit.u);
    assert!(
        (fit.kappa / 15.0 - 1.0).abs() < 0.08,
        "Watson κ {}",
        fit.kappa
    );

    let (u1, u2) = (
        Vector4::new(0.0, 0.0, 0.0, 1.0),
        Vector4::new(1.0, 0.0, 0.0, 0.0),
    );
    let qs = rejection(|q| q.dot(&u1).powi(2) + q.dot(&u2).powi(2), 12.0, 3000, 2);
    let fit = Girdle::fit(&scatter(&qs, &vec![1.0; qs.len()]).unwrap());
    let projector = |a: &Vector4<f64>, b: &Vector4<f64>| a * a.transpose() + b * b.transpose();
    assert!((projector(&fit.u1, &fit.u2) - projector(&u1, &u2)).norm() < 0.08);
    assert!(
        (fit.kappa / 12.0 - 1.0).abs() < 0.08,
        "girdle κ {}",
        fit.kappa
    );
}

#[test]
fn densities_are_antipodally_invariant() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let w = Watson {
        u: Vector4::new(0.5, 0.5, -0.5, 0.5),
        kappa: 7.0,
    };
    let g = Girdle {
        u1: Vector4::new(0.0, 1.0, 0.0, 0.0),
        u2: Vector4::new(0.0, 0.0, 1.0, 0.0),
        kappa: 4.0,
    };
    for _ in 0..100 {
        let q = uniform_s3(&mut rng);
        assert_eq!(w.ln_density(&q), w.ln_density(&-q));
        assert_eq!(g.ln_density(&q), g.ln_density(&-q));
        // Flipping the fitted axes' signs changes nothing either.
        let flipped = Watson { u: -w.u, ..w };
        assert_eq!(w.ln_density(&q), flipped.ln_density(&q));
    }
}
