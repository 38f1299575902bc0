//! A full disk: the coordinator's store on a small tmpfs fills up. The coordinator acknowledges
//! nothing it could not write and stops (status 70: sled cannot write again after a failed
//! write); once there is space, a restart recovers and every acknowledged experiment runs to
//! the end exactly once. Mounting the tmpfs needs root (CI runs as root).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use common::*;

/// A tmpfs mounted at a directory, unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, size: &str) -> Tmpfs {
        std::fs::create_dir_all(at).unwrap();
        let mut mount = Command::new("mount");
        mount
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at);
        run_ok(mount, "this test mounts a tmpfs and needs root");
        Tmpfs(at.to_path_buf())
    }

    fn resize(&self, size: &str) {
        let mut remount = Command::new("mount");
        remount
            .args(["-o", &format!("remount,size={size}")])
            .arg(&self.0);
        run_ok(remount, "remounting the tmpfs");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_stops_the_coordinator_and_a_restart_recovers() {
    let mut c = Cluster::new();
    let disk = Tmpfs::mount(&c.store(), "3m");
    c.start_coordinator(&[]);
    c.start_worker("d0", &["--threads", "2"]);
    let file = c.write_experiment("fill", "name = \"fill\"\nkind = \"null\"\ntrials = 3000\n");
    let mut acked = Vec::new();
    let mut refused = None;
    for _ in 0..60 {
        let out = c.cli(&["submit", &file]);
        if out.status.success() {
            acked.push(String::from_utf8(out.stdout).unwrap().trim().to_string());
        } else {
            refused = Some(String::from_utf8_lossy(&out.stderr).to_string());
            break;
        }
    }
    let refused = refused.expect("the 3 MB store never filled");
    assert!(
        !acked.is_empty(),
        "not one experiment fitted before the disk was full"
    );
    // Refused with the cause when the submission's own write failed; unanswered when the
    // commit loop hit the full disk first and stopped the coordinator at once, during the
    // submission ("no coordinator answered") or before its CLI connected ("nothing answered
    // at": at 10⁵ trials/s the worker fills the disk between two submissions).
    assert!(
        [
            "No space left",
            "cannot write",
            "no coordinator answered",
            "nothing answered at"
        ]
        .iter()
        .any(|m| refused.contains(m)),
        "{refused}"
    );

    let coordinator = &mut c.coordinator.as_mut().unwrap().child;
    let status = wait_exit(
        coordinator,
        Duration::from_secs(20),
        "the coordinator went on with a store that cannot write",
    );
    assert_eq!(status.code(), Some(70));

    disk.resize("256m");
    c.start_coordinator(&[]);
    for id in &acked {
        c.wait_done(id, Duration::from_secs(120));
        assert_exactly_once(&c.results(id), 3_000);
    }
    let again = c.submit(&file);
    c.wait_done(&again, Duration::from_secs(120));
}
