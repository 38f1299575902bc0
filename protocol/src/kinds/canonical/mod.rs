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
    /// The teleoperator's messiness, one data set per value, object and replicate (0 is the
    /// clean script, 1 the paper-like point; docs/canonical.md).
    pub difficulties: Vec<f64>,
    /// Data sets per (object, difficulty), each from its own demonstration seed.
    pub replicates: u32,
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
            difficulties: vec![PAPER_DIFFICULTY],
            replicates: 1,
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

/// How far in front of the palm (along its inward normal, −z) the hand's grasp centre lies, m:
/// where a power grasp holds a 3 cm handle. Demonstrations record, and cluster targets give,
/// the grasp centre's position rather than the palm's, so that turning the hand about the
/// grasped axis leaves the position where it is, as the paper's independence of position and
/// orientation within a cluster assumes (docs/canonical.md).
pub const GRASP_DEPTH: f64 = 0.035;

/// The difficulty whose messiness is the paper's teleoperation (docs/canonical.md).
pub const PAPER_DIFFICULTY: f64 = 1.0;

impl CanonicalTable {
    /// The data sets, in plan order: by difficulty, then replicate, then object.
    pub fn data_sets(&self) -> Vec<DataSet> {
        let mut out = Vec::new();
        for (d, &difficulty) in self.difficulties.iter().enumerate() {
            for replicate in 0..self.replicates {
                for &object in &self.objects {
                    out.push(DataSet {
                        object,
                        difficulty,
                        point: d as u32,
                        replicate,
                    });
                }
            }
        }
        out
    }
}

/// One demonstration and everything fitted to it: an object at one difficulty, one replicate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DataSet {
    pub object: DemoObject,
    pub difficulty: f64,
    /// The difficulty's index in the table.
    pub point: u32,
    pub replicate: u32,
}

impl DataSet {
    /// Its name in model keys and reports: the object alone when the experiment has one data
    /// set per object, else `<object>/d<difficulty>/r<replicate>`.
    pub fn name(&self, single: bool) -> String {
        if single {
            self.object.name().to_string()
        } else {
            format!(
                "{}/d{}/r{}",
                self.object.name(),
                self.difficulty,
                self.replicate
            )
        }
    }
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
        range("replicates", t.replicates, 1, 100)?;
        if t.difficulties.is_empty() || t.difficulties.len() > 20 {
            return Err(ProtocolError::Spec(
                "[canonical] difficulties must list 1 to 20 values".into(),
            ));
        }
        for (k, &d) in t.difficulties.iter().enumerate() {
            check_real("canonical", "difficulties", d, 0.0, 3.0, false)?;
            if t.difficulties[..k].contains(&d) {
                return Err(ProtocolError::Spec(format!(
                    "[canonical] difficulties lists {d} twice; use replicates for more data sets at one difficulty"
                )));
            }
        }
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
        t.data_sets().len() as u64 * (items_before_grasps(t) + most_grasp_trials(t))
    }
}

/// Items per data set before the grasp trials: one demonstration, then every candidate ×
/// restart, with and without the finger model.
pub fn items_before_grasps(t: &CanonicalTable) -> u64 {
    1 + 2 * candidate_count(t.max_clusters) * u64::from(t.restarts)
}

/// The most grasp trials one data set can get: every selection rule picks a different mixture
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
        doc: "canonical grasps on a handrail and a hammer from the clean script (difficulty 0): M ≤ 6 × 3 EM restarts, 60 samples per family, 4 reach-and-grasp trials per cluster and 12 random grasps per object",
        params: || {
            KindParams::Canonical(CanonicalParams {
                canonical: CanonicalTable {
                    difficulties: vec![0.0],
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
        name: "canonical-sweep",
        doc: "the selection rules over the teleoperator's difficulty: 0, 0.5, 1, 1.5, 2 × 3 replicates × both objects, M ≤ 7 × Q = 8, 200 samples per family, 5 reach-and-grasp trials per cluster and 20 random grasps per data set",
        params: || {
            KindParams::Canonical(CanonicalParams {
                canonical: CanonicalTable {
                    difficulties: vec![0.0, 0.5, 1.0, 1.5, 2.0],
                    replicates: 3,
                    max_clusters: 7,
                    restarts: 8,
                    grasp_trials: 5,
                    random_trials: 20,
                    ..CanonicalTable::default()
                },
            })
        },
    },
    Builtin {
        name: "canonical-full",
        doc: "seed 004's protocol at the paper-like difficulty 1: M ≤ 10 × Q = 80 EM restarts on both objects, 200 samples per family, 20 reach-and-grasp trials per cluster and 100 random grasps per object",
        params: || KindParams::Canonical(CanonicalParams::default()),
    },
];

#[cfg(test)]
mod tests {
    use super::*;

    fn with(edit: impl Fn(&mut CanonicalTable)) -> Result<(), ProtocolError> {
        let mut p = CanonicalParams::default();
        edit(&mut p.canonical);
        p.validate()
    }

    #[test]
    fn difficulties_are_checked_and_name_their_data_sets() {
        with(|t| t.difficulties = vec![0.0, 0.5, 3.0]).unwrap();
        for (bad, needle) in [
            (vec![], "1 to 20"),
            (vec![1.0, 1.0], "twice"),
            (vec![f64::NAN], "difficulties"),
            (vec![-0.5], "difficulties"),
            (vec![3.5], "difficulties"),
        ] {
            let e = with(|t| t.difficulties = bad.clone())
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{bad:?}: {e}");
        }
        assert!(with(|t| t.replicates = 0).is_err());
        let t = CanonicalTable {
            difficulties: vec![0.0, 0.5],
            replicates: 2,
            ..CanonicalTable::default()
        };
        let names: Vec<String> = t.data_sets().iter().map(|s| s.name(false)).collect();
        assert_eq!(names.len(), 8);
        assert_eq!(names[0], "rail/d0/r0");
        assert_eq!(names[7], "hammer/d0.5/r1");
        let mut distinct = names.clone();
        distinct.sort();
        distinct.dedup();
        assert_eq!(distinct.len(), 8);
        assert_eq!(
            CanonicalTable::default().data_sets()[1].name(true),
            "hammer"
        );
    }
}
