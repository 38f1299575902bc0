//! The haptic policy as workers run it and the coordinator serves it: a model library, a
//! Q-table and a supervisor, plus the recorder that turns one trial's decisions into the
//! [`Transition`]s the learner absorbs.
//!
//! # A trial, as a worker runs it
//! 1. `state = HapticState::start()`, `allowed = supervisor.allowed(&ctx)`,
//!    `a = explorer.choose(&table, &state, allowed)`, `recorder.decide(state, allowed, a)`.
//! 2. Run `a`'s controller; feed each probe's (ε, ε̇) to a
//!    [`crate::membership::MembershipTracker`]. When it reports a new pattern (or the
//!    controller converges and the pattern is unchanged — the worker's choice, documented in its
//!    own crate), form the new state, ask the supervisor and decide again (step 1).
//!    Where `Terminate` is allowed but another action is taken, also record what stopping
//!    would have scored (`recorder.stop_value`): the reward is μ₀ of the sensed contacts, known
//!    without trying, so the stop value of every visited state is learned off-policy.
//! 3. On `Terminate` or timeout: `recorder.finish(score(μ₀), probes)` gives the transitions to
//!    report.
//!
//! The coordinator absorbs each trial's transitions with [`QTable::absorb_episode`] in commit
//! order.

use nalgebra::Vector2;
use prehend_protocol::grasp::ContactSubset;
use serde::{Deserialize, Serialize};

use crate::dynamic_model::ModelLibrary;
use crate::error::LearnError;
use crate::membership::pattern;
use crate::qlearning::{HapticState, N_ACTIONS, QTable, Transition, eps_band};
use crate::supervisor::{Action, ActionMask, Supervisor};

/// Collects one trial's decisions into transitions (intermediate rewards 0, the final reward on
/// the last decision).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecorder {
    /// The open decision and the trial's probe count when it was taken.
    pending: Option<(HapticState, Action, u32)>,
    transitions: Vec<Transition>,
}

impl EpisodeRecorder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Record a decision: `chosen` in `state`, where the supervisor allowed `allowed`, after
    /// `probes` probes of the trial. Closes the previous decision's transition (reward 0,
    /// next = `state`).
    pub fn decide(&mut self, state: HapticState, allowed: ActionMask, chosen: Action, probes: u32) {
        self.close_pending(0.0, probes, Some(state.clone()), allowed);
        self.pending = Some((state, chosen, probes));
    }

    /// Turns the open decision, if any, into its transition, ending after `probes` probes of
    /// the trial.
    fn close_pending(
        &mut self,
        reward: f64,
        probes: u32,
        next: Option<HapticState>,
        next_allowed: ActionMask,
    ) {
        if let Some((state, action, at)) = self.pending.take() {
            self.transitions.push(Transition {
                state,
                action,
                reward,
                probes: probes.saturating_sub(at),
                next,
                next_allowed,
            });
        }
    }

    /// Record what `Terminate` would have scored in `state`, where another action was chosen:
    /// the reward is a function of the sensed contacts, so stopping's outcome is known at every
    /// decision without trying it (an off-policy update of that one action).
    pub fn stop_value(&mut self, state: HapticState, reward: f64) {
        self.transitions.push(Transition {
            state,
            action: Action::Terminate,
            reward,
            probes: 0,
            next: None,
            next_allowed: ActionMask::NONE,
        });
    }

    /// Transitions recorded so far, the open decision and any stop values included.
    pub fn decisions(&self) -> usize {
        self.transitions.len() + usize::from(self.pending.is_some())
    }

    /// End the episode after `probes` probes with the final reward (e.g.
    /// `quality::score(μ₀)`), whether by `Terminate` or by timeout. Returns the transitions in
    /// decision order.
    pub fn finish(mut self, reward: f64, probes: u32) -> Vec<Transition> {
        self.close_pending(reward, probes, None, ActionMask::NONE);
        self.transitions
    }
}

