//! `prehend report ID --out DIR`: an experiment's report — a Markdown file and PNG figures.
//!
//! The experiment's kind builds the report as a [`Document`] (tables and figures as data,
//! served on `prehend/experiments/<id>/report`); this module adds a short header from the
//! experiment's status and renders the document ([`crate::render`]). Nothing here knows a kind.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use prehend_protocol::Keys;
use prehend_protocol::net;
use prehend_protocol::public::Status;
use prehend_protocol::report::Document;

use crate::NetArgs;
use crate::render;

const TIMEOUT: Duration = Duration::from_secs(30);

/// One id: its report into `out`. Several (one experiment's replicates): each report into
/// `out/<id>/`, and `out/replicates.md` with every score's 95% interval over the seeds.
pub async fn run(net: &NetArgs, ids: &[String], out: &Path) -> anyhow::Result<i32> {
    let (session, keys) = crate::client::open(net).await?;
    if let [id] = ids {
        let (path, _) = fetch_and_write(&session, &keys, id, out).await?;
        println!("{}", path.display());
        return Ok(0);
    }
    let mut statuses = Vec::new();
    for id in ids {
        let (path, _) = fetch_and_write(&session, &keys, id, &out.join(id)).await?;
        println!("{}", path.display());
        statuses.push(crate::client::fetch_status(&session, &keys, id).await?);
    }
    println!("{}", crate::replicates::write(&statuses, out)?.display());
    print!("{}", crate::replicates::terminal(&statuses));
    Ok(0)
}

/// Fetches the report document and the status of `id` and writes the report into `out`;
/// returns the Markdown file's path and the document's summary table for a terminal (empty
/// when the document has none). Usable by `prehend up` at the end of a run.
pub async fn fetch_and_write(
    session: &zenoh::Session,
    keys: &Keys,
    id: &str,
    out: &Path,
) -> anyhow::Result<(PathBuf, String)> {
    let bytes = net::query(session, &keys.experiment_report(id), None, TIMEOUT)
        .await
        .with_context(|| format!("asking for the report of '{id}'"))?;
    let doc: Document = serde_json::from_slice(&bytes).context("undecodable report document")?;
    let status_bytes = net::query(session, &keys.experiment(id), None, TIMEOUT).await?;
    let status: Status = serde_json::from_slice(&status_bytes).context("undecodable status")?;
    let path = render::write(&doc, &header(&status), out)?;
    let summary = doc
        .summary
        .as_ref()
        .map(render::text_table)
        .unwrap_or_default();
    Ok((path, summary))
}

/// The status facts a report starts with (the document itself carries none).
pub fn header(s: &Status) -> String {
    let mut h = format!(
        "Experiment `{}` (kind `{}`, seed {}): state **{}** (phase {}), {}/{} trials, {} failed; **wall time {:.1} s** ({:.1} min).",
        s.id,
        s.kind,
        s.spec.seed,
        s.state.as_str(),
        s.phase,
        s.done,
        s.total,
        s.failed,
        s.elapsed_s,
        s.elapsed_s / 60.0
    );
    if let Some(e) = &s.error {
        h.push_str(&format!("\n\nError: {e}"));
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;
    use prehend_protocol::experiment::ExperimentSpec;
    use prehend_protocol::public::ExperimentState;

    #[test]
    fn the_header_has_the_status_facts() {
        let spec: ExperimentSpec =
            serde_json::from_str(r#"{"name": "n", "kind": "null", "seed": 7}"#).unwrap();
        let s = Status {
            id: "e-1".into(),
            name: "n".into(),
            kind: "example".into(),
            state: ExperimentState::Done,
            phase: "trials".into(),
            phases: vec!["trials".into()],
            done: 10,
            total: 10,
            failed: 1,
            workers: 2,
            elapsed_s: 90.0,
            scores: Default::default(),
            error: None,
            spec,
        };
        assert_eq!(
            header(&s),
            "Experiment `e-1` (kind `example`, seed 7): state **done** (phase trials), 10/10 trials, 1 failed; **wall time 90.0 s** (1.5 min)."
        );
    }
}
