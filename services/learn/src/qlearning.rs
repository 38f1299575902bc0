//! Sparse tabular Q-learning over haptic states (controller, membership pattern) × the five
//! actions, with Boltzmann exploration (seed 000 Sec. 5).
//!
//! # Parameters (the paper gives none) — [`QConfig::default`]
//! * **Q-init** 0: rewards are `1 − min(μ₀, 2)` ∈ [−1, 1] (see [`crate::quality::score`]); 0 is
//!   the mid-point, neither optimistic nor pessimistic, and unvisited states cost no memory.
//!   (The haptic experiment starts optimistic at 1, so every action of a new state is tried.)
//! * **α** per state-action: `max(1/n, 0.05)`, `n` its visit count after the update: the first
//!   visits average exactly (fast with 1,600 trials), later ones track a 0.05 exponential
//!   average (the policy, hence the transition statistics, keeps changing).
//! * **γ** 0.9 per decision, and **γ_probe** 1 (none) per probe: a transition that spent `k`
//!   probes is discounted by `γ_probe^k · γ` (semi-Markov discounting: decisions are events,
//!   their durations differ). With a terminal reward only, γ < 1 favours fewer decisions and
//!   γ_probe < 1 fewer probes.
//! * **Temperature** `τ(e) = τ_min + (τ₀ − τ_min) exp(−e / e_τ)` with `τ₀ = 0.5`,
//!   `τ_min = 0.02`, `e_τ = 400`, `e` = episodes absorbed by the table: near-uniform exploration
//!   at first (Q-differences ≪ 0.5), close to greedy after ~1,600 trials (τ ≈ 0.029).
//! * **Episodes are absorbed last decision first** ([`QTable::absorb_episode`]), so the final
//!   reward reaches every decision of the episode in one pass.
//! * **Greedy ties** (every action of an unvisited state) go to the native behaviour: keep the
//!   running controller, else terminate ([`QTable::greedy`]).
//!
//! # Determinism
//! The table is a `BTreeMap` updated only by [`QTable::update`]; the same transitions in the same
//! order give the same table bit for bit. Exploration draws from a ChaCha8 stream seeded by the
//! caller ([`Explorer`]). Serialised as a list of entries sorted by state (postcard- and
//! JSON-friendly: no map with struct keys, no internally tagged enums).

use std::collections::BTreeMap;

use prehend_protocol::grasp::ContactSubset;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::LearnError;
use crate::membership::Pattern;
use crate::supervisor::{Action, ActionMask};

/// Number of actions (4 controllers + terminate).
pub const N_ACTIONS: usize = 5;

/// A discrete haptic state: the running controller (`None` before the first), the membership
/// pattern of its recent history, and (when the policy's states carry one) the band of the
/// latest ε (see [`eps_band`]).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct HapticState {
    pub controller: Option<ContactSubset>,
    pub pattern: Pattern,
    pub band: Option<i16>,
}

/// The band of `eps` with `per_decade` bands per decade, `⌊per_decade · log10 ε⌋` (ε below
/// 1e-12 counts as 1e-12); `None` when `per_decade` is 0 (the paper's state has no band).
pub fn eps_band(eps: f64, per_decade: u32) -> Option<i16> {
    (per_decade > 0).then(|| {
        crate::dynamic_model::log_band(eps, per_decade, 1e-12)
            .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
    })
}

impl HapticState {
    /// The state before any controller runs.
    pub fn start() -> Self {
        Self {
            controller: None,
            pattern: Pattern::default(),
            band: None,
        }
    }

    /// A running controller's state without an ε band (the paper's state).
    pub fn of(controller: ContactSubset, pattern: Pattern) -> Self {
        Self {
            controller: Some(controller),
            pattern,
            band: None,
        }
    }

    /// A state from wire parts; the pattern must be sorted ascending without duplicates (as
    /// [`crate::membership::pattern`] produces it), and the start state has an empty pattern.
    pub fn from_parts(
        controller: Option<ContactSubset>,
        pattern: Vec<u32>,
        band: Option<i16>,
    ) -> Result<Self, LearnError> {
        if pattern.windows(2).any(|w| w[0] >= w[1]) {
            return Err(LearnError::InvalidParameter {
                name: "pattern",
                reason: "model ids must be sorted ascending and unique",
            });
        }
        if controller.is_none() && !pattern.is_empty() {
            return Err(LearnError::InvalidParameter {
                name: "pattern",
                reason: "the start state (no controller) has an empty pattern",
            });
        }
        if controller.is_none() && band.is_some() {
            return Err(LearnError::InvalidParameter {
                name: "band",
                reason: "the start state (no controller) has no ε band",
            });
        }
        Ok(Self {
            controller,
            pattern: Pattern(pattern),
            band,
        })
    }
}

