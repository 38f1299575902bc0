//! `reactive`: seed 002's reactive reach-and-grasp through clutter. One demonstration trial
//! (recorded by a worker) becomes the motor primitives; then every arm (a reach condition with
//! its η and number of views) runs on the same seeds.

mod wire;
pub use wire::*;

use serde::{Deserialize, Serialize};

use super::{Builtin, KindParams, Params, check_int, check_real};
use crate::ProtocolError;

/// One condition of the comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Arm {
    pub condition: ReachCondition,
    /// η of the amplitude: 0 keeps the demonstration's, 1 takes the new reach's.
    #[serde(default = "one")]
    pub eta: f64,
    /// Stereo views whose descriptors accumulate (1: the paper's single view).
    #[serde(default = "one_view")]
    pub views: u32,
}

fn one() -> f64 {
    1.0
}
fn one_view() -> u32 {
    1
}

impl Arm {
    pub fn new(condition: ReachCondition) -> Self {
        Self {
            condition,
            eta: 1.0,
            views: 1,
        }
    }
    /// A name for scores and reports: the condition, then η and views where not the default.
    pub fn name(&self) -> String {
        let mut name = self.condition.name().to_string();
        if self.eta != 1.0 {
            name += &format!("-eta{}", self.eta);
        }
        if self.views != 1 {
            name += &format!("-views{}", self.views);
        }
        name
    }
}

/// The `[reactive]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReactiveTable {
    /// Trials per arm; trial `s` of every arm runs seed `first_seed + s`.
    pub seeds: u32,
    /// The first trial seed. 7000–7239 are the report seeds of docs/reactive.md (the main
    /// seeds, then the sweep's), named before any report run in the ring scene; its
    /// parameters were chosen on 5000–5099 (and the
    /// earlier flank scene's on 1000–1019, reported on 2000–2049).
    pub first_seed: u64,
    /// Clutter items on the ring around the object.
    pub clutter: u32,
    pub arms: Vec<Arm>,
    /// The difficulty sweep's clutter densities: after the main seeds, every arm runs
    /// `sweep_seeds` more seeds (the same ones at every density) with each of these item
    /// counts. Empty: no sweep.
    pub sweep: Vec<u32>,
    pub sweep_seeds: u32,
}

impl ReactiveTable {
    /// Reaches at the main density, and in the sweep.
    pub fn main_reaches(&self) -> u64 {
        u64::from(self.seeds) * self.arms.len() as u64
    }
    pub fn sweep_reaches(&self) -> u64 {
        self.sweep.len() as u64 * u64::from(self.sweep_seeds) * self.arms.len() as u64
    }
}

pub const MAX_SWEEP: usize = 8;

impl Default for ReactiveTable {
    fn default() -> Self {
        Self {
            seeds: 200,
            first_seed: 7000,
            clutter: 12,
            arms: full_arms(),
            sweep: vec![0, 4, 8, 16, 24],
            sweep_seeds: 40,
        }
    }
}

