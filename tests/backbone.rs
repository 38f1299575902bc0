//! The backbone's integration tests (issue: coordinator, workers and store over Zenoh). Each test
//! starts real `prehend` processes talking over real Zenoh sessions on loopback.

mod common;

use std::time::Duration;

use common::*;

#[test]
fn three_workers_complete_300_smoke_trials() {
    let mut c = Cluster::new();
    c.start_coordinator(&[]);
    for i in 0..3 {
        c.start_worker(&format!("w{i}"), &[]);
    }
    c.wait_workers(3);
    let file = c.write_experiment("smoke300", &smoke_file(300));
    let id = c.submit(&file);
    let status = c.wait_done(&id, Duration::from_secs(120));
    assert_eq!(status["done"], 300);
    assert_eq!(status["total"], 300);
    assert_eq!(status["failed"], 0);
    assert_eq!(status["kind"], "smoke");
    assert_eq!(status["phase"], "trials");
    let results = c.results(&id);
    assert_exactly_once(&results, 300);
    // Real physics came back: a resting object above the table top.
    for r in &results {
        let z = r["outcome"]["smoke"]["rest_position"][2].as_f64().unwrap();
        assert!(z > 0.0 && z < 0.4, "{r}");
    }
    // The work was shared (on a loaded machine one worker may start late and get nothing).
    let mut workers: Vec<&str> = results
        .iter()
        .map(|r| r["worker"].as_str().unwrap())
        .collect();
    workers.sort_unstable();
    workers.dedup();
    assert!(workers.len() >= 2, "only {workers:?} ran trials");
    assert!(
        workers.iter().all(|w| ["w0", "w1", "w2"].contains(w)),
        "{workers:?}"
    );
}

/// `results` in pages (`?from=<item>;limit=<n>`): the pages cover every item once, in order, as
/// the whole listing does; a page past the end is empty; bad page parameters get an error that
/// names them.
#[test]
fn results_come_in_pages() {
    let mut c = Cluster::new();
    c.start_coordinator(&[]);
    c.start_worker("w0", &[]);
    c.wait_workers(1);
    let file = c.write_experiment("smoke25", &smoke_file(25));
    let id = c.submit(&file);
    c.wait_done(&id, Duration::from_secs(120));
    let whole = c.results(&id);
    assert_exactly_once(&whole, 25);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let s = c.session().await;
        let key = format!("prehend/experiments/{id}/results");
        let page = |params: String| {
            let (s, key) = (&s, &key);
            async move {
                prehend_protocol::net::query_with(s, key, &params, None, Duration::from_secs(10))
                    .await
            }
        };
        let mut paged = Vec::new();
        let mut sizes = Vec::new();
        let mut from = 0;
        loop {
            let bytes = page(format!("from={from};limit=7")).await.unwrap();
            let items: Vec<serde_json::Value> = serde_json::from_slice(&bytes).unwrap();
            let Some(last) = items.last() else { break };
            from = last["item"].as_u64().unwrap() + 1;
            sizes.push(items.len());
            paged.extend(items);
        }
        assert_eq!(sizes, [7, 7, 7, 4]);
        assert_eq!(paged, whole);
        for (params, needle) in [("limit=0", "limit=0"), ("from=x", "from=x")] {
            match page(params.to_string()).await {
                Err(prehend_protocol::net::NetError::Remote { message, .. }) => {
                    assert!(message.contains(needle), "{params}: {message}")
                }
                other => panic!("{params}: {other:?}"),
            }
        }
    });
}

#[test]
fn kill_9_a_worker_mid_run_loses_and_duplicates_nothing() {
    let mut c = Cluster::new();
    // A lease deadline far beyond the test: only the liveliness token's loss can reclaim.
    c.start_coordinator(&["--lease-timeout", "600"]);
    for i in 0..3 {
        c.start_worker(&format!("w{i}"), &["--throttle-ms", "10"]);
    }
    let id = c.submit(&c.write_experiment("smoke300", &smoke_file(300)));
    c.wait_for(&id, Duration::from_secs(60), |s| {
        s["done"].as_u64().unwrap() >= 60
    });
    c.workers[1].kill9();
    let status = c.wait_done(&id, Duration::from_secs(120));
    assert_eq!(status["done"], 300);
    let results = c.results(&id);
    assert_exactly_once(&results, 300);
    // The killed worker held a batch: its items were reclaimed and run again elsewhere.
    assert!(
        results.iter().any(|r| r["attempts"].as_u64().unwrap() >= 2),
        "no item was reclaimed"
    );
    assert!(
        results
            .iter()
            .all(|r| r["worker"] != "w1" || r["seq"].as_u64().is_some())
    );
}

