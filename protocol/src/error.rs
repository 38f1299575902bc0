use serde::{Deserialize, Serialize};

/// Everything that can go wrong turning bytes into a message or a spec.
#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    #[error("payload is empty")]
    Empty,
    #[error("undecodable payload: {0}")]
    Decode(String),
    #[error("wire version {found} is not supported (this build speaks version {expected})")]
    Version { found: u16, expected: u16 },
    #[error("invalid value: {0}")]
    Invalid(String),
    #[error("{0}")]
    Spec(String),
}

/// The JSON body of every error reply (`reply_err`) on every queryable.
///
/// ```json
/// {"error": "bad_request", "message": "undecodable payload: ..."}
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorReply {
    /// A stable machine-readable code: `bad_request`, `unsupported_version`, `not_found`,
    /// `conflict`, `unavailable`, `internal`.
    pub error: String,
    /// A human-readable explanation.
    pub message: String,
}

impl ErrorReply {
    pub fn new(code: &str, message: impl Into<String>) -> Self {
        Self {
            error: code.to_string(),
            message: message.into(),
        }
    }
    pub fn bad_request(message: impl Into<String>) -> Self {
        Self::new("bad_request", message)
    }
    pub fn not_found(message: impl Into<String>) -> Self {
        Self::new("not_found", message)
    }
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_else(|_| b"{\"error\":\"internal\"}".to_vec())
    }
}

impl From<&ProtocolError> for ErrorReply {
    fn from(e: &ProtocolError) -> Self {
        match e {
            ProtocolError::Version { .. } => Self::new("unsupported_version", e.to_string()),
            _ => Self::bad_request(e.to_string()),
        }
    }
}
