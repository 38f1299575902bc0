//! Helpers for the multi-process integration tests: real `prehend` processes talking over real
//! Zenoh sessions on loopback.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_prehend")
}

/// The zenohd binary `.ci/run` installs; the tests that need a router fail (never skip)
/// without it.
pub fn zenohd() -> PathBuf {
    let candidates = [
        std::env::var("ZENOHD").ok().map(PathBuf::from),
        std::env::var("HOME")
            .ok()
            .map(|h| PathBuf::from(h).join(".cargo/bin/zenohd")),
        Some(PathBuf::from("/usr/local/bin/zenohd")),
        Some(PathBuf::from("/usr/bin/zenohd")),
    ];
    for c in candidates.into_iter().flatten() {
        if c.exists() {
            return c;
        }
    }
    panic!(
        "zenohd is not installed: run `cargo install zenohd --version 1.10.2 --locked` (as .ci/run does)"
    );
}

/// Runs `command` to completion; panics with `what` and its stderr unless it succeeds.
pub fn run_ok(mut command: Command, what: &str) -> Output {
    let out = command
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot run it: {e}"));
    assert!(
        out.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Waits for `child` to exit; panics with `what` after `timeout`.
pub fn wait_exit(child: &mut Child, timeout: Duration, what: &str) -> std::process::ExitStatus {
    let end = Instant::now() + timeout;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        assert!(Instant::now() < end, "{what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

pub fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind an ephemeral port");
    format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port())
}

/// A child process that is killed (SIGKILL) when dropped, so a failed test leaves nothing behind.
pub struct Proc {
    pub name: String,
    pub child: Child,
}

impl Proc {
    /// `prehend ARGS`, logging to `<log_dir>/<name>.log`.
    pub fn spawn(name: &str, args: &[&str], log_dir: &Path) -> Proc {
        let mut command = Command::new(bin());
        command.args(args);
        Proc::spawn_command(name, command, log_dir)
    }

    /// Any command, logging at info level to `<log_dir>/<name>.log`.
    pub fn spawn_command(name: &str, mut command: Command, log_dir: &Path) -> Proc {
        let log = std::fs::File::create(log_dir.join(format!("{name}.log"))).unwrap();
        let child = command
            .env("PREHEND_LOG", "info")
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("spawning {name}: {e}"));
        Proc {
            name: name.into(),
            child,
        }
    }

    pub fn kill9(&mut self) {
        unsafe { libc::kill(self.child.id() as i32, libc::SIGKILL) };
        let _ = self.child.wait();
    }

    pub fn terminate(&mut self) -> std::process::ExitStatus {
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        self.child.wait().unwrap()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

pub struct Cluster {
    pub dir: tempfile::TempDir,
    pub ep: String,
    pub coordinator: Option<Proc>,
    pub workers: Vec<Proc>,
    /// A zenoh config file every `cli` call passes (the client role's, behind a secured router).
    pub cli_config: Option<String>,
}

impl Drop for Cluster {
    /// On a failing test, print the tail of every process log before the directory goes.
    fn drop(&mut self) {
        if !std::thread::panicking() {
            return;
        }
        let Ok(entries) = std::fs::read_dir(self.dir.path()) else {
            return;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.extension().is_some_and(|e| e == "log") {
                let text = std::fs::read_to_string(&path).unwrap_or_default();
                let tail: Vec<&str> = text.lines().rev().take(25).collect();
                eprintln!("---- {} (last {} lines)", path.display(), tail.len());
                for line in tail.iter().rev() {
                    eprintln!("{line}");
                }
            }
        }
    }
}

impl Cluster {
    pub fn new() -> Cluster {
        Cluster {
            dir: tempfile::tempdir().unwrap(),
            ep: free_endpoint(),
            coordinator: None,
            workers: Vec::new(),
            cli_config: None,
        }
    }

    pub fn store(&self) -> PathBuf {
        self.dir.path().join("store")
    }

    pub fn start_coordinator(&mut self, extra: &[&str]) {
        let store = self.store();
        let mut args = vec![
            "coordinator",
            "--store",
            store.to_str().unwrap(),
            "--listen",
            &self.ep,
        ];
        args.extend_from_slice(extra);
        let n = std::fs::read_dir(self.dir.path())
            .map(|d| d.count())
            .unwrap_or(0);
        self.coordinator = Some(Proc::spawn(
            &format!("coordinator-{n}"),
            &args,
            self.dir.path(),
        ));
        self.wait_ready();
    }

    pub fn start_worker(&mut self, name: &str, extra: &[&str]) {
        let mut args = vec!["worker", "--connect", &self.ep, "--name", name];
        if !extra.contains(&"--threads") {
            args.extend_from_slice(&["--threads", "1"]);
        }
        args.extend_from_slice(extra);
        self.workers.push(Proc::spawn(name, &args, self.dir.path()));
    }

    /// A Zenoh session of the test process itself, connected to the coordinator's endpoint.
    pub async fn session(&self) -> zenoh::Session {
        let options = prehend_protocol::net::NetOptions {
            connect: vec![self.ep.clone()],
            ..Default::default()
        };
        options
            .open()
            .await
            .expect("open a zenoh session to the coordinator")
    }

    /// Polls `prehend status` until the coordinator answers.
    pub fn wait_ready(&self) {
        let deadline = Instant::now() + Duration::from_secs(30);
        while Instant::now() < deadline {
            if self.cli(&["status", "--json"]).status.success() {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        panic!(
            "coordinator did not answer within 30 s; logs in {}",
            self.dir.path().display()
        );
    }

    pub fn cli(&self, args: &[&str]) -> Output {
        let mut all: Vec<&str> = args.to_vec();
        all.extend_from_slice(&["--connect", &self.ep]);
        if let Some(config) = &self.cli_config {
            all.extend_from_slice(&["--zenoh-config", config]);
        }
        Command::new(bin())
            .args(&all)
            .stdin(Stdio::null())
            .output()
            .unwrap()
    }

    /// Waits until `n` workers' liveliness tokens are visible (`prehend workers --json`).
    pub fn wait_workers(&self, n: usize) {
        let deadline = Instant::now() + Duration::from_secs(30);
        while Instant::now() < deadline {
            let out = self.cli(&["workers", "--json"]);
            if out.status.success() {
                let list: Vec<String> =
                    serde_json::from_slice(&out.stdout).expect("workers --json prints a list");
                if list.len() >= n {
                    return;
                }
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        panic!(
            "{n} workers did not come up within 30 s; logs in {}",
            self.dir.path().display()
        );
    }

    pub fn submit(&self, experiment: &str) -> String {
        let out = self.cli(&["submit", experiment]);
        assert!(
            out.status.success(),
            "submit failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let id = String::from_utf8(out.stdout).unwrap().trim().to_string();
        assert!(
            !id.is_empty() && !id.contains('\n'),
            "submit printed more than an id: {id:?}"
        );
        id
    }

    pub fn write_experiment(&self, name: &str, body: &str) -> String {
        let path = self.dir.path().join(format!("{name}.toml"));
        std::fs::write(&path, body).unwrap();
        path.to_str().unwrap().to_string()
    }

    /// Status JSON, or None while the coordinator is unreachable.
    pub fn status(&self, id: &str) -> Option<Value> {
        let out = self.cli(&["status", id, "--json"]);
        out.status
            .success()
            .then(|| serde_json::from_slice(&out.stdout).expect("status --json prints JSON"))
    }

    pub fn results(&self, id: &str) -> Vec<Value> {
        let out = self.cli(&["results", id, "--json"]);
        assert!(
            out.status.success(),
            "results failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).expect("results --json prints a JSON array")
    }

    pub fn wait_for(&self, id: &str, timeout: Duration, pred: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + timeout;
        let mut last = None;
        while Instant::now() < deadline {
            if let Some(s) = self.status(id) {
                if pred(&s) {
                    return s;
                }
                last = Some(s);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        panic!(
            "timed out waiting on {id}; last status {last:?}; logs in {}",
            self.dir.path().display()
        );
    }

    pub fn wait_done(&self, id: &str, timeout: Duration) -> Value {
        let s = self.wait_for(id, timeout, |s| {
            s["state"] != "running" && s["state"] != "queued"
        });
        assert_eq!(s["state"], "done", "{s}");
        s
    }
}

/// Every item done exactly once: `n` items, each done, distinct log positions 0..n.
pub fn assert_exactly_once(results: &[Value], n: usize) {
    assert_eq!(results.len(), n, "item count");
    let mut seqs: Vec<u64> = Vec::new();
    for r in results {
        assert_eq!(r["state"], "done", "{r}");
        assert!(r["attempts"].as_u64().unwrap() >= 1, "{r}");
        assert!(r["outcome"].is_object() || r["outcome"].is_string(), "{r}");
        seqs.push(
            r["seq"]
                .as_u64()
                .expect("committed items have a log position"),
        );
    }
    seqs.sort_unstable();
    let expected: Vec<u64> = (0..n as u64).collect();
    assert_eq!(
        seqs, expected,
        "log positions must be 0..n with no duplicates or gaps"
    );
}

pub fn smoke_file(trials: u64) -> String {
    format!("name = \"smoke-it\"\nkind = \"smoke\"\nseed = 11\ntrials = {trials}\n")
}

/// Reply timeout of the model and policy queries below.
pub const QUERY_TIMEOUT: Duration = Duration::from_secs(10);

/// A served model snapshot (`prehend/models/<id>/<name>`) as JSON.
pub async fn model(s: &zenoh::Session, id: &str, name: &str) -> Value {
    let bytes = prehend_protocol::net::query(
        s,
        &format!("prehend/models/{id}/{name}"),
        None,
        QUERY_TIMEOUT,
    )
    .await
    .unwrap_or_else(|e| panic!("model {name}: {e}"));
    serde_json::from_slice(&bytes).unwrap()
}

/// A served model's JSON body: the `body` text of `prehend/models/<id>/<name>`, parsed. Opens
/// its own session and runtime (for tests that are not async).
pub fn served_body(c: &Cluster, id: &str, name: &str) -> Value {
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let s = c.session().await;
        let snap = model(&s, id, name).await;
        serde_json::from_str(snap["body"].as_str().expect("a model body")).unwrap()
    })
}

/// Asks `prehend/policies/<id>/<policy>`: the answer's bytes, or the error reply's message.
pub async fn ask_policy(
    s: &zenoh::Session,
    id: &str,
    policy: &str,
    q: &str,
) -> Result<Vec<u8>, String> {
    match prehend_protocol::net::query(
        s,
        &format!("prehend/policies/{id}/{policy}"),
        Some(q.as_bytes().to_vec()),
        QUERY_TIMEOUT,
    )
    .await
    {
        Ok(b) => Ok(b),
        Err(prehend_protocol::net::NetError::Remote { message, .. }) => Err(message),
        Err(e) => panic!("{q}: no answer: {e}"),
    }
}
