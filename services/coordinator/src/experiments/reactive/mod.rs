//! `reactive`: seed 002's reactive reaching through clutter. Item 0 is the demonstration, run by
//! a worker in the simulator (the synthetic human-like reach, and the hand's finger kinematics
//! tabulated for the planner; planned again, up to [`DEMO_ATTEMPTS`] times, if it fails); its
//! absorption fits the motor primitives and stores them as the
//! model `reach` (version 0). Then every arm (a reach condition with its η and views) runs on the
//! same seeds: reach `r` runs seed `first_seed + r / arms` with arm `r % arms`, so partial
//! progress covers every arm evenly.
//!
//! Scores per arm: `clutter_contact/<arm>` (fraction of reaches that touched clutter),
//! `glancing/<arm>`, `hard/<arm>`, `knocked_over/<arm>`, `lifted/<arm>`, `gap_mm/<arm>` (mean
//! fingertip gap at the end of the reach), `spread_ms/<arm>` (mean spread of the fingers' first
//! contacts, over reaches where two or more touched) and `n/<arm>`.

mod document;
mod serve;

use std::collections::BTreeMap;

use prehend_learn::kinds::reactive::StoredReach;
use prehend_protocol::ErrorReply;
use prehend_protocol::codec::{from_postcard, to_postcard};
use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::kinds::reactive::ReactiveTable;
use prehend_protocol::kinds::reactive::{
    ClutterContact, DEMO, DemoOutcome, DemoSpec, ReachCondition, ReactiveOutcome, ReactiveSpec,
};
use prehend_protocol::public::CurvePoint;
use prehend_protocol::report::Document;
use prehend_protocol::work::ModelRef;
use serde::{Deserialize, Serialize};

use super::{
    Committed, Effects, Endpoint, Experiment, Plan, PlanCtx, Planned, PolicyTask, Served, Snapshot,
};

impl super::Kind for prehend_protocol::kinds::reactive::ReactiveParams {
    fn create(&self, spec: &ExperimentSpec) -> Result<Box<dyn Experiment>, String> {
        Ok(Box::new(Reactive::new(spec)?))
    }
}

/// The model the reaches run and the policy serves.
pub const MODEL: &str = "reach";

/// Demonstration trials planned before a failing one fails the experiment.
pub const DEMO_ATTEMPTS: u32 = 3;

/// Reaches per arm whose paths the report draws.
pub const EXAMPLES: u64 = 4;

/// Running statistics of one arm.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ArmStats {
    pub n: u64,
    pub failed: u64,
    pub glancing: u64,
    pub hard: u64,
    pub knocked: u64,
    pub lifted: u64,
    pub gap: Moments,
    pub spread: Moments,
    pub impulse: Moments,
    /// The first [`EXAMPLES`] seeds' palm paths and clutter footprints, by seed index.
    pub examples: Vec<(u64, ReactiveOutcome)>,
}

/// Count, sum and sum of squares: a mean and its normal 95% interval without keeping samples.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct Moments {
    pub n: u64,
    pub sum: f64,
    pub squares: f64,
}

impl Moments {
    fn add(&mut self, v: f64) {
        self.n += 1;
        self.sum += v;
        self.squares += v * v;
    }
    pub fn mean(&self) -> Option<f64> {
        (self.n > 0).then(|| self.sum / self.n as f64)
    }
    /// Half the width of the normal 95% interval of the mean.
    pub fn half_width(&self) -> Option<f64> {
        let n = self.n as f64;
        (self.n > 1).then(|| {
            let var = ((self.squares - self.sum * self.sum / n) / (n - 1.0)).max(0.0);
            1.96 * (var / n).sqrt()
        })
    }
}

/// Reaches, clutter contacts and failed reaches of one arm at one density of the sweep.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct Tally {
    pub n: u64,
    pub contact: u64,
    pub failed: u64,
}

/// The reference arm against another on the main seeds where both ran: clutter contact in
/// only one of the two (McNemar's discordant pairs), and the seeds both completed.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct Pairs {
    pub only_reference: u64,
    pub only_other: u64,
    pub seeds: u64,
}

