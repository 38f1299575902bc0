//! The `haptic` experiment's policy-driven episodes (seed 000 Sec. 5): a worker runs a grasp
//! whose controller sequence is chosen at run time by a Q-learned policy, and reports the
//! decisions it took as transitions.
//!
//! The policy snapshot travels inside the spec as opaque postcard bytes of
//! `prehend_learn::policy::HapticPolicy` (this crate cannot name the learn crate's types), so a
//! trial's spec still determines its outcome and a replay of the trial log is exact. Plain serde
//! types only (postcard-encodable).

use serde::{Deserialize, Serialize};

use crate::grasp::{ContactSubset, GraspSpec, ObjectFamily, ObjectPose, ShakeResult, TracePoint};

/// One episode of the learning or test phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HapticEpisodeSpec {
    /// Independent learning run this episode belongs to.
    pub run: u32,
    /// Index of the episode within its run (learning) or its test slot (test).
    pub index: u32,
    /// The grasp: seed (object geometry and pose), hand, object family, probe budget (50),
    /// convergence δ and whether the final grasp takes the lift/shake test. Its `controllers`
    /// list is ignored (the policy chooses); `start_joints` must be `None`.
    pub grasp: GraspSpec,
    /// How decisions are taken.
    pub chooser: Chooser,
    /// postcard bytes of `prehend_learn::policy::HapticPolicy` (library, Q-table, supervisor).
    pub policy: Vec<u8>,
    /// Decide at every membership-pattern change of the running controller (seed 000), or only
    /// when it reaches an equilibrium (`false`).
    pub switch_mid_run: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Chooser {
    /// Boltzmann exploration at the snapshot table's temperature, from this ChaCha8 seed.
    Explore { seed: u64 },
    /// The greedy action of the snapshot (test phase).
    Greedy,
}

/// One controller segment of an episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    pub controller: ContactSubset,
    /// Probes this segment spent.
    pub probes: u32,
    /// The segment ended because its controller converged (not because the policy switched).
    pub converged: bool,
}

/// A decision state as reported: the running controller (`None` before the first) and the
/// sorted ids of the dynamic models in its membership pattern.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct WireState {
    pub controller: Option<ContactSubset>,
    pub pattern: Vec<u32>,
    /// The running ε's band (⌊b · log10 ε⌋, `b` = `state_bands`), when states carry one.
    pub band: Option<i16>,
}

/// One decision's experience (mirrors `prehend_learn::qlearning::Transition`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WireTransition {
    pub state: WireState,
    /// Index into the action order T1, T2, 12, T12, terminate.
    pub action: u8,
    pub reward: f64,
    /// Probes between this decision and the next one (or the end).
    pub probes: u32,
    pub next: Option<WireState>,
    /// Bit mask of the actions allowed in `next`.
    pub next_allowed: u8,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HapticEpisodeOutcome {
    pub run: u32,
    pub index: u32,
    pub family: ObjectFamily,
    pub object_params: Vec<f64>,
    pub object_pose: ObjectPose,
    pub segments: Vec<Segment>,
    /// μ₀ of the final contacts (`None`: no equilibrium up to the search bound).
    pub mu0: Option<f64>,
    /// The reward `score(μ₀) = 1 − min(μ₀, 2)` (−1 without an equilibrium).
    pub score: f64,
    /// Probes over the whole episode.
    pub probes: u32,
    pub timed_out: bool,
    /// The (ε, ε̇) trace over all segments; `controller` indexes `segments`, `probe` counts from
    /// the episode's start.
    pub trace: Vec<TracePoint>,
    pub transitions: Vec<WireTransition>,
    /// The lift/shake test of the final grasp, when the spec asked for it.
    pub shake: Option<ShakeResult>,
}

