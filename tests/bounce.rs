//! The example kind (`bounce`, docs/architecture.md "Adding a kind") end to end over real
//! processes: the coordinator leases drops to two workers, they run them in rapier, the
//! coordinator commits and absorbs them (and is killed with -9 and restarted halfway), and the
//! served model and policy answer over Zenoh.
//!
//! References the kind did not write: the physics' closed form (a ball with restitution e
//! rebounds to e² times its drop height) and the least-squares fit recomputed here from the
//! logged outcomes.

mod common;

use std::time::{Duration, Instant};

use common::*;
use serde_json::Value;

#[test]
fn bounce_quick_learns_the_restitution_and_answers_drop_heights() {
    let mut c = Cluster::new();
    c.start_coordinator(&[]);
    for i in 0..2 {
        c.start_worker(&format!("w{i}"), &["--throttle-ms", "50"]);
    }
    c.wait_workers(2);
    let id = c.submit("bounce-quick");
    let deadline = Instant::now() + Duration::from_secs(120);
    while c.status(&id).expect("status")["done"].as_u64().unwrap() < 10 {
        assert!(Instant::now() < deadline, "no progress");
        std::thread::sleep(Duration::from_millis(50));
    }
    c.coordinator.as_mut().unwrap().kill9();
    c.start_coordinator(&[]);
    let status = c.wait_done(&id, Duration::from_secs(300));
    assert_eq!(status["failed"], 0, "{status}");
    let results = c.results(&id);
    assert_exactly_once(&results, 40);

    // The fit, recomputed from the logged outcomes.
    let (mut hh, mut hr) = (0.0, 0.0);
    for r in &results {
        let h = r["outcome"]["drop"]["height"].as_f64().unwrap();
        let rebound = r["outcome"]["drop"]["rebound"].as_f64().unwrap();
        assert!((0.1..=1.0).contains(&h), "{r}");
        hh += h * h;
        hr += h * rebound;
    }
    let model = served_body(&c, &id, "restitution");
    let ratio = model["rebound_ratio"].as_f64().unwrap();
    assert!(
        (ratio - hr / hh).abs() < 1e-9,
        "{model} against {}",
        hr / hh
    );
    assert_eq!(model["drops"], 40, "{model}");
    // The closed form: e = 0.6. Rapier's contact solver loses about 3% of the rebound height
    // (workers/sim/src/kinds/bounce), so e comes out near 0.59.
    let e = model["restitution"].as_f64().unwrap();
    assert!((e - 0.6).abs() < 0.02, "{model}");
    assert!(model["residual_rms_m"].as_f64().unwrap() < 0.01, "{model}");

    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let s = c.session().await;
        let answer = ask_policy(&s, &id, "drop-height", r#"{"rebound": 0.18}"#)
            .await
            .unwrap();
        let answer: Value = serde_json::from_slice(&answer).unwrap();
        let height = answer["height"].as_f64().unwrap();
        assert!((height - 0.18 / ratio).abs() < 1e-9, "{answer}");
        for (q, needle) in [
            (r#"{"rebound": -1}"#, "must be in (0, 5]"),
            (r#"{"rebound": 1e400}"#, "expected JSON"),
            (r#"{"rebound": 0.2, "spin": 1}"#, "unknown field"),
            ("\u{0}\u{1}", "expected JSON"),
        ] {
            let e = ask_policy(&s, &id, "drop-height", q).await.unwrap_err();
            assert!(e.contains(needle), "{q}: {e}");
        }
        let e = ask_policy(&s, &id, "bounce-height", r#"{"rebound": 0.2}"#)
            .await
            .unwrap_err();
        assert!(e.contains("drop-height"), "{e}");
    });
}
