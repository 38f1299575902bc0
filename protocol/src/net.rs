//! Zenoh session set-up and query helpers shared by the coordinator, the workers and the CLI.

use std::path::PathBuf;
use std::time::Duration;

use zenoh::Wait;

/// How a process joins the Zenoh network.
#[derive(Debug, Clone, Default)]
pub struct NetOptions {
    /// `peer` (default) or `client` (through a zenohd router).
    pub mode: Option<String>,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    /// A zenoh json5 config file; the flags above override its endpoints.
    pub config_file: Option<PathBuf>,
    /// For short-lived clients: give up opening after this long if no endpoint answers, rather
    /// than retrying forever like a long-running peer.
    pub fail_after: Option<Duration>,
}

#[derive(Debug, thiserror::Error)]
pub enum NetError {
    #[error("zenoh config: {0}")]
    Config(String),
    #[error(
        "cannot open a zenoh session ({0}); check --connect/--listen endpoints and that the port is free"
    )]
    Open(String),
    #[error(
        "nothing answered at {0}: is a coordinator (`prehend up --serve`, `prehend coordinator`) or a router running there? Point --connect at it"
    )]
    Unreachable(String),
    #[error(
        "no coordinator answered on {key} within {timeout:?}; is `prehend coordinator` (or `prehend up --serve`) running and reachable at the --connect endpoint? (Through a router that enforces access control, deploy/secure/, a role that may not use this key gets no answer either.)"
    )]
    NoReply { key: String, timeout: Duration },
    #[error("{key}: {message}")]
    Remote { key: String, message: String },
    #[error("zenoh: {0}")]
    Zenoh(String),
}

impl NetOptions {
    pub fn config(&self) -> Result<zenoh::Config, NetError> {
        let mut config = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| NetError::Config(format!("{}: {e}", path.display())))?,
            None => {
                let mut c = zenoh::Config::default();
                // Loopback-only by default: explicit endpoints, no multicast discovery, and no
                // listener unless one is asked for (a Zenoh peer otherwise listens on every
                // interface, on a random port).
                set(&mut c, "scouting/multicast/enabled", "false")?;
                set(&mut c, "listen/endpoints", "[]")?;
                c
            }
        };
        if let Some(mode) = &self.mode {
            set(&mut config, "mode", &format!("{mode:?}"))?;
        }
        if !self.listen.is_empty() {
            set(&mut config, "listen/endpoints", &json_list(&self.listen))?;
        }
        if !self.connect.is_empty() {
            set(&mut config, "connect/endpoints", &json_list(&self.connect))?;
        }
        if let Some(t) = self.fail_after {
            set(
                &mut config,
                "connect/timeout_ms",
                &t.as_millis().to_string(),
            )?;
            set(&mut config, "connect/exit_on_failure", "true")?;
        }
        Ok(config)
    }

    pub async fn open(&self) -> Result<zenoh::Session, NetError> {
        let config = self.config()?;
        zenoh::open(config).await.map_err(|e| {
            let message = without_source_paths(&e.to_string());
            if message.contains("Unable to connect") {
                NetError::Unreachable(self.connect.join(", "))
            } else {
                NetError::Open(message)
            }
        })
    }
}

/// Zenoh's errors end in " at /…/src/file.rs:123." (its source location): not for users.
fn without_source_paths(message: &str) -> String {
    let mut out = String::new();
    let mut rest = message;
    while let Some(at) = rest.find(" at /") {
        out.push_str(&rest[..at]);
        let tail = &rest[at + 4..];
        // Skip the path up to ".rs:<digits>" and an optional trailing '.'.
        match tail.find(".rs:") {
            Some(end) => {
                let after = &tail[end + 4..];
                let digits = after.chars().take_while(|c| c.is_ascii_digit()).count();
                rest = &after[digits..];
                rest = rest.strip_prefix('.').unwrap_or(rest);
            }
            None => {
                rest = tail;
                out.push_str(" at ");
            }
        }
    }
    out.push_str(rest);
    out.trim_end().to_string()
}

fn set(config: &mut zenoh::Config, key: &str, value: &str) -> Result<(), NetError> {
    config
        .insert_json5(key, value)
        .map_err(|e| NetError::Config(format!("{key} = {value}: {e}")))
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}

/// One GET with a payload; the first reply's bytes, or the coordinator's error message.
pub async fn query(
    session: &zenoh::Session,
    key: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<Vec<u8>, NetError> {
    query_with(session, key, "", payload, timeout).await
}

pub async fn query_with(
    session: &zenoh::Session,
    key: &str,
    parameters: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<Vec<u8>, NetError> {
    let selector = if parameters.is_empty() {
        key.to_string()
    } else {
        format!("{key}?{parameters}")
    };
    let mut get = session.get(selector).timeout(timeout);
    if let Some(p) = payload {
        get = get.payload(p);
    }
    let replies = get.await.map_err(|e| NetError::Zenoh(e.to_string()))?;
    match replies.recv_async().await {
        Ok(reply) => match reply.result() {
            Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
            Err(err) => {
                let raw = err.payload().to_bytes();
                let message = serde_json::from_slice::<crate::ErrorReply>(&raw)
                    .map(|e| e.message)
                    .unwrap_or_else(|_| String::from_utf8_lossy(&raw).into_owned());
                Err(NetError::Remote {
                    key: key.to_string(),
                    message,
                })
            }
        },
        Err(_) => Err(NetError::NoReply {
            key: key.to_string(),
            timeout,
        }),
    }
}

/// Closes a session without waiting on the runtime (for drop paths).
pub fn close_now(session: &zenoh::Session) {
    let _ = session.close().wait();
}

#[cfg(test)]
mod tests {
    use super::without_source_paths;

    #[test]
    fn zenoh_source_paths_are_cut() {
        let m = "Unable to connect to any of [Single(tcp/127.0.0.1:7447)]. Timeout! at /root/.cargo/registry/src/index.crates.io-1949cf8c6b5b557f/zenoh-1.10.2/src/net/runtime/orchestrator.rs:388.";
        assert_eq!(
            without_source_paths(m),
            "Unable to connect to any of [Single(tcp/127.0.0.1:7447)]. Timeout!"
        );
        assert_eq!(without_source_paths("plain"), "plain");
        assert_eq!(without_source_paths("look at /tmp/x"), "look at /tmp/x");
    }
}
