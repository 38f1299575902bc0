//! Runs a reference implementation in Python (`tests/reference/<script>`), input on stdin,
//! answer on stdout. A missing Python package fails the test with the pip command to run; it
//! never skips.

use std::io::Write;
use std::process::{Command, Stdio};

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
