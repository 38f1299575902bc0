//! Client commands: submit, status, watch, results, cancel — plain Zenoh queries on the public
//! JSON API, exactly what a Python or C client would send (docs/protocol.md).

use std::time::Duration;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use prehend_protocol::Keys;
use prehend_protocol::codec;
use prehend_protocol::kinds::reactive::{ReactiveOutcome, ReactiveSpec};
use prehend_protocol::net::{self, NetOptions};
use prehend_protocol::public::{Health, ItemView, ProgressEvent, ResultsPage, Status};

use crate::NetArgs;

const TIMEOUT: Duration = Duration::from_secs(10);

/// A short-lived client session: fails after 5 s if no endpoint answers.
pub async fn open(net: &NetArgs) -> anyhow::Result<(zenoh::Session, Keys)> {
    let options = NetOptions {
        fail_after: Some(Duration::from_secs(5)),
        ..net.options(vec![], true)
    };
    let session = options
        .open()
        .await
        .with_context(|| format!("connecting to {}", endpoints(net)))?;
    Ok((session, Keys::new(&net.prefix)))
}

fn endpoints(net: &NetArgs) -> String {
    if net.connect.is_empty() {
        crate::DEFAULT_ENDPOINT.to_string()
    } else {
        net.connect.join(", ")
    }
}

pub async fn submit(net: &NetArgs, experiment: &str, replicates: &[u64]) -> anyhow::Result<i32> {
    let specs = crate::load_experiments(experiment, replicates)?;
    let (session, keys) = open(net).await?;
    for spec in &specs {
        let status = submit_spec(&session, &keys, spec).await?;
        eprintln!(
            "submitted {} (seed {}, {} trials)",
            status.id, spec.seed, status.total
        );
        println!("{}", status.id);
    }
    Ok(0)
}

pub async fn submit_spec(
    session: &zenoh::Session,
    keys: &Keys,
    spec: &prehend_protocol::experiment::ExperimentSpec,
) -> anyhow::Result<Status> {
    let bytes = net::query(
        session,
        &keys.experiments(),
        Some(codec::to_json(spec)),
        TIMEOUT,
    )
    .await?;
    serde_json::from_slice(&bytes).context("undecodable status reply")
}

pub async fn fetch_status(
    session: &zenoh::Session,
    keys: &Keys,
    id: &str,
) -> anyhow::Result<Status> {
    let bytes = net::query(session, &keys.experiment(id), None, TIMEOUT).await?;
    serde_json::from_slice(&bytes).context("undecodable status reply")
}

pub async fn status(net: &NetArgs, id: Option<&str>, json: bool) -> anyhow::Result<i32> {
    let (session, keys) = open(net).await?;
    let list = async {
        anyhow::Ok(match id {
            Some(id) => vec![fetch_status(&session, &keys, id).await?],
            None => {
                let bytes = net::query(&session, &keys.experiments(), None, TIMEOUT).await?;
                serde_json::from_slice::<Vec<Status>>(&bytes)
                    .context("undecodable experiment list")?
            }
        })
    };
    // Asked beside the list, so that a stall shows even when the list does not come.
    let health_key = keys.coordinator();
    let health = net::query(&session, &health_key, None, TIMEOUT);
    let (list, health) = tokio::join!(list, health);
    let health_line = || match &health {
        Ok(bytes) => match serde_json::from_slice::<Health>(bytes) {
            Ok(h) => Ok(health_line(&h)),
            Err(e) => Err(format!("undecodable coordinator health reply: {e}")),
        },
        Err(e) => Err(format!("no coordinator health: {e}")),
    };
    let list = match list {
        Ok(list) => list,
        Err(e) => {
            if let Ok(line) = health_line() {
                eprintln!("{line}");
            }
            return Err(e);
        }
    };
    if json {
        let text = match (id, list.as_slice()) {
            (Some(_), [one]) => serde_json::to_string_pretty(one)?,
            _ => serde_json::to_string_pretty(&list)?,
        };
        println!("{text}");
    } else {
        print!("{}", status_table(&list));
        // The coordinator's store work: a stall shows here before its watchdog fires.
        match health_line() {
            Ok(line) => println!("{line}"),
            Err(e) => eprintln!("{e}"),
        }
    }
    Ok(0)
}

