//! Fit work items over real processes: `fit-demo` spreads a Gaussian-mixture model selection
//! (K = 1..6 × 5 EM restarts) over two workers as leased, committed items; the coordinator's
//! reduction must equal the same fits run in this process.

mod common;

use std::time::Duration;

use common::*;
use prehend_coordinator::experiments::fit_demo::FitDemo;

#[test]
fn distributed_model_selection_equals_one_process() {
    let mut c = Cluster::new();
    c.start_coordinator(&[]);
    // Throttled, so that neither worker can take every fit before the other leases (with fast
    // EM the whole sweep takes well under a second).
    c.start_worker("w0", &["--throttle-ms", "50"]);
    c.start_worker("w1", &["--throttle-ms", "50"]);
    c.wait_workers(2);
    let id = c.submit("fit-demo");
    let status = c.wait_done(&id, Duration::from_secs(300));
    assert_eq!(status["done"], 30, "{status}");
    assert_eq!(status["failed"], 0, "{status}");
    let results = c.results(&id);
    assert_exactly_once(&results, 30);
    let workers: std::collections::BTreeSet<&str> = results
        .iter()
        .filter_map(|r| r["worker"].as_str())
        .collect();
    assert_eq!(workers.len(), 2, "both workers ran fits: {workers:?}");

    let served = served_body(&c, &id, "selection");

    // The same fits in this process, straight through the learn crate.
    let spec = prehend_protocol::experiment::builtin("fit-demo").unwrap();
    let best = FitDemo::new(&spec).unwrap().fits_in_one_process().unwrap();
    let candidates = served["candidates"].as_array().unwrap();
    assert_eq!(candidates.len(), 6);
    for c in candidates {
        let k = c["k"].as_u64().unwrap() as u32;
        let (ll, restart) = best[&k];
        assert_eq!(
            c["log_likelihood"].as_f64().unwrap().to_bits(),
            ll.to_bits(),
            "K = {k}"
        );
        assert_eq!(c["restart"].as_u64().unwrap() as u32, restart, "K = {k}");
    }
    assert_eq!(
        served["selected"]["k"], 3,
        "the planted mixture has 3 components"
    );
    assert_eq!(status["scores"]["selected_k"], 3.0);
}
