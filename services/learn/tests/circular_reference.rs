//! Circular statistics against scipy, which we did not write: the von Mises ML fit against
//! `scipy.stats.vonmises.fit(x, fscale=1)`, its density against `scipy.stats.vonmises.pdf`, the
//! scaled Bessel functions against `scipy.special.i0e`/`i1e`, and the KS distance against
//! `scipy.stats.ks_2samp`, run as `python3 tests/reference/circular_ref.py`. The test FAILS
//! (never skips) without scipy.

mod common;

use prehend_learn::circular::{VonMises, bessel_i01_scaled, ks_distance};
use serde_json::{Value, json};

fn close(ours: f64, theirs: f64, tol: f64, what: &str) {
    assert!(
        (ours - theirs).abs() <= tol * theirs.abs().max(1e-300),
        "{what}: ours {ours}, scipy {theirs}"
    );
}

/// Angles about `mu`, spread by `spread` (a deterministic, uneven scatter).
fn scatter(n: usize, mu: f64, spread: f64, phase: f64) -> Vec<f64> {
    (0..n)
        .map(|i| {
            let f = i as f64;
            let a = mu + spread * ((f * 1.618 + phase).sin() + 0.5 * (f * 0.37).cos().powi(3));
            (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
        })
        .collect()
}

#[test]
fn circular_statistics_match_scipy() {
    let fits = vec![
        scatter(40, 0.3, 0.2, 0.0),
        scatter(200, -2.9, 0.05, 1.0),
        scatter(25, 2.0, 1.2, 2.0),
        scatter(60, 3.1, 0.6, 0.5),
    ];
    let pdf: Vec<[f64; 3]> = [0.2, 1.0, 8.0, 122.09, 700.92]
        .iter()
        .flat_map(|&k| {
            [
                [k, 0.1, 0.1],
                [k, 0.1, 0.15],
                [k, 2.17, -2.0],
                [k, -1.0, 0.4],
            ]
        })
        .collect();
    let bessel = [0.0, 1e-3, 0.7, 5.0, 29.0, 30.0, 31.0, 122.09, 700.92, 1e4];
    let ks = vec![
        (scatter(30, 0.5, 0.3, 0.0), scatter(45, 0.6, 0.2, 1.0)),
        (scatter(10, 0.0, 1.0, 0.0), scatter(12, 0.2, 1.0, 3.0)),
        (vec![0.1, 0.2, 0.2, 0.3], vec![0.2, 0.2, 0.4]),
    ];
    let input = json!({"fits": fits, "pdf": pdf, "bessel": bessel, "ks": ks});
    let out = common::run_reference("circular_ref.py", input.to_string().as_bytes(), "scipy");
    let reference: Value = serde_json::from_slice(&out).unwrap();

    for (x, r) in fits.iter().zip(reference["fits"].as_array().unwrap()) {
        let ours = VonMises::fit(x).unwrap();
        let (kappa, loc) = (r[0].as_f64().unwrap(), r[1].as_f64().unwrap());
        close(ours.kappa, kappa, 1e-6, "kappa");
        let dmu = (ours.mu - loc).sin().abs();
        assert!(dmu < 1e-7, "mean: ours {}, scipy {loc}", ours.mu);
    }
    for (q, r) in pdf.iter().zip(reference["pdf"].as_array().unwrap()) {
        let d = VonMises {
            mu: q[1],
            kappa: q[0],
        }
        .pdf(q[2]);
        close(d, r.as_f64().unwrap(), 1e-10, &format!("pdf {q:?}"));
    }
    for (x, r) in bessel.iter().zip(reference["bessel"].as_array().unwrap()) {
        let (i0, i1) = bessel_i01_scaled(*x);
        close(i0, r[0].as_f64().unwrap(), 1e-13, &format!("i0e({x})"));
        close(i1, r[1].as_f64().unwrap(), 1e-13, &format!("i1e({x})"));
    }
    for ((a, b), r) in ks.iter().zip(reference["ks"].as_array().unwrap()) {
        let (d, _) = ks_distance(a, b).unwrap();
        close(d, r.as_f64().unwrap(), 1e-12, "KS distance");
    }
}
