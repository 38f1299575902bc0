//! Seed 004's canonical-grasp selection over real processes: `canonical-quick` runs the
//! teleoperation trials and then every (candidate, restart) fit as leased, committed items.
//! One worker and three workers (throttled, so that each takes fits) give the same served
//! selection, bit for bit: restarts are seeded by what they are, not by who runs them. Then
//! the reach-and-grasp trials run in rapier, the `canonical-grasps` policy answers over Zenoh
//! (and refuses bad queries), a coordinator killed with -9 replays the same selection, and the
//! report has its figures.

mod common;

use std::collections::BTreeSet;
use std::time::Duration;

use common::*;
use serde_json::Value;

fn run(workers: usize) -> (Value, Value, Cluster, String) {
    let mut c = Cluster::new();
    // Checkpoints along the way (every 10 outcomes) and at the end: the restart below
    // resumes from the last one.
    // One secret for both runs: the demonstrations are drawn from it, so that the two
    // clusters (two stores) fit the same data.
    c.start_coordinator(&["--checkpoint-every", "10", "--secret", "7"]);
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
    (served, status, c, id)
}

#[test]
fn the_selection_is_the_same_on_one_and_three_workers() {
    let (one, status, mut c, id) = run(1);
    let (three, _, _, _) = run(3);
    assert_eq!(one, three);
    // Every item ran, the grasp trials included, and the total is exact once they are planned.
    assert_eq!(status["done"], status["total"], "{status}");
    let objects = one["objects"].as_array().unwrap();
    assert_eq!(objects.len(), 2);
    for o in objects {
        let selections = o["selections"].as_array().unwrap();
        assert_eq!(selections.len(), 6, "{o}");
        assert!(o["canonical_grasps"].is_array(), "{o}");
        // canonical-quick: 4 trials per cluster of the paper's mixture, 12 random grasps.
        let paper = &selections[0];
        let clusters = paper["chosen"]["clusters"].as_u64().unwrap();
        assert_eq!(paper["grasps"]["trials"], 4 * clusters, "{paper}");
        assert_eq!(o["random_grasps"]["trials"], 12, "{o}");
    }
    // The rail's clusters are its five families (a sixth may take the transition samples).
    // Their types need more samples than the quick run has: workers/sim/tests/canonical_recovery.rs.
    let clusters = status["scores"]["rail/clusters"].as_f64().unwrap();
    assert!((5.0..=6.0).contains(&clusters), "{status}");
    assert!(
        status["scores"]["rail/ari"].as_f64().unwrap() > 0.9,
        "{status}"
    );
    // The rail's concentrated Watson clusters (its scripted families; at this size some
    // families come out as girdles, whose nearest orientation grasps worse) hold their grasps,
    // and more often than random grasps do.
    let rail = objects.iter().find(|o| o["object"] == "rail").unwrap();
    let components = rail["canonical_grasps"].as_array().unwrap();
    let tallies = rail["selections"][0]["grasps_per_cluster"]
        .as_array()
        .unwrap();
    let (mut held, mut trials) = (0, 0);
    for (c, t) in components.iter().zip(tallies) {
        if c["girdle"] == false && c["kappa"].as_f64().unwrap() >= 100.0 {
            held += t["successes"].as_u64().unwrap();
            trials += t["trials"].as_u64().unwrap();
        }
    }
    let random = status["scores"]["rail/random_success"].as_f64().unwrap();
    assert!(
        trials >= 8 && held * 5 >= trials * 4,
        "{held}/{trials}: {rail}"
    );
    assert!(
        held as f64 / trials as f64 > random,
        "{held}/{trials} vs random {random}"
    );

    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let s = c.session().await;
        let reply = ask_policy(
            &s,
            &id,
            "canonical-grasps",
            r#"{"object": "hammer", "position": [0.4, 0.1, 0.8], "orientation": [0, 0, 0, 1]}"#,
        )
        .await
        .unwrap();
        let reply: Value = serde_json::from_slice(&reply).unwrap();
        let targets = reply["targets"].as_array().unwrap();
        assert_eq!(targets.len() as u64, reply["clusters"].as_u64().unwrap());
        assert!(targets.iter().all(|t| t["trials"] == 4), "{reply}");
        for (q, needle) in [
            (
                r#"{"object": "hammer", "position": [0, 0, 0], "orientation": [0, 0, 0.5, 0.5]}"#,
                "unit quaternion",
            ),
            (
                r#"{"object": "anvil", "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}"#,
                "unknown object",
            ),
            (
                r#"{"object": "hammer", "position": [NaN, 0, 0], "orientation": [0, 0, 0, 1]}"#,
                "expected JSON",
            ),
        ] {
            let e = ask_policy(&s, &id, "canonical-grasps", q)
                .await
                .unwrap_err();
            assert!(e.contains(needle), "{q}: {e}");
        }
    });

    // A coordinator killed with -9 resumes from its checkpoint into the same selection and
    // tallies.
    c.coordinator.as_mut().unwrap().kill9();
    // Another secret on a store whose experiments were drawn with one is refused, clearly,
    // before the coordinator serves anything.
    let store = c.store();
    let o = std::process::Command::new(bin())
        .args(["coordinator", "--store", store.to_str().unwrap()])
        .args(["--listen", "tcp/127.0.0.1:0", "--secret", "8"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.contains("another secret"),
        "{stderr}"
    );
    c.start_coordinator(&["--checkpoint-every", "10"]);
    assert_eq!(served_body(&c, &id, "selection"), one);

    let out = c.dir.path().join("report");
    let o = c.cli(&["report", &id, "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("random grasps (baseline)") && md.contains("grasp success"),
        "{md}"
    );
    // Finished, the report says where the demonstrations came from, and never the secret.
    assert!(
        md.contains("coordinator's secret") && !md.contains("secret 7"),
        "{md}"
    );
    for object in ["rail", "hammer"] {
        let png = out.join(format!("canonical-{object}.png"));
        assert!(std::fs::metadata(&png).unwrap().len() > 1000, "{png:?}");
    }
}
