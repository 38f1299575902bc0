//! Small-circle densities against scipy, which we did not write: the normaliser's closed form
//! against `scipy.integrate.dblquad` over the sphere's polar angles, and the maximum-likelihood
//! fit against `scipy.optimize.minimize` (Nelder–Mead from 96 starts) on the same aspects, run
//! as `python3 tests/reference/small_circle_ref.py`. The test FAILS (never skips) without scipy.

mod common;

use nalgebra::Vector3;
use prehend_learn::small_circle::{SmallCircle, ln_normaliser};
use serde_json::{Value, json};

/// Aspects scattered about the circle at angle acos(`nu`) from `mu` (deterministic).
fn ring(mu: Vector3<f64>, nu: f64, spread: f64, n: usize) -> Vec<Vector3<f64>> {
    let mu = mu.normalize();
    let u = mu.cross(&Vector3::x()).normalize();
    let v = mu.cross(&u);
    (0..n)
        .map(|i| {
            let f = i as f64;
            let t = (nu + spread * (f * 2.399).sin() * (f * 0.71).cos()).clamp(-1.0, 1.0);
            let phi = f * 2.399963 + 0.3 * (f * 0.5).sin();
            let s = (1.0 - t * t).sqrt();
            (mu * t + (u * phi.cos() + v * phi.sin()) * s).normalize()
        })
        .collect()
}

#[test]
fn small_circles_match_scipy() {
    let normalisers = [
        (50.0, 1.2, [0.0, 0.0, 1.0]),
        (100.0, 0.8, [0.3, -0.5, 0.8]),
        (100.0, 0.0, [1.0, 1.0, 0.0]),
        (0.5, 0.3, [0.0, 1.0, 0.0]),
        (5.0, -1.5, [0.2, 0.1, -0.9]),
    ];
    let sets = [
        ring(Vector3::new(0.3, -0.5, 0.8), 0.8, 0.08, 300),
        ring(Vector3::new(-0.6, 0.2, 0.3), 0.0, 0.15, 200),
        ring(Vector3::new(0.1, 0.9, -0.2), 0.97, 0.03, 150),
    ];
    let as_json = |s: &[Vector3<f64>]| s.iter().map(|a| [a.x, a.y, a.z]).collect::<Vec<_>>();
    let input = json!({
        "normalisers": normalisers.iter().map(|(t, n, m)| json!([t, n, m])).collect::<Vec<_>>(),
        "fits": sets.iter().map(|s| as_json(s)).collect::<Vec<_>>(),
    });
    let out = common::run_reference("small_circle_ref.py", input.to_string().as_bytes(), "scipy");
    let reference: Value = serde_json::from_slice(&out).unwrap();
    for ((tau, nu, _), r) in normalisers
        .iter()
        .zip(reference["normalisers"].as_array().unwrap())
    {
        let ours = ln_normaliser(*tau, *nu);
        let theirs = r.as_f64().unwrap();
        assert!(
            (ours - theirs).abs() < 1e-8,
            "ln F({tau}, {nu}): ours {ours}, scipy {theirs}"
        );
    }
    for (aspects, r) in sets.iter().zip(reference["fits"].as_array().unwrap()) {
        let fit = SmallCircle::fit(aspects).unwrap();
        let ours = -fit.log_likelihood(aspects);
        let theirs = r["nll"].as_f64().unwrap();
        // Ours is at least as good as scipy's best of 96 starts, and the same optimum.
        assert!(
            ours <= theirs + 1e-6,
            "NLL ours {ours} {fit:?}, scipy {theirs} {r}"
        );
        let mu = Vector3::new(
            r["mu"][0].as_f64().unwrap(),
            r["mu"][1].as_f64().unwrap(),
            r["mu"][2].as_f64().unwrap(),
        );
        let same_sign = fit.mu.dot(&mu).signum();
        assert!(
            fit.mu.dot(&mu).abs() > 1.0 - 1e-6,
            "axis {:?} against {mu:?}",
            fit.mu
        );
        let tau = r["tau"].as_f64().unwrap();
        assert!(
            (fit.tau / tau - 1.0).abs() < 1e-3,
            "τ {} against {tau}",
            fit.tau
        );
        let nu = r["nu"].as_f64().unwrap() * same_sign;
        assert!((fit.nu - nu).abs() < 1e-4, "ν {} against {nu}", fit.nu);
    }
}
