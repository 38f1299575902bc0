//! The haptic experiment's policy-driven episode (seed 000 Sec. 5), as a worker runs it.
//!
//! 1. Decode the policy snapshot (model library, Q-table, supervisor) from the spec.
//! 2. First decision in the start state (no controller): the supervisor forbids `Terminate`, so
//!    a controller is chosen — greedily, or by Boltzmann exploration from the spec's seed.
//! 3. Run that controller ([`crate::grasp::run_observed`]); after every probe (not the
//!    segment's first point, whose ε̇ = 0 is a convention, as in the model fit) feed (ε, ε̇) to a
//!    [`MembershipTracker`] of the controller's model set. When the pattern changes (or, when
//!    the policy's states carry it, the band of ε: `HapticPolicy::state_bands`), decide again:
//!    the same controller continues; another controller or `Terminate` stops this one.
//! 4. When a controller converges (or reaches a stationary point), decide again in its final
//!    state. Re-running the converged controller is removed from the choices (it would only
//!    spend probes at the same equilibrium) — the one rule this runner adds to the supervisor's.
//! 5. A new controller resumes from the previous segment's joint angles (`start_joints`) on the
//!    same object (its drawn geometry and pose are passed on explicitly).
//!    At every decision where `Terminate` is allowed but not taken, the score of stopping
//!    there (μ₀ of the running subset's sensed contacts) is reported as a terminal transition
//!    too (see `prehend_learn::kinds::haptic`); every transition carries the probes it spent.
//! 6. `Terminate`, or the 50-probe budget, ends the episode: the reward is `score(μ₀)` of the
//!    final contacts; the final grasp takes the lift/shake test when the spec asks for it.
//!
//! Every random choice comes from the spec (object seed, explorer seed), so the outcome is a
//! pure function of the spec.
//!
//! (Written by the learning engineer against `run_observed`; restored by the sim owner after a
//! concurrent edit removed it.)

use nalgebra::Vector3;
use prehend_learn::kinds::haptic::{EpisodeRecorder, HapticPolicy};
use prehend_learn::membership::MembershipTracker;
use prehend_learn::qlearning::{Explorer, HapticState, Transition, eps_band};
use prehend_learn::quality;
use prehend_learn::supervisor::{Action, ActionMask, Context, finger_bits};
use prehend_protocol::codec;
use prehend_protocol::grasp::{ContactSubset, GraspContact, ObjectSpec, TracePoint};
use prehend_protocol::kinds::haptic::{
    Chooser, HapticEpisodeOutcome, HapticEpisodeSpec, Segment, WireState, WireTransition,
};

use crate::grasp::{Flow, GraspRun, run_observed};
use crate::{Models, TrialError};

/// Takes decisions and records them.
struct Decider<'a> {
    policy: &'a HapticPolicy,
    explorer: Option<Explorer>,
    recorder: EpisodeRecorder,
}

impl Decider<'_> {
    /// Decide in `state` after `probes` probes; `stop_score` gives what terminating now would
    /// score (evaluated only when `Terminate` is allowed but another action is chosen, and
    /// reported as that action's outcome).
    fn decide(
        &mut self,
        state: HapticState,
        allowed: ActionMask,
        probes: u32,
        stop_score: impl FnOnce() -> f64,
    ) -> Action {
        let allowed = if allowed.is_empty() {
            ActionMask::only(Action::Terminate)
        } else {
            allowed
        };
        let chosen = match &mut self.explorer {
            Some(e) => e.choose(&self.policy.table, &state, allowed),
            None => self.policy.table.greedy(&state, allowed),
        }
        .unwrap_or(Action::Terminate);
        let stop = (allowed.contains(Action::Terminate) && chosen != Action::Terminate)
            .then(|| (state.clone(), stop_score()));
        self.recorder.decide(state, allowed, chosen, probes);
        // After the transition that led here, so the list stays in time order.
        if let Some((state, score)) = stop {
            self.recorder.stop_value(state, score);
        }
        chosen
    }
}

fn wire_state(s: &HapticState) -> WireState {
    WireState {
        controller: s.controller,
        pattern: s.pattern.0.clone(),
        band: s.band,
    }
}

