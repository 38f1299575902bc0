//! The Prehend coordinator: experiment registry, phases, work queue, batched leases with
//! deadlines, idempotent group commit with flush-before-ack, learners, status, progress, models
//! and policies — all over Zenoh.

pub mod experiments;
mod server;
mod state;

use std::path::PathBuf;
use std::time::Duration;

pub use server::run;

#[derive(Debug, Clone)]
pub struct CoordinatorConfig {
    pub store: PathBuf,
    pub prefix: String,
    /// How long a worker may hold a lease before its items are reclaimed.
    pub lease_timeout: Duration,
}

impl CoordinatorConfig {
    pub fn new(store: PathBuf) -> Self {
        Self {
            store,
            prefix: prehend_protocol::keys::DEFAULT_PREFIX.into(),
            lease_timeout: Duration::from_secs(30),
        }
    }
}
