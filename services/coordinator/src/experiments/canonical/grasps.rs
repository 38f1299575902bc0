//! Phase `grasp`: reach-and-grasp trials in rapier from the mean of every cluster of every
//! selected mixture (a mixture chosen by several rules runs once), and random grasps, the
//! baseline. Trial `t` of every group on one object runs on the same seed, so conditions differ
//! only by their target. Also the served policy `canonical-grasps`.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use prehend_learn::canonical::SELECTIONS;
use prehend_learn::interval::wilson95;
use prehend_learn::kinds::canonical as canonical_job;
use prehend_protocol::ErrorReply;
use prehend_protocol::experiment::excerpt;
use prehend_protocol::kinds::canonical::CanonicalTable;
use prehend_protocol::kinds::canonical::{
    DataSet, GraspDataset, ReachGraspOutcome, ReachGraspSpec, ReachTarget, WireComponent,
};
use serde::{Deserialize, Serialize};

use super::Chosen;
use crate::experiments::mix;

/// One fitted mixture: its finger model, candidate and restart name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct MixtureKey {
    pub fingers: bool,
    pub clusters: usize,
    pub girdles: usize,
    pub restart: u32,
}

impl MixtureKey {
    pub fn of(c: &Chosen) -> Self {
        MixtureKey {
            fingers: c.fingers,
            clusters: c.clusters,
            girdles: c.girdles,
            restart: c.restart,
        }
    }
}

/// The trials of one condition on one object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Group {
    Cluster {
        object: usize,
        mixture: MixtureKey,
        component: usize,
    },
    Random {
        object: usize,
    },
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Tally {
    pub trials: u64,
    pub successes: u64,
}

impl Tally {
    pub fn add(&mut self, other: Tally) {
        self.trials += other.trials;
        self.successes += other.successes;
    }
    pub fn rate(&self) -> Option<f64> {
        (self.trials > 0).then(|| self.successes as f64 / self.trials as f64)
    }
    /// "k/n (rate, 95% CI lo–hi)", or "–" without trials.
    pub fn cell(&self) -> String {
        match (self.rate(), wilson95(self.successes, self.trials)) {
            (Some(r), Some((lo, hi))) => format!(
                "{}/{} ({:.0}%, {:.0}–{:.0}%)",
                self.successes,
                self.trials,
                100.0 * r,
                100.0 * lo,
                100.0 * hi
            ),
            _ => "–".into(),
        }
    }
}

/// The grasp phase's plan and what it measured.
#[derive(Debug, Default)]
pub struct Grasps {
    /// Every trial's group, in item order; empty until the selections are known.
    pub groups: Vec<Group>,
    /// Whether [`Grasps::groups`] has been built (it may be empty).
    pub built: bool,
    pub tallies: BTreeMap<Group, Tally>,
    pub absorbed: usize,
    pub failed: u64,
}

/// The preshape p̄ + V̂ μₐ of a component's mean eigengrasp coordinates; `None` without the
/// finger model.
fn cluster_preshape(c: &WireComponent, data: &GraspDataset) -> Option<Vec<f64>> {
    if c.finger_mean.is_empty() {
        None
    } else {
        canonical_job::preshape(data, &c.finger_mean)
    }
}

/// The reach target of a component: its mean position and orientation axes, and its preshape.
pub fn cluster_target(c: &WireComponent, data: &GraspDataset) -> ReachTarget {
    ReachTarget::Cluster {
        position: c.position_mean,
        axes: c.axes.clone(),
        preshape: cluster_preshape(c, data),
    }
}

/// The seed of trial `t` on data set `i`: shared by every condition.
fn trial_seed(seed: u64, object: usize, t: u64) -> u64 {
    mix(mix(seed, 1_000 + object as u64), t)
}

/// Every distinct mixture the selections chose on one object, in rule order.
pub fn distinct(chosen: &[Option<Chosen>]) -> Vec<&Chosen> {
    let mut out: Vec<&Chosen> = Vec::new();
    for c in chosen.iter().flatten() {
        if !out.iter().any(|o| MixtureKey::of(o) == MixtureKey::of(c)) {
            out.push(c);
        }
    }
    out
}

