//! Each kind's simulation, in a folder named after the kind (docs/architecture.md, "Adding a
//! kind"). A kind's folder implements [`crate::Simulate`] for each of its trial types;
//! [`crate::run_trial`] is generated from the protocol's list, so nothing else names them.

pub mod adaptation;
pub mod bounce;
pub mod canonical;
pub mod haptic;
pub mod reactive;
pub mod vision;
