//! Absorbing: the models phase's library and oracle, each run's Q-table, the test arms and
//! the lift/shake groups. Called in item order.

use prehend_learn::dynamic_model::split_trace;
use prehend_learn::membership::Pattern;
use prehend_learn::qlearning::{HapticState, QTable, Transition};
use prehend_learn::supervisor::{Action, ActionMask};
use prehend_protocol::grasp::{
    ContactSubset, GraspOutcome, GraspSpec, GraspUntilSpec, ObjectFamily,
};
use prehend_protocol::kinds::haptic::{
    HapticEpisodeOutcome, HapticEpisodeSpec, PortraitTrace, STOP_GRID, WireState, WireTransition,
};
use prehend_protocol::public::CurvePoint;
use prehend_protocol::trial::{TrialOutcome, TrialSpec};

use super::plan::{delta_model, native_controller, table_model};
use super::summary::stats;
use super::{
    Arm, CURVE_WINDOW, Committed, Effects, Haptic, POLICY_MODEL, PORTRAIT_TRACES, SALT_TEST,
    SegmentKey, TrialResult, fam, mix, q_config, threshold,
};
use crate::experiments::{Snapshot, outcome_view, view};

impl Haptic {
    /// Freezes the library, picks the oracle's controllers and stores the policy and every
    /// run's empty table (end of the models phase).
    fn finish_models(&mut self, out: &mut Effects) {
        for family in ObjectFamily::SEED000 {
            let mut best: Option<(f64, f64, ContactSubset)> = None;
            for c in ContactSubset::ALL {
                let Some(v) = self.model_results.get(&(fam(family), c)) else {
                    continue;
                };
                let s = stats(v);
                let better = match best {
                    None => true,
                    Some((m, p, _)) => s.mean > m || (s.mean == m && s.median_probes < p),
                };
                if better {
                    best = Some((s.mean, s.median_probes, c));
                }
            }
            if let Some((_, _, c)) = best {
                let f = fam(family);
                self.oracle.insert(f, c);
                let converged = self
                    .model_results
                    .get(&(f, c))
                    .map_or(&[][..], Vec::as_slice);
                let candidates: Vec<(f64, &[TrialResult])> = STOP_GRID
                    .iter()
                    .enumerate()
                    .map(|(k, tau)| {
                        let v = self.stop_results.get(&(f, c, k as u8));
                        (*tau, v.map_or(&[][..], Vec::as_slice))
                    })
                    .collect();
                let chosen = threshold::choose(converged, &candidates, self.params.gamma_probe);
                self.thresholds.insert(f, chosen);
            }
        }
        self.phase = 1;
        if let Some(mut base) = self.policy_of(0) {
            base.table = QTable::new(q_config(&self.params)).unwrap_or(base.table);
            out.snapshots.push(Snapshot {
                name: POLICY_MODEL.into(),
                version: 0,
                bytes: prehend_protocol::codec::to_postcard(&base),
            });
        }
        for r in 0..self.runs.len() {
            self.snapshot_table(r, out);
        }
    }

    /// Stores run `r`'s table at its current version: whole at checkpoints, else as the delta
    /// against its previous stored version.
    fn snapshot_table(&mut self, r: usize, out: &mut Effects) {
        let version = self.runs[r].committed;
        let whole = self.is_checkpoint(version);
        let run = &mut self.runs[r];
        let (name, bytes) = if whole {
            (
                table_model(r as u32),
                prehend_protocol::codec::to_postcard(&run.table),
            )
        } else {
            (
                delta_model(r as u32),
                prehend_protocol::codec::to_postcard(&run.table.delta_of(&run.touched)),
            )
        };
        out.snapshots.push(Snapshot {
            name,
            version: u64::from(version),
            bytes,
        });
        run.touched.clear();
    }

    pub(super) fn advance_phase(&mut self, out: &mut Effects) {
        while self.phase < 3 {
            let done = match self.phase {
                2 => {
                    self.shake_groups.is_some()
                        && self.committed[2] >= self.phase_total(2) + self.shake_total()
                }
                p => self.committed[p as usize] >= self.phase_total(p),
            };
            if !done {
                break;
            }
            if self.phase == 0 {
                self.finish_models(out);
            } else {
                self.phase += 1;
            }
        }
    }

