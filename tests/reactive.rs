//! Seed 002's reactive reaching over real processes: `reactive-quick` records the demonstration
//! on a worker, the coordinator fits and stores the motor primitives, and every arm's reaches
//! run in rapier on two workers while the coordinator is killed with -9 and restarted. Each
//! trial is done exactly once, the served model is the same before and after the replay, the
//! static preshape touches clutter more often than the reactive reach, the `reach` policy
//! answers over Zenoh (and refuses bad queries with clear errors), and the report has its
//! figure.

mod common;

use std::time::{Duration, Instant};

use common::*;
use serde_json::Value;

const GOOD: &str =
    r#"{"start": [-0.35, 0.04, 0.22], "goal": [-0.09, 0.0, 0.15], "approach": [1, 0, -0.25]}"#;

#[test]
fn reactive_quick_survives_a_restart_and_serves_reaches() {
    let mut c = Cluster::new();
    c.start_coordinator(&[]);
    for i in 0..2 {
        c.start_worker(&format!("w{i}"), &["--throttle-ms", "20"]);
    }
    c.wait_workers(2);
    let id = c.submit("reactive-quick");
    // Once the model is stored and some reaches are in, kill the coordinator mid-run.
    let deadline = Instant::now() + Duration::from_secs(300);
    let before = loop {
        let s = c.status(&id).expect("status");
        if s["done"].as_u64().unwrap() >= 8 {
            break served_body(&c, &id, "reach");
        }
        assert!(Instant::now() < deadline, "no progress: {s}");
        std::thread::sleep(Duration::from_millis(100));
    };
    c.coordinator.as_mut().unwrap().kill9();
    c.start_coordinator(&[]);
    let status = c.wait_done(&id, Duration::from_secs(600));
    assert_eq!(status["failed"], 0, "{status}");
    assert_eq!(status["total"], 31, "{status}");
    assert_exactly_once(&c.results(&id), 31);
    assert_eq!(served_body(&c, &id, "reach"), before);
    let score = |k: &str| status["scores"][k].as_f64().unwrap();
    for arm in ["fields", "static-preshape", "no-fields"] {
        assert_eq!(score(&format!("n/{arm}")), 10.0, "{status}");
    }
    assert!(
        score("clutter_contact/static-preshape") > score("clutter_contact/fields"),
        "{status}"
    );

    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let s = c.session().await;
        let reply: Value =
            serde_json::from_slice(&ask_policy(&s, &id, "reach", GOOD).await.unwrap()).unwrap();
        assert_eq!(reply["fields"], "none", "{reply}");
        assert!(reply["note"].as_str().unwrap().contains("no field acts"));
        let end = reply["palm_position"]
            .as_array()
            .unwrap()
            .last()
            .unwrap()
            .clone();
        let end: Vec<f64> = serde_json::from_value(end).unwrap();
        let goal = [-0.09, 0.0, 0.15];
        let miss: f64 = end
            .iter()
            .zip(goal)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(miss < 0.01, "ends {miss} m from the goal");
        assert_eq!(reply["apertures"][0].as_array().unwrap().len(), 3);
        let with_edges = GOOD.replace(
            "}",
            r#", "obstacles": [{"position": [-0.22, -0.05, 0.18], "direction": [0, 0, 1]}]}"#,
        );
        let reply: Value =
            serde_json::from_slice(&ask_policy(&s, &id, "reach", &with_edges).await.unwrap())
                .unwrap();
        assert_eq!(reply["fields"], "active", "{reply}");
        for (q, needle) in [
            (
                r#"{"start": [NaN, 0, 0], "goal": [0.3, 0, 0], "approach": [1, 0, 0]}"#,
                "expected JSON like",
            ),
            (
                r#"{"start": [0, 0, 0], "goal": [0.3, 0, 0], "approach": [0, 0, 0]}"#,
                "approach has zero length",
            ),
            (
                r#"{"start": [0, 0, 0], "goal": [2, 0, 0], "approach": [1, 0, 0]}"#,
                "out of reach",
            ),
            ("\u{0}\u{1}", "expected JSON like"),
        ] {
            let e = ask_policy(&s, &id, "reach", q).await.unwrap_err();
            assert!(e.contains(needle), "{q}: {e}");
        }
        let e = ask_policy(&s, "no-such-experiment", "reach", GOOD)
            .await
            .unwrap_err();
        assert!(e.contains("no-such-experiment"), "{e}");
    });

    let out = c.dir.path().join("report");
    let o = c.cli(&["report", &id, "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("paper: static preshape") && md.contains("clutter contact"),
        "{md}"
    );
    let png = out.join("reactive-paths.png");
    assert!(std::fs::metadata(&png).unwrap().len() > 1000, "{png:?}");

    // Item 1 is seed 5000's reach with both fields: drawn, and recorded for rerun, whose own
    // reader must accept the file and find the scene, the descriptors and the fields in it.
    let show = c.dir.path().join("show");
    let rrd = show.join("reach.rrd");
    let o = c.cli(&[
        "trial",
        "show",
        &id,
        "1",
        "--out",
        show.to_str().unwrap(),
        "--rrd",
        rrd.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::metadata(show.join("reach.png")).unwrap().len() > 1000);
    let rerun = |args: &[&str]| {
        let out = std::process::Command::new("rerun")
            .args(args)
            .output()
            .expect("the rerun CLI (pip install rerun-sdk)");
        assert!(
            out.status.success(),
            "rerun {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    rerun(&["rrd", "verify", rrd.to_str().unwrap()]);
    let printed = rerun(&["rrd", "print", rrd.to_str().unwrap()]);
    for entity in [
        "/world/object/shape",
        "/world/clutter/0",
        "/world/hand/tips",
        "/world/ecvd/obstacles",
        "/world/fields/reach_push",
        "/world/dmp/planned_path",
    ] {
        assert!(printed.contains(entity), "{entity} is not in the recording");
    }
    // A grasp-kind item has no recording to make: a clear refusal.
    let o = c.cli(&[
        "trial",
        "show",
        &id,
        "0",
        "--out",
        show.to_str().unwrap(),
        "--rrd",
        rrd.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--rrd records reactive reaches"));
}
