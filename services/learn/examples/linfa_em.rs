//! The measurement that decided against `linfa-clustering`'s Gaussian mixture (docs/learning.md):
//! the BIC sweep of `prehend bench em` (K = 1..8 × 5 restarts on 2000 × 19 data), each restart
//! seeded and initialised by each library its own way, timed whole (initialisation included),
//! one thread each. Run: `cargo run --release -p prehend-learn --features linfa --example linfa_em`.
//!
//! linfa takes no initial mixture (only `GmmInitMethod::KMeans` or `Random`), so the two cannot
//! start from the same parameters; what can be compared is each K's best log-likelihood over its
//! restarts, the K that BIC selects, and the time. Its `n_runs` continues EM from the previous
//! run's end instead of re-initialising (linfa-clustering 0.8.1, `GmmValidParams::fit`), so each
//! restart here is its own `fit` with `n_runs(1)` and its own seed.

use std::time::Instant;

use linfa::DatasetBase;
use linfa::traits::Fit;
use linfa_clustering::{GaussianMixtureModel, GmmInitMethod};
use nalgebra::{DMatrix, DVector};
use ndarray::Array2;
use prehend_learn::fit_job::{matrix, planted_dataset};
use prehend_learn::gmm::{self, EmConfig, Gmm};
use rand_xoshiro::Xoshiro256Plus;
use rand_xoshiro::rand_core::SeedableRng;

const MAX_K: usize = 8;
const RESTARTS: u64 = 5;
const REPEATS: usize = 5;

fn main() {
    // One thread for linfa too (ndarray's rayon); set before any pool exists.
    // SAFETY: no other thread is running yet.
    unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    let x = matrix(&planted_dataset(11, 2000, 19, 4)).expect("data");
    let (n, d) = x.shape();
    let records = Array2::from_shape_fn((n, d), |(i, j)| x[(i, j)]);
    let dataset = DatasetBase::from(records);
    let cfg = EmConfig::default();

    let mut ours_s = Vec::new();
    let mut linfa_s = Vec::new();
    let (mut ours_best, mut linfa_best) = (
        vec![f64::NEG_INFINITY; MAX_K],
        vec![f64::NEG_INFINITY; MAX_K],
    );
    let mut linfa_failed = 0;
    for _ in 0..REPEATS {
        let t = Instant::now();
        for k in 1..=MAX_K {
            for r in 0..RESTARTS {
                let f = gmm::fit_restart(&x, k, 1000 * k as u64 + r, &cfg).expect("our fit");
                ours_best[k - 1] = ours_best[k - 1].max(f.log_likelihood);
            }
        }
        ours_s.push(t.elapsed().as_secs_f64());

        let t = Instant::now();
        let mut models = Vec::new();
        for k in 1..=MAX_K {
            for r in 0..RESTARTS {
                let fit = GaussianMixtureModel::params(k)
                    .n_runs(1)
                    .tolerance(cfg.tol)
                    .reg_covariance(cfg.reg_covar)
                    .max_n_iterations(cfg.max_iter as u64)
                    .init_method(GmmInitMethod::KMeans)
                    .with_rng(Xoshiro256Plus::seed_from_u64(1000 * k as u64 + r))
                    .fit(&dataset);
                models.push((k, fit));
            }
        }
        linfa_s.push(t.elapsed().as_secs_f64());
        linfa_failed = 0;
        for (k, fit) in models {
            match fit {
                Ok(m) => {
                    let ll = gmm::log_likelihood(&to_gmm(&m), &x).unwrap_or(f64::NEG_INFINITY);
                    linfa_best[k - 1] = linfa_best[k - 1].max(ll);
                }
                Err(_) => linfa_failed += 1,
            }
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (a, b) = (median(&mut ours_s), median(&mut linfa_s));
    println!(
        "BIC sweep K = 1..{MAX_K} × {RESTARTS} restarts on {n} × {d}, initialisation included, one thread, median of {REPEATS}"
    );
    println!("  prehend-learn            {a:8.3} s");
    println!(
        "  linfa-clustering 0.8.1   {b:8.3} s   ({:.2}× ours)",
        b / a
    );
    println!(
        "  linfa fits that returned an error: {linfa_failed} of {}",
        MAX_K as u64 * RESTARTS
    );
    println!("  K   best ll (ours)     best ll (linfa)    relative difference");
    for k in 0..MAX_K {
        let (o, l) = (ours_best[k], linfa_best[k]);
        println!(
            "  {}   {o:16.6}   {l:16.6}   {:+.1e}",
            k + 1,
            (l - o) / o.abs()
        );
    }
    let pick = |best: &[f64]| {
        (0..MAX_K)
            .min_by(|&i, &j| {
                gmm::bic(best[i], n, i + 1, d).total_cmp(&gmm::bic(best[j], n, j + 1, d))
            })
            .map(|i| i + 1)
            .unwrap_or(0)
    };
    println!(
        "  BIC selects K = {} (ours), K = {} (linfa)",
        pick(&ours_best),
        pick(&linfa_best)
    );
}

fn to_gmm(m: &GaussianMixtureModel<f64>) -> Gmm {
    let (k, d) = m.means().dim();
    Gmm {
        weights: m.weights().to_vec(),
        means: (0..k)
            .map(|c| DVector::from_fn(d, |j, _| m.means()[(c, j)]))
            .collect(),
        covariances: (0..k)
            .map(|c| DMatrix::from_fn(d, d, |i, j| m.covariances()[(c, i, j)]))
            .collect(),
    }
}