/// The `[haptic]` table of an experiment file. Every field has the full configuration's
/// default (seed 000: 35 × 4 × 3 model trials, 15 runs × 1,600 learning trials, 100 test trials
/// per arm, 50-probe timeout).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HapticParams {
    /// Models phase: trials per controller and object family.
    pub model_trials: u32,
    /// Learning phase: independent runs.
    pub runs: u32,
    /// Learning phase: trials per run.
    pub learning_trials: u32,
    /// Test phase: trials per arm (each run's policy, random native, each fixed controller,
    /// the oracle).
    pub test_trials: u32,
    /// Learning trials of one run planned but not yet committed, at most (staleness bound).
    pub in_flight: u32,
    /// Probe budget of a trial (timeout).
    pub max_probes: u32,
    /// Convergence threshold δ on |ε̇|.
    pub convergence_delta: f64,
    /// Model merge threshold δ (distance in (K/0.1, ε₀/0.1) units).
    pub merge_delta: f64,
    /// Piecewise dynamic models: bands per decade of ε (0 = one model per controller run).
    pub bands_per_decade: u32,
    /// The state also carries the running ε's band, this many per decade (0 = the paper's
    /// state: controller and membership pattern only); a band change is a decision point too.
    pub state_bands: u32,
    /// Q-learning: the initial action value (1 = the best possible score: optimistic, so every
    /// action of a new state gets tried).
    pub q_init: f64,
    /// Q-learning: the smallest learning rate α (α = max(1/n, alpha_min)).
    pub alpha_min: f64,
    /// Q-learning discount per decision.
    pub gamma: f64,
    /// Q-learning discount per probe (a transition of k probes is discounted by
    /// `gamma_probe^k`; 1 = none).
    pub gamma_probe: f64,
    /// Decide at every membership-pattern change (true), or only at equilibria (false).
    pub switch_mid_run: bool,
    /// Allow `Terminate` before the running controller has converged (drops the supervisor's
    /// `TerminateOnlyWhenConverged` rule; only meaningful with `switch_mid_run`).
    pub terminate_early: bool,
    /// Allow switching to another controller before the running one has converged (drops the
    /// supervisor's `SwitchOnlyWhenConverged` rule; only meaningful with `switch_mid_run`).
    pub switch_early: bool,
}

impl Default for HapticParams {
    fn default() -> Self {
        Self {
            model_trials: 35,
            runs: 15,
            learning_trials: 1600,
            test_trials: 100,
            in_flight: 4,
            max_probes: 50,
            convergence_delta: 1e-3,
            merge_delta: 10.0,
            bands_per_decade: 1,
            state_bands: 1,
            q_init: 1.0,
            alpha_min: 0.02,
            gamma: 1.0,
            gamma_probe: 0.95,
            switch_mid_run: true,
            terminate_early: true,
            switch_early: false,
        }
    }
}

impl HapticParams {
    /// The quick configuration (`haptic-quick`): the same phases, fewer runs and trials.
    pub fn quick() -> Self {
        Self {
            model_trials: 10,
            runs: 3,
            learning_trials: 600,
            test_trials: 30,
            in_flight: 8,
            ..Self::default()
        }
    }

    /// Test-phase arms that run trials: every run's policy and the 4 fixed controllers (the
    /// random native controller and the oracle reuse the fixed-controller trials on the same
    /// objects: same spec, same outcome).
    pub fn test_arms(&self) -> u64 {
        u64::from(self.runs) + 4
    }

    pub fn total_trials(&self) -> u64 {
        u64::from(self.model_trials) * 12
            + u64::from(self.runs) * u64::from(self.learning_trials)
            + u64::from(self.test_trials) * self.test_arms()
    }

    pub fn validate(&self) -> Result<(), crate::ProtocolError> {
        let range = |name: &str, v: u32, lo: u32, hi: u32| {
            if v < lo || v > hi {
                Err(crate::ProtocolError::Spec(format!(
                    "[haptic] {name} = {v} is out of range ({lo}..={hi})"
                )))
            } else {
                Ok(())
            }
        };
        range("model_trials", self.model_trials, 1, 10_000)?;
        range("runs", self.runs, 1, 100)?;
        range("learning_trials", self.learning_trials, 1, 100_000)?;
        range("test_trials", self.test_trials, 1, 10_000)?;
        range("in_flight", self.in_flight, 1, 64)?;
        range("max_probes", self.max_probes, 1, 1000)?;
        range("bands_per_decade", self.bands_per_decade, 0, 10)?;
        range("state_bands", self.state_bands, 0, 10)?;
        // Real-valued keys: in [lo, hi] or in (lo, hi]; NaN fails both comparisons.
        let real = |name: &str, v: f64, lo: f64, hi: f64, open_lo: bool| {
            let above = if open_lo { v > lo } else { v >= lo };
            if above && v <= hi {
                Ok(())
            } else {
                let bracket = if open_lo { '(' } else { '[' };
                Err(crate::ProtocolError::Spec(format!(
                    "[haptic] {name} = {v} must be in {bracket}{lo}, {hi}]"
                )))
            }
        };
        real("convergence_delta", self.convergence_delta, 0.0, 1.0, true)?;
        real("gamma", self.gamma, 0.0, 1.0, false)?;
        real("q_init", self.q_init, -1.0, 1.0, false)?;
        real("alpha_min", self.alpha_min, 0.0, 1.0, true)?;
        real("gamma_probe", self.gamma_probe, 0.0, 1.0, true)?;
        real("merge_delta", self.merge_delta, 0.0, 100.0, true)?;
        Ok(())
    }
}
