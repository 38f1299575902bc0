//! The `haptic` experiment (seeds 000/001): dynamic models of the four grasp controllers, a
//! Q-learned controller-switching policy per independent run, and a test against the native
//! controllers and an oracle. See `docs/haptic.md`.
//!
//! # Phases
//! 0. **models**: `model_trials` native grasps × 4 controllers × 3 families; every run's trace
//!    is fitted and merged into the [`ModelLibrary`] in item order. At the end of the phase the
//!    library is frozen and the **oracle** controller of each family is chosen: the controller
//!    with the highest mean score in this phase (ties: fewer median probes, then lower index).
//! 1. **learning**: `runs` independent Q-tables, `learning_trials` episodes each. Episode `t`
//!    of a run explores with the run's table as it stood after exactly
//!    [`Haptic::table_version`]`(t)` episodes (`t + 1 − in_flight`, rounded down to a multiple of
//!    the snapshot stride): the policy is stored once as model `policy` and each table version
//!    as model `q-run<r>`, and the episode's spec refers to them (workers fetch a version once
//!    and cache it). Episodes are absorbed in item order, so which version an episode sees never
//!    depends on commit timing: the same spec and seed give the same tables bit for bit.
//!    Runs are interleaved so that every worker stays busy.
//! 2. **test**: `test_trials` objects (families in turn, geometry and pose from the seed) shared
//!    by every arm: each run's greedy policy, a random native controller, each fixed controller,
//!    the oracle, and the oracle's controller stopped early by an ε threshold chosen on the
//!    models phase (`threshold`). Every final grasp takes the lift/shake test. The random native controller
//!    and the oracle pick one of the fixed controllers per object, and that controller's
//!    fixed-arm trial on the same object *is* their trial (same spec, deterministic outcome), so
//!    only the learned, fixed and threshold arms are run: `test_trials × (runs + 5)` trials. The learned
//!    episodes run without the physical test first; then one episode per (object, controller
//!    sequence) group runs again with it, and its lift/shake result holds for the whole group.
//!
//! Everything is absorbed in item order and is a pure function of the trial log.
//!
//! The code is split by job: `plan` (item specs and planning), `absorb` (learning from
//! outcomes), `summary` (statistics, the report and scores), `serve` (models and the policy
//! query) and `document` (the report's tables and figures).

mod absorb;
mod checkpoint;
mod document;
mod plan;
mod serve;
mod summary;
#[cfg(test)]
mod tests;
mod threshold;

pub use absorb::from_wire;
pub use summary::{median, stats};

use std::collections::{BTreeMap, BTreeSet};

use prehend_learn::dynamic_model::{MergeConfig, ModelLibrary};
use prehend_learn::kinds::haptic::HapticPolicy;
use prehend_learn::qlearning::{HapticState, QConfig, QTable};
use prehend_learn::supervisor::{Rule, Supervisor};
use prehend_protocol::ErrorReply;
use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::grasp::{ContactSubset, GraspOutcome, GraspSpec, ObjectFamily};
use prehend_protocol::kinds::haptic::{HapticEpisodeSpec, HapticParams, PortraitTrace};
use prehend_protocol::report::Document;
use prehend_protocol::trial::TrialSpec;
use serde::{Deserialize, Serialize};

use super::{Committed, Effects, Endpoint, Experiment, Plan, PlanCtx, Planned, Served, mix};

impl super::Kind for prehend_protocol::kinds::haptic::HapticKindParams {
    fn create(&self, spec: &ExperimentSpec) -> Result<Box<dyn Experiment>, String> {
        Ok(Box::new(Haptic::new(spec)?))
    }
}

const PHASES: [&str; 3] = ["models", "learning", "test"];
/// Salts of the per-phase seed streams.
const SALT_MODELS: u64 = 0x6d6f_6465_6c73;
const SALT_TEST: u64 = 0x7465_7374;
const SALT_EXPLORE: u64 = 0x6578_706c;
/// Model-phase traces kept per (family, controller) for the phase portraits.
const PORTRAIT_TRACES: usize = 6;
/// The policy without its table (library, supervisor, state bands), stored once.
pub const POLICY_MODEL: &str = "policy";
/// Moving-average window of the learning curves.
pub const CURVE_WINDOW: usize = 10;

