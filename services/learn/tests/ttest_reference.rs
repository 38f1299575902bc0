//! The paired two-tailed t-test against `scipy.stats.ttest_rel` and Student's t tail against
//! `scipy.stats.t.sf`, run as `python3 tests/reference/ttest_ref.py`. The test FAILS (never
//! skips) without scipy.

mod common;

use prehend_learn::ttest::{mean_interval, paired, two_tailed};
use serde_json::{Value, json};

fn sample(n: usize, phase: f64, scale: f64, shift: f64) -> Vec<f64> {
    (0..n)
        .map(|i| shift + scale * ((i as f64 * 1.618 + phase).sin() + 0.3 * (i as f64 * 0.7).cos()))
        .collect()
}

#[test]
fn paired_t_tests_match_scipy() {
    let pairs = vec![
        (sample(10, 0.0, 5.0, 20.0), sample(10, 0.4, 5.0, 23.0)),
        (sample(100, 1.0, 12.0, 30.0), sample(100, 1.3, 12.0, 31.0)),
        (sample(1000, 2.0, 20.0, 40.0), sample(1000, 2.1, 20.0, 38.5)),
        (vec![1.0, 2.0, 4.0], vec![1.5, 2.1, 3.0]),
    ];
    let tails = [
        [0.5, 3.0],
        [2.2, 9.0],
        [4.0, 99.0],
        [7.5, 999.0],
        [1.3, 1.5],
        [30.0, 5.0],
    ];
    let means = vec![
        vec![0.93, 0.95, 0.98, 0.96, 0.97],
        vec![1.0, 2.0],
        sample(30, 0.3, 2.0, 5.0),
        vec![3.0, 3.0, 3.0],
    ];
    let input = json!({"pairs": pairs, "t": tails, "means": means});
    let out = common::run_reference("ttest_ref.py", input.to_string().as_bytes(), "scipy");
    let reference: Value = serde_json::from_slice(&out).unwrap();
    for ((a, b), r) in pairs.iter().zip(reference["pairs"].as_array().unwrap()) {
        let ours = paired(a, b).unwrap();
        let (t, p) = (r[0].as_f64().unwrap(), r[1].as_f64().unwrap());
        assert!(
            (ours.t - t).abs() < 1e-10 * t.abs().max(1.0),
            "t: ours {}, scipy {t}",
            ours.t
        );
        assert!(
            (ours.p - p).abs() < 1e-10 * p.max(1e-300) + 1e-15,
            "p: ours {}, scipy {p}",
            ours.p
        );
    }
    // 95% intervals of a mean (replicate summaries) against scipy's t.interval; scipy gives
    // NaN bounds for values that do not vary, ours collapse onto the mean.
    for (x, r) in means.iter().zip(reference["means"].as_array().unwrap()) {
        let (mean, lo, hi) = mean_interval(x).unwrap();
        match (r[0].as_f64(), r[1].as_f64()) {
            (Some(l), Some(h)) => assert!(
                (lo - l).abs() < 1e-9 && (hi - h).abs() < 1e-9,
                "{x:?}: ours ({lo}, {hi}), scipy ({l}, {h})"
            ),
            _ => assert_eq!((lo, hi), (mean, mean), "{x:?}"),
        }
    }
    for (&[t, df], r) in tails.iter().zip(reference["t"].as_array().unwrap()) {
        let p = r.as_f64().unwrap();
        let ours = two_tailed(t, df);
        assert!(
            (ours - p).abs() < 1e-10 * p + 1e-300,
            "t {t}, df {df}: ours {ours}, scipy {p}"
        );
    }
}
