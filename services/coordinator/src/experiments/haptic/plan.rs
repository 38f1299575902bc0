//! Planning: every phase's item specs, and which items to queue next.

use prehend_protocol::grasp::{ContactSubset, GraspSpec, GraspUntilSpec, ObjectFamily};
use prehend_protocol::kinds::haptic::{
    Chooser, HapticEpisodeSpec, HapticParams, PolicyRef, STOP_GRID,
};
use prehend_protocol::trial::TrialSpec;
use prehend_protocol::work::ModelRef;

use super::{
    Arm, Effects, Haptic, POLICY_MODEL, Plan, Planned, SALT_EXPLORE, SALT_MODELS, SALT_TEST, fam,
    family_of, mix,
};

impl Haptic {
    /// Models-phase item `i`: grasp `i mod g` of the `g` grasps (families, controllers,
    /// objects), run to convergence for `i < g`, else stopped by threshold `STOP_GRID[i / g − 1]`.
    pub(super) fn model_item(&self, i: u64) -> TrialSpec {
        let n = u64::from(self.params.model_trials);
        let g = self.params.model_grasps();
        let (stop, m) = (i / g, i % g);
        let family = ObjectFamily::SEED000[(m / (4 * n)) as usize % 3];
        let c = ContactSubset::ALL[((m / n) % 4) as usize];
        let grasp = self.grasp(mix(self.seed ^ SALT_MODELS, m), family, c);
        match stop.checked_sub(1).and_then(|k| STOP_GRID.get(k as usize)) {
            None => TrialSpec::Grasp(grasp),
            Some(&tau) => TrialSpec::GraspUntil(GraspUntilSpec {
                grasp,
                stop_epsilon: tau,
            }),
        }
    }

    pub(super) fn run_seed(&self, run: u32) -> u64 {
        mix(self.seed, 1_000_000 + u64::from(run))
    }

    /// Episodes between two stored versions of a run's table.
    pub fn snapshot_stride(&self) -> u32 {
        self.params.in_flight.div_ceil(2).max(1)
    }

    /// The version of its run's table that learning episode `t` explores with: the table after
    /// exactly this many of the run's episodes, `t + 1 − in_flight` rounded down to a multiple
    /// of the stride (0 for the first episodes). So an episode misses between `in_flight − 1`
    /// and `in_flight + stride − 2` of the run's latest episodes, whatever the commit timing.
    pub fn table_version(&self, t: u32) -> u32 {
        let s = self.snapshot_stride();
        (t + 1).saturating_sub(self.params.in_flight) / s * s
    }

    /// Whether the run's table at `version` is stored: every stride, and the final table.
    pub fn is_stored_version(&self, version: u32) -> bool {
        version.is_multiple_of(self.snapshot_stride()) || version == self.params.learning_trials
    }

    /// Episodes between two whole stored tables; the versions between are stored as deltas.
    fn checkpoint_interval(&self) -> u32 {
        self.snapshot_stride() * DELTAS_PER_CHECKPOINT
    }

    /// Whether the run's table at `version` is stored whole (else as a delta against the
    /// stored version before it).
    pub fn is_checkpoint(&self, version: u32) -> bool {
        version.is_multiple_of(self.checkpoint_interval()) || version == self.params.learning_trials
    }

    /// The run's table at a stored `version`: the checkpoint at or below it and the deltas
    /// after it, in order.
    pub(super) fn policy_ref(&self, run: u32, version: u32) -> PolicyRef {
        let (checkpoint, deltas) = if self.is_checkpoint(version) {
            (version, Vec::new())
        } else {
            let c = version / self.checkpoint_interval() * self.checkpoint_interval();
            let s = self.snapshot_stride();
            let deltas = (1..=(version - c) / s)
                .map(|k| ModelRef {
                    name: delta_model(run),
                    version: u64::from(c + k * s),
                })
                .collect();
            (c, deltas)
        };
        PolicyRef {
            base: ModelRef {
                name: POLICY_MODEL.into(),
                version: 0,
            },
            table: ModelRef {
                name: table_model(run),
                version: u64::from(checkpoint),
            },
            deltas,
        }
    }

    pub(super) fn learning_item(&self, run: u32, index: u32) -> TrialSpec {
        let rs = self.run_seed(run);
        let t = u64::from(index);
        let family = family_of(mix(rs, t ^ 0x5a5a));
        let policy = self.policy_ref(run, self.table_version(index));
        TrialSpec::Haptic(HapticEpisodeSpec {
            run,
            index,
            grasp: self.grasp(mix(rs, t), family, ContactSubset::T12),
            chooser: Chooser::Explore {
                seed: mix(rs ^ SALT_EXPLORE, t),
            },
            policy,
            switch_mid_run: self.params.switch_mid_run,
        })
    }

