//! A run through a real zenohd router: coordinator and workers in client mode with the shipped
//! deploy/ configs. `.ci/run` installs zenohd; this test fails (never skips) when it is missing.

mod common;

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use common::*;

fn deploy(file: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy")
        .join(file)
        .to_str()
        .unwrap()
        .to_string()
}

#[test]
fn smoke_run_through_a_zenohd_router() {
    let mut c = Cluster::new();
    let router_log = std::fs::File::create(c.dir.path().join("zenohd.log")).unwrap();
    let router = Command::new(zenohd())
        .args([
            "--config",
            &deploy("zenohd.json5"),
            "--listen",
            &c.ep,
            "--no-multicast-scouting",
        ])
        .stdout(router_log.try_clone().unwrap())
        .stderr(router_log)
        .spawn()
        .expect("start zenohd");
    let mut router = Proc {
        name: "zenohd".into(),
        child: router,
    };
    std::thread::sleep(Duration::from_millis(500));

    let store = c.store();
    let coordinator_args = [
        "coordinator",
        "--store",
        store.to_str().unwrap(),
        "--zenoh-config",
        &deploy("coordinator.json5"),
        "--connect",
        &c.ep,
    ];
    c.coordinator = Some(Proc::spawn("coordinator", &coordinator_args, c.dir.path()));
    for i in 0..2 {
        let name = format!("rw{i}");
        let args = [
            "worker",
            "--zenoh-config",
            &deploy("worker.json5"),
            "--connect",
            &c.ep,
            "--name",
            &name,
            "--threads",
            "1",
        ];
        c.workers.push(Proc::spawn(&name, &args, c.dir.path()));
    }
    c.wait_ready();
    let id = c.submit(&c.write_experiment("smoke60", &smoke_file(60)));
    let status = c.wait_done(&id, Duration::from_secs(120));
    assert_eq!(status["done"], 60);
    assert_exactly_once(&c.results(&id), 60);
    // The router carried it all: it is still up, and only it listens on the endpoint.
    assert!(
        router.child.try_wait().unwrap().is_none(),
        "zenohd exited; see zenohd.log"
    );
}
