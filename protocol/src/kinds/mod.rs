//! The registry of experiment kinds, protocol side: each kind's parameter type, its validation,
//! its trial total and its built-in experiments.
//!
//! An experiment spec carries its kind's parameters as one tagged value, [`KindParams`]. The
//! public forms (TOML files, JSON over Zenoh) stay flat: `name`, `kind`, `seed`, then the kind's
//! own keys (`trials = 500` for smoke, a `[haptic]` table for haptic). Each parameter type is
//! exactly the set of those keys, with `deny_unknown_fields`.
//!
//! Adding a kind on this side is one module here with its [`Params`] type and one line in the
//! `kinds!` invocation below; the coordinator's registry (`services/coordinator/src/experiments`)
//! adds the planner and learner. See docs/architecture.md, "Adding a kind".

pub mod canonical;
pub mod fit_demo;
pub mod reactive;
pub mod trials;
pub mod vision;

use serde::{Deserialize, Serialize};

use crate::ProtocolError;

/// What every kind's parameter type provides.
pub trait Params {
    /// Checks every value's range; errors name the key and the allowed interval.
    fn validate(&self) -> Result<(), ProtocolError>;
    /// Trials the experiment plans in all (for the haptic kind, an upper bound until the test
    /// phase groups its episodes).
    fn total(&self) -> u64;
}

/// Checks an integer key of a kind's table: `[table] name = v` must be in `lo..=hi`.
pub fn check_int(table: &str, name: &str, v: u32, lo: u32, hi: u32) -> Result<(), ProtocolError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(ProtocolError::Spec(format!(
            "[{table}] {name} = {v} is out of range ({lo}..={hi})"
        )))
    }
}

/// Checks a real-valued key: in `[lo, hi]`, or in `(lo, hi]` when `open_lo`; NaN fails both.
pub fn check_real(
    table: &str,
    name: &str,
    v: f64,
    lo: f64,
    hi: f64,
    open_lo: bool,
) -> Result<(), ProtocolError> {
    let above = if open_lo { v > lo } else { v >= lo };
    if above && v <= hi {
        Ok(())
    } else {
        let bracket = if open_lo { '(' } else { '[' };
        Err(ProtocolError::Spec(format!(
            "[{table}] {name} = {v} must be in {bracket}{lo}, {hi}]"
        )))
    }
}

/// A built-in experiment: a name accepted wherever an experiment file is.
pub struct Builtin {
    pub name: &'static str,
    pub doc: &'static str,
    pub params: fn() -> KindParams,
}

/// One registered kind.
pub struct KindDef {
    pub name: &'static str,
    /// One line for `prehend kinds` and the docs.
    pub doc: &'static str,
    pub builtins: &'static [Builtin],
}

macro_rules! kinds {
    ($( $variant:ident($ty:ty) = $name:literal, doc: $doc:literal, builtins: $builtins:expr; )*) => {
        /// A kind's parameters. New kinds are appended at the end: postcard stores the variant
        /// index.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        pub enum KindParams {
            $( #[doc = $doc] $variant($ty), )*
        }

        /// Every kind, in registry order.
        pub static KINDS: &[KindDef] = &[
            $( KindDef { name: $name, doc: $doc, builtins: $builtins }, )*
        ];

        impl KindParams {
            /// The kind's name, as written in `kind = "..."`.
            pub fn kind(&self) -> &'static str {
                match self { $( Self::$variant(_) => $name, )* }
            }

            fn params(&self) -> &dyn Params {
                match self { $( Self::$variant(p) => p, )* }
            }

            /// Reads a kind's own keys (everything but `name`, `kind` and `seed`) from a
            /// self-describing value: a JSON object or a TOML table.
            pub fn from_keys<'de, D>(kind: &str, keys: D) -> Result<Self, ProtocolError>
            where
                D: serde::Deserializer<'de>,
                D::Error: std::fmt::Display,
            {
                let bad = |e: D::Error| ProtocolError::Spec(e.to_string());
                match kind {
                    $( $name => <$ty as Deserialize>::deserialize(keys).map(Self::$variant).map_err(bad), )*
                    other => Err(ProtocolError::Spec(format!(
                        "unknown kind '{}'; known kinds: {}",
                        crate::experiment::excerpt(other),
                        KINDS.iter().map(|k| k.name).collect::<Vec<_>>().join(", ")
                    ))),
                }
            }

            /// The kind's own keys, as the public JSON form writes them.
            pub fn to_keys(&self) -> serde_json::Map<String, serde_json::Value> {
                let value = match self { $( Self::$variant(p) => serde_json::to_value(p), )* };
                match value {
                    Ok(serde_json::Value::Object(m)) => m,
                    _ => serde_json::Map::new(),
                }
            }
        }
    };
}