/// A learn-crate transition in its wire form.
pub fn to_wire(t: &Transition) -> WireTransition {
    WireTransition {
        state: wire_state(&t.state),
        action: t.action.index() as u8,
        reward: t.reward,
        probes: t.probes,
        next: t.next.as_ref().map(wire_state),
        next_allowed: t.next_allowed.0,
    }
}

/// The policy an episode names: its base snapshot with the run's table at the named version.
pub fn resolve(spec: &HapticEpisodeSpec, models: &dyn Models) -> Result<HapticPolicy, TrialError> {
    let fetch = |r: &prehend_protocol::work::ModelRef| {
        models.get(r).ok_or_else(|| {
            TrialError::InvalidSpec(format!(
                "haptic: model '{}' version {} is not available",
                r.name, r.version
            ))
        })
    };
    let mut policy: HapticPolicy = codec::from_postcard(fetch(&spec.policy.base)?)
        .map_err(|e| TrialError::InvalidSpec(format!("haptic: policy snapshot: {e}")))?;
    policy.table = codec::from_postcard(fetch(&spec.policy.table)?)
        .map_err(|e| TrialError::InvalidSpec(format!("haptic: Q-table snapshot: {e}")))?;
    for d in &spec.policy.deltas {
        let delta: prehend_learn::qlearning::QTableDelta = codec::from_postcard(fetch(d)?)
            .map_err(|e| TrialError::InvalidSpec(format!("haptic: Q-table delta: {e}")))?;
        policy
            .table
            .apply(&delta)
            .map_err(|e| TrialError::InvalidSpec(format!("haptic: Q-table delta: {e}")))?;
    }
    Ok(policy)
}

/// Runs one episode of `policy` to its end on the calling thread.
pub fn run(
    spec: &HapticEpisodeSpec,
    policy: &HapticPolicy,
) -> Result<HapticEpisodeOutcome, TrialError> {
    run_from(spec, policy, None).map(|(o, _)| o)
}

/// An episode of the policy its spec names (fetched from `models`), with the first controller
/// forced when `first` is given: the episode and the final contacts of its last controller.
/// Vision's policy grasps (blind, or primed by the grasp type) run through this.
pub fn run_primed(
    spec: &HapticEpisodeSpec,
    models: &dyn Models,
    first: Option<ContactSubset>,
) -> Result<(HapticEpisodeOutcome, Vec<GraspContact>), TrialError> {
    let policy = resolve(spec, models)?;
    run_from(spec, &policy, first)
}

