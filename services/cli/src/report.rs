//! `prehend report ID --out DIR`: any experiment's report, rendered from the document its kind
//! serves on `prehend/experiments/<id>/report`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use prehend_protocol::Keys;
use prehend_protocol::net;
use prehend_protocol::public::Status;
use prehend_protocol::report::{Block, Document, Table};

use crate::NetArgs;

const TIMEOUT: Duration = Duration::from_secs(30);

pub async fn run(net: &NetArgs, id: &str, out: &Path) -> anyhow::Result<i32> {
    let (session, keys) = crate::client::open(net).await?;
    let (path, _) = fetch_and_write(&session, &keys, id, out).await?;
    println!("{}", path.display());
    Ok(0)
}

/// Fetches the document and the status of `id` and writes the report into `out`; returns the
/// Markdown file's path and the document's summary table for a terminal.
pub async fn fetch_and_write(
    session: &zenoh::Session,
    keys: &Keys,
    id: &str,
    out: &Path,
) -> anyhow::Result<(PathBuf, String)> {
    let bytes = net::query(session, &keys.experiment_report(id), None, TIMEOUT)
        .await
        .with_context(|| format!("asking for the report of '{id}'"))?;
    let doc: Document = serde_json::from_slice(&bytes).context("undecodable report")?;
    let status_bytes = net::query(session, &keys.experiment(id), None, TIMEOUT).await?;
    let status: Status = serde_json::from_slice(&status_bytes).context("undecodable status")?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut md = format!("# {} ({}): {}\n\n", status.id, status.kind, doc.title);
    for b in &doc.blocks {
        match b {
            Block::Heading { level, text } => {
                let _ = writeln!(md, "{} {text}\n", "#".repeat(*level as usize + 1));
            }
            Block::Text(t) => {
                let _ = writeln!(md, "{t}\n");
            }
            Block::Table(t) => {
                let _ = writeln!(md, "{}", markdown_table(t));
            }
        }
    }
    let path = out.join("report.md");
    std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
    Ok((path, doc.summary.as_ref().map(text_table).unwrap_or_default()))
}

fn markdown_table(t: &Table) -> String {
    let mut s = format!("| {} |\n", t.header.join(" | "));
    let _ = writeln!(s, "|{}", "---|".repeat(t.header.len()));
    for r in &t.rows {
        let _ = writeln!(s, "| {} |", r.join(" | "));
    }
    s
}

fn text_table(t: &Table) -> String {
    let mut s = String::new();
    for r in std::iter::once(&t.header).chain(&t.rows) {
        let _ = writeln!(s, "{}", r.join("  "));
    }
    s
}
