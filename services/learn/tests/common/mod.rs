//! Runs a reference implementation in Python (`tests/reference/<script>`), input on stdin,
//! answer on stdout. A missing Python package fails the test with the pip command to run; it
//! never skips. Also the JSON forms the reference scripts read.

// Each test binary uses only part of this module.
#![allow(dead_code)]

use std::io::Write;
use std::process::{Command, Stdio};

use nalgebra::DMatrix;
use prehend_learn::gmm::Gmm;
use serde_json::{Value, json};

/// A matrix as a JSON array of rows.
pub fn rows_json(m: &DMatrix<f64>) -> Value {
    json!(
        (0..m.nrows())
            .map(|i| m.row(i).iter().copied().collect::<Vec<f64>>())
            .collect::<Vec<_>>()
    )
}

/// A JSON array of numbers.
pub fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// A JSON array of arrays of numbers.
pub fn rows(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().unwrap().iter().map(floats).collect()
}

/// A mixture as `{weights, means, covariances}`, the reference scripts' form.
pub fn gmm_json(g: &Gmm) -> Value {
    json!({
        "weights": g.weights,
        "means": g.means.iter().map(|m| m.iter().copied().collect::<Vec<f64>>()).collect::<Vec<_>>(),
        "covariances": g.covariances.iter().map(rows_json).collect::<Vec<_>>(),
    })
}

pub fn run_reference(script: &str, input: &[u8], packages: &str) -> Vec<u8> {
    let path = format!("{}/tests/reference/{script}", env!("CARGO_MANIFEST_DIR"));
    let mut child = Command::new("python3")
        .arg(&path)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 must be installed for the reference cross-checks");
    child.stdin.take().unwrap().write_all(input).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "reference script {script} failed (pip install {packages}):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}
