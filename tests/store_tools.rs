//! `prehend store check/export/import`: a user can always get their data out. A real run's
//! store is checked, exported, imported into a new store (whose export is byte-identical), and
//! a coordinator on the imported store serves the experiment as it was.

mod common;

use std::process::Command;
use std::time::Duration;

use common::*;

fn prehend(args: &[&str]) -> std::process::Output {
    Command::new(bin()).args(args).output().unwrap()
}

#[test]
fn a_store_survives_export_and_import_whole() {
    let mut c = Cluster::new();
    let dir = c.dir.path().to_path_buf();
    let original = dir.join("original");
    let run = prehend(&[
        "up",
        "--workers",
        "1",
        "--store",
        original.to_str().unwrap(),
        "--listen",
        &free_endpoint(),
        "--experiment",
        "fit-demo",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );

    let check = prehend(&["store", "check", original.to_str().unwrap()]);
    let table = String::from_utf8_lossy(&check.stdout);
    assert!(check.status.success(), "{table}");
    assert!(
        table.contains("fit-demo-1") && !table.contains("problem"),
        "{table}"
    );

    let first = dir.join("first.jsonl");
    let second = dir.join("second.jsonl");
    let out = prehend(&[
        "store",
        "export",
        original.to_str().unwrap(),
        "--out",
        first.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let imported = c.store();
    let out = prehend(&[
        "store",
        "import",
        first.to_str().unwrap(),
        imported.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = prehend(&[
        "store",
        "export",
        imported.to_str().unwrap(),
        "--out",
        second.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let (a, b) = (
        std::fs::read(&first).unwrap(),
        std::fs::read(&second).unwrap(),
    );
    assert!(a.len() > 1000, "the export holds the run");
    assert!(a == b, "the imported store exports the same bytes");
    assert!(
        prehend(&["store", "check", imported.to_str().unwrap()])
            .status
            .success()
    );

    // Importing over a store that exists is refused, and leaves it alone.
    let again = prehend(&[
        "store",
        "import",
        first.to_str().unwrap(),
        imported.to_str().unwrap(),
    ]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("not empty"));

    // A coordinator on the imported store serves the finished experiment and its model.
    c.start_coordinator(&[]);
    let status = c.wait_done("fit-demo-1", Duration::from_secs(30));
    assert_eq!(status["done"], 30);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let selection = rt.block_on(async {
        let s = c.session().await;
        model(&s, "fit-demo-1", "selection").await
    });
    assert_eq!(selection["log_position"], 30, "{selection}");
    let body: serde_json::Value =
        serde_json::from_str(selection["body"].as_str().unwrap()).unwrap();
    assert!(body["selected"]["k"].as_u64().is_some(), "{body}");
}
