//! The summary of one experiment's replicates (the same spec at several master seeds): every
//! score the kind reports, with its mean and 95% t interval over the seeds (the replicate is
//! the unit: models, policies and test objects all change with the seed) and each seed's value.
//! Kinds name per-family scores `metric/arm/family` (the haptic kind does), so every family
//! gets its interval.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use anyhow::Context;
use prehend_learn::ttest::mean_interval;
use prehend_protocol::public::{ExperimentState, Status};

use crate::client::short;
use crate::spec::base_name;

/// Seeds beyond this many get no column of their own (the interval still uses them all).
const SEED_COLUMNS: usize = 10;

/// The Markdown summary of `replicates` (statuses of one experiment at different seeds).
pub fn markdown(replicates: &[Status]) -> String {
    let base = replicates.first().map_or("", |s| base_name(&s.spec));
    let seeds: Vec<String> = replicates.iter().map(|s| s.spec.seed.to_string()).collect();
    let mut out = format!(
        "# Replicates of `{base}`\n\n{} replicates at master seeds {} ({}). Each score: the mean over the finished replicates and its two-sided 95% t interval (mean ± t₀.₉₇₅,ₙ₋₁ · s/√n, n = the finished replicates that report it; not clamped to a score's range).\n\n",
        replicates.len(),
        seeds.join(", "),
        replicates
            .iter()
            .map(|s| format!("`{}` {}", s.id, s.state.as_str()))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let unfinished = replicates
        .iter()
        .filter(|s| s.state != ExperimentState::Done)
        .count();
    if unfinished > 0 {
        out.push_str(&format!(
            "**{unfinished} replicate(s) did not finish**: their columns show partial scores, which the means and intervals leave out.\n\n"
        ));
    }
    let shown = replicates.len().min(SEED_COLUMNS);
    out.push_str("| score | mean | 95% interval |");
    for s in &seeds[..shown] {
        out.push_str(&format!(" seed {s} |"));
    }
    out.push_str("\n|---|---:|---|");
    out.push_str(&"---:|".repeat(shown));
    out.push('\n');
    let keys: BTreeSet<&String> = replicates.iter().flat_map(|s| s.scores.keys()).collect();
    for key in keys {
        let values: Vec<Option<f64>> = replicates
            .iter()
            .map(|s| s.scores.get(key).copied())
            .collect();
        let present: Vec<f64> = replicates
            .iter()
            .zip(&values)
            .filter(|(s, _)| s.state == ExperimentState::Done)
            .filter_map(|(_, v)| *v)
            .collect();
        let (mean, interval) = match mean_interval(&present) {
            Some((m, lo, hi)) => (short(m), format!("[{}, {}]", short(lo), short(hi))),
            None if present.len() == 1 => (short(present[0]), "one replicate".into()),
            None => ("–".into(), "–".into()),
        };
        out.push_str(&format!("| `{key}` | {mean} | {interval} |"));
        for v in &values[..shown] {
            out.push_str(&format!(" {} |", v.map_or("–".into(), short)));
        }
        out.push('\n');
    }
    out
}

/// The per-family tables for a terminal: for each `metric` of `metric/arm/family` scores, rows
/// by arm, columns by family, cells `mean [low, high]`.
pub fn terminal(replicates: &[Status]) -> String {
    let mut cells: BTreeMap<&str, BTreeMap<(&str, &str), Vec<f64>>> = BTreeMap::new();
    for s in replicates
        .iter()
        .filter(|s| s.state == ExperimentState::Done)
    {
        for (key, v) in &s.scores {
            let mut parts = key.splitn(3, '/');
            if let (Some(m), Some(r), Some(c)) = (parts.next(), parts.next(), parts.next()) {
                cells
                    .entry(m)
                    .or_default()
                    .entry((r, c))
                    .or_default()
                    .push(*v);
            }
        }
    }
    let done = replicates
        .iter()
        .filter(|s| s.state == ExperimentState::Done)
        .count();
    let mut out = format!(
        "{} over {done} finished replicates: mean [95% interval]\n",
        replicates.first().map_or("", |s| base_name(&s.spec)),
    );
    if done < replicates.len() {
        out.push_str(&format!(
            "({} replicate(s) did not finish and are left out)\n",
            replicates.len() - done
        ));
    }
    for (metric, table) in &cells {
        let columns: BTreeSet<&str> = table.keys().map(|(_, c)| *c).collect();
        let rows: BTreeSet<&str> = table.keys().map(|(r, _)| *r).collect();
        out.push_str(&format!("\n{metric}\n{:<18}", ""));
        for c in &columns {
            out.push_str(&format!(" {c:>24}"));
        }
        out.push('\n');
        for r in rows {
            out.push_str(&format!("{r:<18}"));
            for c in &columns {
                let cell = match table.get(&(r, *c)).and_then(|v| mean_interval(v)) {
                    Some((m, lo, hi)) => format!("{} [{}, {}]", short(m), short(lo), short(hi)),
                    None => "-".into(),
                };
                out.push_str(&format!(" {cell:>24}"));
            }
            out.push('\n');
        }
    }
    out
}

/// Writes `replicates.md` into `dir`; returns its path.
pub fn write(replicates: &[Status], dir: &Path) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join("replicates.md");
    std::fs::write(&path, markdown(replicates))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use prehend_protocol::experiment::{self, ExperimentSpec};

    fn status(seed: u64, scores: &[(&str, f64)]) -> Status {
        let base = experiment::builtin("smoke").unwrap();
        let spec: ExperimentSpec = experiment::replicate(&base, &[seed]).unwrap().remove(0);
        Status {
            id: format!("{}-1", spec.name),
            name: spec.name.clone(),
            kind: "smoke".into(),
            state: ExperimentState::Done,
            phase: "trials".into(),
            phases: vec!["trials".into()],
            done: 1,
            total: 1,
            failed: 0,
            workers: 1,
            elapsed_s: 1.0,
            scores: scores.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
            error: None,
            spec,
        }
    }

    /// Intervals by hand: 0.9, 0.95, 1.0 → mean 0.95, s = 0.05, t₀.₉₇₅,₂ = 4.302653,
    /// half-width 4.302653 · 0.05 / √3 = 0.124207.
    #[test]
    fn every_score_gets_its_interval_over_the_seeds() {
        let r = [
            status(11, &[("above_0.7/learned/cylinder", 0.9), ("x", 2.0)]),
            status(12, &[("above_0.7/learned/cylinder", 0.95), ("x", 2.0)]),
            status(13, &[("above_0.7/learned/cylinder", 1.0)]),
        ];
        let md = markdown(&r);
        assert!(md.starts_with("# Replicates of `smoke`"), "{md}");
        assert!(md.contains("master seeds 11, 12, 13"), "{md}");
        assert!(
            md.contains(
                "| `above_0.7/learned/cylinder` | 0.950 | [0.826, 1.074] | 0.900 | 0.950 | 1 |"
            ),
            "{md}"
        );
        // Two replicates report `x`, with no spread: the interval collapses on the mean.
        assert!(md.contains("| `x` | 2 | [2, 2] | 2 | 2 | – |"), "{md}");
        let t = terminal(&r);
        assert!(t.contains("above_0.7"), "{t}");
        assert!(t.contains("0.950 [0.826, 1.074]"), "{t}");
    }

    /// A replicate that did not finish shows its partial values, outside the intervals.
    #[test]
    fn unfinished_replicates_are_left_out_of_the_intervals() {
        let mut failed = status(13, &[("x", 100.0)]);
        failed.state = ExperimentState::Failed;
        let r = [status(11, &[("x", 1.0)]), status(12, &[("x", 3.0)]), failed];
        let md = markdown(&r);
        assert!(md.contains("1 replicate(s) did not finish"), "{md}");
        // Mean 2, s = √2, t₀.₉₇₅,₁ = 12.706205: half-width 12.706205 · √2/√2 = 12.706.
        assert!(
            md.contains("| `x` | 2 | [-10.706, 14.706] | 1 | 3 | 100 |"),
            "{md}"
        );
        let t = terminal(&r);
        assert!(
            t.contains("over 2 finished replicates") && t.contains("left out"),
            "{t}"
        );
    }
}