    pub(super) fn test_item(&self, k: u64) -> TrialSpec {
        let n = u64::from(self.params.test_trials);
        let j = k % n;
        let family = family_of(j);
        let seed = mix(self.seed ^ SALT_TEST, j);
        let physical = |mut g: GraspSpec| {
            g.physical_test = true;
            g
        };
        match self
            .test_arms
            .get(k as usize)
            .copied()
            .unwrap_or(Arm::Oracle)
        {
            // The lift/shake test of learned episodes is a second stage (`shake_item`).
            Arm::Learned(run) => TrialSpec::Haptic(HapticEpisodeSpec {
                run,
                index: j as u32,
                grasp: self.grasp(seed, family, ContactSubset::T12),
                chooser: Chooser::Greedy,
                policy: self.policy_ref(run, self.params.learning_trials),
                switch_mid_run: self.params.switch_mid_run,
            }),
            Arm::Fixed(c) => TrialSpec::Grasp(physical(self.grasp(seed, family, c))),
            Arm::Threshold => {
                let f = fam(family);
                let c = self.oracle.get(&f).copied().unwrap_or(ContactSubset::T12);
                TrialSpec::GraspUntil(GraspUntilSpec {
                    grasp: physical(self.grasp(seed, family, c)),
                    stop_epsilon: self.thresholds.get(&f).map_or(0.0, |t| t.tau),
                })
            }
            // Never planned: these arms reuse the fixed-controller trials (see `absorb_test`).
            Arm::Native | Arm::Oracle => {
                TrialSpec::Grasp(physical(self.grasp(seed, family, ContactSubset::T12)))
            }
        }
    }

    /// The second test stage: group `g`'s episode again (the spec of its first run), with the
    /// lift/shake test of its final grasp.
    pub(super) fn shake_item(&self, g: usize) -> TrialSpec {
        let Some((j, runs)) = self.shake_groups.as_ref().and_then(|v| v.get(g)) else {
            return TrialSpec::Null;
        };
        let run = runs.first().copied().unwrap_or(0);
        let k = u64::from(run) * u64::from(self.params.test_trials) + u64::from(*j);
        let spec = self.test_item(k);
        match spec.view::<HapticEpisodeSpec>() {
            Some(h) => {
                let mut h = h.clone();
                h.grasp.physical_test = true;
                h.into()
            }
            None => spec,
        }
    }

    pub(super) fn shake_total(&self) -> u64 {
        self.shake_groups.as_ref().map_or(0, |g| g.len() as u64)
    }

    pub(super) fn plan_next(
        &mut self,
        outstanding: u64,
        out: &mut Effects,
    ) -> Result<Plan, String> {
        self.advance_phase(out);
        let items: Vec<Planned> = match self.phase {
            0 if self.planned[0] == 0 => (0..self.phase_total(0))
                .map(|i| Planned {
                    phase: 0,
                    spec: self.model_item(i),
                })
                .collect(),
            1 => {
                let mut items = Vec::new();
                let total = self.params.learning_trials;
                // Round-robin over runs, one episode at a time, each as soon as the table
                // version it explores with has been absorbed.
                loop {
                    let mut any = false;
                    for r in 0..self.runs.len() {
                        let run = &self.runs[r];
                        if run.planned < total && self.table_version(run.planned) <= run.committed {
                            let index = run.planned;
                            items.push(Planned {
                                phase: 1,
                                spec: self.learning_item(r as u32, index),
                            });
                            self.runs[r].planned += 1;
                            any = true;
                        }
                    }
                    if !any {
                        break;
                    }
                }
                self.planned[1] += items.len() as u64;
                return Ok(if !items.is_empty() {
                    Plan::Items(items)
                } else {
                    Plan::Wait
                });
            }
            2 if self.planned[2] == 0 => (0..self.phase_total(2))
                .map(|k| Planned {
                    phase: 2,
                    spec: self.test_item(k),
                })
                .collect(),
            2 if self.shake_total() > 0 && self.planned[2] == self.phase_total(2) => (0..self
                .shake_total())
                .map(|g| Planned {
                    phase: 2,
                    spec: self.shake_item(g as usize),
                })
                .collect(),
            3 if outstanding == 0 => return Ok(Plan::Done),
            _ => return Ok(Plan::Wait),
        };
        self.planned[self.phase as usize] += items.len() as u64;
        Ok(Plan::Items(items))
    }
}

pub(super) fn test_arms(p: &HapticParams) -> Vec<Arm> {
    let n = p.test_trials as usize;
    let mut arms = Vec::new();
    let mut push = |a: Arm| arms.extend(std::iter::repeat_n(a, n));
    for r in 0..p.runs {
        push(Arm::Learned(r));
    }
    for c in ContactSubset::ALL {
        push(Arm::Fixed(c));
    }
    push(Arm::Threshold);
    arms
}

/// The random native controller of the test object with this seed.
pub(super) fn native_controller(object_seed: u64) -> ContactSubset {
    ContactSubset::ALL[(mix(object_seed, 77) % 4) as usize]
}

/// Stored deltas between two whole stored tables of a run.
const DELTAS_PER_CHECKPOINT: u32 = 32;

/// The name of run `r`'s whole stored tables.
pub fn table_model(run: u32) -> String {
    format!("q-run{run}")
}

/// The name of run `r`'s table deltas (version v: from the stored version before v to v).
pub fn delta_model(run: u32) -> String {
    format!("q-run{run}-delta")
}