/// One line on the coordinator's unacknowledged reports and the store work running now.
pub fn health_line(h: &Health) -> String {
    let mut line = match h.oldest_unacked_report_s {
        None => "coordinator: every report acknowledged".to_string(),
        Some(age) => format!(
            "coordinator: {} report{} waiting for their commit, the oldest for {age:.2} s",
            h.unacked_reports,
            if h.unacked_reports == 1 { "" } else { "s" }
        ),
    };
    line.push_str(&format!(
        " (store work over {:.0} s stops it, status 70)",
        h.stall_timeout_s
    ));
    for b in &h.busy {
        line.push_str(&format!(
            "; {} ({}) in '{}' for {:.2} s",
            b.task, b.detail, b.stage, b.elapsed_s
        ));
    }
    line
}

pub fn status_table(list: &[Status]) -> String {
    let mut out = format!(
        "{:<24} {:<12} {:<10} {:<10} {:>15} {:>7} {:>9}  {}\n",
        "ID", "KIND", "STATE", "PHASE", "DONE/TOTAL", "FAILED", "ELAPSED", "SCORES"
    );
    let mut breakdowns = String::new();
    for s in list {
        // Scores named `metric/row/column` go into a table of their own below.
        let (flat, nested): (Vec<_>, Vec<_>) = s
            .scores
            .iter()
            .partition(|(k, _)| k.matches('/').count() != 2);
        let scores: Vec<String> = flat
            .iter()
            .map(|(k, v)| format!("{k}={}", short(**v)))
            .collect();
        out.push_str(&format!(
            "{:<24} {:<12} {:<10} {:<10} {:>15} {:>7} {:>8.1}s  {}\n",
            s.id,
            s.kind,
            s.state.as_str(),
            s.phase,
            format!("{}/{}", s.done, s.total),
            s.failed,
            s.elapsed_s,
            scores.join(" ")
        ));
        if !nested.is_empty() {
            breakdowns.push_str(&score_breakdown(&s.id, &nested));
        }
    }
    out + &breakdowns
}

/// One table per metric: rows and columns from `metric/row/column` score names.
fn score_breakdown(id: &str, scores: &[(&String, &f64)]) -> String {
    use std::collections::{BTreeMap, BTreeSet};
    let mut metrics: BTreeMap<&str, BTreeMap<(&str, &str), f64>> = BTreeMap::new();
    let mut columns: BTreeSet<&str> = BTreeSet::new();
    for (key, value) in scores {
        let mut parts = key.splitn(3, '/');
        let (Some(m), Some(r), Some(c)) = (parts.next(), parts.next(), parts.next()) else {
            continue;
        };
        metrics.entry(m).or_default().insert((r, c), **value);
        columns.insert(c);
    }
    let mut out = String::new();
    for (metric, cells) in &metrics {
        out.push_str(&format!("\n{id}: {metric}\n{:<14}", ""));
        for c in &columns {
            // A space before each column, so that names as wide as the column stay apart.
            out.push_str(&format!(" {c:>10}"));
        }
        out.push('\n');
        let rows: BTreeSet<&str> = cells.keys().map(|(r, _)| *r).collect();
        for r in rows {
            out.push_str(&format!("{r:<14}"));
            for c in &columns {
                let cell = cells
                    .get(&(r, *c))
                    .map(|v| short(*v))
                    .unwrap_or_else(|| "-".into());
                out.push_str(&format!(" {cell:>10}"));
            }
            out.push('\n');
        }
    }
    out
}

/// A score for a terminal or a table: integers bare, others to three decimals.
pub fn short(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e9 {
        format!("{v:.0}")
    } else {
        format!("{v:.3}")
    }
}