    fn absorb_model(&mut self, spec: &TrialSpec, result: &Result<TrialOutcome, String>) {
        if let Some((u, result)) = view::<GraspUntilSpec>(spec, result) {
            self.absorb_stop_trial(u, result);
            return;
        }
        let Some((g, Ok(o))) = view::<GraspSpec>(spec, result) else {
            self.failed[0] += 1;
            return;
        };
        let family = g.object.family;
        let c = g.controllers.first().copied().unwrap_or(ContactSubset::T12);
        self.model_results
            .entry((fam(family), c))
            .or_default()
            .push(TrialResult::of_grasp(g, o));
        let Ok(runs) = split_trace(&o.trace, &g.controllers, o.mu0) else {
            return;
        };
        for run in &runs {
            if let Err(e) = self.library.absorb(run) {
                tracing::debug!("model fit skipped: {e}");
            }
            let kept = self
                .portraits
                .iter()
                .filter(|p| p.family == family && p.controller == run.controller)
                .count();
            if kept < PORTRAIT_TRACES {
                self.portraits.push(PortraitTrace {
                    family,
                    controller: run.controller,
                    mu0: run.mu0,
                    points: run.observations.iter().map(|o| [o.x, o.y]).collect(),
                });
            }
        }
    }

    /// A models-phase grasp stopped by a threshold of the grid: the threshold choice's data
    /// (never the model library's: its trace is cut short).
    fn absorb_stop_trial(&mut self, u: &GraspUntilSpec, result: Result<&GraspOutcome, &str>) {
        let Ok(o) = result else {
            self.failed[0] += 1;
            return;
        };
        let Some(k) = STOP_GRID.iter().position(|t| *t == u.stop_epsilon) else {
            return;
        };
        let g = &u.grasp;
        let c = g.controllers.first().copied().unwrap_or(ContactSubset::T12);
        self.stop_results
            .entry((fam(g.object.family), c, k as u8))
            .or_default()
            .push(TrialResult::of_grasp(g, o));
    }

    fn absorb_learning(
        &mut self,
        spec: &TrialSpec,
        result: &Result<TrialOutcome, String>,
        out: &mut Effects,
    ) {
        let Some((h, result)) = view::<HapticEpisodeSpec>(spec, result) else {
            self.failed[1] += 1;
            return;
        };
        let r = h.run as usize;
        let Some(run) = self.runs.get_mut(r) else {
            self.failed[1] += 1;
            return;
        };
        run.committed += 1;
        let version = run.committed;
        self.learn_episode(r, h, result, out);
        if self.is_stored_version(version) {
            self.snapshot_table(r, out);
        }
    }

    /// Absorbs one learning episode of run `r` into its table and curve.
    fn learn_episode(
        &mut self,
        r: usize,
        h: &HapticEpisodeSpec,
        result: Result<&HapticEpisodeOutcome, &str>,
        out: &mut Effects,
    ) {
        let run = &mut self.runs[r];
        let Ok(o) = result else {
            run.failed += 1;
            self.failed[1] += 1;
            return;
        };
        let transitions: Option<Vec<Transition>> = o.transitions.iter().map(from_wire).collect();
        match transitions {
            Some(ts) => match run.table.absorb_episode(&ts) {
                Ok(()) => run.touched.extend(ts.into_iter().map(|t| t.state)),
                Err(e) => tracing::warn!(run = h.run, "episode not absorbed: {e}"),
            },
            None => tracing::warn!(run = h.run, "episode with an undecodable transition"),
        }
        self.episodes += 1;
        let family = h.grasp.object.family;
        run.curve.push((family, o.score, o.probes));
        let x = run.curve.len() as f64;
        let ma = |f: Option<ObjectFamily>| -> f64 {
            let v: Vec<f64> = run
                .curve
                .iter()
                .filter(|(fam, _, _)| f.is_none_or(|f| *fam == f))
                .rev()
                .take(CURVE_WINDOW)
                .map(|(_, s, _)| *s)
                .collect();
            v.iter().sum::<f64>() / v.len().max(1) as f64
        };
        out.points.push(CurvePoint {
            series: "score".into(),
            x,
            y: ma(None),
        });
        out.points.push(CurvePoint {
            series: format!("score/{}", family.as_str()),
            x,
            y: ma(Some(family)),
        });
    }

