//! Orientation densities and eigengrasps against references they did not write: Kummer's
//! function from scipy.special.hyp1f1, the Watson and girdle normalisers and moments by
//! scipy.integrate.quad, eigengrasps against scikit-learn's PCA and the adjusted Rand index
//! against sklearn.metrics.adjusted_rand_score, run as
//! `python3 tests/reference/axial_ref.py`. The test FAILS (never skips) without numpy, scipy
//! and scikit-learn.

mod common;

use nalgebra::DMatrix;
use prehend_learn::axial::{Girdle, Watson, girdle_mean_s, ln_kummer, watson_mean_t};
use prehend_learn::canonical::adjusted_rand_index;
use prehend_learn::eigengrasp::Eigengrasps;
use serde_json::{Value, json};

fn close(ours: f64, theirs: f64, tol: f64, what: &str) {
    assert!(
        (ours - theirs).abs() <= tol * theirs.abs().max(1.0),
        "{what}: ours {ours}, reference {theirs}"
    );
}

#[test]
fn densities_and_eigengrasps_match_scipy_and_sklearn() {
    let kummer: Vec<[f64; 3]> = [0.5f64, 1.5]
        .iter()
        .flat_map(|&a| {
            [
                0.0, 0.01, 0.7, 3.0, 12.0, 45.0, 59.9, 60.1, 120.0, 300.0, 650.0, -4.0, -30.0,
            ]
            .map(move |x| [a, a * 2.0 + 1.0, x])
        })
        .chain([[0.5, 2.0, 25.0], [0.5, 2.0, 200.0], [2.5, 4.0, 80.0]])
        .collect();
    let kappas = [0.05, 0.5, 2.0, 8.0, 30.0, 65.0, 150.0, 600.0, 3000.0];
    // Postures of 12 joints from three synergies, noise, and a few outlying grasps.
    let mut rows = Vec::new();
    for i in 0..300 {
        let f = i as f64;
        let (a, b, c) = (
            (f * 0.37).sin(),
            (f * 0.13).cos() * 0.6,
            (f * 0.071).sin() * 0.3,
        );
        for j in 0..12 {
            let jf = j as f64;
            rows.push(
                0.3 + a * (jf * 0.4).sin()
                    + b * (jf * 0.9).cos()
                    + c * (jf - 6.0) / 6.0
                    + 0.02 * ((f * 12.0 + jf) * 1.7).sin(),
            );
        }
    }
    let postures = DMatrix::from_row_slice(300, 12, &rows);
    let data: Vec<Vec<f64>> = (0..300)
        .map(|i| rows[i * 12..i * 12 + 12].to_vec())
        .collect();
    let mut lcg = 7u64;
    let mut label = |k: u64| {
        lcg = lcg
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((lcg >> 33) % k) as usize
    };
    let ari: Vec<(Vec<usize>, Vec<usize>)> = [(3, 3, 60), (5, 2, 200), (4, 6, 17)]
        .into_iter()
        .map(|(ka, kb, n)| {
            let a: Vec<usize> = (0..n).map(|_| label(ka)).collect();
            // Partly agreeing: b copies a where a fits, else draws.
            let b: Vec<usize> = a
                .iter()
                .map(|&x| {
                    if x < kb as usize && label(3) > 0 {
                        x
                    } else {
                        label(kb)
                    }
                })
                .collect();
            (a, b)
        })
        .collect();
    let request = json!({
        "ari": ari,
        "kummer": kummer,
        "kappas": kappas,
        "pca": {"data": data, "min_explained": 0.98},
    });
    let out = common::run_reference(
        "axial_ref.py",
        request.to_string().as_bytes(),
        "numpy scipy scikit-learn",
    );
    let reference: Value = serde_json::from_slice(&out).unwrap();

    for (case, want) in kummer.iter().zip(reference["kummer"].as_array().unwrap()) {
        let [a, b, x] = *case;
        close(
            ln_kummer(a, b, x),
            want.as_f64().unwrap(),
            1e-12,
            &format!("ln 1F1({a}; {b}; {x})"),
        );
    }
    for (i, &k) in kappas.iter().enumerate() {
        let w = &reference["watson"][i];
        let g = &reference["girdle"][i];
        // Our normaliser is exactly 1/(2π² ₁F₁): compare ln ₁F₁ with the integral.
        let watson = Watson {
            u: nalgebra::Vector4::x(),
            kappa: k,
        };
        let ln_area = (2.0 * std::f64::consts::PI.powi(2)).ln();
        close(
            -watson.ln_normaliser() - ln_area,
            w["ln_m"].as_f64().unwrap(),
            1e-10,
            &format!("Watson ln M at {k}"),
        );
        close(
            watson_mean_t(k),
            w["mean_t"].as_f64().unwrap(),
            1e-10,
            &format!("Watson E[t] at {k}"),
        );
        let girdle = Girdle {
            u1: nalgebra::Vector4::x(),
            u2: nalgebra::Vector4::y(),
            kappa: k,
        };
        close(
            -girdle.ln_normaliser() - ln_area,
            g["ln_integral"].as_f64().unwrap(),
            1e-10,
            &format!("girdle integral at {k}"),
        );
        close(
            girdle_mean_s(k),
            g["mean_s"].as_f64().unwrap(),
            1e-10,
            &format!("girdle E[s] at {k}"),
        );
    }

    for ((a, b), want) in ari.iter().zip(reference["ari"].as_array().unwrap()) {
        close(
            adjusted_rand_index(a, b),
            want.as_f64().unwrap(),
            1e-12,
            "adjusted Rand index",
        );
    }

    let ours = Eigengrasps::fit(&postures, 0.98).unwrap();
    let pca = &reference["pca"];
    assert_eq!(
        ours.k() as u64,
        pca["k"].as_u64().unwrap(),
        "components kept at 98%"
    );
    let total: f64 = ours.variances.iter().sum();
    for (i, r) in pca["ratio"].as_array().unwrap().iter().enumerate() {
        close(
            ours.variances[i] / total,
            r.as_f64().unwrap(),
            1e-9,
            &format!("variance ratio {i}"),
        );
    }
    for (i, m) in pca["mean"].as_array().unwrap().iter().enumerate() {
        close(
            ours.mean[i],
            m.as_f64().unwrap(),
            1e-12,
            &format!("mean {i}"),
        );
    }
    for (c, component) in pca["components"].as_array().unwrap().iter().enumerate() {
        // Components are defined up to sign.
        let theirs: Vec<f64> = component
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let dot: f64 = (0..12).map(|j| ours.basis[(j, c)] * theirs[j]).sum();
        assert!(
            (dot.abs() - 1.0).abs() < 1e-8,
            "component {c}: |cos| = {}",
            dot.abs()
        );
    }
}