/// A controller segment as the lift/shake groups tell episodes apart: (controller, probes).
type SegmentKey = (ContactSubset, u32);

/// A test-phase arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Arm {
    Learned(u32),
    Native,
    Fixed(ContactSubset),
    Oracle,
    /// The oracle's controller stopped by the family's ε threshold (chosen on the models phase).
    Threshold,
}

impl Arm {
    pub fn label(&self) -> String {
        match self {
            Arm::Learned(r) => format!("learned/run{r}"),
            Arm::Native => "native-random".into(),
            Arm::Fixed(c) => format!("fixed-{}", c.as_str()),
            Arm::Oracle => "oracle".into(),
            Arm::Threshold => "epsilon-threshold".into(),
        }
    }
}

/// One finished trial, as the summaries need it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrialResult {
    pub family: ObjectFamily,
    pub score: f64,
    pub probes: u32,
    /// Lift/shake success, when tested.
    pub shake: Option<bool>,
}

impl TrialResult {
    /// A grasp trial's result; the object comes from the spec the coordinator planned, never
    /// from the report, and a lift/shake result counts only where the spec asked for one.
    pub fn of_grasp(g: &GraspSpec, o: &GraspOutcome) -> Self {
        Self {
            family: g.object.family,
            score: prehend_learn::quality::score(o.mu0.unwrap_or(f64::INFINITY)),
            probes: o.probes,
            shake: o.shake.filter(|_| g.physical_test).map(|s| s.success),
        }
    }
}

#[derive(Clone, Serialize, Deserialize)]
struct RunState {
    table: QTable,
    /// States updated since the table's last stored version: the next delta's entries.
    touched: BTreeSet<HapticState>,
    planned: u32,
    /// Episodes absorbed (in item order): the table's version.
    committed: u32,
    /// (family, score, probes) per absorbed episode, in episode order.
    curve: Vec<(ObjectFamily, f64, u32)>,
    failed: u32,
}

pub struct Haptic {
    params: HapticParams,
    seed: u64,
    phase: u32,
    planned: [u64; 3],
    committed: [u64; 3],
    failed: [u64; 3],
    library: ModelLibrary,
    model_results: BTreeMap<(u8, ContactSubset), Vec<TrialResult>>,
    portraits: Vec<PortraitTrace>,
    oracle: BTreeMap<u8, ContactSubset>,
    /// Models-phase grasps stopped by threshold `STOP_GRID[k]`, per (family, controller, k).
    stop_results: BTreeMap<(u8, ContactSubset, u8), Vec<TrialResult>>,
    /// Per family, the ε threshold of the `Threshold` arm (chosen with the oracle).
    thresholds: BTreeMap<u8, prehend_protocol::kinds::haptic::StopThreshold>,
    runs: Vec<RunState>,
    test: BTreeMap<Arm, Vec<TrialResult>>,
    /// Arm of each test item, in planning order.
    test_arms: Vec<Arm>,
    /// Index into `test[Learned(run)]` of the result of (run, object j).
    learned_index: BTreeMap<(u32, u32), usize>,
    /// Learned test episodes grouped by (object j, segments as (controller, probes)): the same
    /// controllers stopped after the same probes on one object reach the same final grasp
    /// (deterministic simulation). The probes matter: a policy may stop a controller mid-run.
    sequences: BTreeMap<(u32, Vec<SegmentKey>), Vec<u32>>,
    /// The lift/shake trials of the learned arms, one per group, in planning order (known once
    /// every first-stage test trial is committed).
    shake_groups: Option<Vec<(u32, Vec<u32>)>>,
    /// Outcomes absorbed, all phases.
    absorbed: u64,
    /// Learning episodes absorbed over all runs (the q-table model's version).
    episodes: u64,
    /// Set when restored items do not follow this build's item layout (a store written by an
    /// older build): the experiment then fails with this message instead of running on.
    layout_error: Option<String>,
}

