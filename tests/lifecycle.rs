//! Processes end when they should and listen only where asked: `prehend up` takes its workers
//! with it however it ends (SIGTERM, SIGKILL), a worker or client opens no listener of its own,
//! and a worker whose coordinator stays away retries at a bounded rate.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;

/// Processes whose parent is `pid` (from /proc).
fn children(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(child) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{child}/stat")) else {
            continue;
        };
        // pid (comm) state ppid ...: comm may hold spaces, so split after the last ')'.
        let after = &stat[stat.rfind(')').unwrap() + 2..];
        let ppid: u32 = after.split(' ').nth(1).unwrap().parse().unwrap();
        if ppid == pid {
            out.push(child);
        }
    }
    out
}

fn alive(pid: u32) -> bool {
    // A zombie is gone for our purpose (its parent has not reaped it yet).
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| !s[s.rfind(')').unwrap() + 2..].starts_with('Z'))
        .unwrap_or(false)
}

fn wait_until(timeout: Duration, what: &str, mut ok: impl FnMut() -> bool) {
    let end = Instant::now() + timeout;
    while !ok() {
        assert!(Instant::now() < end, "timed out waiting: {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Starts `prehend up` with two workers on a long smoke run; returns it and the pids of its
/// children (the coordinator and both workers) once all three run.
fn up(dir: &Path) -> (Proc, Vec<u32>) {
    let file = dir.join("long.toml");
    std::fs::write(&file, smoke_file(20_000)).unwrap();
    let store = dir.join("store");
    let ep = free_endpoint();
    let p = Proc::spawn(
        "up",
        &[
            "up",
            "--workers",
            "2",
            "--store",
            store.to_str().unwrap(),
            "--listen",
            &ep,
            "--experiment",
            file.to_str().unwrap(),
        ],
        dir,
    );
    let pid = p.child.id();
    wait_until(
        Duration::from_secs(60),
        "a coordinator and two worker processes",
        || children(pid).len() == 3,
    );
    (p, children(pid))
}

#[test]
fn prehend_up_stopped_by_sigterm_stops_its_workers() {
    let dir = tempfile::tempdir().unwrap();
    let (mut p, workers) = up(dir.path());
    std::thread::sleep(Duration::from_secs(2));
    unsafe { libc::kill(p.child.id() as i32, libc::SIGTERM) };
    let status = wait_exit(
        &mut p.child,
        Duration::from_secs(10),
        "prehend up did not exit within 10 s of SIGTERM during a run",
    );
    assert_eq!(status.code(), Some(130), "prehend up exits 130 on a signal");
    for w in workers {
        assert!(!alive(w), "child {w} outlived prehend up");
    }
    let log = std::fs::read_to_string(dir.path().join("up.log")).unwrap();
    assert!(log.contains("signal received"), "{log}");
}

#[test]
fn prehend_up_killed_takes_its_workers_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let (mut p, workers) = up(dir.path());
    p.kill9();
    wait_until(
        Duration::from_secs(15),
        "the coordinator and workers to exit",
        || workers.iter().all(|&w| !alive(w)),
    );
}

/// Socket inodes of `pid` in the LISTEN state (from /proc/<pid>/fd and /proc/net/tcp{,6}).
fn listening(pid: u32) -> usize {
    let inodes: Vec<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .flatten()
        .filter_map(|e| std::fs::read_link(e.path()).ok())
        .filter_map(|l| {
            let l = l.to_string_lossy().to_string();
            l.strip_prefix("socket:[")
                .and_then(|s| s.strip_suffix(']'))
                .map(String::from)
        })
        .collect();
    ["tcp", "tcp6", "udp", "udp6"]
        .iter()
        .flat_map(|t| {
            std::fs::read_to_string(format!("/proc/{pid}/net/{t}"))
                .unwrap_or_default()
                .lines()
                .skip(1)
                .map(|l| l.split_whitespace().map(String::from).collect::<Vec<_>>())
                .collect::<Vec<_>>()
        })
        // tcp: state 0A is LISTEN; udp: any bound socket (07) receives.
        .filter(|f| f.len() > 9 && (f[3] == "0A" || f[3] == "07") && inodes.contains(&f[9]))
        .count()
}

fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    let f: Vec<&str> = stat[stat.rfind(')').unwrap() + 2..].split(' ').collect();
    // utime and stime are fields 14 and 15 of stat, 12 and 13 after "pid (comm) ".
    let ticks: f64 = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
    ticks / unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64
}

#[test]
fn workers_and_clients_listen_nowhere_and_an_orphan_worker_waits_quietly() {
    let mut c = Cluster::new();
    c.start_coordinator(&[]);
    c.start_worker("w1", &["--throttle-ms", "50"]);
    c.wait_workers(1);
    // A run that lasts (50 ms a trial) for a client to watch.
    let id = c.submit(&c.write_experiment("slow", &smoke_file(1000)));
    let coordinator = c.coordinator.as_ref().unwrap().child.id();
    assert!(
        listening(coordinator) >= 1,
        "the coordinator listens (the check can see it)"
    );
    assert_eq!(
        listening(c.workers[0].child.id()),
        0,
        "the worker opened a listener"
    );
    // A client that stays connected while it watches the run opens none either.
    let mut watch = Command::new(bin())
        .args(["watch", &id, "--connect", &c.ep])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    assert!(matches!(watch.try_wait(), Ok(None)), "watch ended early");
    assert_eq!(listening(watch.id()), 0, "a client opened a listener");
    let _ = watch.kill();
    let _ = watch.wait();

    // With the coordinator gone, the worker backs off to one lease attempt every few seconds.
    c.coordinator.as_mut().unwrap().kill9();
    let w = c.workers[0].child.id();
    std::thread::sleep(Duration::from_secs(3));
    let before = cpu_seconds(w);
    std::thread::sleep(Duration::from_secs(8));
    let used = cpu_seconds(w) - before;
    assert!(
        used < 0.25,
        "an orphan worker used {used:.2} s of CPU in 8 s"
    );
    assert!(alive(w), "the worker keeps waiting");
}

/// A client with no coordinator, and a second `prehend up` on a busy port, say what is wrong in
/// our words: no Zenoh source paths, no "listening on" before the failure.
#[test]
fn user_facing_errors_name_the_cause_in_our_words() {
    let nowhere = free_endpoint();
    let out = Command::new(bin())
        .args(["status", "--connect", &nowhere])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("nothing answered at"), "{err}");
    assert!(!err.contains(".rs:") && !err.contains(".cargo"), "{err}");

    let mut c = Cluster::new();
    c.start_coordinator(&[]);
    let store = c.dir.path().join("second");
    let out = Command::new(bin())
        .args(["up", "--workers", "1", "--store", store.to_str().unwrap()])
        .args(["--listen", &c.ep, "--experiment", "smoke"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("cannot listen on") && !err.contains("listening on"),
        "{err}"
    );
}

/// A panic in a handler (a bug; injected here) does not leave a coordinator that never answers
/// again: it exits with status 70, and a restart on the same store serves at once.
#[test]
fn a_panicking_handler_ends_the_coordinator_and_a_restart_recovers() {
    let mut c = Cluster::new();
    let store = c.store();
    let mut command = Command::new(bin());
    command
        .args(["coordinator", "--store", store.to_str().unwrap()])
        .args(["--listen", &c.ep])
        .env("PREHEND_INJECT_PANIC", "boom-1");
    let mut coordinator = Proc::spawn_command("panicking", command, c.dir.path());
    c.wait_ready();
    let id = c.submit("smoke");
    let out = c.cli(&["status", "boom-1"]);
    assert!(
        !out.status.success(),
        "the query that panicked gets no answer"
    );
    let status = wait_exit(
        &mut coordinator.child,
        Duration::from_secs(20),
        "the coordinator lives on after a panic",
    );
    assert_eq!(status.code(), Some(70));
    let text = std::fs::read_to_string(c.dir.path().join("panicking.log")).unwrap();
    assert!(text.contains("the experiments task panicked"), "{text}");
    c.start_coordinator(&[]);
    assert!(
        c.status(&id).is_some(),
        "the restarted coordinator serves the experiment"
    );
}

/// A worker that comes back under the same name before its old process is known gone keeps its
/// new leases: the old process's departure reclaims nothing while the name is alive.
#[test]
fn a_second_process_under_a_workers_name_keeps_its_leases() {
    let mut c = Cluster::new();
    // The dead process's own leases come back by their deadline: keep it short.
    c.start_coordinator(&["--lease-timeout", "3"]);
    c.start_worker("twin", &["--throttle-ms", "100"]);
    c.wait_workers(1);
    let file = c.write_experiment("twins", &smoke_file(60));
    let id = c.submit(&file);
    c.wait_for(&id, Duration::from_secs(30), |s| {
        s["done"].as_u64() > Some(2)
    });
    c.start_worker("twin", &["--throttle-ms", "100"]);
    std::thread::sleep(Duration::from_secs(2));
    c.workers[0].kill9();
    let status = c.wait_done(&id, Duration::from_secs(120));
    assert_eq!(status["done"], 60);
    assert_exactly_once(&c.results(&id), 60);
    // Whether Zenoh reports the old token's end at all while the name lives on (1.10 does not:
    // one token key, one liveliness) or the coordinator finds the name still alive, nothing of
    // the name's leases is reclaimed: no "worker left".
    let log = std::fs::read_to_string(c.dir.path().join("coordinator-0.log")).unwrap();
    assert!(
        !log.contains("worker left"),
        "the live name lost its leases: {log}"
    );
}

/// `prehend up --replicates` runs the experiment once per seed, named `<name>-s<seed>`, and
/// writes every score's mean and 95% interval over the seeds beside each seed's value.
#[test]
fn prehend_up_replicates_an_experiment_and_summarises_the_seeds() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("small.toml");
    std::fs::write(&file, smoke_file(30)).unwrap();
    let store = dir.path().join("store");
    let out = Command::new(bin())
        .args(["up", "--workers", "1", "--store", store.to_str().unwrap()])
        .args([
            "--listen",
            &free_endpoint(),
            "--experiment",
            file.to_str().unwrap(),
        ])
        .args(["--replicates", "3..4"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    for id in ["smoke-it-s3-1", "smoke-it-s4-2"] {
        assert!(stdout.contains(id), "{stdout}");
    }
    let md =
        std::fs::read_to_string(store.join("reports/smoke-it-replicates/replicates.md")).unwrap();
    assert!(md.contains("2 replicates at master seeds 3, 4"), "{md}");
    // The mean contacts row: mean of the two seeds' values, and an interval around it.
    let row = md
        .lines()
        .find(|l| l.starts_with("| `mean_contacts` |"))
        .unwrap_or_else(|| panic!("{md}"));
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    let num = |s: &str| s.parse::<f64>().unwrap();
    let (mean, a, b) = (num(cells[2]), num(cells[4]), num(cells[5]));
    assert!((mean - (a + b) / 2.0).abs() < 2e-3, "{row}");
    assert!(cells[3].starts_with('['), "{row}");
}
