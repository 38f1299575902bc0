//! Reproducible runs (issue "One experiment kind, one slice"): the same spec and seed give the
//! same results bit for bit, whatever the number of workers and their speed. `haptic-quick` runs
//! once with one worker and once with three, one of them throttled; the report, the Q-tables and
//! the dynamic models must be identical.

mod common;

use std::time::Duration;

use common::*;
use prehend_protocol::net;
use serde_json::Value;

const T: Duration = Duration::from_secs(10);

/// The served bodies that must not depend on the schedule.
fn results(c: &Cluster, id: &str) -> Vec<(String, Value)> {
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let s = c.session().await;
        let mut out = Vec::new();
        for name in ["report", "q-table", "dynamic-models"] {
            let bytes = net::query(&s, &format!("prehend/models/{id}/{name}"), None, T)
                .await
                .unwrap_or_else(|e| panic!("model {name}: {e}"));
            let snap: Value = serde_json::from_slice(&bytes).unwrap();
            let body: Value = serde_json::from_str(snap["body"].as_str().unwrap()).unwrap();
            out.push((name.to_string(), body));
        }
        let bytes = net::query(&s, &format!("prehend/experiments/{id}/report"), None, T)
            .await
            .unwrap();
        out.push(("document".into(), serde_json::from_slice(&bytes).unwrap()));
        out
    })
}

fn run(workers: &[(&str, &[&str])]) -> Vec<(String, Value)> {
    let mut c = Cluster::new();
    c.start_coordinator(&[]);
    for (name, extra) in workers {
        c.start_worker(name, extra);
    }
    c.wait_workers(workers.len());
    let id = c.submit("haptic-quick");
    let status = c.wait_done(&id, Duration::from_secs(1200));
    assert_eq!(status["done"], status["total"], "{status}");
    results(&c, &id)
}

#[test]
fn haptic_quick_gives_the_same_results_on_one_and_three_workers() {
    let one = run(&[("solo", &[])]);
    let three = run(&[("w0", &[]), ("w1", &[]), ("slow", &["--throttle-ms", "3"])]);
    for ((name, a), (_, b)) in one.iter().zip(&three) {
        assert!(a == b, "{name} differs between 1 and 3 workers");
    }
    // The comparison is not vacuous: the runs learned something.
    let report = &one[0].1;
    assert_eq!(report["complete"], true, "{report}");
    assert!(report["rows"].as_array().unwrap().len() > 4);
}