#[test]
fn kill_9_the_coordinator_repeatedly_keeps_every_acked_outcome() {
    let mut c = Cluster::new();
    // A small planning window and frequent checkpoints: each restart resumes from a
    // checkpoint, replays a tail and plans the rest as the run goes.
    let bounded = ["--plan-window", "64", "--checkpoint-every", "25"];
    c.start_coordinator(&bounded);
    for i in 0..2 {
        c.start_worker(&format!("w{i}"), &["--throttle-ms", "10"]);
    }
    let id = c.submit(&c.write_experiment("smoke300", &smoke_file(300)));
    let mut seen: Vec<serde_json::Value> = Vec::new();
    for threshold in [40u64, 110, 180] {
        c.wait_for(&id, Duration::from_secs(60), |s| {
            s["done"].as_u64().unwrap() >= threshold
        });
        // What the coordinator reports as done has been flushed before it was acknowledged.
        seen = c
            .results(&id)
            .into_iter()
            .filter(|r| r["state"] == "done")
            .collect();
        c.coordinator.as_mut().unwrap().kill9();
        std::thread::sleep(Duration::from_millis(300));
        c.start_coordinator(&bounded);
        let after = c.results(&id);
        for before in &seen {
            let item = before["item"].as_u64().unwrap() as usize;
            assert_eq!(
                after[item]["state"], "done",
                "acked item {item} lost by the kill"
            );
            assert_eq!(
                after[item]["outcome"], before["outcome"],
                "item {item} changed"
            );
            assert_eq!(
                after[item]["seq"], before["seq"],
                "item {item} moved in the log"
            );
        }
    }
    let status = c.wait_done(&id, Duration::from_secs(180));
    assert_eq!(status["done"], 300);
    assert!(!seen.is_empty());
    assert_exactly_once(&c.results(&id), 300);
}

#[test]
fn a_frozen_worker_loses_its_lease_at_the_deadline_and_its_late_report_is_a_duplicate() {
    let mut c = Cluster::new();
    c.start_coordinator(&["--lease-timeout", "2"]);
    c.start_worker("frozen", &["--throttle-ms", "20"]);
    c.wait_workers(1);
    let id = c.submit(&c.write_experiment("smoke120", &smoke_file(120)));
    c.wait_for(&id, Duration::from_secs(60), |s| {
        s["done"].as_u64().unwrap() >= 5
    });
    // SIGSTOP: the process (and its liveliness token) stays, but it stops working.
    unsafe { libc::kill(c.workers[0].child.id() as i32, libc::SIGSTOP) };
    c.start_worker("healthy", &[]);
    let status = c.wait_done(&id, Duration::from_secs(120));
    assert_eq!(status["done"], 120);
    let before = c.results(&id);
    assert!(
        before.iter().any(|r| r["attempts"].as_u64().unwrap() >= 2),
        "the frozen lease was never reclaimed"
    );
    // Thaw it: it finishes its stale batch and reports it; every result must be a duplicate.
    unsafe { libc::kill(c.workers[0].child.id() as i32, libc::SIGCONT) };
    std::thread::sleep(Duration::from_secs(3));
    let after = c.results(&id);
    assert_exactly_once(&after, 120);
    assert_eq!(before, after, "a late report changed committed results");
}

#[test]
fn worker_sigterm_finishes_or_returns_its_batch() {
    let mut c = Cluster::new();
    c.start_coordinator(&[]);
    c.start_worker("w0", &["--throttle-ms", "20"]);
    let id = c.submit(&c.write_experiment("smoke100", &smoke_file(100)));
    c.wait_for(&id, Duration::from_secs(60), |s| {
        s["done"].as_u64().unwrap() >= 10
    });
    let code = c.workers[0].terminate();
    assert!(code.success(), "worker exited with {code:?} on SIGTERM");
    // Nothing it held is stuck in a lease: a new worker finishes the run well before the
    // 30 s lease deadline could have reclaimed anything.
    c.start_worker("w1", &[]);
    let status = c.wait_done(&id, Duration::from_secs(25));
    assert_eq!(status["done"], 100);
    assert_exactly_once(&c.results(&id), 100);
}

#[test]
fn null_builtin_runs_10000_trials() {
    let mut c = Cluster::new();
    c.start_coordinator(&[]);
    c.start_worker("w0", &["--threads", "2"]);
    let id = c.submit("null");
    let status = c.wait_done(&id, Duration::from_secs(120));
    assert_eq!(status["done"], 10_000);
    assert_eq!(status["kind"], "null");
}

#[test]
fn malformed_experiment_files_are_refused_with_line_and_field() {
    let mut c = Cluster::new();
    c.start_coordinator(&[]);
    let file = c.write_experiment("typo", "name = \"x\"\nkind = \"smoke\"\ntrails = 3\n");
    let out = c.cli(&["submit", &file]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 3") && err.contains("trails"), "{err}");
    assert!(out.stdout.is_empty(), "nothing on stdout when submit fails");
    let out = c.cli(&["submit", "no-such-builtin"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("neither a built-in"));
    // The coordinator never saw either.
    let list: serde_json::Value =
        serde_json::from_slice(&c.cli(&["status", "--json"]).stdout).unwrap();
    assert_eq!(list, serde_json::json!([]));
}

#[test]
fn client_without_coordinator_gets_a_clear_error() {
    let c = Cluster::new();
    let out = c.cli(&["status"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&c.ep), "{err}");
}
