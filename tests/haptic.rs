//! The haptic experiment over real processes (issue 4): a coordinator and two workers run the
//! built-in `haptic-quick` configuration end to end. Then, over a real Zenoh session:
//! * the learned policy beats the random native controller on the test set by the margin below;
//! * policy queries with malformed or unknown states get clear error replies;
//! * after a `kill -9` of the coordinator, recovery from its checkpoint serves the very same
//!   Q-tables (postcard bytes) and dynamic models as before;
//! * `prehend report` writes the Markdown report and its figures.

mod common;

use std::time::Duration;

use common::*;
use prehend_protocol::net::{self, NetError};
use serde_json::Value;

const T: Duration = Duration::from_secs(10);

/// The learned policy's mean score must exceed the random native controller's by this much on
/// the same test objects (measured on haptic-quick, seed 1: see docs/haptic.md).
const MEAN_SCORE_MARGIN: f64 = 0.1;

async fn ask(s: &zenoh::Session, id: &str, q: &str) -> Result<Value, String> {
    ask_policy(s, id, "haptic", q)
        .await
        .map(|b| serde_json::from_slice(&b).unwrap())
}

#[test]
fn quick_haptic_experiment_learns_serves_replays_and_reports() {
    let mut c = Cluster::new();
    // Checkpoints along the way (the kind's learned state and counters, every 500 outcomes)
    // and at the end, so that the restart below resumes from one.
    c.start_coordinator(&["--checkpoint-every", "500"]);
    c.start_worker("w0", &[]);
    c.start_worker("w1", &[]);
    c.wait_workers(2);
    let id = c.submit("haptic-quick");
    let status = c.wait_done(&id, Duration::from_secs(900));
    assert_eq!(status["kind"], "haptic");
    assert_eq!(status["done"], status["total"]);
    let sc = &status["scores"];
    let learned = sc["learned_mean_score"].as_f64().unwrap();
    let native = sc["native_mean_score"].as_f64().unwrap();
    eprintln!("scores: {sc}");
    assert!(
        learned > native + MEAN_SCORE_MARGIN,
        "learned mean score {learned} does not beat native {native} by {MEAN_SCORE_MARGIN}"
    );
    assert!(
        sc["learned_above_0.7"].as_f64().unwrap() > sc["native_above_0.7"].as_f64().unwrap(),
        "{sc}"
    );
    // The ε-threshold arm ran with a threshold of the models phase's grid per family, and
    // every arm has its per-family scores.
    for f in ["cylinder", "rect-prism", "tri-prism"] {
        let tau = sc[format!("epsilon_threshold/tau/{f}")].as_f64().unwrap();
        assert!(
            [0.0, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0].contains(&tau),
            "{f}: {tau}"
        );
        for arm in ["learned", "native", "oracle", "threshold"] {
            assert!(
                sc[format!("above_0.7/{arm}/{f}")].is_f64(),
                "{arm} {f}: {sc}"
            );
        }
        // The threshold arm cuts the oracle's trials short on the same objects: never more
        // probes per object, so never a larger median.
        let probes = |arm: &str| sc[format!("median_probes/{arm}/{f}")].as_f64().unwrap();
        assert!(probes("threshold") <= probes("oracle"), "{f}: {sc}");
    }

    let rt = tokio::runtime::Runtime::new().unwrap();
    let (tables, models) = rt.block_on(async {
        let s = c.session().await;
        // Well-formed queries: the start state, a pattern, a raw history.
        let a = ask(&s, &id, r#"{"run": 0, "controller": null}"#)
            .await
            .unwrap();
        assert!(a["greedy"].is_string(), "{a}");
        assert_eq!(a["values"].as_array().unwrap().len(), 5);
        let a = ask(
            &s,
            &id,
            r#"{"run": 1, "controller": "t12", "pattern": [], "band": -1}"#,
        )
        .await
        .unwrap();
        assert!(a["greedy"].is_string(), "{a}");
        let a = ask(
            &s,
            &id,
            r#"{"controller": "t1", "history": [[0.8, -0.2], [0.6, -0.2], [0.5, -0.1]]}"#,
        )
        .await
        .unwrap();
        assert_eq!(a["state"]["controller"], "t1", "{a}");
        // Malformed and unknown states.
        for (q, needle) in [
            ("{", "policy query"),
            (r#"{"run": 0, "controler": "t1"}"#, "controler"),
            (
                r#"{"run": 99, "controller": "t1", "pattern": []}"#,
                "no learning run 99",
            ),
            (r#"{"controller": "t1", "pattern": [4000000]}"#, "unknown"),
            (r#"{"controller": "t1", "pattern": [5, 2]}"#, "sorted"),
            (r#"{"controller": null, "pattern": [0]}"#, "start state"),
            (r#"{"controller": "t7", "pattern": []}"#, "t7"),
            (r#"{"controller": "t1", "pattern": []}"#, "carry the ε band"),
            (
                r#"{"controller": "t1", "history": [[1.0, "x"]]}"#,
                "policy query",
            ),
            (r#"{"history": [[0.1, 0.2]]}"#, "needs the 'controller'"),
        ] {
            let err = ask(&s, &id, q).await.expect_err(q);
            assert!(err.contains(needle), "{q}: '{err}' lacks '{needle}'");
        }
        let err = match net::query(&s, &format!("prehend/policies/{id}/other"), None, T).await {
            Err(NetError::Remote { message, .. }) => message,
            other => panic!("{other:?}"),
        };
        assert!(err.contains("haptic"), "{err}");
        // Listing names every policy the kind serves (the same declaration serves them).
        let listed = net::query(&s, &format!("prehend/policies/{id}"), None, T)
            .await
            .unwrap();
        let listed: Vec<String> = serde_json::from_slice(&listed).unwrap();
        assert_eq!(listed, ["haptic"]);

        let q = model(&s, &id, "q-table").await;
        let m = model(&s, &id, "dynamic-models").await;
        assert_eq!(q["log_position"], status["done"]);
        (q, m)
    });
    let body = |v: &Value| -> Value { serde_json::from_str(v["body"].as_str().unwrap()).unwrap() };
    let hex_of = |v: &Value| -> Vec<String> {
        body(v)["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["postcard_hex"].as_str().unwrap().to_string())
            .collect()
    };
    let before = hex_of(&tables);
    assert_eq!(before.len(), 3);
    assert!(body(&models)["models_kept"].as_u64().unwrap() > 0);

    // Kill the coordinator; its replacement rebuilds everything from the last checkpoint (and
    // the log after it, if any).
    c.coordinator.as_mut().unwrap().kill9();
    c.start_coordinator(&[]);
    let (tables2, models2) = rt.block_on(async {
        let s = c.session().await;
        (
            model(&s, &id, "q-table").await,
            model(&s, &id, "dynamic-models").await,
        )
    });
    assert_eq!(hex_of(&tables2), before, "replayed Q-tables differ");
    assert_eq!(tables2["version"], tables["version"]);
    assert_eq!(models2["body"], models["body"], "replayed models differ");

    // The report.
    let out = c.dir.path().join("report");
    let o = c.cli(&["report", &id, "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("1−μ₀ > 0.7") && md.contains("paper"), "{md}");
    for png in ["learning_curves.png", "phase_portraits.png"] {
        let meta = std::fs::metadata(out.join(png)).unwrap();
        assert!(meta.len() > 1000, "{png} is too small");
    }
}
