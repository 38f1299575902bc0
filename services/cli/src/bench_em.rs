//! `prehend bench em`: the BIC sweep K = 1..8 × 5 restarts on 2000 × 19 data (seed 003's
//! dimension), our EM against scikit-learn's `GaussianMixture` on the same data from the same
//! initial mixtures, both on one core, in the same run. Only the EM fits are timed.

use std::io::Write;
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{Context, bail};
use nalgebra::DMatrix;
use prehend_learn::fit_job::{matrix, planted_dataset};
use prehend_learn::gmm::{self, EmConfig, Gmm};
use serde_json::{Value, json};

use crate::bench::median;

const SCRIPT: &str = include_str!("bench_em.py");

fn gmm_json(g: &Gmm) -> Value {
    json!({
        "weights": g.weights,
        "means": g.means.iter().map(|m| m.iter().copied().collect::<Vec<f64>>()).collect::<Vec<_>>(),
        "covariances": g.covariances.iter().map(|c| (0..c.nrows()).map(|i| c.row(i).iter().copied().collect::<Vec<f64>>()).collect::<Vec<_>>()).collect::<Vec<_>>(),
    })
}

fn rows(x: &DMatrix<f64>) -> Value {
    json!(
        (0..x.nrows())
            .map(|i| x.row(i).iter().copied().collect::<Vec<f64>>())
            .collect::<Vec<_>>()
    )
}

pub fn run(samples: u32, max_k: u32, restarts: u32, repeats: usize) -> anyhow::Result<i32> {
    let (d, planted) = (19, 4);
    let x = matrix(&planted_dataset(11, samples, d, planted))?;
    let cfg = EmConfig::default();
    let mut inits = Vec::new();
    for k in 1..=max_k as usize {
        for r in 0..restarts as u64 {
            let means = gmm::kmeans_pp(&x, k, 1000 * k as u64 + r)?;
            inits.push((k, gmm::init_from_means(&x, &means, cfg.reg_covar)?));
        }
    }
    eprintln!(
        "{} EM fits (K = 1..{max_k} × {restarts} restarts) on {samples} × {d} samples of {planted} planted Gaussians, {repeats} repeats",
        inits.len()
    );
    let mut ours = Vec::new();
    let mut fits = Vec::new();
    for _ in 0..repeats {
        let t = Instant::now();
        fits = inits
            .iter()
            .map(|(_, g)| gmm::em(&x, g, &cfg))
            .collect::<Result<Vec<_>, _>>()?;
        ours.push(t.elapsed().as_secs_f64());
    }
    let request = json!({
        "data": rows(&x),
        "inits": inits.iter().map(|(_, g)| gmm_json(g)).collect::<Vec<_>>(),
        "tol": cfg.tol, "reg_covar": cfg.reg_covar, "max_iter": cfg.max_iter, "repeats": repeats,
    });
    let mut child = Command::new("python3")
        .args(["-c", SCRIPT])
        // One core for the baseline too: no BLAS threads.
        .env("OMP_NUM_THREADS", "1")
        .env("OPENBLAS_NUM_THREADS", "1")
        .env("MKL_NUM_THREADS", "1")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .context("python3 is needed for the scikit-learn baseline")?;
    // A script that dies at import closes its stdin early: report its stderr, not the pipe.
    let sent = child
        .stdin
        .take()
        .context("python stdin")?
        .write_all(request.to_string().as_bytes());
    let out = child.wait_with_output()?;
    if out.status.success() {
        sent?;
    }
    if !out.status.success() {
        bail!(
            "the scikit-learn baseline failed (pip install scikit-learn):\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let reply: Value = serde_json::from_slice(&out.stdout)?;
    let mut theirs: Vec<f64> = reply["seconds"]
        .as_array()
        .context("seconds")?
        .iter()
        .filter_map(Value::as_f64)
        .collect();
    let their_ll: Vec<f64> = reply["total_ll"]
        .as_array()
        .context("total_ll")?
        .iter()
        .filter_map(Value::as_f64)
        .collect();
    let worst = fits
        .iter()
        .zip(&their_ll)
        .map(|(f, t)| ((f.log_likelihood - t) / t.abs().max(1.0)).abs())
        .fold(0.0, f64::max);
    let select = |ll: &dyn Fn(usize) -> f64| {
        (0..inits.len())
            .map(|i| {
                (
                    gmm::bic(ll(i), samples as usize, inits[i].0, d as usize),
                    inits[i].0,
                )
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|b| b.1)
            .unwrap_or(0)
    };
    let (k_ours, k_theirs) = (
        select(&|i| fits[i].log_likelihood),
        select(&|i| their_ll[i]),
    );
    let (a, b) = (median(&mut ours), median(&mut theirs));
    println!(
        "EM, K = 1..{max_k} × {restarts} restarts on {samples} × {d} (one core each, median of {repeats})"
    );
    if cfg!(debug_assertions) {
        println!(
            "  (a debug build: quote figures from `cargo run --release -p prehend -- bench em`)"
        );
    }
    println!("  prehend-learn        {a:8.3} s");
    println!(
        "  scikit-learn {:<7} {b:8.3} s",
        reply["sklearn"].as_str().unwrap_or("?")
    );
    println!("  speed-up             {:8.2}×  (goal ≥ 5×)", b / a);
    println!(
        "  log-likelihood: largest relative difference {worst:.1e} over {} fits",
        fits.len()
    );
    println!("  BIC selects K = {k_ours} (ours), K = {k_theirs} (scikit-learn)");
    Ok(0)
}
