//! The `haptic` experiment's policy-driven episodes (seed 000 Sec. 5): a worker runs a grasp
//! whose controller sequence is chosen at run time by a Q-learned policy, and reports the
//! decisions it took as transitions.
//!
//! The policy snapshot travels by reference: the spec names two versioned models of its
//! experiment (the policy without its table, stored once, and the run's Q-table at a version),
//! which the worker fetches once and caches. A version never changes once written, so a
//! trial's spec still determines its outcome and a replay of the trial log is exact. The models'
//! bytes are postcard of `prehend_learn::kinds::haptic::HapticPolicy` (this crate cannot name the learn
//! crate's types). Plain serde types only (postcard-encodable).
//!
//! The `[haptic]` table ([`HapticParams`]), the report ([`HapticReport`]) and the policy query
//! and reply ([`PolicyQuery`], [`PolicyReply`]) are here too, so clients never need the
//! coordinator's crate.

use crate::outcome_check::{ensure, in_range, probes_and_trace};
use serde::{Deserialize, Serialize};

use std::collections::BTreeMap;

use crate::grasp::{ContactSubset, GraspSpec, ObjectFamily, ObjectPose, ShakeResult, TracePoint};
use crate::kinds::{Builtin, KindParams, Params, check_int, check_real};
use crate::work::ModelRef;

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
    /// The policy this episode runs.
    pub policy: PolicyRef,
    /// Decide at every membership-pattern change of the running controller (seed 000), or only
    /// when it reaches an equilibrium (`false`).
    pub switch_mid_run: bool,
}

/// A policy snapshot by reference: `base` is a `HapticPolicy` whose Q-table is empty (model
/// library, supervisor, state bands), `table` the run's `QTable` at a checkpoint version, and
/// `deltas` the chain of `QTableDelta`s that bring it to the version the episode runs, in
/// order (empty when that version is a checkpoint).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PolicyRef {
    pub base: ModelRef,
    pub table: ModelRef,
    pub deltas: Vec<ModelRef>,
}

impl PolicyRef {
    /// Every model the snapshot is built from, in the order they apply.
    pub fn refs(&self) -> Vec<&ModelRef> {
        [&self.base, &self.table]
            .into_iter()
            .chain(&self.deltas)
            .collect()
    }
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
    /// the oracle, the oracle's controller stopped by an ε threshold).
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

    /// Test-phase arms that run trials: every run's policy, the 4 fixed controllers and the
    /// ε-threshold arm (the random native controller and the oracle reuse the fixed-controller
    /// trials on the same objects: same spec, same outcome).
    pub fn test_arms(&self) -> u64 {
        u64::from(self.runs) + 5
    }

    /// Models phase: `model_trials` × 4 controllers × 3 families, each grasp run to
    /// convergence and once per [`STOP_GRID`] threshold.
    pub fn model_phase_trials(&self) -> u64 {
        self.model_grasps() * (1 + STOP_GRID.len() as u64)
    }

    /// The models phase's grasps run to convergence: `model_trials` × 4 × 3.
    pub fn model_grasps(&self) -> u64 {
        u64::from(self.model_trials) * 4 * 3
    }

    pub fn learning_phase_trials(&self) -> u64 {
        u64::from(self.runs) * u64::from(self.learning_trials)
    }

    /// The test phase's first stage: every arm that runs trials, on `test_trials` objects.
    pub fn test_phase_trials(&self) -> u64 {
        u64::from(self.test_trials) * self.test_arms()
    }

    /// The test phase's second stage re-runs one learned episode per group of identical ones
    /// with the lift/shake test: at most one per learned test episode.
    pub fn shake_bound(&self) -> u64 {
        u64::from(self.runs) * u64::from(self.test_trials)
    }

    /// Every phase but the second test stage.
    pub fn total_trials(&self) -> u64 {
        self.model_phase_trials() + self.learning_phase_trials() + self.test_phase_trials()
    }

