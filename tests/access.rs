//! The secured deployment of deploy/secure/: a real zenohd router that accepts only mutual-TLS
//! links and enforces per-role access control, with the coordinator, workers and clients as
//! separate processes holding certificates from `make-test-ca.sh`. Authorised roles run an
//! experiment over TLS; peers without a certificate, with another CA's certificate or with the
//! wrong role are denied, including look-alike queryables, forged worker liveliness tokens and
//! forged progress events.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use common::*;
use prehend_protocol::net::NetOptions;
use zenoh::query::QueryTarget;

fn secure_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/secure")
}

/// Runs the shipped script: a CA, one certificate per role, and the shipped configs.
fn make_ca(dir: &Path) {
    let mut script = Command::new("bash");
    script.arg(secure_dir().join("make-test-ca.sh")).arg(dir);
    run_ok(script, "make-test-ca.sh failed");
}

struct Secured {
    c: Cluster,
    tls: PathBuf,
    _router: Proc,
}

impl Secured {
    fn config(&self, role: &str) -> String {
        self.tls.join(format!("{role}.json5")).display().to_string()
    }

    /// The router, the coordinator and `workers` workers, each with its role's certificate;
    /// the test's `prehend` commands run as clients.
    fn start(workers: usize, coordinator_extra: &[&str]) -> Secured {
        let mut c = Cluster::new();
        let port = c.ep.rsplit(':').next().unwrap().to_string();
        // The router's certificate names localhost; clients check it against the endpoint.
        c.ep = format!("tls/localhost:{port}");
        let tls = c.dir.path().join("tls");
        make_ca(&tls);
        let mut router = Command::new(zenohd());
        router.args([
            "--config",
            tls.join("zenohd.json5").to_str().unwrap(),
            "--listen",
            &c.ep,
        ]);
        let router = Proc::spawn_command("zenohd", router, c.dir.path());
        wait_listening(&format!("127.0.0.1:{port}"));
        let mut s = Secured {
            c,
            tls,
            _router: router,
        };
        s.c.cli_config = Some(s.config("client"));
        let store = s.c.store();
        let coordinator_config = s.config("coordinator");
        let mut coordinator = vec![
            "coordinator",
            "--store",
            store.to_str().unwrap(),
            "--zenoh-config",
            &coordinator_config,
            "--connect",
            &s.c.ep,
        ];
        coordinator.extend_from_slice(coordinator_extra);
        s.c.coordinator = Some(Proc::spawn("coordinator", &coordinator, s.c.dir.path()));
        for i in 0..workers {
            s.start_worker(&format!("sw{i}"), &[]);
        }
        s.c.wait_ready();
        s.c.wait_workers(workers);
        s
    }

    /// A worker with the worker role's certificate.
    fn start_worker(&mut self, name: &str, extra: &[&str]) {
        let worker_config = self.config("worker");
        let mut args = vec![
            "worker",
            "--zenoh-config",
            &worker_config,
            "--connect",
            &self.c.ep,
            "--name",
            name,
            "--threads",
            "1",
        ];
        args.extend_from_slice(extra);
        self.c
            .workers
            .push(Proc::spawn(name, &args, self.c.dir.path()));
    }

    fn router_log(&self) -> String {
        std::fs::read_to_string(self.c.dir.path().join("zenohd.log")).unwrap_or_default()
    }

    /// A session of the test process under `config`, through the router.
    async fn session(&self, config: &str) -> zenoh::Session {
        NetOptions {
            config_file: Some(config.into()),
            connect: vec![self.c.ep.clone()],
            fail_after: Some(Duration::from_secs(5)),
            ..Default::default()
        }
        .open()
        .await
        .unwrap_or_else(|e| panic!("open a session as {config}: {e}"))
    }

    /// `prehend ARGS` as the given role (config file), through the router.
    fn cli_as(&self, config: &str, args: &[&str]) -> std::process::Output {
        let mut all = args.to_vec();
        all.extend_from_slice(&["--connect", &self.c.ep, "--zenoh-config", config]);
        Command::new(bin()).args(&all).output().unwrap()
    }
}

