//! Experiment specs: TOML files, JSON over Zenoh, and the built-in experiments.

use serde::{Deserialize, Serialize};

use crate::ProtocolError;

/// Upper bound on one experiment's trial count, so a typo cannot fill the disk.
pub const MAX_TRIALS: u64 = 10_000_000;

/// One experiment, as written in a TOML file or sent as JSON.
///
/// ```toml
/// name = "my-smoke"
/// kind = "smoke"
/// seed = 7
/// trials = 500
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    /// A short label; letters, digits, `-`, `_` and `.`.
    pub name: String,
    pub kind: ExperimentKind,
    /// Master seed; every trial's seed is derived from it and the trial's index.
    #[serde(default)]
    pub seed: u64,
    /// Number of trials for single-phase kinds (smoke, null). Defaults per kind.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trials: Option<u64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExperimentKind {
    /// Real rapier drops of random objects onto a table.
    Smoke,
    /// Trials that return at once: measures dispatch.
    Null,
}

impl ExperimentKind {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Smoke => "smoke",
            Self::Null => "null",
        }
    }
    fn default_trials(self) -> u64 {
        match self {
            Self::Smoke => 200,
            Self::Null => 10_000,
        }
    }
}

impl ExperimentSpec {
    /// Parses a TOML experiment file. Errors name the line and the offending field.
    pub fn from_toml(text: &str) -> Result<Self, ProtocolError> {
        let spec: Self = toml::from_str(text).map_err(|e| ProtocolError::Spec(e.to_string()))?;
        spec.validate()?;
        Ok(spec)
    }

    /// Parses a JSON spec (the public submit API).
    pub fn from_json(bytes: &[u8]) -> Result<Self, ProtocolError> {
        let spec: Self = crate::codec::from_json(bytes)?;
        spec.validate()?;
        Ok(spec)
    }

    pub fn trials(&self) -> u64 {
        self.trials.unwrap_or_else(|| self.kind.default_trials())
    }

    pub fn validate(&self) -> Result<(), ProtocolError> {
        if !crate::keys::valid_segment(&self.name) {
            return Err(ProtocolError::Spec(format!(
                "experiment name '{}' must be 1-128 characters of letters, digits, '-', '_' or '.'",
                self.name
            )));
        }
        let trials = self.trials();
        if trials == 0 || trials > MAX_TRIALS {
            return Err(ProtocolError::Spec(format!(
                "trials = {trials} is out of range (1..={MAX_TRIALS})"
            )));
        }
        Ok(())
    }
}

/// The names accepted wherever an experiment file is.
pub const BUILTINS: &[&str] = &["smoke", "null"];

pub fn builtin(name: &str) -> Option<ExperimentSpec> {
    let kind = match name {
        "smoke" => ExperimentKind::Smoke,
        "null" => ExperimentKind::Null,
        _ => return None,
    };
    Some(ExperimentSpec {
        name: name.to_string(),
        kind,
        seed: 1,
        trials: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_file() {
        let s = ExperimentSpec::from_toml("name = \"a\"\nkind = \"smoke\"\nseed = 3\ntrials = 5\n")
            .unwrap();
        assert_eq!(s.trials(), 5);
        assert_eq!(s.kind, ExperimentKind::Smoke);
    }

    #[test]
    fn unknown_field_names_line_and_field() {
        let err =
            ExperimentSpec::from_toml("name = \"a\"\nkind = \"smoke\"\ntrails = 5\n").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("line 3"), "{msg}");
        assert!(msg.contains("trails"), "{msg}");
    }

    #[test]
    fn malformed_toml_names_the_line() {
        let err = ExperimentSpec::from_toml("name = \"a\"\nkind = smoke\n").unwrap_err();
        assert!(err.to_string().contains("line 2"), "{err}");
    }

    #[test]
    fn bad_values_are_refused() {
        assert!(ExperimentSpec::from_toml("name = \"a b\"\nkind = \"smoke\"\n").is_err());
        assert!(ExperimentSpec::from_toml("name = \"a\"\nkind = \"smoke\"\ntrials = 0\n").is_err());
        let err = ExperimentSpec::from_toml("name = \"a\"\nkind = \"lunch\"\n").unwrap_err();
        assert!(err.to_string().contains("lunch"), "{err}");
    }

    #[test]
    fn builtins_are_valid() {
        for name in BUILTINS {
            builtin(name).unwrap().validate().unwrap();
        }
        assert_eq!(builtin("null").unwrap().trials(), 10_000);
        assert_eq!(builtin("smoke").unwrap().trials(), 200);
    }
}