    pub fn validate(&self) -> Result<(), crate::ProtocolError> {
        let range = |name: &str, v: u32, lo: u32, hi: u32| check_int("haptic", name, v, lo, hi);
        range("model_trials", self.model_trials, 1, 10_000)?;
        range("runs", self.runs, 1, 100)?;
        range("learning_trials", self.learning_trials, 1, 100_000)?;
        range("test_trials", self.test_trials, 1, 10_000)?;
        range("in_flight", self.in_flight, 1, 64)?;
        range("max_probes", self.max_probes, 1, 1000)?;
        range("bands_per_decade", self.bands_per_decade, 0, 10)?;
        range("state_bands", self.state_bands, 0, 10)?;
        let real = |name: &str, v: f64, lo: f64, hi: f64, open_lo: bool| {
            check_real("haptic", name, v, lo, hi, open_lo)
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

/// The haptic kind's keys: the `[haptic]` table (the full configuration when absent).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HapticKindParams {
    #[serde(default)]
    pub haptic: HapticParams,
}

impl Params for HapticKindParams {
    fn validate(&self) -> Result<(), crate::ProtocolError> {
        self.haptic.validate()
    }
    fn total(&self) -> u64 {
        self.haptic.total_trials() + self.haptic.shake_bound()
    }
}

pub static BUILTINS: &[Builtin] = &[
    Builtin {
        name: "haptic-quick",
        doc: "the haptic learning experiment, 3 runs × 600 learning trials (about 20 s on 2 cores)",
        params: || {
            KindParams::Haptic(HapticKindParams {
                haptic: HapticParams::quick(),
            })
        },
    },
    Builtin {
        name: "haptic-full",
        doc: "the paper's configuration: 420 model grasps (each also re-run at 6 ε thresholds), 15 runs × 1,600 learning trials, 100 test trials per arm",
        params: || KindParams::Haptic(HapticKindParams::default()),
    },
];

/// Summary statistics of a set of trials.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Stats {
    pub n: u64,
    /// Fraction with score 1 − μ₀ > 0.7.
    pub above_07: f64,
    pub mean: f64,
    pub variance: f64,
    pub median_probes: f64,
    /// Fraction of lift/shake successes among the tested grasps.
    pub shake_success: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReportRow {
    pub arm: String,
    /// `all` or an object family.
    pub family: String,
    pub stats: Stats,
    /// Per-run statistics (learned arm only): the spread across runs.
    pub runs: Vec<Stats>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurveEntry {
    pub family: ObjectFamily,
    pub score: f64,
    pub probes: u32,
}

/// A models-phase trace kept for the phase portraits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PortraitTrace {
    pub family: ObjectFamily,
    pub controller: ContactSubset,
    pub mu0: Option<f64>,
    /// (ε, ε̇) per probe (the first point of the run dropped, as for the fit).
    pub points: Vec<[f64; 2]>,
}

/// The ε thresholds the models phase tries for the ε-threshold arm: half-decades over the ε
/// the controllers visit (a 3-contact ε ranges over 0 to 9; converged grasps end near
/// 0.01–1). Each models-phase grasp also runs once per threshold, stopped early.
pub const STOP_GRID: [f64; 6] = [0.01, 0.03, 0.1, 0.3, 1.0, 3.0];

/// The ε-threshold arm's threshold for one family, chosen on the models phase: of τ = 0 (run
/// to convergence, as the oracle does) and [`STOP_GRID`], the τ with the best mean
/// probe-discounted score `γ_probe^probes × score` of the oracle controller's models-phase
/// grasps stopped at the first probe where every finger touches and ε < τ (docs/haptic.md,
/// "The ε-threshold arm").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StopThreshold {
    /// 0: never stop early.
    pub tau: f64,
    /// Mean probe-discounted score at `tau` on the models phase.
    pub value: f64,
    /// The same for τ = 0.
    pub value_converged: f64,
    pub median_probes: f64,
    pub median_probes_converged: f64,
    /// Models-phase grasps of the oracle's controller on the family.
    pub trials: u32,
}

/// The haptic experiment's results (the `report` model, `prehend/models/<id>/report`). The
/// fitted dynamic models are the `dynamic-models` model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HapticReport {
    pub params: HapticParams,
    pub seed: u64,
    pub phase: String,
    pub complete: bool,
    pub models_kept: u64,
    pub model_runs: u64,
    pub oracle: BTreeMap<String, String>,
    /// Per family, the ε-threshold arm's threshold (empty before the models phase ends).
    #[serde(default)]
    pub thresholds: BTreeMap<String, StopThreshold>,
    pub models_phase: Vec<ReportRow>,
    pub rows: Vec<ReportRow>,
    /// Per run, its learning episodes in episode order.
    pub curves: Vec<Vec<CurveEntry>>,
    pub portraits: Vec<PortraitTrace>,
    /// Failed trials per phase.
    pub failed: [u64; 3],
}