/// The experiment's Q-learning parameters: the `[haptic]` table's `gamma` (default 1 per
/// decision), `gamma_probe` (0.95 per probe), `q_init` (1, optimistic) and `alpha_min` (0.02),
/// and a **temperature schedule scaled to the run length**: `e_τ = learning_trials / 4`, so
/// every configuration ends at τ ≈ 0.029 (the learn default `e_τ = 400` is the full 1,600-trial
/// run's). Why these values: docs/haptic.md.
pub fn q_config(p: &HapticParams) -> QConfig {
    QConfig {
        gamma: p.gamma,
        gamma_probe: p.gamma_probe,
        alpha_min: p.alpha_min,
        q_init: p.q_init,
        tau_episodes: (f64::from(p.learning_trials) / 4.0).max(1.0),
        ..QConfig::default()
    }
}

/// The experiment's supervisor: seed 000's rules (probe budget, ≥ 2 contacts to terminate, no
/// terminate at the start, controllers need their fingers), plus by default
/// `SwitchOnlyWhenConverged` (mid-run decisions are continue-or-stop; finger gaits switch at
/// equilibria), and `TerminateOnlyWhenConverged` when `terminate_early = false`.
pub fn supervisor(p: &HapticParams) -> Supervisor {
    let mut s = Supervisor::seed000();
    if !p.terminate_early {
        s.rules.push(Rule::TerminateOnlyWhenConverged);
    }
    if !p.switch_early {
        s.rules.push(Rule::SwitchOnlyWhenConverged);
    }
    s
}

fn fam(f: ObjectFamily) -> u8 {
    ObjectFamily::SEED000
        .iter()
        .position(|x| *x == f)
        .unwrap_or(0) as u8
}

fn fam_name(i: u8) -> &'static str {
    ObjectFamily::SEED000[i as usize % 3].as_str()
}

fn family_of(i: u64) -> ObjectFamily {
    ObjectFamily::SEED000[(i % 3) as usize]
}

impl Haptic {
    pub fn new(spec: &ExperimentSpec) -> Result<Self, String> {
        let p: &prehend_protocol::kinds::haptic::HapticKindParams = spec
            .params
            .view()
            .ok_or_else(|| format!("not a haptic experiment: {}", spec.kind()))?;
        Self::from_params(p.haptic.clone(), spec.seed)
    }

