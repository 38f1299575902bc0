//! Gaussian mixture regression against the Python `gmr` package, run as
//! `python3 tests/reference/gmr_ref.py` on a mixture fitted by our EM (3 components on seeded
//! 5-D data), passed to `gmr.GMM(n_components, priors, means, covariances)`. Needs
//! `pip install gmr`; the test FAILS (does not skip) when it is missing.
//!
//! Measured, for several input/output splits and query points (typical samples and points
//! several standard deviations out, where the responsibilities are lopsided):
//! * `GMM.predict(in_indices, X)` (the conditional mean) against [`Conditional::mean`];
//! * `GMM.condition(in_indices, x)`'s priors, per-component means and covariances against our
//!   responsibilities, conditional means and covariances;
//! * the law-of-total-covariance of gmr's conditional (computed in the script with numpy) against
//!   [`Conditional::covariance`];
//!
//! each to 1e-9 relative: `|ours − gmr| ≤ 1e-9 · max(|gmr|, scale)` entrywise, where `scale` is
//! the largest magnitude in that vector or matrix (so entries that cancel to near zero are held
//! to the precision of their neighbours, not to their own tiny magnitude); responsibilities are
//! compared with `scale` = 1e-300, i.e. purely relatively.

mod common;

use common::{floats, rows};

use nalgebra::{DMatrix, DVector};
use prehend_learn::gmm::{EmConfig, fit_restart};
use prehend_learn::gmr::{Conditional, Gmr};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};

const REL: f64 = 1e-9;

/// Standard normal draws (Box–Muller).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// 600 samples in 5-D from 3 planted correlated Gaussians.
fn data(seed: u64) -> DMatrix<f64> {
    let d = 5;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut rows = Vec::new();
    for &size in &[150usize, 200, 250] {
        let mean = DVector::from_fn(d, |_, _| 2.5 * normal(&mut rng));
        let a = DMatrix::from_fn(d, d, |_, _| normal(&mut rng));
        let cov = &a * a.transpose() / d as f64 + DMatrix::identity(d, d) * 0.05;
        let l = cov.cholesky().unwrap().l();
        for _ in 0..size {
            let z = DVector::from_fn(d, |_, _| normal(&mut rng));
            rows.extend((&mean + &l * z).iter());
        }
    }
    DMatrix::from_row_slice(rows.len() / d, d, &rows)
}

fn reference(request: &Value) -> Value {
    let out = common::run_reference("gmr_ref.py", request.to_string().as_bytes(), "gmr");
    serde_json::from_slice(&out).unwrap()
}

/// Worst `|a − b| / max(|b|, scale)` with `scale` the largest `|b|` (or `floor` if given).
fn worst(ours: &[f64], theirs: &[f64], floor: Option<f64>) -> f64 {
    assert_eq!(ours.len(), theirs.len());
    let scale = floor.unwrap_or_else(|| theirs.iter().fold(0.0f64, |m, v| m.max(v.abs())));
    ours.iter()
        .zip(theirs)
        .map(|(a, b)| (a - b).abs() / b.abs().max(scale).max(1e-300))
        .fold(0.0, f64::max)
}

fn flat(m: &DMatrix<f64>) -> Vec<f64> {
    (0..m.nrows())
        .flat_map(|i| m.row(i).iter().copied().collect::<Vec<_>>())
        .collect()
}

#[derive(Default)]
struct Worst {
    predict: f64,
    priors: f64,
    means: f64,
    covariances: f64,
    total: f64,
}