impl Grasps {
    /// Builds the plan from the selections (per data set) and returns the trials in item order.
    pub fn build(
        &mut self,
        table: &CanonicalTable,
        sets: &[DataSet],
        seed: u64,
        selections: &[Vec<Option<Chosen>>],
        datasets: &[Option<GraspDataset>],
    ) -> Vec<ReachGraspSpec> {
        let mut specs = Vec::new();
        self.groups.clear();
        for (i, chosen) in selections.iter().enumerate() {
            let (Some(data), object) = (&datasets[i], sets[i].object) else {
                continue;
            };
            for c in distinct(chosen) {
                for (j, component) in c.components.iter().enumerate() {
                    for t in 0..u64::from(table.grasp_trials) {
                        self.groups.push(Group::Cluster {
                            object: i,
                            mixture: MixtureKey::of(c),
                            component: j,
                        });
                        specs.push(ReachGraspSpec {
                            object,
                            target: cluster_target(component, data),
                            seed: trial_seed(seed, i, t),
                        });
                    }
                }
            }
            for t in 0..u64::from(table.random_trials) {
                self.groups.push(Group::Random { object: i });
                specs.push(ReachGraspSpec {
                    object,
                    target: ReachTarget::Random,
                    seed: trial_seed(seed, i, t),
                });
            }
        }
        self.built = true;
        specs
    }

    /// Absorbs the next grasp outcome in item order (`None`: a failed trial).
    pub fn absorb(&mut self, outcome: Option<&ReachGraspOutcome>) {
        let Some(group) = self.groups.get(self.absorbed).copied() else {
            self.failed += 1;
            return;
        };
        self.absorbed += 1;
        match outcome {
            Some(o) => {
                let t = self.tallies.entry(group).or_default();
                t.trials += 1;
                t.successes += u64::from(o.success);
            }
            None => self.failed += 1,
        }
    }

    pub fn tally(&self, group: &Group) -> Tally {
        self.tallies.get(group).copied().unwrap_or_default()
    }

    /// A mixture's tally over all its clusters.
    pub fn mixture_tally(&self, object: usize, key: MixtureKey) -> Tally {
        let mut sum = Tally::default();
        for (g, t) in &self.tallies {
            if matches!(g, Group::Cluster { object: o, mixture, .. } if *o == object && *mixture == key)
            {
                sum.add(*t);
            }
        }
        sum
    }

    pub fn random_tally(&self, object: usize) -> Tally {
        self.tally(&Group::Random { object })
    }
}

/// A `canonical-grasps` query: the object's pose in the world, and optionally the hand's
/// current orientation (default: the identity, palm down), which picks each girdle's nearest
/// orientation.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspQuery {
    pub object: String,
    pub position: [f64; 3],
    /// Unit quaternion (i, j, k, w).
    pub orientation: [f64; 4],
    #[serde(default)]
    pub hand_orientation: Option<[f64; 4]>,
}

#[derive(Debug, Serialize)]
pub struct HandTarget {
    pub cluster: usize,
    pub girdle: bool,
    pub weight: f64,
    /// Reach-and-grasp trials of this cluster so far, and how many held.
    pub trials: u64,
    pub successes: u64,
    pub success_rate: Option<f64>,
    /// World frame: the palm's position (m) and orientation (i, j, k, w).
    pub position: [f64; 3],
    pub orientation: [f64; 4],
    /// Joint angles of the preshape (jpl3 joint order).
    pub preshape: Option<Vec<f64>>,
}

pub const EXAMPLE: &str =
    r#"{"object": "hammer", "position": [0.5, 0.0, 0.8], "orientation": [0, 0, 0, 1]}"#;

