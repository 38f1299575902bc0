//! Prehend's wire contract: message types, key expressions and codecs.
//!
//! The worker hot path (lease, report) speaks postcard; the public API (experiments, status,
//! progress, models, policies) speaks JSON, and postcard on request. Every postcard message is
//! wrapped in an [`Envelope`] that carries [`WIRE_VERSION`], so a peer from another release gets a
//! clear error instead of a misdecoded message.

pub mod codec;
pub mod error;
pub mod experiment;
pub mod finite;
pub mod fit;
pub mod grasp;
pub mod keys;
pub mod kinds;
#[cfg(feature = "net")]
pub mod net;
pub mod outcome_check;
pub mod public;
pub mod report;
pub mod trial;
pub mod work;

pub use codec::{Encoding, WIRE_VERSION};
pub use error::{ErrorReply, ProtocolError};
pub use keys::Keys;
