//! Typed errors of the learning crate.

use thiserror::Error;

/// Errors returned by the fallible (`try_*`) entry points of this crate.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum LearnError {
    /// An input contained NaN or an infinity.
    #[error("non-finite input: {0}")]
    NonFinite(&'static str),
    /// Vectors or slices that must agree in length did not.
    #[error("dimension mismatch: {what} (expected {expected}, got {got})")]
    Dimension {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// Too few items for the operation (e.g. a virtual finger of no contacts).
    #[error("not enough data: {0}")]
    NotEnough(&'static str),
    /// A contact normal has (near) zero length and cannot be normalised.
    #[error("degenerate contact normal (length {0})")]
    DegenerateNormal(f64),
    /// A parameter is outside its documented range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        name: &'static str,
        reason: &'static str,
    },
    /// The conic solver failed (numerical trouble), not an infeasibility verdict.
    #[error("conic solver failed: {0}")]
    Solver(String),
    /// An id that is not in the table/model set.
    #[error("unknown {what}: {id}")]
    Unknown { what: &'static str, id: u64 },
}
