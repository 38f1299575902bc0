//! EM against scikit-learn's `GaussianMixture(covariance_type="full")`, run as
//! `python3 tests/reference/gmm_ref.py` with the same data and the same initial weights, means
//! and precisions (inverse covariances). Needs `pip install numpy scikit-learn`; the tests FAIL
//! (do not skip) when they are missing.
//!
//! Measured: the total log-likelihood of the fitted model (sklearn's `score(X) · n`) to 1e-6
//! relative, the number of EM iterations and the convergence flag exactly, and a BIC sweep
//! K = 1..6 choosing the same K (each BIC to 1e-6 relative too).

mod common;

use nalgebra::{DMatrix, DVector};
use prehend_learn::gmm::{
    EmConfig, EmFit, Gmm, bic, em, free_parameters, init_from_means, kmeans_pp,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};

const REL: f64 = 1e-6;

/// Standard normal draws (Box–Muller).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

struct Dataset {
    name: &'static str,
    data: DMatrix<f64>,
    planted: usize,
}

/// `sizes.len()` planted Gaussians in `d` dimensions: means `separation · N(0, I)`, covariances
/// `A Aᵀ / d + 0.05 I` with `A` standard normal.
fn planted(name: &'static str, d: usize, sizes: &[usize], separation: f64, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n: usize = sizes.iter().sum();
    let mut rows = Vec::with_capacity(n * d);
    for &size in sizes {
        let mean = DVector::from_fn(d, |_, _| separation * normal(&mut rng));
        let a = DMatrix::from_fn(d, d, |_, _| normal(&mut rng));
        let cov = &a * a.transpose() / d as f64 + DMatrix::identity(d, d) * 0.05;
        let l = cov.cholesky().unwrap().l();
        for _ in 0..size {
            let z = DVector::from_fn(d, |_, _| normal(&mut rng));
            rows.extend((&mean + &l * z).iter());
        }
    }
    // Interleave the clusters (a fixed shuffle), so sample order carries no label.
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    let shuffled: Vec<f64> = order
        .iter()
        .flat_map(|&i| rows[i * d..(i + 1) * d].iter().copied())
        .collect();
    Dataset {
        name,
        data: DMatrix::from_row_slice(n, d, &shuffled),
        planted: sizes.len(),
    }
}

fn datasets() -> Vec<Dataset> {
    vec![
        planted("2-D, 3 planted", 2, &[100, 150, 200], 3.0, 1),
        planted("4-D, 3 planted", 4, &[150, 200, 250], 2.5, 2),
        planted("19-D, 4 planted", 19, &[400, 500, 500, 600], 1.5, 3),
    ]
}

