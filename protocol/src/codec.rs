//! Encoding and decoding, with version checks, for both wire formats.

use serde::{Serialize, de::DeserializeOwned};

use crate::ProtocolError;

/// Bumped whenever a message on the wire changes shape. Decoders keep a test for the previous one.
pub const WIRE_VERSION: u16 = 4;

/// How a public-API payload is encoded. Clients choose postcard with the `enc=postcard` query
/// parameter; JSON is the default.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    Json,
    Postcard,
}

impl Encoding {
    /// Reads the `enc` parameter of a Zenoh query's parameters string (`enc=postcard;x=1`).
    pub fn from_parameters(params: &str) -> Result<Self, ProtocolError> {
        for pair in params.split(['&', ';']) {
            if let Some(v) = pair.strip_prefix("enc=") {
                return match v {
                    "json" => Ok(Self::Json),
                    "postcard" => Ok(Self::Postcard),
                    other => Err(ProtocolError::Invalid(format!(
                        "unknown encoding '{other}' (use enc=json or enc=postcard)"
                    ))),
                };
            }
        }
        Ok(Self::Json)
    }

    pub fn encode<T: Serialize>(self, value: &T) -> Vec<u8> {
        match self {
            Self::Json => to_json(value),
            Self::Postcard => to_postcard(value),
        }
    }
}

/// A postcard message: the version first, so any future layout can still be rejected cleanly.
#[derive(serde::Serialize)]
struct EnvelopeRef<'a, T> {
    version: u16,
    body: &'a T,
}

pub fn to_postcard<T: Serialize>(value: &T) -> Vec<u8> {
    // Serialising our own in-memory types into a Vec cannot fail.
    postcard::to_stdvec(&EnvelopeRef {
        version: WIRE_VERSION,
        body: value,
    })
    .expect("postcard serialisation of an owned value")
}

pub fn from_postcard<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ProtocolError> {
    if bytes.is_empty() {
        return Err(ProtocolError::Empty);
    }
    let (version, rest): (u16, &[u8]) =
        postcard::take_from_bytes(bytes).map_err(|e| ProtocolError::Decode(e.to_string()))?;
    if version != WIRE_VERSION {
        return Err(ProtocolError::Version {
            found: version,
            expected: WIRE_VERSION,
        });
    }
    let (body, rest) = postcard::take_from_bytes::<T>(rest)
        .map_err(|e| ProtocolError::Decode(format!("postcard: {e}")))?;
    if !rest.is_empty() {
        return Err(ProtocolError::Decode(format!(
            "{} trailing bytes",
            rest.len()
        )));
    }
    Ok(body)
}

pub fn to_json<T: Serialize>(value: &T) -> Vec<u8> {
    serde_json::to_vec(value).expect("JSON serialisation of an owned value")
}

/// A request's optional `version` (JSON, TOML, a built-in's submission) must be ours.
pub fn check_version(found: Option<u64>) -> Result<(), ProtocolError> {
    match found {
        Some(v) if v != u64::from(WIRE_VERSION) => Err(ProtocolError::Version {
            found: u16::try_from(v).unwrap_or(u16::MAX),
            expected: WIRE_VERSION,
        }),
        _ => Ok(()),
    }
}

/// [`check_version`] of a JSON object's optional `"version"` field.
pub fn check_json_version(value: &serde_json::Value) -> Result<(), ProtocolError> {
    check_version(value.get("version").map(|v| v.as_u64().unwrap_or(u64::MAX)))
}

/// Decodes a public JSON request. A `"version"` field, when present, must match.
pub fn from_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ProtocolError> {
    if bytes.is_empty() {
        return Err(ProtocolError::Empty);
    }
    let value: serde_json::Value =
        serde_json::from_slice(bytes).map_err(|e| ProtocolError::Decode(format!("JSON: {e}")))?;
    check_json_version(&value)?;
    let mut value = value;
    if let Some(obj) = value.as_object_mut() {
        obj.remove("version");
    }
    serde_json::from_value(value).map_err(|e| ProtocolError::Decode(format!("JSON: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::work::LeaseRequest;

    #[test]
    fn postcard_round_trip() {
        let req = LeaseRequest {
            worker: "w1".into(),
            max: 64,
        };
        let bytes = to_postcard(&req);
        assert_eq!(from_postcard::<LeaseRequest>(&bytes).unwrap(), req);
    }

    #[test]
    fn postcard_rejects_other_versions_garbage_and_truncation() {
        let req = LeaseRequest {
            worker: "w1".into(),
            max: 64,
        };
        let mut bytes = to_postcard(&req);
        let truncated = &bytes[..bytes.len() - 1];
        assert!(matches!(
            from_postcard::<LeaseRequest>(truncated),
            Err(ProtocolError::Decode(_))
        ));
        bytes[0] = 5; // varint 5: a future version
        assert!(matches!(
            from_postcard::<LeaseRequest>(&bytes),
            Err(ProtocolError::Version {
                found: 5,
                expected: 4
            })
        ));
        // The previous versions: 3 (specs with one optional field per kind, haptic episodes
        // carrying their whole policy), 2 (haptic states without the ε band), 1 (transitions
        // without probe counts).
        for old in [3u8, 2, 1] {
            bytes[0] = old;
            assert!(matches!(
                from_postcard::<LeaseRequest>(&bytes),
                Err(ProtocolError::Version { found, expected: 4 }) if found == u16::from(old)
            ));
        }
        assert!(from_postcard::<LeaseRequest>(&[]).is_err());
        assert!(from_postcard::<LeaseRequest>(&[1, 0xff, 0xff, 0xff]).is_err());
    }

    /// The version-0 draft had no envelope; its first byte (a string length) must not be taken for
    /// a current message.
    #[test]
    fn previous_version_is_refused_with_a_version_error() {
        let v0 = postcard::to_stdvec(&(
            0u16,
            LeaseRequest {
                worker: "w".into(),
                max: 1,
            },
        ))
        .unwrap();
        assert!(matches!(
            from_postcard::<LeaseRequest>(&v0),
            Err(ProtocolError::Version { found: 0, .. })
        ));
    }

    #[test]
    fn json_checks_version() {
        let ok: LeaseRequest = from_json(br#"{"version":4,"worker":"a","max":3}"#).unwrap();
        assert!(from_json::<LeaseRequest>(br#"{"version":3,"worker":"a","max":3}"#).is_err());
        assert_eq!(ok.max, 3);
        let err = from_json::<LeaseRequest>(br#"{"version":7,"worker":"a","max":3}"#).unwrap_err();
        assert!(err.to_string().contains("version 7"));
        assert!(from_json::<LeaseRequest>(b"{not json").is_err());
    }

    #[test]
    fn encoding_parameter() {
        assert_eq!(Encoding::from_parameters("").unwrap(), Encoding::Json);
        assert_eq!(
            Encoding::from_parameters("enc=postcard").unwrap(),
            Encoding::Postcard
        );
        assert!(Encoding::from_parameters("enc=xml").is_err());
    }
}
