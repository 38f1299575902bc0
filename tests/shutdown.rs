//! The coordinator never hangs on its store: a stalled commit group trips the watchdog (status
//! 70, the stage named, nothing lost) and a restart finishes the work exactly once; `prehend
//! up` restarts its coordinator itself; and a SIGTERM stops `prehend up --serve` within 10 s.

mod common;

use std::process::Command;
use std::time::{Duration, Instant};

use common::*;

/// A coordinator whose `n`-th commit-group flush blocks for ever (fault injection), with a
/// watchdog bound of `stall_timeout` seconds.
fn stalling_coordinator(c: &Cluster, n: u32, stall_timeout: &str) -> (Proc, std::path::PathBuf) {
    let marker = c.dir.path().join("stalled");
    let mut command = Command::new(bin());
    command
        .args(["coordinator", "--store", c.store().to_str().unwrap()])
        .args(["--listen", &c.ep, "--stall-timeout", stall_timeout])
        .env(
            "PREHEND_INJECT_STALL",
            format!("commit group/flush:{n}:{}", marker.display()),
        );
    let p = Proc::spawn_command("stalling", command, c.dir.path());
    c.wait_ready();
    (p, marker)
}

/// `prehend status` (stdout, then stderr) once the injected stall has begun.
fn status_once_stalled(c: &Cluster, marker: &std::path::Path) -> String {
    let end = Instant::now() + Duration::from_secs(120);
    while !marker.exists() {
        assert!(Instant::now() < end, "the injected stall never came");
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = c.cli(&["status"]);
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn a_stalled_commit_is_shown_then_stopped_and_a_restart_finishes_exactly_once() {
    let mut c = Cluster::new();
    // A bound long enough for a cold `prehend status` on a loaded machine to see the stall.
    let (mut coordinator, marker) = stalling_coordinator(&c, 1, "20");
    c.start_worker("w1", &[]);
    c.wait_workers(1);
    let id = c.submit(&c.write_experiment("stall", &smoke_file(80)));
    // Before the watchdog fires, `prehend status` shows the waiting report and the stage.
    let text = status_once_stalled(&c, &marker);
    assert!(
        text.contains("waiting for their commit") && text.contains("commit group"),
        "{text}"
    );
    assert!(text.contains("in 'flush'"), "{text}");
    let status = wait_exit(
        &mut coordinator.child,
        Duration::from_secs(60),
        "the watchdog did not stop the stalled coordinator",
    );
    assert_eq!(status.code(), Some(70));
    let log = std::fs::read_to_string(c.dir.path().join("stalling.log")).unwrap();
    assert!(
        log.contains("the commit group (") && log.contains("stuck in stage 'flush'"),
        "{log}"
    );
    assert!(log.contains("(before it: commit "), "{log}");
    // Restarted on the same store, the coordinator finishes the experiment exactly once: the
    // stuck group's results were never acknowledged, so the worker sends them again.
    c.start_coordinator(&[]);
    let done = c.wait_done(&id, Duration::from_secs(180));
    assert_eq!(done["done"], 80);
    assert_exactly_once(&c.results(&id), 80);
}

#[test]
fn prehend_up_restarts_a_coordinator_its_watchdog_stopped() {
    let mut c = Cluster::new();
    let marker = c.dir.path().join("stalled");
    let file = c.write_experiment("stall-up", &smoke_file(60));
    let out = Command::new(bin())
        .args([
            "up",
            "--workers",
            "1",
            "--store",
            c.store().to_str().unwrap(),
        ])
        .args(["--listen", &c.ep, "--experiment", &file])
        // Every commit group of the run has this bound, restarts included: room for slow
        // fsyncs on a loaded machine.
        .env("PREHEND_STALL_TIMEOUT", "8")
        .env(
            "PREHEND_INJECT_STALL",
            format!("commit group/flush:1:{}", marker.display()),
        )
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(marker.exists(), "the stall was never injected: {err}");
    assert!(
        err.contains("the coordinator stopped with status 70")
            && err.contains("stuck in stage 'flush'")
            && err.contains("restarting it on the same store"),
        "{err}"
    );
    // The store holds every trial exactly once.
    c.start_coordinator(&[]);
    let list = c.cli(&["status", "--json"]);
    let list: serde_json::Value = serde_json::from_slice(&list.stdout).unwrap();
    let id = list[0]["id"].as_str().unwrap().to_string();
    assert_eq!(list[0]["state"], "done", "{list}");
    assert_exactly_once(&c.results(&id), 60);
}

/// `prehend up --serve` after the vision and canonical quick runs (the runs that outlived a
/// SIGTERM for an hour, and for 30 s, before the store's flushes were made blocking) stops
/// within 10 s of SIGTERM, and the store opens again.
#[test]
fn prehend_up_serve_stops_within_10_s_of_sigterm() {
    let c = Cluster::new();
    let mut up = Proc::spawn(
        "up",
        &[
            "up",
            "--serve",
            "--workers",
            "2",
            "--store",
            c.store().to_str().unwrap(),
            "--listen",
            &c.ep,
            "--experiment",
            "vision-quick",
            "--experiment",
            "canonical-quick",
        ],
        c.dir.path(),
    );
    let log = c.dir.path().join("up.log");
    let end = Instant::now() + Duration::from_secs(900);
    loop {
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        if text.contains("press Ctrl-C to stop") {
            break;
        }
        assert!(
            up.child.try_wait().unwrap().is_none(),
            "prehend up ended before serving: {text}"
        );
        assert!(Instant::now() < end, "the runs did not finish: {text}");
        std::thread::sleep(Duration::from_millis(200));
    }
    // Served: a client query answers.
    let out = c.cli(&["status"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let t0 = Instant::now();
    unsafe { libc::kill(up.child.id() as i32, libc::SIGTERM) };
    let status = wait_exit(
        &mut up.child,
        Duration::from_secs(10),
        "prehend up --serve did not exit within 10 s of SIGTERM",
    );
    let took = t0.elapsed();
    let text = std::fs::read_to_string(&log).unwrap();
    assert_eq!(status.code(), Some(0), "{text}");
    assert!(
        !text.contains("killed"),
        "something had to be killed: {text}"
    );
    eprintln!("prehend up --serve stopped {took:?} after SIGTERM");
    // The store reopens and serves both experiments as done.
    let mut c = c;
    c.start_coordinator(&[]);
    let list = c.cli(&["status", "--json"]);
    let list: serde_json::Value = serde_json::from_slice(&list.stdout).unwrap();
    let states: Vec<&str> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["state"].as_str().unwrap())
        .collect();
    assert_eq!(states, ["done", "done"], "{list}");
}

/// A coordinator whose store work is stuck (a submission's flush that never returns, injected)
/// still stops within 10 s of SIGTERM, and says what was running.
#[test]
fn a_coordinator_stuck_in_a_flush_stops_within_10_s_of_sigterm() {
    let c = Cluster::new();
    let marker = c.dir.path().join("stalled");
    let mut command = Command::new(bin());
    command
        .args(["coordinator", "--store", c.store().to_str().unwrap()])
        .args(["--listen", &c.ep, "--stall-timeout", "120"])
        .env(
            "PREHEND_INJECT_STALL",
            format!("flush/flush:1:{}", marker.display()),
        );
    let mut coordinator = Proc::spawn_command("stuck", command, c.dir.path());
    c.wait_ready();
    // The submission's flush blocks: the client gets no answer, but other queries do.
    let mut submit = Command::new(bin())
        .args(["submit", "smoke", "--connect", &c.ep])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let text = status_once_stalled(&c, &marker);
    assert!(
        text.contains("flush (of a submission or an experiment's end) in 'flush'"),
        "{text}"
    );
    let t0 = Instant::now();
    unsafe { libc::kill(coordinator.child.id() as i32, libc::SIGTERM) };
    wait_exit(
        &mut coordinator.child,
        Duration::from_secs(10),
        "a coordinator stuck in a flush did not exit within 10 s of SIGTERM",
    );
    eprintln!("stopped {:?} after SIGTERM", t0.elapsed());
    let _ = submit.kill();
    let _ = submit.wait();
}
