//! Kinds whose simulation lives in a folder of its own (docs/architecture.md, "Adding a
//! kind"). A kind's folder implements [`crate::Simulate`] for each of its trial types;
//! [`crate::run_trial`] is generated from the protocol's list, so nothing else names them.

pub mod bounce;