/// Everything absorbing builds: what a checkpoint holds.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Learned {
    /// Demonstration and reach items planned.
    demos: u32,
    reaches: u64,
    stored: Option<StoredReach>,
    demo_error: Option<String>,
    arms: Vec<ArmStats>,
    /// By density, then arm.
    sweep: Vec<Vec<Tally>>,
    /// The reference arm against each arm (itself included, all zero).
    pairs: Vec<Pairs>,
    /// Main seeds with some arms still out: each arm's contact (`Some(None)`: the reach
    /// failed). Seeds are planned one after another, so this holds the seeds in flight only.
    pending: BTreeMap<u64, Vec<Option<Option<bool>>>>,
}

pub struct Reactive {
    table: ReactiveTable,
    learned: Learned,
}

impl Reactive {
    pub fn new(spec: &ExperimentSpec) -> Result<Self, String> {
        let p: &prehend_protocol::kinds::reactive::ReactiveParams = spec
            .params
            .view()
            .ok_or_else(|| format!("not a reactive experiment: {}", spec.kind()))?;
        let table = p.reactive.clone();
        let learned = Learned {
            arms: vec![ArmStats::default(); table.arms.len()],
            sweep: vec![vec![Tally::default(); table.arms.len()]; table.sweep.len()],
            pairs: vec![Pairs::default(); table.arms.len()],
            ..Learned::default()
        };
        Ok(Self { table, learned })
    }

    fn reaches(&self) -> u64 {
        self.table.main_reaches() + self.table.sweep_reaches()
    }

    /// Reach `r`: the main seeds first, seed-major; then each density of the sweep in turn,
    /// on the seeds after the main ones.
    fn reach_spec(&self, r: u64) -> ReactiveSpec {
        let t = &self.table;
        let arms = t.arms.len() as u64;
        let main = t.main_reaches();
        let (seed_index, clutter, within) = if r < main {
            (r / arms, t.clutter, r % arms)
        } else {
            let r = r - main;
            let block = u64::from(t.sweep_seeds) * arms;
            let density = t.sweep[(r / block) as usize];
            let r = r % block;
            (u64::from(t.seeds) + r / arms, density, r % arms)
        };
        let arm = &t.arms[within as usize];
        ReactiveSpec {
            seed: t.first_seed + seed_index,
            condition: arm.condition,
            eta: arm.eta,
            views: arm.views,
            clutter,
            model: model_ref(),
        }
    }

    /// The arm the paired tests compare every other against: the paper's method at the
    /// default η and one view, else the first arm.
    pub fn reference_arm(table: &ReactiveTable) -> usize {
        table
            .arms
            .iter()
            .position(|a| a.condition == ReachCondition::Fields && a.eta == 1.0 && a.views == 1)
            .unwrap_or(0)
    }

    /// Notes arm `a`'s contact on main seed `s`; once every arm of the seed is in, counts its
    /// discordant pairs against the reference arm.
    fn pair(&mut self, s: u64, a: usize, contact: Option<bool>) {
        let arms = self.table.arms.len();
        let slots = self
            .learned
            .pending
            .entry(s)
            .or_insert_with(|| vec![None; arms]);
        if slots[a].is_some() {
            return;
        }
        slots[a] = Some(contact);
        if slots.iter().any(Option::is_none) {
            return;
        }
        let slots = self.learned.pending.remove(&s).unwrap_or_default();
        let reference = Self::reference_arm(&self.table);
        let Some(Some(r)) = slots[reference] else {
            return;
        };
        for (pairs, slot) in self.learned.pairs.iter_mut().zip(&slots) {
            if let Some(Some(o)) = slot {
                pairs.seeds += 1;
                pairs.only_reference += u64::from(r && !o);
                pairs.only_other += u64::from(*o && !r);
            }
        }
    }

    fn absorb_demo(&mut self, c: &Committed, out: &mut Effects) {
        let fitted = match c.result {
            Ok(o) => match o.view::<DemoOutcome>() {
                Some(demo) => {
                    StoredReach::from_demonstration(demo).map_err(|e| format!("cannot fit: {e}"))
                }
                None => Err(format!("a {} outcome", o.kind())),
            },
            Err(e) => Err(e.clone()),
        };
        match fitted {
            Ok(stored) => {
                out.snapshots.push(Snapshot {
                    name: MODEL.into(),
                    version: 0,
                    bytes: to_postcard(&stored),
                });
                self.learned.stored = Some(stored);
            }
            Err(e) => self.learned.demo_error = Some(format!("the demonstration trial: {e}")),
        }
    }