/// Runs the reference script on `(data, inits)` pairs; returns, per dataset, its fits.
fn sklearn(cfg: &EmConfig, sets: &[(&DMatrix<f64>, Vec<Gmm>)]) -> Vec<Vec<Value>> {
    let request = json!({
        "tol": cfg.tol,
        "reg_covar": cfg.reg_covar,
        "max_iter": cfg.max_iter,
        "datasets": sets
            .iter()
            .map(|(data, inits)| json!({
                "data": common::rows_json(data),
                "inits": inits.iter().map(common::gmm_json).collect::<Vec<_>>(),
            }))
            .collect::<Vec<_>>(),
    });
    let out = common::run_reference(
        "gmm_ref.py",
        request.to_string().as_bytes(),
        "numpy scikit-learn",
    );
    let reply: Value = serde_json::from_slice(&out).unwrap();
    eprintln!("scikit-learn {}", reply["sklearn"]);
    let fits: Vec<Vec<Value>> = reply["datasets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["fits"].as_array().unwrap().clone())
        .collect();
    assert_eq!(fits.len(), sets.len());
    for (f, (_, inits)) in fits.iter().zip(sets) {
        assert_eq!(f.len(), inits.len());
    }
    fits
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

fn init(data: &DMatrix<f64>, k: usize, seed: u64, cfg: &EmConfig) -> Gmm {
    let means = kmeans_pp(data, k, seed).unwrap();
    init_from_means(data, &means, cfg.reg_covar).unwrap()
}

#[test]
fn em_matches_sklearn_log_likelihood_and_iterations() {
    let cfg = EmConfig::default();
    assert_eq!(
        cfg,
        EmConfig {
            max_iter: 100,
            tol: 1e-3,
            reg_covar: 1e-6
        }
    );
    let sets = datasets();
    let seeds = [1u64, 2, 3];
    let inits: Vec<(&DMatrix<f64>, Vec<Gmm>)> = sets
        .iter()
        .map(|s| {
            (
                &s.data,
                seeds
                    .iter()
                    .map(|&seed| init(&s.data, s.planted, seed, &cfg))
                    .collect(),
            )
        })
        .collect();
    let mut worst: f64 = 0.0;
    // The defaults, then a run cut short by max_iter (not converged).
    let short = EmConfig { max_iter: 3, ..cfg };
    for cfg in [cfg, short] {
        let reference = sklearn(&cfg, &inits);
        for ((set, (data, gs)), refs) in sets.iter().zip(&inits).zip(&reference) {
            for ((g, r), seed) in gs.iter().zip(refs).zip(seeds) {
                let fit: EmFit = em(data, g, &cfg).unwrap();
                let (ll, n_iter, converged) = (
                    r["total_ll"].as_f64().unwrap(),
                    r["n_iter"].as_u64().unwrap() as u32,
                    r["converged"].as_bool().unwrap(),
                );
                let d = rel(fit.log_likelihood, ll);
                eprintln!(
                    "{} seed {seed}, max_iter {}: ll ours {:.10} sklearn {:.10} (rel {d:.2e}), iterations ours {} \
                 sklearn {n_iter}, converged {}/{converged}",
                    set.name, cfg.max_iter, fit.log_likelihood, ll, fit.iterations, fit.converged
                );
                worst = worst.max(d);
                assert!(
                    d < REL,
                    "{} seed {seed}: log-likelihood differs by {d:e}",
                    set.name
                );
                assert_eq!(
                    fit.iterations, n_iter,
                    "{} seed {seed}: iterations",
                    set.name
                );
                assert_eq!(
                    fit.converged, converged,
                    "{} seed {seed}: converged",
                    set.name
                );
                assert_eq!(
                    free_parameters(g.k(), g.dim()) as u64,
                    r["n_parameters"].as_u64().unwrap()
                );
                // The reported log-likelihood is that of the returned model.
                let again = prehend_learn::gmm::log_likelihood(&fit.gmm, data).unwrap();
                assert_eq!(again, fit.log_likelihood);
            }
        }
    }
    eprintln!("worst relative log-likelihood difference: {worst:.2e}");
}

#[test]
fn bic_sweep_picks_the_same_k_as_sklearn() {
    let cfg = EmConfig::default();
    let sets = datasets();
    let ks: Vec<usize> = (1..=6).collect();
    let inits: Vec<(&DMatrix<f64>, Vec<Gmm>)> = sets
        .iter()
        .map(|s| {
            (
                &s.data,
                ks.iter()
                    .map(|&k| init(&s.data, k, 100 + k as u64, &cfg))
                    .collect(),
            )
        })
        .collect();
    let reference = sklearn(&cfg, &inits);
    let mut worst: f64 = 0.0;
    for ((set, (data, gs)), refs) in sets.iter().zip(&inits).zip(&reference) {
        let (n, d) = data.shape();
        let mut ours = Vec::new();
        let mut theirs = Vec::new();
        for (g, r) in gs.iter().zip(refs) {
            let fit = em(data, g, &cfg).unwrap();
            let b = bic(fit.log_likelihood, n, g.k(), d);
            let rb = r["bic"].as_f64().unwrap();
            assert!(
                rel(b, rb) < REL,
                "{} K = {}: BIC ours {b} vs sklearn {rb}",
                set.name,
                g.k()
            );
            worst = worst.max(rel(b, rb));
            ours.push(b);
            theirs.push(rb);
        }
        let argmin = |v: &[f64]| {
            ks[v.iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .unwrap()
                .0]
        };
        let (k_ours, k_theirs) = (argmin(&ours), argmin(&theirs));
        eprintln!(
            "{}: BIC ours {ours:.1?} sklearn {theirs:.1?}: K = {k_ours} / {k_theirs}",
            set.name
        );
        assert_eq!(k_ours, k_theirs, "{}: BIC choice", set.name);
        assert_eq!(
            k_ours, set.planted,
            "{}: BIC should find the planted K",
            set.name
        );
    }
    eprintln!("worst relative BIC difference: {worst:.2e}");
}