fn compare(c: &Conditional, predicted: &[f64], r: &Value, w: &mut Worst, what: &str) {
    let e = worst(c.mean().as_slice(), predicted, None);
    w.predict = w.predict.max(e);
    assert!(e < REL, "{what}: predict differs by {e:e}");
    let e = worst(&c.responsibilities, &floats(&r["priors"]), Some(1e-300));
    w.priors = w.priors.max(e);
    assert!(e < REL, "{what}: priors differ by {e:e}");
    for (k, (m, theirs)) in c.means.iter().zip(rows(&r["means"])).enumerate() {
        let e = worst(m.as_slice(), &theirs, None);
        w.means = w.means.max(e);
        assert!(e < REL, "{what}: component {k} mean differs by {e:e}");
    }
    let covs = r["covariances"].as_array().unwrap();
    assert_eq!(covs.len(), c.covariances.len());
    for (k, (s, theirs)) in c.covariances.iter().zip(covs).enumerate() {
        let theirs: Vec<f64> = rows(theirs).concat();
        let e = worst(&flat(s), &theirs, None);
        w.covariances = w.covariances.max(e);
        assert!(e < REL, "{what}: component {k} covariance differs by {e:e}");
    }
    let e = worst(
        &flat(&c.covariance()),
        &rows(&r["total_covariance"]).concat(),
        None,
    );
    w.total = w.total.max(e);
    assert!(e < REL, "{what}: total covariance differs by {e:e}");
}

#[test]
fn gmr_matches_the_python_gmr_package() {
    let x = data(7);
    let fit = fit_restart(&x, 3, 5, &EmConfig::default()).unwrap();
    let g = fit.gmm;
    let d = g.dim();
    assert_eq!((d, g.k()), (5, 3));

    // Input splits (in the order the inputs are given; gmr's outputs are the ascending rest).
    let splits: [&[usize]; 5] = [&[0, 1], &[4, 1, 2], &[2], &[0, 1, 2, 3], &[3, 0]];
    // Queries: 8 samples, and 4 points pushed 3–6 standard deviations (per dimension) out.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let n = x.nrows();
    let sd: Vec<f64> = (0..d)
        .map(|j| {
            let col = x.column(j);
            let m = col.mean();
            (col.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n as f64).sqrt()
        })
        .collect();
    let mut queries: Vec<Vec<f64>> = (0..8)
        .map(|_| x.row(rng.random_range(0..n)).iter().copied().collect())
        .collect();
    for s in [3.0, 4.0, 5.0, 6.0] {
        let base: Vec<f64> = x.row(rng.random_range(0..n)).iter().copied().collect();
        queries.push(
            (0..d)
                .map(|j| base[j] + s * sd[j] * if rng.random::<bool>() { 1.0 } else { -1.0 })
                .collect(),
        );
    }

    let cases: Vec<Value> = splits
        .iter()
        .map(|ins| {
            let xs: Vec<Vec<f64>> = queries
                .iter()
                .map(|q| ins.iter().map(|&i| q[i]).collect())
                .collect();
            json!({"in_indices": ins, "X": xs})
        })
        .collect();
    let reply = reference(&json!({"gmm": common::gmm_json(&g), "cases": cases}));
    eprintln!("gmr {}", reply["gmr"]);
    let results = reply["cases"].as_array().unwrap();
    assert_eq!(results.len(), splits.len());

    let mut w = Worst::default();
    let mut lopsided = 0;
    for (ins, (case, result)) in splits.iter().zip(cases.iter().zip(results)) {
        let outs: Vec<usize> = (0..d).filter(|i| !ins.contains(i)).collect();
        let theirs_out: Vec<usize> = result["out_indices"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(outs, theirs_out);
        let r = Gmr::new(&g, ins, &outs).unwrap();
        let predicted = rows(&result["predict"]);
        let conditions = result["conditions"].as_array().unwrap();
        for (q, (xq, (p, cond))) in rows(&case["X"])
            .iter()
            .zip(predicted.iter().zip(conditions))
            .enumerate()
        {
            let c = r.condition(xq).unwrap();
            if c.responsibilities.iter().any(|&h| h > 0.0 && h < 1e-6) {
                lopsided += 1;
            }
            compare(&c, p, cond, &mut w, &format!("inputs {ins:?}, query {q}"));
        }
    }
    eprintln!(
        "worst relative differences: predict {:.2e}, priors {:.2e}, component means {:.2e}, \
         component covariances {:.2e}, total covariance {:.2e} ({lopsided} queries with a \
         responsibility below 1e-6)",
        w.predict, w.priors, w.means, w.covariances, w.total
    );
    assert!(lopsided > 0, "no query exercised tiny responsibilities");
}
