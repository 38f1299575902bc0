//! Serving: the `gmm` models (an index, and every mixture at `gmm/<object>/<round>[/<rep>]`)
//! and the `adaptation` policy (GMR at the projected normals).

use prehend_learn::kinds::adaptation::AdaptPolicy;
use prehend_protocol::ErrorReply;
use prehend_protocol::experiment::excerpt;
use prehend_protocol::kinds::adaptation::{AdaptObject, AdaptQuery, AdaptReply};

use super::Adaptation;
use super::lane::Fitted;

/// Every fitted mixture with its served path.
fn mixtures(a: &Adaptation) -> impl Iterator<Item = (String, &Fitted)> {
    a.lanes.iter().flat_map(|l| {
        l.fitted
            .iter()
            .filter(move |f| f.stored.lineage.reused_from == l.reused_from)
            .map(|f| (f.model.name.clone(), f))
    })
}

fn find<'a>(a: &'a Adaptation, object: &str, round: &str, rep: u32) -> Option<&'a Fitted> {
    let path = format!("gmm/{object}/{round}/{rep}");
    mixtures(a).find(|(p, _)| *p == path).map(|(_, f)| f)
}

pub(super) fn model(a: &Adaptation, name: &str) -> Option<(u64, String)> {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        ["gmm"] => {
            let index: Vec<serde_json::Value> = mixtures(a)
                .map(|(path, f)| {
                    let l = &f.stored.lineage;
                    serde_json::json!({
                        "path": path,
                        "object": l.object.as_str(),
                        "repetition": l.repetition,
                        "round": l.round,
                        "corrected_only": l.corrected_only,
                        "reused_from": l.reused_from.map(AdaptObject::as_str),
                        "k": l.k,
                        "bic": l.bic,
                        "samples": l.samples,
                        "parent": l.parent.as_ref().map(|p| &p.name),
                    })
                })
                .collect();
            Some((
                index.len() as u64,
                serde_json::Value::Array(index).to_string(),
            ))
        }
        ["gmm", object, round] => find(a, object, round, 1).map(json),
        ["gmm", object, round, rep] => find(a, object, round, rep.parse().ok()?).map(json),
        _ => None,
    }
}

fn json(f: &Fitted) -> (u64, String) {
    (
        f.model.version,
        serde_json::to_string(&f.stored).unwrap_or_default(),
    )
}

const EXAMPLE: &str =
    r#"{"object": "small-can", "round": "omega2", "s": [1.2, 0.8, 0.9], "zeta": [9 numbers]}"#;

pub(super) fn policy(a: &Adaptation, name: &str, query: &[u8]) -> Result<Vec<u8>, ErrorReply> {
    if name != "adaptation" {
        return Err(ErrorReply::not_found(format!(
            "this experiment serves the policy 'adaptation', not '{}'",
            excerpt(name)
        )));
    }
    let q: AdaptQuery = crate::experiments::policy_query("policy", query, EXAMPLE)?;
    if AdaptObject::parse(&q.object).is_none() {
        return Err(ErrorReply::not_found(format!(
            "unknown object '{}'; objects: small-can, big-can, box, ruler",
            excerpt(&q.object)
        )));
    }
    let rep = q.repetition.unwrap_or(1);
    let round = match &q.round {
        Some(r) => r.clone(),
        None => (0..=a.table.rounds)
            .rev()
            .map(|r| format!("omega{r}"))
            .find(|r| find(a, &q.object, r, rep).is_some())
            .ok_or_else(|| {
                ErrorReply::new("unavailable", format!("no model of the {} yet", q.object))
            })?,
    };
    let f = find(a, &q.object, &round, rep).ok_or_else(|| {
        let have: Vec<String> = mixtures(a)
            .filter_map(|(p, _)| {
                p.strip_prefix(&format!("gmm/{}/", q.object))
                    .map(String::from)
            })
            .collect();
        ErrorReply::not_found(format!(
            "no model '{}' (repetition {rep}) of the {}; it has: [{}]",
            excerpt(&round),
            q.object,
            have.join(", ")
        ))
    })?;
    let policy = AdaptPolicy::from_mixture(&f.stored.mixture)
        .map_err(|e| ErrorReply::new("internal", format!("stored mixture: {e}")))?;
    let p = policy
        .predict(&q.s, &q.zeta, q.augmented.unwrap_or(true))
        .map_err(|e| ErrorReply::bad_request(format!("query: {e}; expected {EXAMPLE}")))?;
    let reply = AdaptReply {
        model: f.model.clone(),
        theta: p.theta.iter().copied().collect(),
        s: p.s.iter().copied().collect(),
        covariance: p.covariance.transpose().iter().copied().collect(),
        lambda: p.lambda.to_vec(),
        membership: p.membership,
        projected_membership: p.projected_membership,
        zeta_star: p.zeta_star.iter().copied().collect(),
    };
    crate::experiments::policy_answer(&reply)
}