    /// A reach's place, from its spec: its arm, and a main seed index or a sweep density
    /// index (`None` for a spec this experiment did not plan).
    fn locate(&self, spec: &ReactiveSpec) -> Option<(Place, usize)> {
        let t = &self.table;
        let a = t.arms.iter().position(|arm| {
            arm.condition == spec.condition && arm.eta == spec.eta && arm.views == spec.views
        })?;
        let s = spec.seed.checked_sub(t.first_seed)?;
        let seeds = u64::from(t.seeds);
        if s < seeds {
            return (spec.clutter == t.clutter).then_some((Place::Main(s), a));
        }
        let d = t.sweep.iter().position(|d| *d == spec.clutter)?;
        (s - seeds < u64::from(t.sweep_seeds)).then_some((Place::Sweep(d), a))
    }

    fn absorb_reach(
        &mut self,
        spec: &ReactiveSpec,
        result: Result<&ReactiveOutcome, &str>,
        out: &mut Effects,
    ) {
        let Some((place, a)) = self.locate(spec) else {
            return;
        };
        let s = match place {
            Place::Main(s) => s,
            Place::Sweep(d) => {
                let tally = &mut self.learned.sweep[d][a];
                match result {
                    Ok(o) => {
                        tally.n += 1;
                        tally.contact += u64::from(o.clutter_contact != ClutterContact::None);
                    }
                    Err(_) => tally.failed += 1,
                }
                return;
            }
        };
        self.pair(
            s,
            a,
            result
                .ok()
                .map(|o| o.clutter_contact != ClutterContact::None),
        );
        let arm_name = self.table.arms[a].name();
        let stats = &mut self.learned.arms[a];
        let Ok(o) = result else {
            stats.failed += 1;
            return;
        };
        stats.n += 1;
        match o.clutter_contact {
            ClutterContact::None => {}
            ClutterContact::Glancing => stats.glancing += 1,
            ClutterContact::Hard => stats.hard += 1,
        }
        stats.knocked += u64::from(o.knocked_over);
        stats.lifted += u64::from(o.lifted);
        stats.gap.add(o.fingertip_gap_m);
        stats.impulse.add(o.clutter_impulse);
        if let Some(spread) = o.first_contact_spread_s {
            stats.spread.add(spread);
        }
        if s < EXAMPLES {
            stats.examples.push((s, o.clone()));
        }
        out.points.push(CurvePoint {
            series: format!("clutter_contact/{arm_name}"),
            x: stats.n as f64,
            y: (stats.glancing + stats.hard) as f64 / stats.n as f64,
        });
    }
}

/// Where a reach belongs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Place {
    /// A main seed (its index).
    Main(u64),
    /// A density of the sweep (its index).
    Sweep(usize),
}

pub fn model_ref() -> ModelRef {
    ModelRef {
        name: MODEL.into(),
        version: 0,
    }
}