/// [`run`], with the first controller forced when `first` is given (recorded as the start
/// state's decision), and the final contacts of the last controller's subset.
fn run_from(
    spec: &HapticEpisodeSpec,
    policy: &HapticPolicy,
    first: Option<ContactSubset>,
) -> Result<(HapticEpisodeOutcome, Vec<GraspContact>), TrialError> {
    if spec.grasp.start_joints.is_some() {
        return Err(TrialError::InvalidSpec(
            "haptic: the episode starts from the open preshape (start_joints must be None)".into(),
        ));
    }
    let budget = spec.grasp.max_probes;
    if budget == 0 || budget > crate::grasp::MAX_PROBE_BUDGET {
        return Err(TrialError::InvalidSpec(
            "haptic: max_probes must be 1..=1000".into(),
        ));
    }
    let mut decider = Decider {
        policy,
        explorer: match spec.chooser {
            Chooser::Explore { seed } => Some(Explorer::new(seed)),
            Chooser::Greedy => None,
        },
        recorder: EpisodeRecorder::new(),
    };
    let supervisor = &policy.supervisor;
    let start_ctx = Context {
        controller: None,
        touching: 0,
        available: 0b111,
        probes_used: 0,
        probe_budget: budget,
        converged: false,
    };
    let mut action = match first {
        Some(c) => {
            let allowed = supervisor.allowed(&start_ctx);
            decider
                .recorder
                .decide(HapticState::start(), allowed, Action::run(c), 0);
            Action::run(c)
        }
        None => decider.decide(
            HapticState::start(),
            supervisor.allowed(&start_ctx),
            0,
            || -1.0,
        ),
    };

    let mut object: ObjectSpec = spec.grasp.object.clone();
    let mut joints: Option<Vec<f64>> = None;
    let mut segments: Vec<Segment> = Vec::new();
    let mut trace: Vec<TracePoint> = Vec::new();
    let mut probes = 0u32;
    let mut timed_out = false;
    let mut last: Option<(ContactSubset, GraspRun)> = None;

    while let Some(c) = action.controller() {
        if probes >= budget {
            timed_out = true;
            break;
        }
        let mut g = spec.grasp.clone();
        g.controllers = vec![c];
        g.start_joints = joints.clone();
        g.max_probes = budget - probes;
        g.physical_test = false;
        g.object = object.clone();
        let mut tracker = MembershipTracker::new(c);
        let mut switch: Option<Action> = None;
        let offset = probes;
        let mut first = true;
        let mut band = None;
        let run = run_observed(&g, &mut |v| {
            if std::mem::take(&mut first) {
                // A segment's first point has ε̇ = 0 by convention (no probe of this controller
                // yet): not an observation. Skipping it also means every segment spends at
                // least one probe before the next decision (no zero-probe switching loops).
                return Flow::Continue;
            }
            let pattern_changed = tracker
                .observe(&policy.library, v.point.epsilon, v.point.epsilon_dot)
                .is_some();
            let new_band = eps_band(v.point.epsilon, policy.state_bands);
            let band_changed = new_band != std::mem::replace(&mut band, new_band);
            let changed = pattern_changed || band_changed;
            if !changed || v.point.converged || !spec.switch_mid_run {
                // Converged points are decided on after the segment ends.
                return Flow::Continue;
            }
            let ctx = Context {
                controller: Some(c),
                touching: v.touching & finger_bits(c),
                available: 0b111,
                probes_used: offset + v.point.probe,
                probe_budget: budget,
                converged: false,
            };
            let state = HapticState {
                controller: Some(c),
                pattern: tracker.current.clone(),
                band,
            };
            let a = decider.decide(state, supervisor.allowed(&ctx), ctx.probes_used, || {
                quality::score(quality::mu0(&v.contacts, &Vector3::zeros()))
            });
            if a == Action::run(c) {
                Flow::Continue
            } else {
                switch = Some(a);
                Flow::Stop
            }
        })?;
        let o = &run.outcome;
        let index = segments.len() as u8;
        trace.extend(o.trace.iter().map(|p| TracePoint {
            controller: index,
            probe: p.probe + offset,
            ..*p
        }));
        probes += o.probes;
        segments.push(Segment {
            controller: c,
            probes: o.probes,
            converged: switch.is_none() && o.converged,
        });
        object = ObjectSpec {
            params: Some(o.object_params.clone()),
            pose: Some(o.object_pose),
            ..object
        };
        joints = Some(o.final_joints.clone());
        let touching = o
            .contacts
            .iter()
            .fold(0u8, |acc, k| acc | (1u8 << (k.finger & 7)));
        let timed = o.timed_out;
        let stop = quality::score(o.mu0.unwrap_or(f64::INFINITY));
        let final_band = o
            .trace
            .last()
            .and_then(|p| eps_band(p.epsilon, policy.state_bands));
        last = Some((c, run));
        if let Some(a) = switch {
            action = a;
            continue;
        }
        if timed || probes >= budget {
            timed_out = true;
            break;
        }
        // The controller converged: decide in its final state.
        let ctx = Context {
            controller: Some(c),
            touching,
            available: 0b111,
            probes_used: probes,
            probe_budget: budget,
            converged: true,
        };
        let mut allowed = supervisor.allowed(&ctx);
        allowed.remove(Action::run(c));
        let state = HapticState {
            controller: Some(c),
            pattern: tracker.current.clone(),
            band: final_band,
        };
        action = decider.decide(state, allowed, probes, || stop);
    }

    let Some((c, mut run)) = last else {
        return Err(TrialError::InvalidSpec(
            "haptic: the policy terminated before any controller ran".into(),
        ));
    };
    let o = &run.outcome;
    let mu0 = o.mu0;
    let score = quality::score(mu0.unwrap_or(f64::INFINITY));
    let shake = if spec.grasp.physical_test {
        let contacts: Vec<_> = c
            .fingers()
            .iter()
            .filter_map(|f| run.scene.sense_tip(*f))
            .collect();
        Some(crate::physical::lift_and_shake(
            &mut run.scene,
            &contacts,
            &run.object,
        )?)
    } else {
        None
    };
    let o = &run.outcome;
    let transitions = decider.recorder.finish(score, probes);
    let episode = HapticEpisodeOutcome {
        run: spec.run,
        index: spec.index,
        family: spec.grasp.object.family,
        object_params: o.object_params.clone(),
        object_pose: o.object_pose,
        segments,
        mu0,
        score,
        probes,
        timed_out,
        trace,
        transitions: transitions.iter().map(to_wire).collect(),
        shake,
    };
    Ok((episode, o.contacts.clone()))
}

