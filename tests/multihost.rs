//! Several hosts on one machine: network namespaces that this test creates (a router, the
//! coordinator and two workers, each its own host on a bridged 10.77.0.0/24), so that links
//! can be cut. A worker host cut off mid-run has its items done elsewhere, and when its link
//! comes back the counts stay exact; a coordinator partitioned from the router loses nothing:
//! the workers keep their results until it returns. Needs root (CI runs as root) and iproute2.

mod common;

use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use common::*;

fn ip(args: &[&str]) {
    let mut ip = Command::new("ip");
    ip.args(args);
    run_ok(
        ip,
        &format!(
            "ip {} (this test creates network namespaces and needs root)",
            args.join(" ")
        ),
    );
}

/// The namespaces and the bridge; removed when dropped (deleting a namespace removes its links).
struct Net {
    tag: String,
}

impl Net {
    fn ns(&self, host: &str) -> String {
        format!("pr{}{host}", self.tag)
    }

    /// `hosts[i]` gets 10.77.0.(i + 1).
    fn new(hosts: &[&str]) -> Net {
        let net = Net {
            tag: (std::process::id() % 100_000).to_string(),
        };
        let sw = net.ns("sw");
        ip(&["netns", "add", &sw]);
        ip(&["-n", &sw, "link", "add", "br0", "type", "bridge"]);
        ip(&["-n", &sw, "link", "set", "br0", "up"]);
        for (i, h) in hosts.iter().enumerate() {
            let ns = net.ns(h);
            ip(&["netns", "add", &ns]);
            let (inner, outer) = (format!("v{h}"), format!("b{h}"));
            ip(&[
                "link", "add", &inner, "netns", &ns, "type", "veth", "peer", "name", &outer,
                "netns", &sw,
            ]);
            ip(&["-n", &sw, "link", "set", "dev", &outer, "master", "br0"]);
            ip(&["-n", &sw, "link", "set", "dev", &outer, "up"]);
            ip(&[
                "-n",
                &ns,
                "addr",
                "add",
                &format!("10.77.0.{}/24", i + 1),
                "dev",
                &inner,
            ]);
            ip(&["-n", &ns, "link", "set", "dev", &inner, "up"]);
            ip(&["-n", &ns, "link", "set", "dev", "lo", "up"]);
        }
        net
    }

    fn link(&self, host: &str, up: bool) {
        let ns = self.ns(host);
        ip(&[
            "-n",
            &ns,
            "link",
            "set",
            &format!("v{host}"),
            if up { "up" } else { "down" },
        ]);
    }

    /// A process on `host`, logging to `<dir>/<name>.log`.
    fn spawn(&self, host: &str, name: &str, program: &Path, args: &[&str], dir: &Path) -> Proc {
        let mut command = Command::new("ip");
        command
            .args(["netns", "exec", &self.ns(host)])
            .arg(program)
            .args(args);
        Proc::spawn_command(name, command, dir)
    }

    fn run(&self, host: &str, program: &Path, args: &[&str]) -> Output {
        Command::new("ip")
            .args(["netns", "exec", &self.ns(host)])
            .arg(program)
            .args(args)
            .output()
            .unwrap()
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        for h in ["sw", "r", "c", "w1", "w2"] {
            let _ = Command::new("ip")
                .args(["netns", "del", &self.ns(h)])
                .status();
        }
    }
}

const ROUTER: &str = "tcp/10.77.0.1:7447";

#[test]
fn cut_links_lose_and_double_count_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let net = Net::new(&["r", "c", "w1", "w2"]);
    let bin = Path::new(bin());
    let _router = net.spawn(
        "r",
        "zenohd",
        &zenohd(),
        &["--listen", ROUTER, "--no-multicast-scouting"],
        dir.path(),
    );
    std::thread::sleep(Duration::from_millis(500));
    let store = dir.path().join("store");
    let _coordinator = net.spawn(
        "c",
        "coordinator",
        bin,
        &[
            "coordinator",
            "--store",
            store.to_str().unwrap(),
            "--connect",
            ROUTER,
            "--lease-timeout",
            "3",
        ],
        dir.path(),
    );
    let mut workers: Vec<Proc> = ["w1", "w2"]
        .iter()
        .map(|h| {
            net.spawn(
                h,
                h,
                bin,
                &[
                    "worker",
                    "--connect",
                    ROUTER,
                    "--name",
                    h,
                    "--threads",
                    "1",
                    "--throttle-ms",
                    "20",
                ],
                dir.path(),
            )
        })
        .collect();
    // Clients run on the coordinator's host, through the router.
    let cli = |args: &[&str]| {
        let mut a = args.to_vec();
        a.extend_from_slice(&["--connect", ROUTER]);
        net.run("c", bin, &a)
    };
    let file = dir.path().join("smoke.toml");
    std::fs::write(&file, smoke_file(400)).unwrap();
    let end = Instant::now() + Duration::from_secs(30);
    let id = loop {
        let out = cli(&["submit", file.to_str().unwrap()]);
        if out.status.success() {
            break String::from_utf8(out.stdout).unwrap().trim().to_string();
        }
        assert!(Instant::now() < end, "no coordinator through the router");
        std::thread::sleep(Duration::from_millis(300));
    };
    let done = || -> u64 {
        let out = cli(&["status", &id, "--json"]);
        if !out.status.success() {
            return 0;
        }
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()["done"]
            .as_u64()
            .unwrap()
    };
    let wait_done_at_least = |n: u64, what: &str| {
        let end = Instant::now() + Duration::from_secs(90);
        while done() < n {
            assert!(Instant::now() < end, "stuck below {n} done: {what}");
            std::thread::sleep(Duration::from_millis(200));
        }
    };

    // A worker host loses its link mid-run: its items are reclaimed and w2 does them.
    wait_done_at_least(60, "before the cut");
    net.link("w1", false);
    let before = done();
    wait_done_at_least(before + 100, "w2 alone");
    // The link comes back: w1's late reports count at most once.
    net.link("w1", true);
    wait_done_at_least(250, "after w1 returned");

    // The coordinator is cut off from the router: workers keep their results and retry.
    net.link("c", false);
    std::thread::sleep(Duration::from_secs(4));
    net.link("c", true);
    wait_done_at_least(400, "after the coordinator returned");

    let out = cli(&["results", &id, "--json"]);
    let results: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    assert_exactly_once(&results, 400);
    for w in &mut workers {
        assert!(
            matches!(w.child.try_wait(), Ok(None)),
            "worker {} died",
            w.name
        );
    }
}