/// A served answer: the state, its action values, the allowed set and the greedy action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyAnswer {
    pub state: HapticState,
    /// Values in `Action::ALL` order (`q_init` for a state never visited).
    pub values: [f64; N_ACTIONS],
    pub allowed: ActionMask,
    pub greedy: Action,
    /// True when the table has never visited this state.
    pub unvisited: bool,
}

/// A policy snapshot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HapticPolicy {
    pub library: ModelLibrary,
    pub table: QTable,
    pub supervisor: Supervisor,
    /// Bands per decade of the latest ε that a running state carries (0: none, the paper's
    /// state).
    pub state_bands: u32,
}

impl HapticPolicy {
    /// The state of a raw (ε, ε̇) history of `controller` (its membership pattern, and the band
    /// of its last ε when this policy's states carry one).
    pub fn state_of(&self, controller: ContactSubset, history: &[Vector2<f64>]) -> HapticState {
        HapticState {
            controller: Some(controller),
            pattern: pattern(&self.library, controller, history),
            band: history.last().and_then(|o| eps_band(o.x, self.state_bands)),
        }
    }

    /// Check that a state could have been produced by this library: ids sorted and unique,
    /// known, and of the state's controller; the start state has an empty pattern.
    pub fn validate_state(&self, s: &HapticState) -> Result<(), LearnError> {
        if s.pattern.0.windows(2).any(|w| w[0] >= w[1]) {
            return Err(LearnError::InvalidParameter {
                name: "pattern",
                reason: "model ids must be sorted ascending and unique",
            });
        }
        match s.controller {
            None if !s.pattern.is_empty() => Err(LearnError::InvalidParameter {
                name: "pattern",
                reason: "the start state (no controller) has an empty pattern",
            }),
            None => Ok(()),
            Some(c) => {
                for &id in &s.pattern.0 {
                    match self.library.get(id) {
                        None => {
                            return Err(LearnError::Unknown {
                                what: "dynamic model id",
                                id: u64::from(id),
                            });
                        }
                        Some(m) if m.controller != c => {
                            return Err(LearnError::InvalidParameter {
                                name: "pattern",
                                reason: "a model id belongs to another controller's set",
                            });
                        }
                        Some(_) => {}
                    }
                }
                Ok(())
            }
        }?;
        let wants_band = self.state_bands > 0 && s.controller.is_some();
        if wants_band != s.band.is_some() {
            return Err(LearnError::InvalidParameter {
                name: "band",
                reason: if wants_band {
                    "this policy's running states carry the ε band (give 'band' or a 'history')"
                } else {
                    "this policy's states carry no ε band here"
                },
            });
        }
        Ok(())
    }

    /// Answer a query for `state` with the actions `allowed` (pass `ActionMask::ALL` when the
    /// client has no context). Errors on invalid states or an empty mask.
    pub fn answer(
        &self,
        state: &HapticState,
        allowed: ActionMask,
    ) -> Result<PolicyAnswer, LearnError> {
        self.validate_state(state)?;
        let greedy = self
            .table
            .greedy(state, allowed)
            .ok_or(LearnError::NotEnough("no action allowed"))?;
        let unvisited = self.table.get(state).is_none();
        Ok(PolicyAnswer {
            state: state.clone(),
            values: self.table.values(state),
            allowed,
            greedy,
            unvisited,
        })
    }

    /// [`HapticPolicy::answer`] for a raw history; non-finite observations are an error.
    pub fn answer_history(
        &self,
        controller: ContactSubset,
        history: &[Vector2<f64>],
        allowed: ActionMask,
    ) -> Result<PolicyAnswer, LearnError> {
        if history.iter().any(|o| !o.x.is_finite() || !o.y.is_finite()) {
            return Err(LearnError::NonFinite("(ε, ε̇) history"));
        }
        self.answer(&self.state_of(controller, history), allowed)
    }
}