impl crate::Simulate for prehend_protocol::kinds::haptic::HapticEpisodeSpec {
    fn simulate(&self, models: &dyn crate::Models) -> Result<Self::Outcome, crate::TrialError> {
        let policy = resolve(self, models)?;
        run(self, &policy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinds::vision::policy_grasp::run as run_policy_grasp;
    use prehend_learn::dynamic_model::{MergeConfig, ModelLibrary, split_trace};
    use prehend_learn::qlearning::{QConfig, QTable};
    use prehend_learn::supervisor::{Rule, Supervisor};
    use prehend_protocol::grasp::{GraspSpec, ObjectFamily};
    use prehend_protocol::kinds::vision::PolicyGraspSpec;
    use prehend_protocol::work::ModelRef;

    /// A greedy policy that runs T12 and, in states it never visited, keeps running it and
    /// stops at its equilibrium; models from a few native runs, one per decade of ε.
    fn t12_policy() -> HapticPolicy {
        let mut library = ModelLibrary::new(MergeConfig {
            delta: 10.0,
            bands_per_decade: 1,
            ..MergeConfig::default()
        })
        .unwrap();
        for seed in 0..6 {
            for family in ObjectFamily::SEED000 {
                let g = GraspSpec::seed000(seed, family, ContactSubset::T12);
                let o = crate::grasp::run(&g).unwrap();
                for r in split_trace(&o.trace, &g.controllers, o.mu0).unwrap() {
                    library.absorb(&r).unwrap();
                }
            }
        }
        let mut table = QTable::new(QConfig::default()).unwrap();
        table
            .update(&Transition {
                state: HapticState::start(),
                action: Action::T12,
                reward: 1.0,
                probes: 0,
                next: None,
                next_allowed: ActionMask::NONE,
            })
            .unwrap();
        let mut supervisor = Supervisor::seed000();
        supervisor.rules.push(Rule::SwitchOnlyWhenConverged);
        HapticPolicy {
            library,
            table,
            supervisor,
            state_bands: 0,
        }
    }

    fn spec(seed: u64, max_probes: u32) -> HapticEpisodeSpec {
        let mut grasp = GraspSpec::seed000(seed, ObjectFamily::TriPrism, ContactSubset::T12);
        grasp.max_probes = max_probes;
        HapticEpisodeSpec {
            run: 0,
            index: 0,
            grasp,
            chooser: Chooser::Greedy,
            policy: prehend_protocol::kinds::haptic::PolicyRef {
                base: ModelRef {
                    name: "policy".into(),
                    version: 0,
                },
                table: ModelRef {
                    name: "q-run0".into(),
                    version: 0,
                },
                deltas: Vec::new(),
            },
            switch_mid_run: true,
        }
    }

    /// The score reported for stopping at a decision is the score the trial gets when it does
    /// end there: the same object with the probe budget cut at that decision.
    #[test]
    fn reported_stop_values_are_the_scores_of_stopping_there() {
        let policy = t12_policy();
        let mut checked = 0;
        for seed in 100..104 {
            let full = run(&spec(seed, 50), &policy).unwrap();
            assert!(
                full.segments
                    .iter()
                    .all(|s| s.controller == ContactSubset::T12)
            );
            // Stop values are the terminal transitions before the last, in time order: each at
            // the probe count reached by the transitions before it.
            let mut probes = 0;
            let mut stops = Vec::new();
            let n = full.transitions.len();
            for (i, t) in full.transitions.iter().enumerate() {
                probes += t.probes;
                if t.action == Action::Terminate.index() as u8 && t.next.is_none() && i + 1 < n {
                    stops.push((probes, t.reward));
                }
            }
            assert_eq!(probes, full.probes);
            for (k, value) in stops {
                let cut = run(&spec(seed, k), &policy).unwrap();
                assert_eq!(cut.probes, k);
                assert_eq!(cut.score, value, "seed {seed}, stop at probe {k}");
                checked += 1;
            }
        }
        assert!(checked >= 4, "only {checked} stop values checked");
    }

    /// With `state_bands = 1`, every running state carries the decade of ε at its decision,
    /// and consecutive decisions of one controller differ in pattern or decade.
    #[test]
    fn banded_states_carry_the_decade_of_epsilon_at_each_decision() {
        let mut policy = t12_policy();
        policy.state_bands = 1;
        let mut decisions = 0;
        for seed in 100..112 {
            let o = run(&spec(seed, 50), &policy).unwrap();
            let mut probes = 0;
            let mut previous: Option<&WireState> = None;
            for t in &o.transitions {
                let s = &t.state;
                if s.controller.is_some() && t.next.is_some() {
                    // The trace point at this decision: the last one at this probe count.
                    let p = o.trace.iter().rev().find(|p| p.probe == probes).unwrap();
                    assert_eq!(
                        s.band,
                        eps_band(p.epsilon, 1),
                        "seed {seed}, probe {probes}"
                    );
                    if let Some(prev) = previous.filter(|_| !p.converged) {
                        assert!(prev.pattern != s.pattern || prev.band != s.band, "{prev:?}");
                    }
                    previous = Some(s);
                    decisions += 1;
                } else if s.controller.is_none() {
                    assert_eq!(s.band, None);
                }
                probes += t.probes;
            }
        }
        assert!(decisions >= 12, "only {decisions} decisions checked");
    }

    /// A primed episode starts with the forced controller (the T12 policy would never run T1
    /// first) and reports the final grasp's contacts, one per finger of the last subset; an
    /// unprimed one is the plain episode.
    #[test]
    fn a_primed_episode_runs_the_forced_controller_first() {
        let policy = t12_policy();
        let mut models = std::collections::BTreeMap::new();
        models.insert(
            ModelRef {
                name: "policy".into(),
                version: 0,
            },
            prehend_protocol::codec::to_postcard(&HapticPolicy {
                table: QTable::new(QConfig::default()).unwrap(),
                ..policy.clone()
            }),
        );
        models.insert(
            ModelRef {
                name: "q-run0".into(),
                version: 0,
            },
            prehend_protocol::codec::to_postcard(&policy.table),
        );
        for seed in 100..103 {
            let episode = spec(seed, 50);
            let blind = run_policy_grasp(
                &PolicyGraspSpec {
                    episode: episode.clone(),
                    first: None,
                },
                &models,
            )
            .unwrap();
            assert_eq!(blind.episode, run(&episode, &policy).unwrap());
            let primed = run_policy_grasp(
                &PolicyGraspSpec {
                    episode: episode.clone(),
                    first: Some(ContactSubset::T1),
                },
                &models,
            )
            .unwrap();
            let segments = &primed.episode.segments;
            assert_eq!(segments[0].controller, ContactSubset::T1, "seed {seed}");
            let last = segments.last().unwrap().controller;
            let fingers: Vec<u8> = primed.contacts.iter().map(|c| c.finger).collect();
            assert!(
                fingers
                    .iter()
                    .all(|f| last.fingers().contains(&usize::from(*f))),
                "{fingers:?} for {last:?}"
            );
            let spec = prehend_protocol::trial::TrialSpec::PolicyGrasp(PolicyGraspSpec {
                episode,
                first: Some(ContactSubset::T1),
            });
            let outcome = prehend_protocol::trial::TrialOutcome::PolicyGrasp(Box::new(primed));
            assert_eq!(
                prehend_protocol::outcome_check::check(&spec, &outcome),
                Ok(())
            );
        }
    }
}
