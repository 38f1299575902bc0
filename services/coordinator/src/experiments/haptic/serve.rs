//! Serving: the `dynamic-models`, `q-table` and `report` models and the `haptic` policy.

use std::collections::BTreeMap;

use prehend_learn::dynamic_model::ModelLibrary;
use prehend_learn::membership::Pattern;
use prehend_learn::qlearning::HapticState;
use prehend_learn::supervisor::{Action, ActionMask};
use prehend_protocol::ErrorReply;
use prehend_protocol::kinds::haptic::{PolicyQuery, PolicyReply, WireState};

use super::{Haptic, fam_name};

/// An action's name as JSON writes it (`t1`, `one-two`, `terminate`, ...).
fn action_name(a: Action) -> String {
    serde_json::to_value(a)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

impl Haptic {
    pub(super) fn model_json(&self, name: &str) -> Option<(u64, String)> {
        let json = |v: &serde_json::Value| serde_json::to_string(v).unwrap_or_default();
        match name {
            "dynamic-models" => Some((
                self.library.runs_absorbed,
                json(&serde_json::json!({
                    "frozen": self.phase >= 1,
                    "absorbed": self.absorbed,
                    "models_kept": self.library.models.len(),
                    "runs_absorbed": self.library.runs_absorbed,
                    "library": self.library,
                    "oracle": self.oracle.iter().map(|(f, c)| (fam_name(*f), c.as_str())).collect::<BTreeMap<_, _>>(),
                })),
            )),
            "q-table" => Some((
                self.episodes,
                json(&serde_json::json!({
                    "absorbed": self.absorbed,
                    "episodes": self.episodes,
                    "runs": self.runs.iter().enumerate().map(|(i, r)| serde_json::json!({
                        "run": i,
                        "episodes": r.table.episodes(),
                        "states": r.table.len(),
                        "table": r.table,
                        "postcard_hex": hex(&postcard::to_stdvec(&r.table).unwrap_or_default()),
                    })).collect::<Vec<_>>(),
                })),
            )),
            "report" => Some((
                self.absorbed,
                serde_json::to_string(&self.report()).unwrap_or_default(),
            )),
            _ => None,
        }
    }

    pub(super) fn answer(&self, name: &str, query: &[u8]) -> Result<Vec<u8>, ErrorReply> {
        if name != "haptic" {
            return Err(ErrorReply::not_found(format!(
                "this experiment serves the policy 'haptic', not '{name}'"
            )));
        }
        let q: PolicyQuery = crate::experiments::policy_query(
            "policy",
            query,
            r#"{"run": 0, "controller": "t1", "pattern": [ids], "band": -1} or {"run": 0, "controller": "t1", "history": [[eps, eps_dot], ...]} (controllers: t1, t2, one-two, t12; null at the start)"#,
        )?;
        if self.phase == 0 {
            return Err(ErrorReply::new(
                "unavailable",
                "no policy yet: the models phase is still running",
            ));
        }
        let policy = self.policy_of(q.run as usize).ok_or_else(|| {
            ErrorReply::not_found(format!(
                "no learning run {}; this experiment has runs 0..{}",
                q.run,
                self.runs.len()
            ))
        })?;
        let bad = |e: prehend_learn::LearnError| ErrorReply::bad_request(format!("state: {e}"));
        let answer = match (q.controller, q.pattern, q.history) {
            (_, Some(_), Some(_)) => {
                return Err(ErrorReply::bad_request(
                    "give either 'pattern' or 'history', not both",
                ));
            }
            (_, None, Some(_)) if q.band.is_some() => {
                return Err(ErrorReply::bad_request(
                    "a 'history' gives the band itself: drop 'band'",
                ));
            }
            (Some(c), None, Some(h)) => {
                let h: Vec<nalgebra::Vector2<f64>> = h
                    .iter()
                    .map(|o| nalgebra::Vector2::new(o[0], o[1]))
                    .collect();
                policy.answer_history(c, &h, ActionMask::ALL).map_err(bad)?
            }
            (None, None, Some(_)) => {
                return Err(ErrorReply::bad_request(
                    "a 'history' needs the 'controller' that produced it",
                ));
            }
            (c, p, None) => {
                let state = HapticState {
                    controller: c,
                    pattern: Pattern(p.unwrap_or_default()),
                    band: q.band,
                };
                policy.answer(&state, ActionMask::ALL).map_err(bad)?
            }
        };
        let reply = PolicyReply {
            run: q.run,
            episodes: policy.table.episodes(),
            state: WireState {
                controller: answer.state.controller,
                pattern: answer.state.pattern.0.clone(),
                band: answer.state.band,
            },
            values: answer.values,
            actions: Action::ALL.iter().map(|a| action_name(*a)).collect(),
            greedy: action_name(answer.greedy),
            unvisited: answer.unvisited,
        };
        crate::experiments::policy_answer(&reply)
    }

    /// Serialised Q-table of `run` (postcard), for exact comparisons.
    pub fn table_bytes(&self, run: usize) -> Option<Vec<u8>> {
        self.runs
            .get(run)
            .map(|r| postcard::to_stdvec(&r.table).unwrap_or_default())
    }

    pub fn library(&self) -> &ModelLibrary {
        &self.library
    }
}

pub(super) fn hex(b: &[u8]) -> String {
    use std::fmt::Write;
    b.iter()
        .fold(String::with_capacity(2 * b.len()), |mut s, x| {
            let _ = write!(s, "{x:02x}");
            s
        })
}