    pub(super) fn absorb_test(
        &mut self,
        item_in_phase: u64,
        result: &Result<TrialOutcome, String>,
        spec: &TrialSpec,
    ) {
        let Some(&arm) = self.test_arms.get(item_in_phase as usize) else {
            return;
        };
        let episode = view::<HapticEpisodeSpec>(spec, result);
        let r = if let Some((g, Ok(o))) = view::<GraspSpec>(spec, result) {
            TrialResult::of_grasp(g, o)
        } else if let Some((u, Ok(o))) = view::<GraspUntilSpec>(spec, result) {
            TrialResult::of_grasp(&u.grasp, o)
        } else if let Some((h, Ok(o))) = episode {
            // The object comes from the spec the coordinator planned, never from the report.
            TrialResult {
                family: h.grasp.object.family,
                score: o.score,
                probes: o.probes,
                shake: o.shake.map(|s| s.success),
            }
        } else {
            self.failed[2] += 1;
            return;
        };
        if let (Arm::Learned(run), Some((h, Ok(o)))) = (arm, episode) {
            let j = h.index;
            let v = self.test.entry(arm).or_default();
            self.learned_index.insert((run, j), v.len());
            v.push(r);
            let seq: Vec<SegmentKey> = o
                .segments
                .iter()
                .map(|s| (s.controller, s.probes))
                .collect();
            self.sequences.entry((j, seq)).or_default().push(run);
            return;
        }
        self.test.entry(arm).or_default().push(r);
        // The random native controller and the oracle run the very same spec as the fixed
        // controller they pick on the same object (deterministic simulation), so their trials
        // are these fixed-controller trials, not re-run.
        if let Arm::Fixed(c) = arm {
            let n = u64::from(self.params.test_trials);
            let j = item_in_phase % n;
            if c == native_controller(mix(self.seed ^ SALT_TEST, j)) {
                self.test.entry(Arm::Native).or_default().push(r);
            }
            if self.oracle.get(&fam(r.family)).copied() == Some(c) {
                self.test.entry(Arm::Oracle).or_default().push(r);
            }
        }
    }

    /// A second-stage lift/shake result: it holds for every run of its group.
    fn absorb_shake(&mut self, g: u64, result: &Result<TrialOutcome, String>) {
        let Some((j, runs)) = self
            .shake_groups
            .as_ref()
            .and_then(|v| v.get(g as usize))
            .cloned()
        else {
            return;
        };
        let Ok(o) = outcome_view::<HapticEpisodeOutcome>(result) else {
            self.failed[2] += 1;
            return;
        };
        let shake = o.shake.map(|s| s.success);
        for run in runs {
            if let Some(&i) = self.learned_index.get(&(run, j))
                && let Some(r) = self
                    .test
                    .get_mut(&Arm::Learned(run))
                    .and_then(|v| v.get_mut(i))
            {
                r.shake = shake;
            }
        }
    }

    /// Groups the learned test episodes once the first test stage is committed.
    fn build_shake_groups(&mut self) {
        if self.shake_groups.is_none()
            && self.phase == 2
            && self.committed[2] >= self.phase_total(2)
        {
            self.shake_groups = Some(
                self.sequences
                    .iter()
                    .map(|((j, _), runs)| (*j, runs.clone()))
                    .collect(),
            );
        }
    }

    pub(super) fn absorb_one(&mut self, c: &Committed, out: &mut Effects) {
        self.absorbed += 1;
        let ph = c.phase.min(2) as usize;
        match ph {
            0 => self.absorb_model(c.spec, c.result),
            1 => self.absorb_learning(c.spec, c.result, out),
            _ => {
                let k = self.committed_test_index(c);
                if k < self.phase_total(2) {
                    self.absorb_test(k, c.result, c.spec);
                } else {
                    self.absorb_shake(k - self.phase_total(2), c.result);
                }
            }
        }
        self.committed[ph] += 1;
        self.build_shake_groups();
        self.advance_phase(out);
    }

    /// Position of a committed test item within the test phase's planning order.
    fn committed_test_index(&self, c: &Committed) -> u64 {
        c.item.saturating_sub(self.test_base())
    }

    /// Item number of the first test item: every model and learning item precedes it.
    pub(super) fn test_base(&self) -> u64 {
        self.phase_total(0) + self.phase_total(1)
    }
}

fn state_from_wire(s: &WireState) -> HapticState {
    HapticState {
        controller: s.controller,
        pattern: Pattern(s.pattern.clone()),
        band: s.band,
    }
}

/// A reported transition in the learn crate's form; `None` for an unknown action index.
pub fn from_wire(t: &WireTransition) -> Option<Transition> {
    Some(Transition {
        state: state_from_wire(&t.state),
        action: Action::from_index(t.action as usize)?,
        reward: t.reward,
        probes: t.probes,
        next: t.next.as_ref().map(state_from_wire),
        next_allowed: ActionMask(t.next_allowed & ActionMask::ALL.0),
    })
}
