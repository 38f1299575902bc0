//! Seed 004's canonical-grasp selection over real processes: `canonical-quick` runs the
//! teleoperation trials and then every (candidate, restart) fit as leased, committed items.
//! One worker and three workers (throttled, so that each takes fits) give the same served
//! selection, bit for bit: restarts are seeded by what they are, not by who runs them.

mod common;

use std::collections::BTreeSet;
use std::time::Duration;

use common::*;
use serde_json::Value;

fn run(workers: usize) -> (Value, Value) {
    let mut c = Cluster::new();
    c.start_coordinator(&[]);
    for i in 0..workers {
        c.start_worker(&format!("w{i}"), &["--throttle-ms", "5"]);
    }
    c.wait_workers(workers);
    let id = c.submit("canonical-quick");
    let status = c.wait_done(&id, Duration::from_secs(600));
    assert_eq!(status["failed"], 0, "{status}");
    // Fits the kind rejected on validation count in its own score.
    assert_eq!(status["scores"]["failed"], 0.0, "{status}");
    let results = c.results(&id);
    let n = results.len();
    assert_exactly_once(&results, n);
    let ran: BTreeSet<&str> = results
        .iter()
        .filter_map(|r| r["worker"].as_str())
        .collect();
    assert_eq!(ran.len(), workers, "every worker ran items: {ran:?}");
    let served = served_body(&c, &id, "selection");
    (served, status)
}

#[test]
fn the_selection_is_the_same_on_one_and_three_workers() {
    let (one, status) = run(1);
    let (three, _) = run(3);
    assert_eq!(one, three);
    // 2 objects × (1 demonstration + 2 finger models × 27 candidates × 3 restarts).
    assert_eq!(status["done"], 326, "{status}");
    let objects = one["objects"].as_array().unwrap();
    assert_eq!(objects.len(), 2);
    for o in objects {
        let selections = o["selections"].as_array().unwrap();
        assert_eq!(selections.len(), 6, "{o}");
        assert!(o["canonical_grasps"].is_array(), "{o}");
    }
    // The rail's clusters are its five families (a sixth may take the transition samples).
    // Their types need more samples than the quick run has: workers/sim/tests/canonical_recovery.rs.
    let clusters = status["scores"]["rail/clusters"].as_f64().unwrap();
    assert!((5.0..=6.0).contains(&clusters), "{status}");
    assert!(
        status["scores"]["rail/ari"].as_f64().unwrap() > 0.9,
        "{status}"
    );
}