pub fn progress_bar(label: &str, total: u64) -> ProgressBar {
    let bar = ProgressBar::new(total);
    let style = ProgressStyle::with_template(
        "{prefix:<20} [{bar:40}] {pos}/{len} {per_sec:>12} eta {eta} {msg}",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar())
    .progress_chars("=> ");
    bar.set_style(style);
    bar.set_prefix(label.to_string());
    bar
}

pub async fn watch(net: &NetArgs, id: &str) -> anyhow::Result<i32> {
    let (session, keys) = open(net).await?;
    let sub = session
        .declare_subscriber(keys.progress(id))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut status = fetch_status(&session, &keys, id).await?;
    let bar = progress_bar(id, status.total);
    bar.set_position(status.done);
    while !status.state.is_final() {
        match tokio::time::timeout(Duration::from_secs(2), sub.recv_async()).await {
            Ok(Ok(sample)) => {
                if let Ok(ev) =
                    serde_json::from_slice::<ProgressEvent>(&sample.payload().to_bytes())
                {
                    bar.set_length(ev.total);
                    bar.set_position(ev.done);
                    bar.set_message(format!("{} {}", ev.phase, ev.state.as_str()));
                    status.state = ev.state;
                }
            }
            // No event for a while: ask directly (the coordinator may have restarted).
            _ => {
                if let Ok(s) = fetch_status(&session, &keys, id).await {
                    bar.set_length(s.total);
                    bar.set_position(s.done);
                    status = s;
                }
            }
        }
    }
    bar.finish();
    let status = fetch_status(&session, &keys, id).await?;
    eprint!("{}", status_table(std::slice::from_ref(&status)));
    Ok(
        if status.state == prehend_protocol::public::ExperimentState::Done {
            0
        } else {
            1
        },
    )
}

/// Prints every item, read page by page (`?from=<item>;limit=<n>`) and printed as it comes, so
/// neither side holds the whole experiment at once. `--json` prints one JSON array.
pub async fn results(net: &NetArgs, id: &str, json: bool) -> anyhow::Result<i32> {
    let (session, keys) = open(net).await?;
    let mut from = 0u64;
    loop {
        let page = format!("from={from};limit={}", ResultsPage::DEFAULT_LIMIT);
        let bytes = net::query_with(
            &session,
            &keys.results(id),
            &page,
            None,
            Duration::from_secs(60),
        )
        .await?;
        let items: Vec<ItemView> = serde_json::from_slice(&bytes).context("undecodable results")?;
        // The header (or the opening bracket) only once the first page is in, so that an error
        // leaves nothing half-printed.
        if from == 0 {
            if json {
                print!("[");
            } else {
                println!(
                    "{:>8} {:<10} {:<8} {:>8} {:>8} {:<20} OUTCOME",
                    "ITEM", "PHASE", "STATE", "ATTEMPTS", "SEQ", "WORKER"
                );
            }
        }
        let (Some(head), Some(last)) = (items.first(), items.last()) else {
            break;
        };
        if head.item != from {
            anyhow::bail!(
                "asked for items from {from}, the coordinator answered from {}: it does not page results (an older version?)",
                head.item
            );
        }
        for v in &items {
            if json {
                let comma = if v.item == 0 { "" } else { "," };
                print!("{comma}{}", serde_json::to_string(v)?);
                continue;
            }
            let outcome = match (&v.outcome, &v.error) {
                // A category and the outcome's first characters: episodes carry whole sample
                // series (`--json` prints everything).
                (Some(o), _) => format!("{}: {}", o.category(), clip(&serde_json::to_string(o)?)),
                (None, Some(e)) => format!("error: {e}"),
                _ => String::new(),
            };
            println!(
                "{:>8} {:<10} {:<8} {:>8} {:>8} {:<20} {}",
                v.item,
                v.phase,
                v.state,
                v.attempts,
                v.seq.map(|s| s.to_string()).unwrap_or_default(),
                v.worker.clone().unwrap_or_default(),
                outcome
            );
        }
        from = last.item + 1;
    }
    if json {
        println!("]");
    }
    Ok(0)
}