    /// The experiment of these parameters and master seed (also run inside the vision kind).
    pub fn from_params(params: HapticParams, seed: u64) -> Result<Self, String> {
        params.validate().map_err(|e| e.to_string())?;
        let library = ModelLibrary::new(MergeConfig {
            delta: params.merge_delta,
            bands_per_decade: params.bands_per_decade,
            ..MergeConfig::default()
        })
        .map_err(|e| e.to_string())?;
        let runs = (0..params.runs)
            .map(|_| {
                let table = QTable::new(q_config(&params)).map_err(|e| e.to_string())?;
                Ok(RunState {
                    touched: BTreeSet::new(),
                    table,
                    planned: 0,
                    committed: 0,
                    curve: Vec::new(),
                    failed: 0,
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        Ok(Self {
            test_arms: plan::test_arms(&params),
            params,
            seed,
            phase: 0,
            planned: [0; 3],
            committed: [0; 3],
            failed: [0; 3],
            library,
            model_results: BTreeMap::new(),
            portraits: Vec::new(),
            oracle: BTreeMap::new(),
            stop_results: BTreeMap::new(),
            thresholds: BTreeMap::new(),
            runs,
            test: BTreeMap::new(),
            learned_index: BTreeMap::new(),
            sequences: BTreeMap::new(),
            shake_groups: None,
            absorbed: 0,
            episodes: 0,
            layout_error: None,
        })
    }

    fn phase_total(&self, phase: u32) -> u64 {
        let p = &self.params;
        match phase {
            0 => p.model_phase_trials(),
            1 => p.learning_phase_trials(),
            _ => p.test_phase_trials(),
        }
    }

    fn grasp(&self, seed: u64, family: ObjectFamily, c: ContactSubset) -> GraspSpec {
        let mut g = GraspSpec::seed000(seed, family, c);
        g.max_probes = self.params.max_probes;
        g.convergence_delta = self.params.convergence_delta;
        g
    }

    pub fn params(&self) -> &HapticParams {
        &self.params
    }

    /// Every learning episode is absorbed: the runs' final tables are stored.
    pub fn policies_final(&self) -> bool {
        self.phase >= 2
    }

    /// The reference to `run`'s final policy (stored once the learning phase is absorbed).
    pub fn final_policy(&self, run: u32) -> prehend_protocol::kinds::haptic::PolicyRef {
        self.policy_ref(run, self.params.learning_trials)
    }

    /// The policy snapshot of `run` as it stands.
    pub fn policy_of(&self, run: usize) -> Option<HapticPolicy> {
        let r = self.runs.get(run)?;
        Some(HapticPolicy {
            library: self.library.clone(),
            table: r.table.clone(),
            supervisor: supervisor(&self.params),
            state_bands: self.params.state_bands,
        })
    }
}

impl Experiment for Haptic {
    fn phases(&self) -> Vec<String> {
        PHASES.iter().map(|s| s.to_string()).collect()
    }

    fn phase(&self) -> u32 {
        self.phase.min(2)
    }

    /// Until the learned test episodes are grouped, the second test stage counts at its upper
    /// bound (one lift/shake trial per learned episode), as the spec's total does.
    fn total(&self) -> u64 {
        let shakes = match &self.shake_groups {
            Some(g) => g.len() as u64,
            None => self.params.shake_bound(),
        };
        self.params.total_trials() + shakes
    }

    fn restore(&mut self, item: u64, planned: &Planned) {
        let ph = planned.phase.min(2) as usize;
        // Items below `phase_total(0)` are the models phase's, and only they are.
        if (ph == 0) != (item < self.phase_total(0)) && self.layout_error.is_none() {
            self.layout_error = Some(format!(
                "item {item} of this haptic experiment was planned in phase {ph}, where this build plans the {} phase: an older Prehend planned it (before the models phase re-ran its grasps at ε thresholds). Its trial log is kept as it is; submit the spec again to run it with this build",
                if item < self.phase_total(0) {
                    "models"
                } else {
                    "learning or test"
                }
            ));
        }
        self.planned[ph] += 1;
        if let (1, Some(h)) = (ph, planned.spec.view::<HapticEpisodeSpec>())
            && let Some(r) = self.runs.get_mut(h.run as usize)
        {
            r.planned += 1;
        }
    }

    fn plan(&mut self, ctx: PlanCtx, out: &mut Effects) -> Result<Plan, String> {
        if let Some(e) = &self.layout_error {
            return Err(e.clone());
        }
        self.plan_next(ctx.outstanding, out)
    }

    fn absorb(&mut self, c: &Committed, out: &mut Effects) {
        self.absorb_one(c, out)
    }

    fn checkpoint(&self) -> Option<Vec<u8>> {
        Some(self.checkpoint_bytes())
    }

    fn resume(&mut self, bytes: &[u8]) -> Result<(), String> {
        self.resume_from(bytes)
    }

    /// Each learning run is a stream of its own: runs learn independent tables, so one run's
    /// slow episode never holds up another's. The models and test phases, whose statistics
    /// pool every item, are one stream in item order.
    fn stream(&self, phase: u32, spec: &TrialSpec) -> u32 {
        match (phase, spec.view::<HapticEpisodeSpec>()) {
            (1, Some(h)) => 1 + h.run,
            _ => 0,
        }
    }

    fn scores(&self) -> BTreeMap<String, f64> {
        self.score_table()
    }

    fn served(&self) -> Vec<Served> {
        let model = |name| Served {
            name,
            endpoint: Endpoint::Model,
        };
        vec![
            model("dynamic-models"),
            model("q-table"),
            model("report"),
            Served {
                name: "haptic",
                endpoint: Endpoint::Policy,
            },
        ]
    }

    fn model(&self, name: &str) -> Option<(u64, String)> {
        self.model_json(name)
    }

    fn policy(&self, name: &str, query: &[u8]) -> Result<Vec<u8>, ErrorReply> {
        self.answer(name, query)
    }

    fn document(&self) -> Document {
        let mut doc = document::document(&self.report(), &self.library);
        if let Some(e) = &self.layout_error {
            doc.blocks.insert(
                0,
                prehend_protocol::report::Block::Text(format!("**Not valid:** {e}.")),
            );
        }
        doc
    }
}