kinds! {
    Smoke(trials::SmokeParams) = "smoke",
        doc: "real rapier drops of random objects onto a table",
        builtins: trials::SMOKE_BUILTINS;
    Null(trials::NullParams) = "null",
        doc: "trials that return at once: measures dispatch",
        builtins: trials::NULL_BUILTINS;
    Haptic(crate::haptic::HapticKindParams) = "haptic",
        doc: "seeds 000/001: dynamic models of grasp controllers, a Q-learned switching policy, tests against native controllers and an oracle",
        builtins: crate::haptic::BUILTINS;
    GraspDemo(trials::GraspDemoParams) = "grasp-demo",
        doc: "the four seed-000 grasp controllers on three object families, with lift/shake",
        builtins: trials::GRASP_DEMO_BUILTINS;
    FitDemo(fit_demo::FitDemoParams) = "fit-demo",
        doc: "EM restarts of a Gaussian mixture as fit work items, with a BIC model selection",
        builtins: fit_demo::BUILTINS;
    Adaptation(crate::adaptation::AdaptationParams) = "adaptation",
        doc: "seed 003: grasp adaptation, GMMs learned from a demonstration, tactile corrections and self-demonstration, served through GMR",
        builtins: crate::adaptation::BUILTINS;
    Canonical(canonical::CanonicalParams) = "canonical",
        doc: "seed 004 part B: canonical grasps (position × Watson/girdle orientation × eigengrasp mixtures) from a scripted teleoperator, ICL model selection spread over the workers",
        builtins: canonical::BUILTINS;
    Reactive(reactive::ReactiveParams) = "reactive",
        doc: "seed 002: reactive reaching through clutter, motor primitives from one demonstration adapted by ECVD potential fields, against a static preshape",
        builtins: reactive::BUILTINS;
    Vision(vision::VisionParams) = "vision",
        doc: "seed 004 part A: aspect recognition from edgel constellations with small-circle densities, learned on rendered images of a cup, a block, a mug and a spray bottle; filtered against unfiltered and random",
        builtins: vision::BUILTINS;
}

impl KindParams {
    pub fn validate(&self) -> Result<(), ProtocolError> {
        self.params().validate()
    }
    pub fn total(&self) -> u64 {
        self.params().total()
    }
}

/// The registered kind called `name`.
pub fn kind(name: &str) -> Option<&'static KindDef> {
    KINDS.iter().find(|k| k.name == name)
}

/// Every built-in experiment with its kind, in registry order.
pub fn builtins() -> impl Iterator<Item = (&'static KindDef, &'static Builtin)> {
    KINDS
        .iter()
        .flat_map(|k| k.builtins.iter().map(move |b| (k, b)))
}

/// Names of every built-in experiment.
pub fn builtin_names() -> Vec<&'static str> {
    builtins().map(|(_, b)| b.name).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_round_trip() {
        let mut names: Vec<&str> = KINDS.iter().map(|k| k.name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), KINDS.len());
        let mut b = builtin_names();
        b.sort();
        b.dedup();
        assert_eq!(b.len(), builtin_names().len(), "duplicate built-in names");
        for (k, b) in builtins() {
            let p = (b.params)();
            assert_eq!(p.kind(), k.name, "{}", b.name);
            p.validate().unwrap();
            let back =
                KindParams::from_keys(k.name, serde_json::Value::Object(p.to_keys())).unwrap();
            assert_eq!(back, p, "{}", b.name);
            assert!(!k.doc.is_empty() && !b.doc.is_empty());
        }
    }
}