/// Learning parameters (see the module docs for the defaults and why).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct QConfig {
    pub q_init: f64,
    pub alpha_min: f64,
    pub gamma: f64,
    /// Discount per probe (semi-Markov: a transition of `k` probes is discounted by
    /// `gamma_probe^k`); 1 = none.
    pub gamma_probe: f64,
    pub tau0: f64,
    pub tau_min: f64,
    pub tau_episodes: f64,
}

impl Default for QConfig {
    fn default() -> Self {
        Self {
            q_init: 0.0,
            alpha_min: 0.05,
            gamma: 0.9,
            gamma_probe: 1.0,
            tau0: 0.5,
            tau_min: 0.02,
            tau_episodes: 400.0,
        }
    }
}

impl QConfig {
    fn validate(&self) -> Result<(), LearnError> {
        let bad = |name, reason| Err(LearnError::InvalidParameter { name, reason });
        if !self.q_init.is_finite() {
            return bad("q_init", "must be finite");
        }
        if !(self.alpha_min > 0.0 && self.alpha_min <= 1.0) {
            return bad("alpha_min", "must be in (0, 1]");
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad("gamma", "must be in [0, 1]");
        }
        if !(self.gamma_probe > 0.0 && self.gamma_probe <= 1.0) {
            return bad("gamma_probe", "must be in (0, 1]");
        }
        if !(self.tau_min > 0.0 && self.tau0 >= self.tau_min && self.tau0.is_finite()) {
            return bad("tau", "need 0 < tau_min <= tau0 < inf");
        }
        if !(self.tau_episodes > 0.0 && self.tau_episodes.is_finite()) {
            return bad("tau_episodes", "must be finite and > 0");
        }
        Ok(())
    }
}

/// Values and visit counts of one state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct QEntry {
    pub q: [f64; N_ACTIONS],
    pub visits: [u32; N_ACTIONS],
}

/// One decision's experience, as a worker reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    pub state: HapticState,
    pub action: Action,
    /// Immediate reward: 0 between decisions, `score(μ₀)` at the end.
    pub reward: f64,
    /// Probes spent between this decision and the next one (or the end): the transition's
    /// duration, over which [`QConfig::gamma_probe`] discounts.
    pub probes: u32,
    /// The next decision state, `None` when the episode ended (terminate or timeout).
    pub next: Option<HapticState>,
    /// Actions the supervisor allows in `next` (the max of the target runs over these; empty or
    /// `next = None` makes the target the reward alone).
    pub next_allowed: ActionMask,
}

impl Transition {
    /// A transition from wire parts (action as its `Action::ALL` index, the next state's allowed
    /// actions as a 5-bit mask). Rejects an unknown action, a non-finite reward and mask bits
    /// beyond the five actions.
    pub fn from_parts(
        state: HapticState,
        action: u8,
        reward: f64,
        probes: u32,
        next: Option<HapticState>,
        next_allowed: u8,
    ) -> Result<Self, LearnError> {
        let action = Action::from_index(usize::from(action)).ok_or(LearnError::Unknown {
            what: "action index",
            id: u64::from(action),
        })?;
        if !reward.is_finite() {
            return Err(LearnError::NonFinite("reward"));
        }
        if next_allowed & !ActionMask::ALL.0 != 0 {
            return Err(LearnError::InvalidParameter {
                name: "next_allowed",
                reason: "bits beyond the five actions",
            });
        }
        Ok(Self {
            state,
            action,
            reward,
            probes,
            next,
            next_allowed: ActionMask(next_allowed),
        })
    }
}

/// The sparse Q-table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(into = "QTableRepr", try_from = "QTableRepr")]
pub struct QTable {
    config: QConfig,
    entries: BTreeMap<HapticState, QEntry>,
    episodes: u64,
    updates: u64,
}

