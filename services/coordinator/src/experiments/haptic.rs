//! The `haptic` experiment (seeds 000/001): dynamic models of the four grasp controllers, a
//! Q-learned controller-switching policy per independent run, and a test against the native
//! controllers and an oracle. See `docs/haptic.md`.
//!
//! # Phases
//! 0. **models**: `model_trials` native grasps × 4 controllers × 3 families; every run's trace
//!    is fitted and merged into the [`ModelLibrary`] in commit order. At the end of the phase the
//!    library is frozen and the **oracle** controller of each family is chosen: the controller
//!    with the highest mean score in this phase (ties: fewer median probes, then lower index).
//! 1. **learning**: `runs` independent Q-tables, `learning_trials` episodes each. Each planned
//!    episode carries a snapshot of its run's table as committed so far; at most `in_flight`
//!    episodes of a run are outstanding, so a snapshot misses at most `in_flight − 1` of the run's
//!    earlier episodes (the staleness is bounded and recorded in the spec, so replay is exact).
//!    Runs are interleaved so that every worker stays busy.
//! 2. **test**: `test_trials` objects (families in turn, geometry and pose from the seed) shared
//!    by every arm: each run's greedy policy, a random native controller, each fixed controller
//!    and the oracle. Every final grasp takes the lift/shake test. The random native controller
//!    and the oracle pick one of the fixed controllers per object, and that controller's
//!    fixed-arm trial on the same object *is* their trial (same spec, deterministic outcome), so
//!    only the learned and fixed arms are run: `test_trials × (runs + 4)` trials. The learned
//!    episodes run without the physical test first; then one episode per (object, controller
//!    sequence) group runs again with it, and its lift/shake result holds for the whole group.
//!
//! Everything is absorbed in commit order and is a pure function of the trial log.

use std::collections::BTreeMap;

use prehend_learn::dynamic_model::{MergeConfig, ModelLibrary, split_trace};
use prehend_learn::membership::Pattern;
use prehend_learn::policy::HapticPolicy;
use prehend_learn::qlearning::{HapticState, QConfig, QTable, Transition};
use prehend_learn::quality;
use prehend_learn::supervisor::{Action, ActionMask, Rule, Supervisor};
use prehend_protocol::ErrorReply;
use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::grasp::{ContactSubset, GraspSpec, ObjectFamily};
use prehend_protocol::haptic::{
    Chooser, HapticEpisodeSpec, HapticParams, WireState, WireTransition,
};
use prehend_protocol::public::CurvePoint;
use prehend_protocol::trial::{TrialOutcome, TrialSpec};
use serde::{Deserialize, Serialize};

use super::trials::mix;
use super::{Committed, Experiment, Plan, Planned};

const PHASES: [&str; 3] = ["models", "learning", "test"];
/// Salts of the per-phase seed streams.
const SALT_MODELS: u64 = 0x6d6f_6465_6c73;
const SALT_TEST: u64 = 0x7465_7374;
const SALT_EXPLORE: u64 = 0x6578_706c;
/// Model-phase traces kept per (family, controller) for the phase portraits.
const PORTRAIT_TRACES: usize = 6;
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
}