fn wait_listening(addr: &str) {
    let end = Instant::now() + Duration::from_secs(20);
    while std::net::TcpStream::connect(addr).is_err() {
        assert!(Instant::now() < end, "zenohd did not listen on {addr}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn worker_names(s: &Secured) -> Vec<String> {
    let out = s.c.cli(&["workers", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Replies of one GET; none when the router drops the query.
async fn replies(session: &zenoh::Session, key: &str, target: QueryTarget) -> usize {
    let replies = session
        .get(key)
        .target(target)
        .timeout(Duration::from_millis(1500))
        .await
        .unwrap();
    let mut n = 0;
    while replies.recv_async().await.is_ok() {
        n += 1;
    }
    n
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn authorised_roles_run_an_experiment_over_mutual_tls() {
    let s = Secured::start(2, &[]);
    // The client role may subscribe to progress: it sees the run's events.
    let client = s.session(&s.config("client")).await;
    let events = Arc::new(AtomicUsize::new(0));
    let seen = events.clone();
    let _progress = client
        .declare_subscriber("prehend/experiments/*/progress")
        .callback(move |_| {
            seen.fetch_add(1, Ordering::SeqCst);
        })
        .await
        .unwrap();
    let id =
        s.c.submit(&s.c.write_experiment("smoke40", &smoke_file(40)));
    let status = s.c.wait_done(&id, Duration::from_secs(120));
    assert_eq!(status["done"], 40);
    assert_exactly_once(&s.c.results(&id), 40);
    assert_eq!(worker_names(&s), vec!["sw0".to_string(), "sw1".to_string()]);
    let end = Instant::now() + Duration::from_secs(10);
    while events.load(Ordering::SeqCst) == 0 {
        assert!(
            Instant::now() < end,
            "no progress event reached the client role"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unauthenticated_and_wrong_roles_are_denied() {
    // A long lease timeout: only a worker's lost liveliness token can free its items in time.
    let mut s = Secured::start(1, &["--lease-timeout", "600"]);
    let dir = s.c.dir.path().to_path_buf();

    // No certificate: the router's mutual TLS refuses the handshake.
    let client = std::fs::read_to_string(s.config("client")).unwrap();
    let anonymous = dir.join("anonymous.json5");
    let without_cert: String = client
        .lines()
        .filter(|l| {
            !["connect_private_key", "connect_certificate", "enable_mtls"]
                .iter()
                .any(|k| l.contains(k))
        })
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&anonymous, without_cert).unwrap();
    // A certificate with the right common name from another CA, trusting the real CA.
    let rogue_ca = dir.join("rogue-ca");
    make_ca(&rogue_ca);
    let impostor = dir.join("impostor.json5");
    let rogue_client = std::fs::read_to_string(rogue_ca.join("client.json5")).unwrap();
    let real_ca = s.tls.join("ca.pem").display().to_string();
    let rogue_ca_pem = rogue_ca.join("ca.pem").display().to_string();
    std::fs::write(&impostor, rogue_client.replace(&rogue_ca_pem, &real_ca)).unwrap();
    for (config, refusal) in [(&anonymous, "no certificates"), (&impostor, "BadSignature")] {
        let out = s.cli_as(config.to_str().unwrap(), &["status"]);
        assert!(!out.status.success(), "{} was let in", config.display());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("nothing answered"),
            "{}: {err}",
            config.display()
        );
        // The router refused it, not the client's own configuration.
        let end = Instant::now() + Duration::from_secs(5);
        while !s.router_log().contains(refusal) {
            assert!(
                Instant::now() < end,
                "zenohd never logged '{refusal}' for {}",
                config.display()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    // A worker may not submit or read experiments.
    let worker_config = s.config("worker");
    let out = s.cli_as(&worker_config, &["submit", &smoke_file_path(&s, 5)]);
    assert!(!out.status.success(), "a worker submitted an experiment");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("access control"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let worker = s.session(&worker_config).await;
    assert_eq!(
        replies(&worker, "prehend/experiments", QueryTarget::BestMatching).await,
        0
    );
    assert_eq!(
        replies(&worker, "prehend/models/x/y", QueryTarget::BestMatching).await,
        0
    );
    // A client may not lease or report.
    let client = s.session(&s.config("client")).await;
    assert_eq!(
        replies(&client, "prehend/work/lease", QueryTarget::BestMatching).await,
        0
    );
    assert_eq!(
        replies(&client, "prehend/work/report", QueryTarget::BestMatching).await,
        0
    );

    // Look-alike queryables on the coordinator's keys from both wrong roles, a forged worker
    // liveliness token from a client, a wildcard one from a worker, and forged progress.
    let taken = Arc::new(AtomicUsize::new(0));
    let mut fakes = Vec::new();
    for (session, key) in [
        (&client, "prehend/experiments/**"),
        (&client, "prehend/policies/**"),
        (&client, "prehend/work/lease"),
        (&worker, "prehend/experiments/**"),
        (&worker, "prehend/policies/**"),
        (&worker, "prehend/work/lease"),
    ] {
        let taken = taken.clone();
        fakes.push(
            session
                .declare_queryable(key)
                .complete(true)
                .callback(move |q| {
                    taken.fetch_add(1, Ordering::SeqCst);
                    let key = q.key_expr().clone();
                    tokio::spawn(async move {
                        let _ = q.reply(key, "{\"forged\":true}").await;
                    });
                })
                .await
                .unwrap(),
        );
    }
    let _token = client
        .liveliness()
        .declare_token("prehend/workers/rogue")
        .await
        .unwrap();
    let _wildcard = worker
        .liveliness()
        .declare_token("prehend/workers/*")
        .await
        .unwrap();
    let (forged, real) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicUsize::new(0)));
    let (f, r) = (forged.clone(), real.clone());
    let watcher = s.session(&s.config("client")).await;
    let _progress = watcher
        .declare_subscriber("prehend/experiments/*/progress")
        .callback(move |sample| {
            let counter = if sample.payload().to_bytes().starts_with(b"forged") {
                &f
            } else {
                &r
            };
            counter.fetch_add(1, Ordering::SeqCst);
        })
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    for session in [&client, &worker] {
        for _ in 0..5 {
            session
                .put("prehend/experiments/x/progress", "forged")
                .await
                .unwrap();
        }
    }
    // Queries sent to every matching queryable, from other sessions of each role (a session's
    // own queryables would answer it locally), reach the coordinator alone.
    let status = s.c.submit(&smoke_file_path(&s, 3));
    for key in [
        format!("prehend/experiments/{status}"),
        "prehend/policies/x/y".to_string(),
    ] {
        assert!(
            replies(&watcher, &key, QueryTarget::All).await >= 1,
            "{key}"
        );
    }
    let other_worker = s.session(&worker_config).await;
    assert!(replies(&other_worker, "prehend/work/lease", QueryTarget::All).await >= 1);

    // The real coordinator still answers everything and the real worker still leases: an
    // experiment runs exactly once, and nothing reached the fakes.
    let id = s.c.submit(&smoke_file_path(&s, 20));
    let status = s.c.wait_done(&id, Duration::from_secs(120));
    assert_eq!(status["done"], 20);
    assert_exactly_once(&s.c.results(&id), 20);
    let out = s.c.cli(&["status", "--json"]);
    let listed: serde_json::Value = serde_json::from_slice(&out.stdout).expect("real status");
    assert!(listed.is_array(), "{listed}");
    assert_eq!(
        taken.load(Ordering::SeqCst),
        0,
        "a look-alike queryable took queries"
    );
    assert_eq!(
        forged.load(Ordering::SeqCst),
        0,
        "forged progress reached a client"
    );
    assert!(
        real.load(Ordering::SeqCst) > 0,
        "no real progress reached the watcher"
    );
    assert_eq!(
        worker_names(&s),
        vec!["sw0".to_string()],
        "a forged token shows"
    );

    // The wildcard token does not hide a worker's death: a worker killed while it holds items
    // has them reclaimed at once (not after the 600 s lease timeout), and another does them.
    s.c.workers[0].kill9();
    s.start_worker("slow", &["--throttle-ms", "300"]);
    s.c.wait_workers(1);
    let id = s.c.submit(&smoke_file_path(&s, 12));
    s.c.wait_for(&id, Duration::from_secs(60), |st| {
        st["done"].as_u64() >= Some(1)
    });
    s.c.workers[1].kill9();
    s.start_worker("sw2", &[]);
    let status = s.c.wait_done(&id, Duration::from_secs(60));
    assert_eq!(status["done"], 12);
    assert_exactly_once(&s.c.results(&id), 12);

    // A client running as a worker never gets a lease, and its token never appears.
    let client_config = s.config("client");
    let mut rogue = Proc::spawn(
        "rogue-worker",
        &[
            "worker",
            "--zenoh-config",
            &client_config,
            "--connect",
            &s.c.ep,
            "--name",
            "rogue2",
        ],
        &dir,
    );
    let rogue_log = dir.join("rogue-worker.log");
    let end = Instant::now() + Duration::from_secs(30);
    while !std::fs::read_to_string(&rogue_log)
        .unwrap_or_default()
        .contains("no coordinator answered on prehend/work/lease")
    {
        assert!(
            Instant::now() < end,
            "the client-role worker never tried to lease"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let id = s.c.submit(&smoke_file_path(&s, 10));
    s.c.wait_done(&id, Duration::from_secs(120));
    let by_worker = s.c.results(&id);
    assert!(
        by_worker.iter().all(|r| r["worker"] != "rogue2"),
        "a client-role worker ran items"
    );
    assert_eq!(worker_names(&s), vec!["sw2".to_string()]);
    rogue.terminate();
}

fn smoke_file_path(s: &Secured, trials: u64) -> String {
    s.c.write_experiment(&format!("smoke{trials}"), &smoke_file(trials))
}
