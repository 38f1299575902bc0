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
    // No `skip_serializing_if`: the store encodes specs with postcard, which is positional, so a
    // skipped `None` would shift every later field (a stored haptic spec did not decode).
    #[serde(default)]
    pub trials: Option<u64>,
    /// Parameters of the `haptic` kind (`[haptic]` table); defaults to the full configuration.
    #[serde(default)]
    pub haptic: Option<crate::haptic::HapticParams>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExperimentKind {
    /// Real rapier drops of random objects onto a table.
    Smoke,
    /// Trials that return at once: measures dispatch.
    Null,
    /// Seed 000/001: dynamic models of grasp controllers, a Q-learned switching policy, tests.
    Haptic,
    /// Grasp trials (with the lift/shake test) over the three seed-000 object families with each
    /// of the four controllers; summarises μ₀ and shake success per controller × object.
    GraspDemo,
}

impl ExperimentKind {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Smoke => "smoke",
            Self::Null => "null",
            Self::Haptic => "haptic",
            Self::GraspDemo => "grasp-demo",
        }
    }
    fn default_trials(self) -> u64 {
        match self {
            Self::Smoke => 200,
            Self::Null => 10_000,
            Self::Haptic => crate::haptic::HapticParams::default().total_trials(),
            // 3 families × 4 controllers × 10 seeds.
            Self::GraspDemo => 120,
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
        if self.kind == ExperimentKind::Haptic {
            return self.haptic_params().total_trials();
        }
        self.trials.unwrap_or_else(|| self.kind.default_trials())
    }

    /// The `[haptic]` table, or the full configuration's defaults.
    pub fn haptic_params(&self) -> crate::haptic::HapticParams {
        self.haptic.clone().unwrap_or_default()
    }

    pub fn validate(&self) -> Result<(), ProtocolError> {
        if !crate::keys::valid_segment(&self.name) {
            return Err(ProtocolError::Spec(format!(
                "experiment name '{}' must be 1-128 characters of letters, digits, '-', '_' or '.'",
                self.name
            )));
        }
        if self.haptic.is_some() && self.kind != ExperimentKind::Haptic {
            return Err(ProtocolError::Spec(format!(
                "a [haptic] table is only allowed with kind = \"haptic\", not \"{}\"",
                self.kind.as_str()
            )));
        }
        if self.kind == ExperimentKind::Haptic {
            if self.trials.is_some() {
                return Err(ProtocolError::Spec(
                    "kind = \"haptic\" takes its trial counts from the [haptic] table, not `trials`"
                        .into(),
                ));
            }
            self.haptic_params().validate()?;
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
pub const BUILTINS: &[&str] = &["smoke", "null", "haptic-quick", "haptic-full", "grasp-demo"];

pub fn builtin(name: &str) -> Option<ExperimentSpec> {
    let haptic = match name {
        "haptic-quick" => Some(crate::haptic::HapticParams::quick()),
        "haptic-full" => Some(crate::haptic::HapticParams::default()),
        _ => None,
    };
    if let Some(params) = haptic {
        return Some(ExperimentSpec {
            name: name.to_string(),
            kind: ExperimentKind::Haptic,
            seed: 1,
            trials: None,
            haptic: Some(params),
        });
    }
    let kind = match name {
        "smoke" => ExperimentKind::Smoke,
        "null" => ExperimentKind::Null,
        "grasp-demo" => ExperimentKind::GraspDemo,
        _ => return None,
    };
    Some(ExperimentSpec {
        name: name.to_string(),
        kind,
        seed: 1,
        trials: None,
        haptic: None,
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
        assert_eq!(
            builtin("haptic-full").unwrap().trials(),
            420 + 15 * 1600 + 1900
        );
    }

    #[test]
    fn specs_survive_postcard() {
        for name in BUILTINS {
            let s = builtin(name).unwrap();
            let back: ExperimentSpec =
                crate::codec::from_postcard(&crate::codec::to_postcard(&s)).unwrap();
            assert_eq!(back, s, "{name}");
        }
    }

    #[test]
    fn haptic_table_is_checked() {
        let s = ExperimentSpec::from_toml(
            "name = \"h\"\nkind = \"haptic\"\n[haptic]\nruns = 2\nlearning_trials = 50\n",
        )
        .unwrap();
        assert_eq!(s.haptic_params().runs, 2);
        let err =
            ExperimentSpec::from_toml("name = \"h\"\nkind = \"haptic\"\n[haptic]\nrunz = 2\n")
                .unwrap_err();
        assert!(err.to_string().contains("runz"), "{err}");
        assert!(
            ExperimentSpec::from_toml("name = \"h\"\nkind = \"haptic\"\n[haptic]\nruns = 0\n")
                .is_err()
        );
        assert!(
            ExperimentSpec::from_toml("name = \"h\"\nkind = \"smoke\"\n[haptic]\nruns = 2\n")
                .is_err()
        );
        // Real-valued keys name the key, the value and the interval; ends are as documented.
        for (line, message) in [
            ("gamma_probe = 0.0", "gamma_probe = 0 must be in (0, 1]"),
            ("gamma = 1.5", "gamma = 1.5 must be in [0, 1]"),
            ("q_init = -1.5", "q_init = -1.5 must be in [-1, 1]"),
            ("alpha_min = nan", "alpha_min = NaN must be in (0, 1]"),
            ("merge_delta = inf", "merge_delta = inf must be in (0, 100]"),
            (
                "convergence_delta = 0.0",
                "convergence_delta = 0 must be in (0, 1]",
            ),
        ] {
            let toml = format!("name = \"h\"\nkind = \"haptic\"\n[haptic]\n{line}\n");
            let err = ExperimentSpec::from_toml(&toml).unwrap_err();
            assert!(err.to_string().contains(message), "{line}: {err}");
        }
        for line in ["gamma = 0.0", "q_init = -1.0", "gamma_probe = 1.0"] {
            let toml = format!("name = \"h\"\nkind = \"haptic\"\n[haptic]\n{line}\n");
            assert!(ExperimentSpec::from_toml(&toml).is_ok(), "{line}");
        }
    }
}