impl Experiment for Reactive {
    fn phases(&self) -> Vec<String> {
        vec!["demonstration".into(), "reaches".into()]
    }
    fn phase(&self) -> u32 {
        u32::from(self.learned.stored.is_some())
    }
    fn total(&self) -> u64 {
        u64::from(self.learned.demos.max(1)) + self.reaches()
    }
    fn restore(&mut self, _item: u64, planned: &Planned) {
        if planned.spec.view::<DemoSpec>().is_some() {
            self.learned.demos += 1;
        } else {
            self.learned.reaches += 1;
        }
    }
    fn plan(&mut self, ctx: PlanCtx, _: &mut Effects) -> Result<Plan, String> {
        let l = &mut self.learned;
        if l.stored.is_none() {
            if ctx.outstanding > 0 {
                return Ok(Plan::Wait);
            }
            if l.demos >= DEMO_ATTEMPTS {
                let e = l.demo_error.clone().unwrap_or_default();
                return Err(format!("{e} ({DEMO_ATTEMPTS} attempts)"));
            }
            l.demos += 1;
            return Ok(Plan::Items(vec![Planned {
                phase: 0,
                spec: DEMO.into(),
            }]));
        }
        let (planned, total) = (self.learned.reaches, self.reaches());
        if planned < total {
            let n = (total - planned).min(ctx.budget);
            if n == 0 {
                return Ok(Plan::Wait);
            }
            let items = (planned..planned + n)
                .map(|r| Planned {
                    phase: 1,
                    spec: self.reach_spec(r).into(),
                })
                .collect();
            self.learned.reaches += n;
            return Ok(Plan::Items(items));
        }
        Ok(if ctx.outstanding > 0 {
            Plan::Wait
        } else {
            Plan::Done
        })
    }
    fn windowed(&self) -> bool {
        true
    }
    fn checkpoint(&self) -> Option<Vec<u8>> {
        Some(to_postcard(&self.learned))
    }
    fn resume(&mut self, bytes: &[u8]) -> Result<(), String> {
        let learned: Learned = from_postcard(bytes).map_err(|e| e.to_string())?;
        let arms = self.table.arms.len();
        if learned.arms.len() != arms
            || learned.pairs.len() != arms
            || learned.sweep.len() != self.table.sweep.len()
            || learned.sweep.iter().any(|d| d.len() != arms)
        {
            return Err("a checkpoint of another arm list or sweep".into());
        }
        self.learned = learned;
        Ok(())
    }
    fn absorb(&mut self, c: &Committed, out: &mut Effects) {
        if c.spec.view::<DemoSpec>().is_some() {
            if self.learned.stored.is_none() {
                self.absorb_demo(c, out);
            }
        } else if let Some((spec, result)) = c.view::<ReactiveSpec>() {
            self.absorb_reach(spec, result, out);
        }
    }
    fn scores(&self) -> BTreeMap<String, f64> {
        let mut out = BTreeMap::new();
        for (arm, s) in self.table.arms.iter().zip(&self.learned.arms) {
            let name = arm.name();
            let key = |what: &str| format!("{what}/{name}");
            out.insert(key("n"), s.n as f64);
            if s.n == 0 {
                continue;
            }
            let rate = |k: u64| k as f64 / s.n as f64;
            out.insert(key("clutter_contact"), rate(s.glancing + s.hard));
            out.insert(key("glancing"), rate(s.glancing));
            out.insert(key("hard"), rate(s.hard));
            out.insert(key("knocked_over"), rate(s.knocked));
            out.insert(key("lifted"), rate(s.lifted));
            if let Some(m) = s.gap.mean() {
                out.insert(key("gap_mm"), m * 1e3);
            }
            if let Some(m) = s.spread.mean() {
                out.insert(key("spread_ms"), m * 1e3);
            }
            if let Some(m) = s.impulse.mean() {
                out.insert(key("impulse"), m);
            }
            if s.failed > 0 {
                out.insert(key("failed"), s.failed as f64);
            }
        }
        let reference = Self::reference_arm(&self.table);
        for (a, (arm, p)) in self.table.arms.iter().zip(&self.learned.pairs).enumerate() {
            if a != reference && p.seeds > 0 {
                let p = prehend_learn::mcnemar::exact_p(p.only_reference, p.only_other);
                out.insert(format!("mcnemar_p/{}", arm.name()), p);
            }
        }
        for (d, tallies) in self.table.sweep.iter().zip(&self.learned.sweep) {
            for (arm, t) in self.table.arms.iter().zip(tallies) {
                if t.n > 0 {
                    let rate = t.contact as f64 / t.n as f64;
                    out.insert(format!("sweep_contact/{}/{d}", arm.name()), rate);
                }
            }
        }
        out
    }
    fn served(&self) -> Vec<Served> {
        vec![
            Served {
                name: MODEL,
                endpoint: Endpoint::Model,
            },
            Served {
                name: MODEL,
                endpoint: Endpoint::Policy,
            },
        ]
    }
    fn model(&self, name: &str) -> Option<(u64, String)> {
        let stored = self.learned.stored.as_ref().filter(|_| name == MODEL)?;
        Some((0, serde_json::to_string(stored).ok()?))
    }
    fn policy(&self, name: &str, query: &[u8]) -> Result<Vec<u8>, ErrorReply> {
        self.policy_task(name, query.to_vec())?()
    }
    fn policy_task(&self, name: &str, query: Vec<u8>) -> Result<PolicyTask, ErrorReply> {
        // A copy of the model (tens of kB) so that planning runs unlocked.
        let stored = serve::model_for(self.learned.stored.as_ref(), name)?.clone();
        Ok(Box::new(move || serve::policy(&stored, &query)))
    }
    fn document(&self) -> Document {
        document::document(&self.table, &self.learned)
    }
}

#[cfg(test)]
mod tests;
