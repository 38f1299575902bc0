//! Experiment arguments: a built-in name or a TOML file path.

use std::path::Path;

use anyhow::{Context, bail};
use prehend_protocol::experiment::{self, ExperimentSpec};

pub fn load(arg: &str) -> anyhow::Result<ExperimentSpec> {
    if let Some(spec) = experiment::builtin(arg) {
        return Ok(spec);
    }
    let path = Path::new(arg);
    if !path.exists() {
        bail!(
            "'{arg}' is neither a built-in experiment ({}) nor a file",
            experiment::builtin_names().join(", ")
        );
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    ExperimentSpec::from_toml(&text)
        .with_context(|| format!("{} is not a valid experiment file", path.display()))
}
