//! `canonical`: seed 004's canonical grasps. A scripted teleoperator demonstrates grasps on each
//! object (one trial per object); the coordinator splits the samples and fits eigengrasps; every
//! (candidate, restart) of the model selection is then a fit work item, with and without the
//! finger model; the coordinator reduces them by ICL (and the baselines).

mod wire;
pub use wire::*;

use serde::{Deserialize, Serialize};

use super::{Builtin, KindParams, Params, check_int, check_real};
use crate::ProtocolError;

/// The `[canonical]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CanonicalTable {
    /// `rail`, `hammer`, or both.
    pub objects: Vec<DemoObject>,
    /// Demonstrated samples per grasp family (five families per object).
    pub samples_per_family: u32,
    /// Transition samples, as a fraction of the family samples.
    pub transitions: f64,
    /// Candidates: every M ≤ max_clusters with every number of girdles.
    pub max_clusters: u32,
    /// EM restarts per candidate (Q).
    pub restarts: u32,
    /// Weight filter: drop a mixture whose smallest weight is below the mean weight / λ.
    pub lambda: f64,
    pub max_iter: u32,
    /// Stop when the log-likelihood gains less than this per sample.
    pub tol: f64,
    /// Reach-and-grasp trials in rapier per cluster of every selected mixture.
    pub grasp_trials: u32,
    /// Random grasps per object (the baseline).
    pub random_trials: u32,
}

impl Default for CanonicalTable {
    fn default() -> Self {
        Self {
            objects: DemoObject::ALL.to_vec(),
            samples_per_family: 200,
            transitions: 0.1,
            max_clusters: 10,
            restarts: 80,
            lambda: 5.0,
            max_iter: 300,
            tol: 1e-7,
            grasp_trials: 20,
            random_trials: 100,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanonicalParams {
    #[serde(default)]
    pub canonical: CanonicalTable,
}

/// Candidates with M ≤ m clusters and any number of girdles.
pub fn candidate_count(max_clusters: u32) -> u64 {
    let m = u64::from(max_clusters);
    m * (m + 3) / 2
}

impl Params for CanonicalParams {
    fn validate(&self) -> Result<(), ProtocolError> {
        let t = &self.canonical;
        let mut distinct = t.objects.clone();
        distinct.sort();
        distinct.dedup();
        if t.objects.is_empty() || distinct.len() != t.objects.len() {
            return Err(ProtocolError::Spec(
                "[canonical] objects must name rail, hammer or both, each once".into(),
            ));
        }
        let range = |name: &str, v: u32, lo: u32, hi: u32| check_int("canonical", name, v, lo, hi);
        range("samples_per_family", t.samples_per_family, 10, 10_000)?;
        range("max_clusters", t.max_clusters, 1, 20)?;
        range("restarts", t.restarts, 1, 1000)?;
        range("max_iter", t.max_iter, 1, 100_000)?;
        range("grasp_trials", t.grasp_trials, 0, 10_000)?;
        range("random_trials", t.random_trials, 0, 100_000)?;
        check_real("canonical", "transitions", t.transitions, 0.0, 1.0, false)?;
        check_real("canonical", "lambda", t.lambda, 1.0, 1e6, true)?;
        check_real("canonical", "tol", t.tol, 0.0, 1.0, true)
    }
    fn total(&self) -> u64 {
        let t = &self.canonical;
        t.objects.len() as u64 * (items_before_grasps(t) + most_grasp_trials(t))
    }
}

/// Items per object before the grasp trials: one demonstration, then every candidate ×
/// restart, with and without the finger model.
pub fn items_before_grasps(t: &CanonicalTable) -> u64 {
    1 + 2 * candidate_count(t.max_clusters) * u64::from(t.restarts)
}

/// The most grasp trials one object can get: every selection rule picks a different mixture
/// of the most clusters, plus the random baseline. The exact count is known once the
/// selection is.
pub fn most_grasp_trials(t: &CanonicalTable) -> u64 {
    SELECTION_RULES * u64::from(t.max_clusters) * u64::from(t.grasp_trials)
        + u64::from(t.random_trials)
}

/// The selection rules compared (the paper's and five baselines; `services/learn`'s
/// `canonical::SELECTIONS`).
pub const SELECTION_RULES: u64 = 6;

pub static BUILTINS: &[Builtin] = &[
    Builtin {
        name: "canonical-quick",
        doc: "canonical grasps on a handrail and a hammer: M ≤ 6 × 3 EM restarts, 60 samples per family, 4 reach-and-grasp trials per cluster and 12 random grasps per object",
        params: || {
            KindParams::Canonical(CanonicalParams {
                canonical: CanonicalTable {
                    samples_per_family: 60,
                    max_clusters: 6,
                    restarts: 3,
                    grasp_trials: 4,
                    random_trials: 12,
                    ..CanonicalTable::default()
                },
            })
        },
    },
    Builtin {
        name: "canonical-full",
        doc: "seed 004's protocol: M ≤ 10 × Q = 80 EM restarts on both objects, 200 samples per family, 20 reach-and-grasp trials per cluster and 100 random grasps per object",
        params: || KindParams::Canonical(CanonicalParams::default()),
    },
];
