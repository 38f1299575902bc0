//! A DEDS-style supervisor (seed 001 Sec. "interaction-based state"): a declared rule set over
//! the observable grasp context that says which actions are allowed. Exploration and greedy
//! choice only ever pick allowed actions ([`crate::qlearning`]).
//!
//! In DEDS terms the actions are the controllable events; pattern changes, contact changes and
//! probe counts are uncontrollable and enter through [`Context`]. The rules prune actions that
//! are illegal or pointless; they never choose.
//!
//! # Semantics
//! Start from all five actions; every *forbidding* rule removes actions; then
//! [`Rule::BudgetExhaustedTerminates`], if declared and the probe budget is spent, leaves only
//! `Terminate`. If nothing is left, `Terminate` alone is allowed (the grasp must end somehow):
//! [`Supervisor::allowed`] is never empty.

use prehend_protocol::grasp::ContactSubset;
use serde::{Deserialize, Serialize};

/// A decision of the haptic policy: run one of the four controllers, or stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Action {
    T1,
    T2,
    OneTwo,
    T12,
    Terminate,
}

impl Action {
    /// All actions in index order (the Q-table's column order).
    pub const ALL: [Action; 5] = [
        Action::T1,
        Action::T2,
        Action::OneTwo,
        Action::T12,
        Action::Terminate,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    pub fn from_index(i: usize) -> Option<Self> {
        Self::ALL.get(i).copied()
    }

    /// The controller this action runs, `None` for `Terminate`.
    pub fn controller(self) -> Option<ContactSubset> {
        match self {
            Action::T1 => Some(ContactSubset::T1),
            Action::T2 => Some(ContactSubset::T2),
            Action::OneTwo => Some(ContactSubset::OneTwo),
            Action::T12 => Some(ContactSubset::T12),
            Action::Terminate => None,
        }
    }

    /// The action that runs `c`.
    pub fn run(c: ContactSubset) -> Self {
        match c {
            ContactSubset::T1 => Action::T1,
            ContactSubset::T2 => Action::T2,
            ContactSubset::OneTwo => Action::OneTwo,
            ContactSubset::T12 => Action::T12,
        }
    }
}

/// A set of actions as a 5-bit mask (bit `i` = `Action::ALL[i]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct ActionMask(pub u8);

impl ActionMask {
    pub const ALL: ActionMask = ActionMask(0b1_1111);
    pub const NONE: ActionMask = ActionMask(0);

    pub fn only(a: Action) -> Self {
        Self(1 << a.index())
    }

    pub fn contains(self, a: Action) -> bool {
        self.0 & (1 << a.index()) != 0
    }

    pub fn insert(&mut self, a: Action) {
        self.0 |= 1 << a.index();
    }

    pub fn remove(&mut self, a: Action) {
        self.0 &= !(1 << a.index());
    }

    pub fn is_empty(self) -> bool {
        self.0 & Self::ALL.0 == 0
    }

    pub fn iter(self) -> impl Iterator<Item = Action> {
        Action::ALL.into_iter().filter(move |a| self.contains(*a))
    }
}

/// Finger bits of [`Context::touching`] and [`Context::available`]: T = 1, finger 1 = 2,
/// finger 2 = 4 (finger index `i` is bit `1 << i`, as in `ContactSubset::fingers`).
pub fn finger_bits(c: ContactSubset) -> u8 {
    c.fingers().iter().fold(0, |acc, f| acc | (1u8 << f))
}

/// What the supervisor observes at a decision point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Context {
    /// The controller that is running, `None` before the first one.
    pub controller: Option<ContactSubset>,
    /// Fingers currently touching the object (bit mask, see [`finger_bits`]).
    pub touching: u8,
    /// Fingers the hand can use (bit mask; `0b111` for an intact 3-finger hand).
    pub available: u8,
    /// Probes spent so far in the trial.
    pub probes_used: u32,
    /// The trial's probe budget (50 in seed 000).
    pub probe_budget: u32,
    /// The running controller's convergence predicate |ε̇| < δ.
    pub converged: bool,
}

/// One declared rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Rule {
    /// When `probes_used ≥ probe_budget` only `Terminate` is allowed (seed 000's 50-probe
    /// timeout). Overrides every other rule.
    BudgetExhaustedTerminates,
    /// `Terminate` needs at least this many fingers touching: a "grasp" of fewer than two
    /// contacts can not be an equilibrium (μ₀ = ∞), so stopping there is never useful.
    MinContactsToTerminate(u8),
    /// No `Terminate` before any controller ran (the first decision picks a controller).
    NoTerminateAtStart,
    /// A controller is allowed only if all of its fingers are available.
    FingersAvailable,
    /// `Terminate` only once the running controller has converged (optional shaping rule, not
    /// in the seed-000 default: it makes the policy wait for equilibria as the native
    /// controllers do).
    TerminateOnlyWhenConverged,
    /// While a controller runs (not converged), the only choices are to let it continue or to
    /// terminate: switching to another controller waits for an equilibrium (finger gaits are
    /// sequences of attractors; mid-run decisions are about when to stop).
    SwitchOnlyWhenConverged,
}

/// A declared, ordered rule set.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Supervisor {
    pub rules: Vec<Rule>,
}

impl Default for Supervisor {
    fn default() -> Self {
        Self::seed000()
    }
}

impl Supervisor {
    /// The haptic experiment's rules: probe budget, at least two contacts to terminate, no
    /// terminate at start, controllers need their fingers.
    pub fn seed000() -> Self {
        Self {
            rules: vec![
                Rule::BudgetExhaustedTerminates,
                Rule::MinContactsToTerminate(2),
                Rule::NoTerminateAtStart,
                Rule::FingersAvailable,
            ],
        }
    }

    /// The allowed actions in `ctx` (never empty; see the module docs).
    pub fn allowed(&self, ctx: &Context) -> ActionMask {
        let mut mask = ActionMask::ALL;
        let mut budget_rule = false;
        for rule in &self.rules {
            match *rule {
                Rule::BudgetExhaustedTerminates => budget_rule = true,
                Rule::MinContactsToTerminate(n) => {
                    if ctx.touching.count_ones() < u32::from(n) {
                        mask.remove(Action::Terminate);
                    }
                }
                Rule::NoTerminateAtStart => {
                    if ctx.controller.is_none() {
                        mask.remove(Action::Terminate);
                    }
                }
                Rule::FingersAvailable => {
                    for c in ContactSubset::ALL {
                        let bits = finger_bits(c);
                        if ctx.available & bits != bits {
                            mask.remove(Action::run(c));
                        }
                    }
                }
                Rule::TerminateOnlyWhenConverged => {
                    if !ctx.converged {
                        mask.remove(Action::Terminate);
                    }
                }
                Rule::SwitchOnlyWhenConverged => {
                    if let Some(running) = ctx.controller.filter(|_| !ctx.converged) {
                        for c in ContactSubset::ALL {
                            if c != running {
                                mask.remove(Action::run(c));
                            }
                        }
                    }
                }
            }
        }
        if budget_rule && ctx.probes_used >= ctx.probe_budget {
            return ActionMask::only(Action::Terminate);
        }
        if mask.is_empty() {
            return ActionMask::only(Action::Terminate);
        }
        mask
    }

    /// True when `a` is allowed in `ctx`.
    pub fn permits(&self, ctx: &Context, a: Action) -> bool {
        self.allowed(ctx).contains(a)
    }
}