/// Wire form of a [`QTable`]: entries sorted by state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QTableRepr {
    pub config: QConfig,
    pub entries: Vec<(HapticState, QEntry)>,
    pub episodes: u64,
    pub updates: u64,
}

impl From<QTable> for QTableRepr {
    fn from(t: QTable) -> Self {
        Self {
            config: t.config,
            entries: t.entries.into_iter().collect(),
            episodes: t.episodes,
            updates: t.updates,
        }
    }
}

impl TryFrom<QTableRepr> for QTable {
    type Error = LearnError;
    fn try_from(r: QTableRepr) -> Result<Self, LearnError> {
        r.config.validate()?;
        if r.entries
            .iter()
            .any(|(_, e)| e.q.iter().any(|v| !v.is_finite()))
        {
            return Err(LearnError::NonFinite("Q value"));
        }
        Ok(Self {
            config: r.config,
            entries: r.entries.into_iter().collect(),
            episodes: r.episodes,
            updates: r.updates,
        })
    }
}

/// What changed in a [`QTable`] between two of its versions: the entries updated since the
/// older one and the newer counters. Tables only ever gain or change entries, so applying the deltas of a chain
/// to the older table gives the newer one exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QTableDelta {
    pub entries: Vec<(HapticState, QEntry)>,
    pub episodes: u64,
    pub updates: u64,
}