/// At most 100 characters of `text`, with an ellipsis when cut.
fn clip(text: &str) -> String {
    match text.char_indices().nth(100) {
        Some((i, _)) => format!("{}…", &text[..i]),
        None => text.to_string(),
    }
}

pub async fn cancel(net: &NetArgs, id: &str) -> anyhow::Result<i32> {
    let (session, keys) = open(net).await?;
    let bytes = net::query(&session, &keys.cancel(id), None, TIMEOUT).await?;
    let status: Status = serde_json::from_slice(&bytes)?;
    eprintln!("{} is {}", status.id, status.state.as_str());
    Ok(0)
}

pub async fn workers(net: &NetArgs, json: bool) -> anyhow::Result<i32> {
    let (session, keys) = open(net).await?;
    let replies = session
        .liveliness()
        .get(keys.workers_any())
        .timeout(Duration::from_secs(2))
        .await
        .map_err(|e| anyhow::anyhow!("liveliness query: {e}"))?;
    let mut names = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result()
            && let Some(name) = keys.worker_of(sample.key_expr().as_str())
        {
            names.push(name.to_string());
        }
    }
    names.sort();
    if json {
        println!("{}", serde_json::to_string(&names)?);
    } else {
        for n in &names {
            println!("{n}");
        }
        eprintln!("{} workers alive", names.len());
    }
    Ok(0)
}

pub async fn trial_show(
    net: &NetArgs,
    id: &str,
    item: u64,
    out: &std::path::Path,
    rrd: Option<&std::path::Path>,
) -> anyhow::Result<i32> {
    let (session, keys) = open(net).await?;
    let key = format!("{}/items/{item}", keys.experiment(id));
    let bytes = net::query(&session, &key, None, Duration::from_secs(60)).await?;
    let detail: prehend_protocol::public::ItemDetail =
        serde_json::from_slice(&bytes).context("undecodable item")?;
    let Some(outcome) = detail.view.outcome else {
        anyhow::bail!(
            "item {item} of {id} has no outcome yet (state {})",
            detail.view.state
        );
    };
    let spec = detail.spec;
    let out_dir = out.to_path_buf();
    let reach = spec
        .view::<ReactiveSpec>()
        .zip(outcome.view::<ReactiveOutcome>());
    let paths = match reach {
        Some((r, o)) => {
            let stored = reach_model(&session, &keys, id, &r.model.name).await?;
            let (r, o, rrd) = (r.clone(), o.clone(), rrd.map(|p| p.to_path_buf()));
            tokio::task::spawn_blocking(move || {
                crate::kinds::reactive::write_reach(&r, &o, &stored, &out_dir, rrd.as_deref())
            })
            .await??
        }
        None => {
            if rrd.is_some() {
                anyhow::bail!(
                    "--rrd records reactive reaches; item {item} is a {} trial",
                    spec.kind()
                );
            }
            tokio::task::spawn_blocking(move || {
                crate::trial_show::write_trial_pngs(&spec, &outcome, &out_dir)
            })
            .await??
        }
    };
    for p in paths {
        println!("{}", p.display());
    }
    Ok(0)
}

/// The reach model an experiment serves, decoded.
async fn reach_model(
    session: &zenoh::Session,
    keys: &Keys,
    id: &str,
    name: &str,
) -> anyhow::Result<prehend_learn::kinds::reactive::StoredReach> {
    let key = keys.model(id, name);
    let bytes = net::query(session, &key, None, Duration::from_secs(60))
        .await
        .with_context(|| format!("fetching the reach model on {key}"))?;
    let snapshot: prehend_protocol::public::ModelSnapshot =
        serde_json::from_slice(&bytes).context("undecodable model snapshot")?;
    serde_json::from_str(&snapshot.body).context("undecodable reach model")
}
