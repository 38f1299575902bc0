//! A store written before the kind registry (schema 3, by the previous release; the fixture is
//! `tests/fixtures/store-schema3.tar.gz`: a 12-trial smoke run, a tiny haptic run and
//! grasp-demo) is refused with a message that names the migration command; `prehend store
//! migrate` copies it, and a coordinator on the copy serves the same counts and runs the
//! re-queued haptic experiment to the end.

mod common;

use std::process::Command;
use std::time::Duration;

use common::*;

#[test]
fn an_old_store_is_refused_then_migrated() {
    let mut c = Cluster::new();
    let old = c.dir.path().join("old");
    std::fs::create_dir_all(&old).unwrap();
    let fixture = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/fixtures/store-schema3.tar.gz"
    );
    let untar = Command::new("tar")
        .args(["xzf", fixture, "-C", old.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(untar.success());

    // The coordinator refuses it and says what to do.
    let o = Command::new(bin())
        .args([
            "coordinator",
            "--store",
            old.to_str().unwrap(),
            "--listen",
            &c.ep,
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("schema version 3"), "{err}");
    assert!(err.contains("prehend store migrate"), "{err}");

    // Migrating into a non-empty directory is refused; into a new one it works.
    let migrate = |to: &std::path::Path| {
        Command::new(bin())
            .args([
                "store",
                "migrate",
                old.to_str().unwrap(),
                to.to_str().unwrap(),
            ])
            .output()
            .unwrap()
    };
    assert!(!migrate(&old).status.success());
    let store = c.store();
    let o = migrate(&store);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("copied s-1: spec, items and 12 logged outcomes"),
        "{err}"
    );
    assert!(
        err.contains("copied grasp-demo-3: spec, items and 120 logged outcomes"),
        "{err}"
    );
    assert!(err.contains("re-queued tiny-haptic-2"), "{err}");

    c.start_coordinator(&[]);
    let s = c.status("s-1").unwrap();
    assert_eq!(
        (s["state"].as_str(), s["done"].as_u64()),
        (Some("done"), Some(12)),
        "{s}"
    );
    assert_eq!(s["spec"]["trials"], 12);
    assert_exactly_once(&c.results("s-1"), 12);
    let g = c.status("grasp-demo-3").unwrap();
    assert_eq!(g["done"], 120, "{g}");
    assert!(
        g["scores"]["score_mean/cylinder/T12"].as_f64().unwrap() > 0.5,
        "{g}"
    );

    // The re-queued haptic experiment runs from its spec; new ids do not reuse old numbers.
    c.start_worker("w0", &[]);
    let h = c.wait_done("tiny-haptic-2", Duration::from_secs(300));
    assert_eq!(h["done"], h["total"], "{h}");
    let id = c.submit("smoke");
    let n: u64 = id.rsplit('-').next().unwrap().parse().unwrap();
    assert!(n > 3, "{id}");
}