/// A `prehend/policies/<id>/haptic` query.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyQuery {
    /// Learning run whose table answers (default 0).
    #[serde(default)]
    pub run: u32,
    /// The running controller; `null` or absent for the start state.
    #[serde(default)]
    pub controller: Option<ContactSubset>,
    /// A membership pattern (model ids)…
    #[serde(default)]
    pub pattern: Option<Vec<u32>>,
    /// …or a raw (ε, ε̇) history of `controller`.
    #[serde(default)]
    pub history: Option<Vec<[f64; 2]>>,
    /// With a pattern: the band of the latest ε, when the experiment's states carry one
    /// (`state_bands` > 0; a history gives it).
    #[serde(default)]
    pub band: Option<i16>,
}

/// The answer to a [`PolicyQuery`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyReply {
    pub run: u32,
    /// Episodes absorbed by the answering table.
    pub episodes: u64,
    pub state: WireState,
    /// Values in action order T1, T2, 12, T12, terminate.
    pub values: [f64; 5],
    /// The action names, in the order of `values`.
    pub actions: Vec<String>,
    pub greedy: String,
    pub unvisited: bool,
}

impl crate::trial::TrialType for HapticEpisodeSpec {
    const NAME: &'static str = "haptic";
    type Outcome = HapticEpisodeOutcome;
    fn check(&self, o: &HapticEpisodeOutcome) -> Result<(), String> {
        check_episode(self, o)
    }
    fn model_refs(&self) -> Vec<&ModelRef> {
        self.policy.refs()
    }
    fn grasp(&self) -> Option<&crate::grasp::GraspSpec> {
        Some(&self.grasp)
    }
}

impl HapticEpisodeOutcome {
    /// "timed out", or the score against the 0.7 the paper counts as a good grasp.
    pub fn category(&self) -> String {
        if self.timed_out {
            "timed out"
        } else if self.score >= 0.7 {
            "score ≥ 0.7"
        } else {
            "score < 0.7"
        }
        .into()
    }
}

impl crate::trial::TrialResult for HapticEpisodeOutcome {
    const NAME: &'static str = "haptic";
    fn category(&self) -> String {
        HapticEpisodeOutcome::category(self)
    }
    fn trace(&self) -> Option<&[crate::grasp::TracePoint]> {
        Some(&self.trace)
    }
}

fn check_episode(h: &HapticEpisodeSpec, o: &HapticEpisodeOutcome) -> Result<(), String> {
    ensure((o.run, o.index) == (h.run, h.index), || {
        format!(
            "run {} episode {} answers run {} episode {}",
            o.run, o.index, h.run, h.index
        )
    })?;
    let budget = h.grasp.max_probes;
    probes_and_trace(
        budget,
        o.probes,
        o.segments.len(),
        &o.trace,
        o.mu0,
        o.shake.as_ref(),
    )?;
    in_range("score", o.score, -1.0, 1.0)?;
    // Decisions may spend no probe, so allow twice the budget (and a few) of each.
    let decisions = 2 * budget as usize + 8;
    ensure(o.segments.len() <= decisions, || {
        format!("{} segments", o.segments.len())
    })?;
    ensure(o.transitions.len() <= decisions, || {
        format!("{} transitions", o.transitions.len())
    })?;
    for t in &o.transitions {
        in_range("transition reward", t.reward, -1.0, 1.0)?;
        ensure(t.probes <= budget && t.action < 5, || {
            format!(
                "a transition of action {} over {} probes",
                t.action, t.probes
            )
        })?;
    }
    Ok(())
}