fn unit(q: &[f64; 4], what: &str) -> Result<UnitQuaternion<f64>, ErrorReply> {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !n.is_finite() || (n - 1.0).abs() > 1e-6 {
        return Err(ErrorReply::bad_request(format!(
            "{what} must be a unit quaternion [i, j, k, w]; its norm is {n}"
        )));
    }
    Ok(UnitQuaternion::from_quaternion(Quaternion::new(
        q[3], q[0], q[1], q[2],
    )))
}

/// Answers `canonical-grasps`: the paper's selected mixture's clusters as hand targets for the
/// object at the queried pose, best measured success first, then by weight.
pub fn answer(
    sets: &[DataSet],
    names: &[String],
    selections: &[Vec<Option<Chosen>>],
    datasets: &[Option<GraspDataset>],
    grasps: &Grasps,
    query: &[u8],
) -> Result<serde_json::Value, ErrorReply> {
    let q: GraspQuery = crate::experiments::policy_query("policy", query, EXAMPLE)?;
    // A data set by its name, or an object by its name: that object's first data set.
    let i = names
        .iter()
        .position(|n| *n == q.object)
        .or_else(|| sets.iter().position(|s| s.object.name() == q.object))
        .ok_or_else(|| {
            ErrorReply::not_found(format!(
                "unknown object '{}'; this experiment has: {}",
                excerpt(&q.object),
                names.join(", ")
            ))
        })?;
    if q.position.iter().any(|v| !v.is_finite()) {
        return Err(ErrorReply::bad_request(
            "position must be three finite numbers (m)",
        ));
    }
    let rotation = unit(&q.orientation, "orientation")?;
    let hand = match &q.hand_orientation {
        Some(h) => unit(h, "hand_orientation")?,
        None => UnitQuaternion::identity(),
    };
    let (Some(Some(chosen)), Some(data)) = (
        selections.get(i).map(|s| s.first().cloned().flatten()),
        datasets.get(i).and_then(|d| d.as_ref()),
    ) else {
        // Once every fit is in, a missing mixture is final (a failed demonstration, or no
        // candidate passed the filter): not a reason to retry.
        return Err(if selections.is_empty() {
            ErrorReply::new(
                "unavailable",
                format!("no mixture of the {} is selected yet", q.object),
            )
        } else {
            ErrorReply::not_found(format!(
                "no mixture was selected for the {}: see the experiment's report",
                q.object
            ))
        });
    };
    let pose = Isometry3::from_parts(Translation3::from(Vector3::from(q.position)), rotation);
    let hand_in_object = rotation.inverse() * hand;
    let key = MixtureKey::of(&chosen);
    let mut targets: Vec<HandTarget> = chosen
        .components
        .iter()
        .enumerate()
        .map(|(j, c)| {
            let rotation = canonical_job::target_orientation(&c.axes, &hand_in_object);
            let palm = canonical_job::palm_position(&Vector3::from(c.position_mean), &rotation);
            let in_object = Isometry3::from_parts(Translation3::from(palm), rotation);
            let world = pose * in_object;
            let t = grasps.tally(&Group::Cluster {
                object: i,
                mixture: key,
                component: j,
            });
            let p = world.translation.vector;
            let r = world.rotation.coords;
            HandTarget {
                cluster: j,
                girdle: c.girdle,
                weight: c.weight,
                trials: t.trials,
                successes: t.successes,
                success_rate: t.rate(),
                position: [p.x, p.y, p.z],
                orientation: [r.x, r.y, r.z, r.w],
                preshape: cluster_preshape(c, data),
            }
        })
        .collect();
    targets.sort_by(|a, b| {
        let rate = |t: &HandTarget| t.success_rate.unwrap_or(-1.0);
        rate(b)
            .total_cmp(&rate(a))
            .then(b.weight.total_cmp(&a.weight))
    });
    Ok(serde_json::json!({
        "object": sets[i].object.name(),
        "data_set": names[i],
        "selection": SELECTIONS[0].name,
        "clusters": chosen.clusters,
        "girdles": chosen.girdles,
        "targets": targets,
    }))
}
