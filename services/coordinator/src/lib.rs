//! The Prehend coordinator: experiment registry, phases, work queue, batched leases with
//! deadlines, idempotent group commit with flush-before-ack, learners, status, progress, models
//! and policies — all over Zenoh.

pub mod experiments;
mod server;
mod state;
mod watchdog;

use std::path::PathBuf;

pub use server::run;
pub use state::Limits;
pub use watchdog::DEFAULT_STALL_TIMEOUT;

#[derive(Debug, Clone)]
pub struct CoordinatorConfig {
    pub store: PathBuf,
    pub prefix: String,
    /// Lease timeout, planning window, checkpoint interval.
    pub limits: Limits,
    /// The secret to draw hidden seeds from (`Store::secret`); `None` keeps the store's.
    pub secret: Option<u64>,
}

impl CoordinatorConfig {
    pub fn new(store: PathBuf) -> Self {
        Self {
            store,
            prefix: prehend_protocol::keys::DEFAULT_PREFIX.into(),
            limits: Limits::default(),
            secret: None,
        }
    }
}
