//! Experiment arguments: a built-in name or a TOML file path, each possibly replicated at
//! several master seeds.

use std::path::Path;

use anyhow::{Context, bail};
use prehend_protocol::experiment::{self, ExperimentFile, ExperimentSpec};

/// The experiments `arg` stands for: one, or one per replicate seed. `seeds` (the
/// `--replicates` flag) overrides a file's `replicates` list.
pub fn load(arg: &str, seeds: &[u64]) -> anyhow::Result<Vec<ExperimentSpec>> {
    let file = if let Some(spec) = experiment::builtin(arg) {
        ExperimentFile {
            spec,
            replicates: Vec::new(),
        }
    } else {
        let path = Path::new(arg);
        if !path.exists() {
            bail!(
                "'{arg}' is neither a built-in experiment ({}) nor a file",
                experiment::builtin_names().join(", ")
            );
        }
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        ExperimentFile::from_toml(&text)
            .with_context(|| format!("{} is not a valid experiment file", path.display()))?
    };
    let seeds = if seeds.is_empty() {
        &file.replicates[..]
    } else {
        seeds
    };
    Ok(experiment::replicate(&file.spec, seeds)?)
}

/// A replicate's experiment name without its `-s<seed>` suffix (the name itself otherwise).
pub fn base_name(spec: &ExperimentSpec) -> &str {
    spec.name
        .strip_suffix(&format!("-s{}", spec.seed))
        .unwrap_or(&spec.name)
}

/// The master seeds of a `--replicates` flag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Seeds(pub Vec<u64>);

/// The `--replicates` flag's parser.
pub fn seeds_arg(s: &str) -> Result<Seeds, String> {
    parse_seeds(s).map(Seeds)
}

/// Parses `--replicates`: seeds separated by commas, and ranges `a..b` (inclusive), e.g.
/// `11..15` or `1,4,9`.
pub fn parse_seeds(s: &str) -> Result<Vec<u64>, String> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let num = |t: &str| {
            t.trim()
                .parse::<u64>()
                .map_err(|_| format!("'{t}' is not a seed (an integer in 0..=2^64-1)"))
        };
        match part.split_once("..") {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if b < a || b - a >= experiment::MAX_REPLICATES as u64 {
                    return Err(format!(
                        "range {part}: from low to high, at most {} seeds",
                        experiment::MAX_REPLICATES
                    ));
                }
                out.extend(a..=b);
            }
            None => out.push(num(part)?),
        }
    }
    if out.is_empty() {
        return Err("no seeds given".into());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_lists_and_ranges() {
        assert_eq!(parse_seeds("11..15").unwrap(), [11, 12, 13, 14, 15]);
        assert_eq!(parse_seeds("1, 4,9").unwrap(), [1, 4, 9]);
        assert_eq!(parse_seeds("3..3,7").unwrap(), [3, 7]);
        assert!(parse_seeds("5..2").is_err());
        assert!(parse_seeds("0..100000").is_err());
        assert!(parse_seeds("a").unwrap_err().contains("'a'"));
        assert!(parse_seeds("").is_err());
    }

    #[test]
    fn a_builtin_replicated_is_one_experiment_per_seed() {
        let specs = load("smoke", &[2, 3]).unwrap();
        let names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["smoke-s2", "smoke-s3"]);
        assert_eq!(load("smoke", &[]).unwrap().len(), 1);
        assert!(load("smoke", &[2, 2]).is_err());
    }
}