/// The paper's comparison and every ablation the issue names: each field on and off, an η
/// sweep, and three views against one.
pub fn full_arms() -> Vec<Arm> {
    let mut arms: Vec<Arm> = ReachCondition::ALL.into_iter().map(Arm::new).collect();
    for eta in [0.0, 0.5] {
        arms.push(Arm {
            eta,
            ..Arm::new(ReachCondition::Fields)
        });
    }
    arms.push(Arm {
        views: 3,
        ..Arm::new(ReachCondition::Fields)
    });
    arms
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReactiveParams {
    #[serde(default)]
    pub reactive: ReactiveTable,
}

pub const MAX_ARMS: usize = 32;

impl Params for ReactiveParams {
    fn validate(&self) -> Result<(), ProtocolError> {
        let t = &self.reactive;
        check_int("reactive", "seeds", t.seeds, 1, 1_000_000)?;
        check_int("reactive", "clutter", t.clutter, 0, MAX_CLUTTER)?;
        if t.first_seed > u64::MAX / 2 {
            return Err(ProtocolError::Spec(format!(
                "[reactive] first_seed = {} is too large",
                t.first_seed
            )));
        }
        if t.arms.is_empty() || t.arms.len() > MAX_ARMS {
            return Err(ProtocolError::Spec(format!(
                "[reactive] arms: {} given, 1..={MAX_ARMS} allowed",
                t.arms.len()
            )));
        }
        check_int("reactive", "sweep_seeds", t.sweep_seeds, 0, 100_000)?;
        if t.sweep.len() > MAX_SWEEP {
            return Err(ProtocolError::Spec(format!(
                "[reactive] sweep: {} densities given, at most {MAX_SWEEP}",
                t.sweep.len()
            )));
        }
        for (k, d) in t.sweep.iter().enumerate() {
            check_int("reactive", "sweep", *d, 0, MAX_CLUTTER)?;
            if t.sweep[..k].contains(d) {
                return Err(ProtocolError::Spec(format!(
                    "[reactive] sweep lists {d} items twice"
                )));
            }
        }
        if !t.sweep.is_empty() && t.sweep_seeds == 0 {
            return Err(ProtocolError::Spec(
                "[reactive] a sweep needs sweep_seeds ≥ 1".into(),
            ));
        }
        let mut names: Vec<String> = Vec::new();
        for a in &t.arms {
            check_real("reactive.arms", "eta", a.eta, 0.0, 1.0, false)?;
            check_int("reactive.arms", "views", a.views, 1, MAX_VIEWS)?;
            let name = a.name();
            if names.contains(&name) {
                return Err(ProtocolError::Spec(format!(
                    "[reactive] arm {name} is listed twice"
                )));
            }
            names.push(name);
        }
        Ok(())
    }
    fn total(&self) -> u64 {
        // The demonstration, then every arm on every seed, then the sweep.
        1 + self.reactive.main_reaches() + self.reactive.sweep_reaches()
    }
}

pub static BUILTINS: &[Builtin] = &[
    Builtin {
        name: "reactive-quick",
        doc: "reactive reaching into a ring of 12 clutter items: fields against the static preshape and the bare motor primitives, 10 tuning seeds each",
        params: || {
            KindParams::Reactive(ReactiveParams {
                reactive: ReactiveTable {
                    seeds: 10,
                    first_seed: 5000,
                    sweep: Vec::new(),
                    arms: vec![
                        Arm::new(ReachCondition::Fields),
                        Arm::new(ReachCondition::StaticPreshape),
                        Arm::new(ReachCondition::NoFields),
                    ],
                    ..ReactiveTable::default()
                },
            })
        },
    },
    Builtin {
        name: "reactive-full",
        doc: "seed 002's protocol: 200 report seeds per arm, and a sweep of 0, 4, 8, 16 and 24 items on 40 more; fields, each field alone, none, the static preshapes (widest and the demonstration's final aperture, without and with the reaching field), eta 0 and 0.5, three views",
        params: || KindParams::Reactive(ReactiveParams::default()),
    },
];

#[cfg(test)]
mod tests {
    use super::*;

    /// docs/protocol.md's example file parses to what it says, and mistakes are named.
    #[test]
    fn the_documented_file_parses() {
        let text = r#"
name = "my-reactive"
kind = "reactive"

[reactive]
seeds = 50
first_seed = 7000
clutter = 12

[[reactive.arms]]
condition = "fields"
eta = 1.0
views = 1

[[reactive.arms]]
condition = "static-preshape"
"#;
        let spec = crate::experiment::ExperimentSpec::from_toml(text).unwrap();
        let KindParams::Reactive(p) = &spec.params else {
            panic!("{spec:?}")
        };
        assert_eq!(p.reactive.arms.len(), 2);
        assert_eq!(p.reactive.arms[1], Arm::new(ReachCondition::StaticPreshape));
        // The sweep's defaults are reactive-full's: 5 densities × 40 seeds × 2 arms.
        assert_eq!(spec.total(), 1 + 100 + 400);
        let no_sweep = text.replace("clutter = 12", "clutter = 12\nsweep = []");
        let spec = crate::experiment::ExperimentSpec::from_toml(&no_sweep).unwrap();
        assert_eq!(spec.total(), 1 + 100);
        for (bad, needle) in [
            ("sweep = [0, 4, 4]", "4 items twice"),
            ("sweep = [0, 99]", "sweep = 99"),
            ("sweep = [1, 2, 3, 4, 5, 6, 7, 8, 9]", "at most 8"),
            ("sweep = [4]\nsweep_seeds = 0", "sweep_seeds"),
        ] {
            let text = text.replace("clutter = 12", &format!("clutter = 12\n{bad}"));
            let e = crate::experiment::ExperimentSpec::from_toml(&text)
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{bad}: {e}");
        }
        let typo = text.replace("condition = \"fields\"", "condition = \"feilds\"");
        let e = crate::experiment::ExperimentSpec::from_toml(&typo)
            .unwrap_err()
            .to_string();
        assert!(e.contains("feilds"), "{e}");
        let bad = text.replace("clutter = 12", "clutter = 99");
        let e = crate::experiment::ExperimentSpec::from_toml(&bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("clutter = 99"), "{e}");
    }

    #[test]
    fn arms_are_named_and_checked() {
        let p = ReactiveParams::default();
        p.validate().unwrap();
        assert_eq!(p.total(), 1 + 200 * 10 + 5 * 40 * 10);
        let names: Vec<String> = p.reactive.arms.iter().map(Arm::name).collect();
        assert_eq!(names[0], "fields");
        assert!(names.contains(&"fields-eta0.5".to_string()));
        assert!(names.contains(&"fields-views3".to_string()));
        let mut bad = p.clone();
        bad.reactive.arms[1] = bad.reactive.arms[0].clone();
        assert!(bad.validate().unwrap_err().to_string().contains("twice"));
        let mut bad = p.clone();
        bad.reactive.arms[0].eta = f64::NAN;
        assert!(bad.validate().is_err());
        let mut bad = p;
        bad.reactive.arms.clear();
        assert!(bad.validate().is_err());
    }
}