impl QTable {
    /// The delta that brings an earlier version of this table up to this one, given the
    /// states updated since then ([`QTable::update`] changes only its transition's state).
    pub fn delta_of<'a>(&self, updated: impl IntoIterator<Item = &'a HapticState>) -> QTableDelta {
        QTableDelta {
            entries: updated
                .into_iter()
                .filter_map(|s| self.entries.get(s).map(|e| (s.clone(), *e)))
                .collect(),
            episodes: self.episodes,
            updates: self.updates,
        }
    }

    /// Applies a delta of [`QTable::delta_of`].
    pub fn apply(&mut self, delta: &QTableDelta) -> Result<(), LearnError> {
        if delta
            .entries
            .iter()
            .any(|(_, e)| e.q.iter().any(|v| !v.is_finite()))
        {
            return Err(LearnError::NonFinite("Q value"));
        }
        for (s, e) in &delta.entries {
            self.entries.insert(s.clone(), *e);
        }
        self.episodes = delta.episodes;
        self.updates = delta.updates;
        Ok(())
    }

    pub fn new(config: QConfig) -> Result<Self, LearnError> {
        config.validate()?;
        Ok(Self {
            config,
            entries: BTreeMap::new(),
            episodes: 0,
            updates: 0,
        })
    }

    pub fn config(&self) -> &QConfig {
        &self.config
    }

    /// Episodes absorbed ([`QTable::end_episode`] calls).
    pub fn episodes(&self) -> u64 {
        self.episodes
    }

    /// Transitions applied.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Number of visited states.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Visited states and their entries, sorted.
    pub fn entries(&self) -> impl Iterator<Item = (&HapticState, &QEntry)> {
        self.entries.iter()
    }

    /// The entry of a visited state.
    pub fn get(&self, s: &HapticState) -> Option<&QEntry> {
        self.entries.get(s)
    }

    /// Action values of a state (`q_init` for unvisited states), in `Action::ALL` order.
    pub fn values(&self, s: &HapticState) -> [f64; N_ACTIONS] {
        self.entries
            .get(s)
            .map(|e| e.q)
            .unwrap_or([self.config.q_init; N_ACTIONS])
    }

    /// The current Boltzmann temperature.
    pub fn temperature(&self) -> f64 {
        let c = &self.config;
        c.tau_min + (c.tau0 - c.tau_min) * (-(self.episodes as f64) / c.tau_episodes).exp()
    }

    /// The best allowed action; `None` for an empty mask. Ties (every action of a state the
    /// table has never visited) go to the native behaviour: continue the running controller,
    /// else terminate, else the lowest index.
    pub fn greedy(&self, s: &HapticState, allowed: ActionMask) -> Option<Action> {
        let q = self.values(s);
        let rank = |a: Action| {
            let native = if Some(a) == s.controller.map(Action::run) {
                2
            } else if a == Action::Terminate {
                1
            } else {
                0
            };
            (q[a.index()], native)
        };
        let mut best: Option<Action> = None;
        for a in allowed.iter() {
            if best.is_none_or(|b| rank(a) > rank(b)) {
                best = Some(a);
            }
        }
        best
    }

    /// Boltzmann probabilities `∝ exp(Q/τ)` over the allowed actions (0 elsewhere); all zero for
    /// an empty mask.
    pub fn boltzmann(&self, s: &HapticState, allowed: ActionMask, tau: f64) -> [f64; N_ACTIONS] {
        let q = self.values(s);
        let mut p = [0.0; N_ACTIONS];
        let tau = if tau.is_finite() && tau > 0.0 {
            tau
        } else {
            self.config.tau_min
        };
        let values: Vec<f64> = allowed.iter().map(|a| q[a.index()]).collect();
        if let Some(w) = crate::numerics::softmax_at(&values, tau) {
            for (a, w) in allowed.iter().zip(w) {
                p[a.index()] = w;
            }
        }
        p
    }

    /// Apply one transition of `k` probes:
    /// `Q(s,a) += α (γ_p^k (r + γ max_{a' ∈ allowed(s')} Q(s',a')) − Q(s,a))`.
    /// A non-finite reward is rejected and changes nothing.
    pub fn update(&mut self, t: &Transition) -> Result<(), LearnError> {
        if !t.reward.is_finite() {
            return Err(LearnError::NonFinite("reward"));
        }
        let future = match &t.next {
            Some(next) if !t.next_allowed.is_empty() => {
                let q = self.values(next);
                t.next_allowed
                    .iter()
                    .map(|a| q[a.index()])
                    .fold(f64::NEG_INFINITY, f64::max)
            }
            _ => 0.0,
        };
        let duration = self
            .config
            .gamma_probe
            .powi(t.probes.min(i32::MAX as u32) as i32);
        let target = duration * (t.reward + self.config.gamma * future);
        let init = self.config.q_init;
        let alpha_min = self.config.alpha_min;
        let e = self.entries.entry(t.state.clone()).or_insert(QEntry {
            q: [init; N_ACTIONS],
            visits: [0; N_ACTIONS],
        });
        let i = t.action.index();
        e.visits[i] = e.visits[i].saturating_add(1);
        let alpha = (1.0 / f64::from(e.visits[i])).max(alpha_min);
        e.q[i] += alpha * (target - e.q[i]);
        self.updates += 1;
        Ok(())
    }

    /// Count one finished episode (advances the temperature schedule).
    pub fn end_episode(&mut self) {
        self.episodes += 1;
    }

    /// Apply an episode's transitions in order and count it. All transitions are checked first,
    /// so a bad one leaves the table unchanged.
    pub fn absorb_episode(&mut self, transitions: &[Transition]) -> Result<(), LearnError> {
        if transitions.iter().any(|t| !t.reward.is_finite()) {
            return Err(LearnError::NonFinite("reward"));
        }
        // Last decision first: the final reward reaches every earlier decision of the episode
        // in this one pass (in decision order it would move back one decision per episode).
        for t in transitions.iter().rev() {
            self.update(t)?;
        }
        self.end_episode();
        Ok(())
    }
}

/// Boltzmann exploration driven by a seeded ChaCha8 stream: the same seed, table and decision
/// sequence give the same choices.
#[derive(Debug, Clone)]
pub struct Explorer {
    rng: ChaCha8Rng,
}

impl Explorer {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Sample an allowed action at the table's current temperature; `None` for an empty mask.
    pub fn choose(
        &mut self,
        table: &QTable,
        s: &HapticState,
        allowed: ActionMask,
    ) -> Option<Action> {
        self.choose_at(table, s, allowed, table.temperature())
    }

    /// Sample at an explicit temperature.
    pub fn choose_at(
        &mut self,
        table: &QTable,
        s: &HapticState,
        allowed: ActionMask,
        tau: f64,
    ) -> Option<Action> {
        let p = table.boltzmann(s, allowed, tau);
        let u: f64 = self.rng.random();
        let mut acc = 0.0;
        let mut last = None;
        for a in allowed.iter() {
            acc += p[a.index()];
            last = Some(a);
            if u < acc {
                return Some(a);
            }
        }
        // Round-off left u ≥ Σp: the last allowed action.
        last
    }
}
