//! McNemar's exact test against `scipy.stats.binomtest` on the discordant pairs, run as
//! `python3 tests/reference/mcnemar_ref.py`. The test FAILS (never skips) without scipy.

mod common;

use prehend_learn::mcnemar::exact_p;

#[test]
fn exact_mcnemar_matches_scipy() {
    // From a handful of pairs to the sizes of a 200-reach arm, balanced and lopsided.
    let pairs: Vec<[u64; 2]> = vec![
        [0, 1],
        [1, 0],
        [3, 9],
        [9, 3],
        [10, 10],
        [11, 10],
        [2, 40],
        [0, 120],
        [60, 95],
        [150, 20],
        [400, 430],
    ];
    let input = serde_json::to_vec(&pairs).unwrap();
    let out = common::run_reference("mcnemar_ref.py", &input, "scipy");
    let reference: Vec<f64> = serde_json::from_slice(&out).unwrap();
    for (&[a, b], p) in pairs.iter().zip(reference) {
        let ours = exact_p(a, b);
        assert!(
            (ours - p).abs() <= 1e-12 * p.max(1e-300) + 1e-300,
            "{a} against {b}: ours {ours:e}, scipy {p:e}"
        );
    }
}