impl Arm {
    pub fn label(&self) -> String {
        match self {
            Arm::Learned(r) => format!("learned/run{r}"),
            Arm::Native => "native-random".into(),
            Arm::Fixed(c) => format!("fixed-{}", c.as_str()),
            Arm::Oracle => "oracle".into(),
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

pub fn stats<'a>(results: impl IntoIterator<Item = &'a TrialResult>) -> Stats {
    let v: Vec<&TrialResult> = results.into_iter().collect();
    if v.is_empty() {
        return Stats::default();
    }
    let n = v.len() as f64;
    let mean = v.iter().map(|r| r.score).sum::<f64>() / n;
    let variance = v.iter().map(|r| (r.score - mean).powi(2)).sum::<f64>() / n;
    let mut probes: Vec<f64> = v.iter().map(|r| f64::from(r.probes)).collect();
    let shaken: Vec<bool> = v.iter().filter_map(|r| r.shake).collect();
    Stats {
        n: v.len() as u64,
        above_07: v.iter().filter(|r| r.score > 0.7).count() as f64 / n,
        mean,
        variance,
        median_probes: median(&mut probes),
        shake_success: if shaken.is_empty() {
            0.0
        } else {
            shaken.iter().filter(|s| **s).count() as f64 / shaken.len() as f64
        },
    }
}

pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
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

struct RunState {
    table: QTable,
    planned: u32,
    committed: u32,
    /// (family, score, probes) per committed episode, in commit order.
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
    log_position: u64,
    /// Learning episodes absorbed over all runs (the q-table model's version).
    episodes: u64,
}

/// The experiment's Q-learning parameters: the `[haptic]` table's `gamma` (default 1 per
/// decision), `gamma_probe` (0.97 per probe), `q_init` (1, optimistic) and `alpha_min` (0.02),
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
        let params = spec.haptic_params();
        params.validate().map_err(|e| e.to_string())?;
        let library = ModelLibrary::new(MergeConfig {
            delta: params.merge_delta,
            bands_per_decade: params.bands_per_decade,
            ..MergeConfig::default()
        })
        .map_err(|e| e.to_string())?;
        let runs = (0..params.runs)
            .map(|_| {
                Ok(RunState {
                    table: QTable::new(q_config(&params)).map_err(|e| e.to_string())?,
                    planned: 0,
                    committed: 0,
                    curve: Vec::new(),
                    failed: 0,
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        Ok(Self {
            test_arms: test_arms(&params),
            params,
            seed: spec.seed,
            phase: 0,
            planned: [0; 3],
            committed: [0; 3],
            failed: [0; 3],
            library,
            model_results: BTreeMap::new(),
            portraits: Vec::new(),
            oracle: BTreeMap::new(),
            runs,
            test: BTreeMap::new(),
            learned_index: BTreeMap::new(),
            sequences: BTreeMap::new(),
            shake_groups: None,
            log_position: 0,
            episodes: 0,
        })
    }

    fn phase_total(&self, phase: u32) -> u64 {
        let p = &self.params;
        match phase {
            0 => u64::from(p.model_trials) * 12,
            1 => u64::from(p.runs) * u64::from(p.learning_trials),
            _ => u64::from(p.test_trials) * p.test_arms(),
        }
    }

    fn grasp(&self, seed: u64, family: ObjectFamily, c: ContactSubset) -> GraspSpec {
        let mut g = GraspSpec::seed000(seed, family, c);
        g.max_probes = self.params.max_probes;
        g.convergence_delta = self.params.convergence_delta;
        g
    }

    fn model_item(&self, i: u64) -> TrialSpec {
        let n = u64::from(self.params.model_trials);
        let family = ObjectFamily::SEED000[(i / (4 * n)) as usize % 3];
        let c = ContactSubset::ALL[((i / n) % 4) as usize];
        TrialSpec::Grasp(self.grasp(mix(self.seed ^ SALT_MODELS, i), family, c))
    }

    fn run_seed(&self, run: u32) -> u64 {
        mix(self.seed, 1_000_000 + u64::from(run))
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

    fn learning_item(&self, run: u32, index: u32) -> TrialSpec {
        let rs = self.run_seed(run);
        let t = u64::from(index);
        let family = family_of(mix(rs, t ^ 0x5a5a));
        let policy = self
            .policy_of(run as usize)
            .map(|p| encode(&p))
            .unwrap_or_default();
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

    fn test_item(&self, k: u64) -> TrialSpec {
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
                policy: self
                    .policy_of(run as usize)
                    .map(|p| encode(&p))
                    .unwrap_or_default(),
                switch_mid_run: self.params.switch_mid_run,
            }),
            Arm::Fixed(c) => TrialSpec::Grasp(physical(self.grasp(seed, family, c))),
            // Never planned: these arms reuse the fixed-controller trials (see `absorb_test`).
            Arm::Native | Arm::Oracle => {
                TrialSpec::Grasp(physical(self.grasp(seed, family, ContactSubset::T12)))
            }
        }
    }

    /// The second test stage: group `g`'s episode again (the spec of its first run), with the
    /// lift/shake test of its final grasp.
    fn shake_item(&self, g: usize) -> TrialSpec {
        let Some((j, runs)) = self.shake_groups.as_ref().and_then(|v| v.get(g)) else {
            return TrialSpec::Null;
        };
        let run = runs.first().copied().unwrap_or(0);
        let k = u64::from(run) * u64::from(self.params.test_trials) + u64::from(*j);
        match self.test_item(k) {
            TrialSpec::Haptic(mut h) => {
                h.grasp.physical_test = true;
                TrialSpec::Haptic(h)
            }
            other => other,
        }
    }

    fn shake_total(&self) -> u64 {
        self.shake_groups.as_ref().map_or(0, |g| g.len() as u64)
    }

    /// Freezes the library and picks the oracle's controllers (end of the models phase).
    fn finish_models(&mut self) {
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
                self.oracle.insert(fam(family), c);
            }
        }
        self.phase = 1;
    }

    fn advance_phase(&mut self) {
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
                self.finish_models();
            } else {
                self.phase += 1;
            }
        }
    }

    fn absorb_model(&mut self, spec: &TrialSpec, result: &Result<TrialOutcome, String>) {
        let (TrialSpec::Grasp(g), Ok(TrialOutcome::Grasp(o))) = (spec, result) else {
            self.failed[0] += 1;
            return;
        };
        let family = g.object.family;
        let c = g.controllers.first().copied().unwrap_or(ContactSubset::T12);
        self.model_results
            .entry((fam(family), c))
            .or_default()
            .push(TrialResult {
                family,
                score: quality::score(o.mu0.unwrap_or(f64::INFINITY)),
                probes: o.probes,
                shake: None,
            });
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

    fn absorb_learning(
        &mut self,
        spec: &TrialSpec,
        result: &Result<TrialOutcome, String>,
    ) -> Vec<CurvePoint> {
        let TrialSpec::Haptic(h) = spec else {
            self.failed[1] += 1;
            return Vec::new();
        };
        let Some(run) = self.runs.get_mut(h.run as usize) else {
            self.failed[1] += 1;
            return Vec::new();
        };
        run.committed += 1;
        let Ok(TrialOutcome::Haptic(o)) = result else {
            run.failed += 1;
            self.failed[1] += 1;
            return Vec::new();
        };
        let transitions: Option<Vec<Transition>> = o.transitions.iter().map(from_wire).collect();
        match transitions {
            Some(ts) => {
                if let Err(e) = run.table.absorb_episode(&ts) {
                    tracing::warn!(run = h.run, "episode not absorbed: {e}");
                }
            }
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
        vec![
            CurvePoint {
                series: "score".into(),
                x,
                y: ma(None),
            },
            CurvePoint {
                series: format!("score/{}", family.as_str()),
                x,
                y: ma(Some(family)),
            },
        ]
    }

    fn absorb_test(
        &mut self,
        item_in_phase: u64,
        result: &Result<TrialOutcome, String>,
        spec: &TrialSpec,
    ) {
        let Some(&arm) = self.test_arms.get(item_in_phase as usize) else {
            return;
        };
        let r = match (spec, result) {
            (TrialSpec::Grasp(g), Ok(TrialOutcome::Grasp(o))) => TrialResult {
                family: g.object.family,
                score: quality::score(o.mu0.unwrap_or(f64::INFINITY)),
                probes: o.probes,
                shake: o.shake.map(|s| s.success),
            },
            (_, Ok(TrialOutcome::Haptic(o))) => TrialResult {
                family: o.family,
                score: o.score,
                probes: o.probes,
                shake: o.shake.map(|s| s.success),
            },
            _ => {
                self.failed[2] += 1;
                return;
            }
        };
        if let (Arm::Learned(run), Ok(TrialOutcome::Haptic(o))) = (arm, result) {
            let j = o.index;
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
        let Ok(TrialOutcome::Haptic(o)) = result else {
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

    /// The learned arm pooled over runs.
    fn learned(&self) -> Vec<TrialResult> {
        self.test
            .iter()
            .filter(|(a, _)| matches!(a, Arm::Learned(_)))
            .flat_map(|(_, v)| v.iter().copied())
            .collect()
    }

    /// The report data served as the `report` model.
    pub fn report(&self) -> Report {
        let mut rows = Vec::new();
        let mut arms: Vec<(String, Vec<TrialResult>, Vec<Vec<TrialResult>>)> = Vec::new();
        let per_run: Vec<Vec<TrialResult>> = (0..self.params.runs)
            .map(|r| self.test.get(&Arm::Learned(r)).cloned().unwrap_or_default())
            .collect();
        arms.push(("learned".into(), self.learned(), per_run));
        for (a, v) in &self.test {
            if !matches!(a, Arm::Learned(_)) {
                arms.push((a.label(), v.clone(), Vec::new()));
            }
        }
        for (label, all, runs) in &arms {
            for family in [
                None,
                Some(ObjectFamily::Cylinder),
                Some(ObjectFamily::RectPrism),
                Some(ObjectFamily::TriPrism),
            ] {
                let keep = |r: &&TrialResult| family.is_none_or(|f| r.family == f);
                let s = stats(all.iter().filter(keep));
                let per: Vec<Stats> = runs.iter().map(|v| stats(v.iter().filter(keep))).collect();
                rows.push(ReportRow {
                    arm: label.clone(),
                    family: family.map_or("all", |f| f.as_str()).to_string(),
                    stats: s,
                    runs: per,
                });
            }
        }
        Report {
            params: self.params.clone(),
            seed: self.seed,
            phase: PHASES[self.phase.min(2) as usize].to_string(),
            complete: self.phase >= 3,
            models_kept: self.library.models.len() as u64,
            model_runs: self.library.runs_absorbed,
            oracle: self
                .oracle
                .iter()
                .map(|(f, c)| (fam_name(*f).to_string(), c.as_str().to_string()))
                .collect(),
            models_phase: self
                .model_results
                .iter()
                .map(|((f, c), v)| ReportRow {
                    arm: format!("native-{}", c.as_str()),
                    family: fam_name(*f).to_string(),
                    stats: stats(v),
                    runs: Vec::new(),
                })
                .collect(),
            rows,
            curves: self
                .runs
                .iter()
                .map(|r| {
                    r.curve
                        .iter()
                        .map(|(f, s, p)| CurveEntry {
                            family: *f,
                            score: *s,
                            probes: *p,
                        })
                        .collect()
                })
                .collect(),
            portraits: self.portraits.clone(),
            library: self.library.clone(),
            failed: self.failed,
        }
    }
}

fn test_arms(p: &HapticParams) -> Vec<Arm> {
    let n = p.test_trials as usize;
    let mut arms = Vec::new();
    let mut push = |a: Arm| arms.extend(std::iter::repeat_n(a, n));
    for r in 0..p.runs {
        push(Arm::Learned(r));
    }
    for c in ContactSubset::ALL {
        push(Arm::Fixed(c));
    }
    arms
}

/// The random native controller of the test object with this seed.
fn native_controller(object_seed: u64) -> ContactSubset {
    ContactSubset::ALL[(mix(object_seed, 77) % 4) as usize]
}

/// The snapshot as the worker's episode runner decodes it (versioned postcard envelope).
fn encode(p: &HapticPolicy) -> Vec<u8> {
    prehend_protocol::codec::to_postcard(p)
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

/// Everything `prehend report` needs (the `report` model).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub params: HapticParams,
    pub seed: u64,
    pub phase: String,
    pub complete: bool,
    pub models_kept: u64,
    pub model_runs: u64,
    pub oracle: BTreeMap<String, String>,
    pub models_phase: Vec<ReportRow>,
    pub rows: Vec<ReportRow>,
    /// Per run, its learning episodes in commit order.
    pub curves: Vec<Vec<CurveEntry>>,
    pub portraits: Vec<PortraitTrace>,
    pub library: ModelLibrary,
    /// Failed trials per phase.
    pub failed: [u64; 3],
}

/// A `prehend/policies/<id>/haptic` query.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct PolicyQuery {
    /// Learning run whose table answers (default 0).
    #[serde(default)]
    run: u32,
    /// The running controller; `null` or absent for the start state.
    #[serde(default)]
    controller: Option<ContactSubset>,
    /// A membership pattern (model ids)…
    #[serde(default)]
    pattern: Option<Vec<u32>>,
    /// …or a raw (ε, ε̇) history of `controller`.
    #[serde(default)]
    history: Option<Vec<[f64; 2]>>,
    /// With a pattern: the band of the latest ε, when the experiment's states carry one
    /// (`state_bands` > 0; a history gives it).
    #[serde(default)]
    band: Option<i16>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
struct PolicyReply {
    run: u32,
    /// Episodes absorbed by the answering table.
    episodes: u64,
    state: HapticState,
    /// Values in action order T1, T2, 12, T12, terminate.
    values: [f64; 5],
    actions: [Action; 5],
    greedy: Action,
    unvisited: bool,
}

impl Experiment for Haptic {
    fn phases(&self) -> Vec<String> {
        PHASES.iter().map(|s| s.to_string()).collect()
    }

    fn phase(&self) -> u32 {
        self.phase.min(2)
    }

    /// Until the learned test episodes are grouped, the second test stage counts at its upper
    /// bound (one lift/shake trial per learned episode).
    fn total(&self) -> u64 {
        let shakes = match &self.shake_groups {
            Some(g) => g.len() as u64,
            None => u64::from(self.params.runs) * u64::from(self.params.test_trials),
        };
        self.params.total_trials() + shakes
    }

    fn restore(&mut self, _item: u64, planned: &Planned) {
        let ph = planned.phase.min(2) as usize;
        self.planned[ph] += 1;
        if let (1, TrialSpec::Haptic(h)) = (ph, &planned.spec)
            && let Some(r) = self.runs.get_mut(h.run as usize)
        {
            r.planned += 1;
        }
    }

    fn plan(&mut self, _next_item: u64, outstanding: u64) -> Result<Plan, String> {
        self.advance_phase();
        let items: Vec<Planned> = match self.phase {
            0 if self.planned[0] == 0 => (0..self.phase_total(0))
                .map(|i| Planned {
                    phase: 0,
                    spec: self.model_item(i),
                })
                .collect(),
            1 => {
                let mut items = Vec::new();
                let (cap, total) = (self.params.in_flight, self.params.learning_trials);
                // Round-robin over runs, one episode at a time, up to `in_flight` per run.
                loop {
                    let mut any = false;
                    for r in 0..self.runs.len() {
                        let run = &self.runs[r];
                        if run.planned < total && run.planned - run.committed < cap {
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

    fn absorb(&mut self, c: &Committed) -> Vec<CurvePoint> {
        self.log_position = c.seq + 1;
        let ph = c.phase.min(2) as usize;
        let points = match ph {
            0 => {
                self.absorb_model(c.spec, c.result);
                Vec::new()
            }
            1 => self.absorb_learning(c.spec, c.result),
            _ => {
                let k = self.committed_test_index(c);
                if k < self.phase_total(2) {
                    self.absorb_test(k, c.result, c.spec);
                } else {
                    self.absorb_shake(k - self.phase_total(2), c.result);
                }
                Vec::new()
            }
        };
        self.committed[ph] += 1;
        self.build_shake_groups();
        self.advance_phase();
        points
    }

    fn scores(&self) -> BTreeMap<String, f64> {
        let mut out = BTreeMap::new();
        out.insert("models_kept".into(), self.library.models.len() as f64);
        if !self.runs.is_empty() && self.phase >= 1 {
            let recent: Vec<f64> = self
                .runs
                .iter()
                .flat_map(|r| r.curve.iter().rev().take(50).map(|(_, s, _)| *s))
                .collect();
            if !recent.is_empty() {
                out.insert(
                    "learning_recent_mean_score".into(),
                    recent.iter().sum::<f64>() / recent.len() as f64,
                );
            }
        }
        let learned = self.learned();
        if !learned.is_empty() {
            let s = stats(&learned);
            out.insert("learned_above_0.7".into(), s.above_07);
            out.insert("learned_mean_score".into(), s.mean);
            out.insert("learned_median_probes".into(), s.median_probes);
            out.insert("learned_shake_success".into(), s.shake_success);
        }
        for (arm, key) in [(Arm::Native, "native"), (Arm::Oracle, "oracle")] {
            if let Some(v) = self.test.get(&arm) {
                let s = stats(v);
                out.insert(format!("{key}_above_0.7"), s.above_07);
                out.insert(format!("{key}_mean_score"), s.mean);
                out.insert(format!("{key}_median_probes"), s.median_probes);
            }
        }
        out
    }

    fn model_names(&self) -> Vec<String> {
        vec!["dynamic-models".into(), "q-table".into(), "report".into()]
    }

    fn model(&self, name: &str) -> Option<(u64, String)> {
        let json = |v: &serde_json::Value| serde_json::to_string(v).unwrap_or_default();
        match name {
            "dynamic-models" => Some((
                self.library.runs_absorbed,
                json(&serde_json::json!({
                    "frozen": self.phase >= 1,
                    "log_position": self.log_position,
                    "models_kept": self.library.models.len(),
                    "runs_absorbed": self.library.runs_absorbed,
                    "library": self.library,
                    "oracle": self.oracle.iter().map(|(f, c)| (fam_name(*f), c.as_str())).collect::<BTreeMap<_, _>>(),
                })),
            )),
            "q-table" => Some((
                self.episodes,
                json(&serde_json::json!({
                    "log_position": self.log_position,
                    "episodes": self.episodes,
                    "runs": self.runs.iter().enumerate().map(|(i, r)| serde_json::json!({
                        "run": i,
                        "episodes": r.table.episodes(),
                        "states": r.table.len(),
                        "table": r.table,
                        "postcard_hex": hex(&postcard::to_stdvec(&r.table).unwrap_or_default()),
                    })).collect::<Vec<_>>(),
                })),
            )),
            "report" => Some((
                self.log_position,
                serde_json::to_string(&self.report()).unwrap_or_default(),
            )),
            _ => None,
        }
    }

    fn policy(&self, name: &str, query: &[u8]) -> Result<Vec<u8>, ErrorReply> {
        if name != "haptic" {
            return Err(ErrorReply::not_found(format!(
                "this experiment serves the policy 'haptic', not '{name}'"
            )));
        }
        let q: PolicyQuery = serde_json::from_slice(query).map_err(|e| {
            ErrorReply::bad_request(format!(
                "policy query: {e}; expected JSON {{\"run\": 0, \"controller\": \"t1\", \"pattern\": [ids], \"band\": -1}} or {{\"run\": 0, \"controller\": \"t1\", \"history\": [[eps, eps_dot], ...]}} (controllers: t1, t2, one-two, t12; null at the start)"
            ))
        })?;
        if self.phase == 0 {
            return Err(ErrorReply::new(
                "unavailable",
                "no policy yet: the models phase is still running",
            ));
        }
        let policy = self.policy_of(q.run as usize).ok_or_else(|| {
            ErrorReply::not_found(format!(
                "no learning run {}; this experiment has runs 0..{}",
                q.run,
                self.runs.len()
            ))
        })?;
        let bad = |e: prehend_learn::LearnError| ErrorReply::bad_request(format!("state: {e}"));
        let answer = match (q.controller, q.pattern, q.history) {
            (_, Some(_), Some(_)) => {
                return Err(ErrorReply::bad_request(
                    "give either 'pattern' or 'history', not both",
                ));
            }
            (_, None, Some(_)) if q.band.is_some() => {
                return Err(ErrorReply::bad_request(
                    "a 'history' gives the band itself: drop 'band'",
                ));
            }
            (Some(c), None, Some(h)) => {
                let h: Vec<nalgebra::Vector2<f64>> = h
                    .iter()
                    .map(|o| nalgebra::Vector2::new(o[0], o[1]))
                    .collect();
                policy.answer_history(c, &h, ActionMask::ALL).map_err(bad)?
            }
            (None, None, Some(_)) => {
                return Err(ErrorReply::bad_request(
                    "a 'history' needs the 'controller' that produced it",
                ));
            }
            (c, p, None) => {
                let state = HapticState {
                    controller: c,
                    pattern: Pattern(p.unwrap_or_default()),
                    band: q.band,
                };
                policy.answer(&state, ActionMask::ALL).map_err(bad)?
            }
        };
        let reply = PolicyReply {
            run: q.run,
            episodes: policy.table.episodes(),
            state: answer.state,
            values: answer.values,
            actions: Action::ALL,
            greedy: answer.greedy,
            unvisited: answer.unvisited,
        };
        serde_json::to_vec(&reply)
            .map_err(|e| ErrorReply::new("internal", format!("cannot encode the answer: {e}")))
    }
}

impl Haptic {
    /// Position of a committed test item within the test phase's planning order.
    fn committed_test_index(&self, c: &Committed) -> u64 {
        c.item.saturating_sub(self.test_base())
    }

    /// Item number of the first test item: every model and learning item precedes it.
    fn test_base(&self) -> u64 {
        self.phase_total(0) + self.phase_total(1)
    }

    /// Serialised Q-table of `run` (postcard), for exact comparisons.
    pub fn table_bytes(&self, run: usize) -> Option<Vec<u8>> {
        self.runs
            .get(run)
            .map(|r| postcard::to_stdvec(&r.table).unwrap_or_default())
    }

    pub fn library(&self) -> &ModelLibrary {
        &self.library
    }
}

fn hex(b: &[u8]) -> String {
    use std::fmt::Write;
    b.iter()
        .fold(String::with_capacity(2 * b.len()), |mut s, x| {
            let _ = write!(s, "{x:02x}");
            s
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use prehend_protocol::experiment::ExperimentKind;

    fn spec() -> ExperimentSpec {
        ExperimentSpec {
            name: "h".into(),
            kind: ExperimentKind::Haptic,
            seed: 5,
            trials: None,
            haptic: Some(HapticParams {
                model_trials: 2,
                runs: 2,
                learning_trials: 12,
                test_trials: 3,
                in_flight: 3,
                ..HapticParams::default()
            }),
        }
    }

    struct Logged {
        item: u64,
        phase: u32,
        spec: TrialSpec,
        result: Result<TrialOutcome, String>,
    }

    /// Runs the whole experiment in-process with the real simulation, committing each planned
    /// batch in reverse order (any order is a valid commit order). Returns the experiment, the
    /// planned items and the log.
    fn run_all() -> (Haptic, Vec<Planned>, Vec<Logged>) {
        let mut exp = Haptic::new(&spec()).unwrap();
        let mut planned: Vec<Planned> = Vec::new();
        let mut log: Vec<Logged> = Vec::new();
        let mut costs = [(0u32, 0.0f64); 3];
        loop {
            let next = planned.len() as u64;
            let outstanding = next - log.len() as u64;
            match exp.plan(next, outstanding).unwrap() {
                Plan::Done => break,
                Plan::Wait => panic!("waiting with nothing outstanding"),
                Plan::Items(items) => {
                    let base = planned.len() as u64;
                    planned.extend(items.iter().cloned());
                    for (k, p) in items.iter().enumerate().rev() {
                        let t = std::time::Instant::now();
                        let result = prehend_sim_run(&p.spec);
                        let cost = &mut costs[p.phase as usize];
                        cost.0 += 1;
                        cost.1 += t.elapsed().as_secs_f64();
                        let entry = Logged {
                            item: base + k as u64,
                            phase: p.phase,
                            spec: p.spec.clone(),
                            result,
                        };
                        exp.absorb(&Committed {
                            item: entry.item,
                            seq: log.len() as u64,
                            phase: entry.phase,
                            spec: &entry.spec,
                            result: &entry.result,
                        });
                        log.push(entry);
                    }
                }
            }
        }
        for (phase, (n, t)) in costs.iter().enumerate() {
            eprintln!(
                "phase {phase}: {n} trials, {:.2} ms per trial",
                1e3 * t / f64::from((*n).max(1))
            );
        }
        (exp, planned, log)
    }

    fn prehend_sim_run(spec: &TrialSpec) -> Result<TrialOutcome, String> {
        prehend_sim::run_trial(spec).map_err(|e| e.to_string())
    }

    #[test]
    fn replay_rebuilds_the_served_q_tables_bit_for_bit() {
        let (exp, planned, log) = run_all();
        assert_eq!(log.len() as u64, exp.total());
        assert!(log.iter().all(|l| l.result.is_ok()), "a trial failed");
        assert!(exp.library().models.len() > 3);
        // Every learning episode was absorbed by its run's table.
        for r in 0..2 {
            let t = &exp.runs[r].table;
            assert_eq!(t.episodes(), 12);
            assert!(!t.is_empty());
        }

        let mut replay = Haptic::new(&spec()).unwrap();
        for (i, p) in planned.iter().enumerate() {
            replay.restore(i as u64, p);
        }
        for (seq, l) in log.iter().enumerate() {
            replay.absorb(&Committed {
                item: l.item,
                seq: seq as u64,
                phase: l.phase,
                spec: &l.spec,
                result: &l.result,
            });
        }
        for r in 0..2 {
            assert_eq!(exp.table_bytes(r), replay.table_bytes(r), "run {r}");
        }
        assert_eq!(exp.model("q-table"), replay.model("q-table"));
        assert_eq!(exp.model("dynamic-models"), replay.model("dynamic-models"));
        assert_eq!(exp.report(), replay.report());
        // After the replay, the planner agrees that nothing is left.
        assert!(matches!(
            replay.plan(planned.len() as u64, 0).unwrap(),
            Plan::Done
        ));

        // The served q-table body carries the exact bytes of the table it was built from.
        let (_, body) = exp.model("q-table").unwrap();
        let v: serde_json::Value = serde_json::from_str(&body).unwrap();
        let served = v["runs"][1]["postcard_hex"].as_str().unwrap().to_string();
        assert_eq!(served, hex(&replay.table_bytes(1).unwrap()));

        // Every learned test episode got its lift/shake result from a second-stage trial, which
        // re-ran the same episode (same score and probes) with the physical test.
        let a_end = exp.test_base() + exp.phase_total(2);
        let stage_b: Vec<&Logged> = log.iter().filter(|l| l.item >= a_end).collect();
        assert!(
            !stage_b.is_empty() && stage_b.len() <= 6,
            "{}",
            stage_b.len()
        );
        for b in &stage_b {
            let Ok(TrialOutcome::Haptic(bo)) = &b.result else {
                panic!("stage b outcome")
            };
            assert!(bo.shake.is_some());
            let a = log
                .iter()
                .find(|l| {
                    l.item < a_end
                        && matches!(&l.result, Ok(TrialOutcome::Haptic(o)) if o.run == bo.run && o.index == bo.index && l.phase == 2)
                })
                .unwrap();
            let Ok(TrialOutcome::Haptic(ao)) = &a.result else {
                unreachable!()
            };
            assert!(ao.shake.is_none());
            assert_eq!(
                (ao.score, ao.probes, &ao.segments),
                (bo.score, bo.probes, &bo.segments)
            );
        }
        for r in 0..2 {
            assert!(exp.test[&Arm::Learned(r)].iter().all(|t| t.shake.is_some()));
        }
        // A group's runs share its lift/shake result, so they must have run the very same
        // episode: same object, same controllers stopped after the same probes.
        let stage_a = |run: u32, j: u32| {
            log.iter()
                .filter(|l| l.item < a_end && l.phase == 2)
                .find_map(|l| match &l.result {
                    Ok(TrialOutcome::Haptic(o)) if o.run == run && o.index == j => {
                        Some(o.segments.clone())
                    }
                    _ => None,
                })
                .unwrap()
        };
        for (j, runs) in exp.shake_groups.as_ref().unwrap() {
            let first = stage_a(runs[0], *j);
            for r in runs {
                assert_eq!(stage_a(*r, *j), first, "object {j}, run {r}");
            }
        }

        // The test phase filled every arm, native and oracle from the fixed-controller trials.
        let report = exp.report();
        for arm in ["learned", "native-random", "oracle", "fixed-T12"] {
            let row = report
                .rows
                .iter()
                .find(|r| r.arm == arm && r.family == "all")
                .unwrap_or_else(|| panic!("no row {arm}"));
            assert_eq!(row.stats.n, if arm == "learned" { 6 } else { 3 }, "{arm}");
        }
    }

    /// Two runs that ran T12 on the same object but stopped it after different probes reached
    /// different grasps: they must not share a lift/shake group.
    #[test]
    fn shake_groups_tell_apart_runs_that_stopped_at_different_probes() {
        use prehend_protocol::grasp::ObjectPose;
        use prehend_protocol::haptic::{HapticEpisodeOutcome, Segment};
        let mut exp = Haptic::new(&spec()).unwrap();
        let outcome = |run: u32, probes: u32| {
            Ok(TrialOutcome::Haptic(HapticEpisodeOutcome {
                run,
                index: 0,
                family: ObjectFamily::TriPrism,
                object_params: vec![],
                object_pose: ObjectPose {
                    x: 0.0,
                    y: 0.0,
                    yaw: 0.0,
                },
                segments: vec![Segment {
                    controller: ContactSubset::T12,
                    probes,
                    converged: false,
                }],
                mu0: Some(0.1),
                score: 0.9,
                probes,
                timed_out: false,
                trace: vec![],
                transitions: vec![],
                shake: None,
            }))
        };
        let n = u64::from(exp.params.test_trials);
        for (run, probes) in [(0u32, 2u32), (1, 5)] {
            let k = u64::from(run) * n;
            assert_eq!(exp.test_arms[k as usize], Arm::Learned(run));
            let spec = exp.test_item(k);
            exp.absorb_test(k, &outcome(run, probes), &spec);
        }
        assert_eq!(exp.sequences.len(), 2);
        // The same stop point on the same object is one group.
        let k = n;
        let spec = exp.test_item(k);
        exp.absorb_test(k, &outcome(1, 2), &spec);
        assert_eq!(exp.sequences.len(), 2);
        assert_eq!(exp.sequences.values().map(Vec::len).max(), Some(2));
    }

    #[test]
    fn policy_queries_with_bad_states_get_clear_errors() {
        let (exp, _, _) = run_all();
        let ask = |q: &str| exp.policy("haptic", q.as_bytes());
        let ok = ask(r#"{"run": 0, "controller": null}"#).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&ok).unwrap();
        assert!(v["greedy"].is_string(), "{v}");
        let ok = ask(r#"{"run": 1, "controller": "t12", "history": [[0.5, -0.1], [0.04, -0.1]]}"#);
        let v: serde_json::Value = serde_json::from_slice(&ok.unwrap()).unwrap();
        // The state carries the decade of the history's last ε: ⌊log10 0.04⌋ = −2.
        assert_eq!(v["state"]["band"], -2, "{v}");
        let ok = ask(r#"{"run": 1, "controller": "t12", "pattern": [], "band": -1}"#);
        assert!(ok.is_ok(), "{ok:?}");
        for (q, needle) in [
            ("not json", "policy query"),
            (r#"{"run": 0, "controler": "t1"}"#, "controler"),
            (
                r#"{"run": 9, "controller": "t1", "pattern": []}"#,
                "no learning run 9",
            ),
            (r#"{"controller": "t1", "pattern": [999999]}"#, "unknown"),
            (r#"{"controller": "t1", "pattern": [3, 1]}"#, "sorted"),
            (r#"{"controller": null, "pattern": [1]}"#, "start state"),
            (r#"{"controller": "t5", "pattern": []}"#, "t5"),
            (r#"{"controller": "t1", "pattern": []}"#, "carry the ε band"),
            (r#"{"controller": null, "band": -1}"#, "no ε band"),
            (
                r#"{"controller": "t1", "history": [[0.1, 0.2]], "band": -1}"#,
                "drop 'band'",
            ),
            (r#"{"history": [[0.1, 0.2]]}"#, "needs the 'controller'"),
            (
                r#"{"controller": "t1", "pattern": [], "history": []}"#,
                "not both",
            ),
        ] {
            let err = ask(q).unwrap_err();
            assert!(
                err.message.contains(needle),
                "{q}: {} does not mention {needle}",
                err.message
            );
        }
        assert_eq!(exp.policy("other", b"{}").unwrap_err().error, "not_found");
    }
}
