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
    ClutterContact, DEMO, DemoOutcome, DemoSpec, ReactiveOutcome, ReactiveSpec,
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

/// Everything absorbing builds: what a checkpoint holds.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Learned {
    /// Demonstration and reach items planned.
    demos: u32,
    reaches: u64,
    stored: Option<StoredReach>,
    demo_error: Option<String>,
    arms: Vec<ArmStats>,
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
            ..Learned::default()
        };
        Ok(Self { table, learned })
    }

    fn reaches(&self) -> u64 {
        u64::from(self.table.seeds) * self.table.arms.len() as u64
    }

    fn reach_spec(&self, r: u64) -> ReactiveSpec {
        let arms = self.table.arms.len() as u64;
        let (s, arm) = (r / arms, &self.table.arms[(r % arms) as usize]);
        ReactiveSpec {
            seed: self.table.first_seed + s,
            condition: arm.condition,
            eta: arm.eta,
            views: arm.views,
            clutter: self.table.clutter,
            model: model_ref(),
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

    /// A reach's (seed index, arm index), from its spec.
    fn locate(&self, spec: &ReactiveSpec) -> Option<(u64, usize)> {
        let a = self.table.arms.iter().position(|arm| {
            arm.condition == spec.condition && arm.eta == spec.eta && arm.views == spec.views
        })?;
        Some((spec.seed.checked_sub(self.table.first_seed)?, a))
    }

    fn absorb_reach(
        &mut self,
        spec: &ReactiveSpec,
        result: Result<&ReactiveOutcome, &str>,
        out: &mut Effects,
    ) {
        let Some((s, a)) = self.locate(spec) else {
            return;
        };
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
        if learned.arms.len() != self.table.arms.len() {
            return Err("a checkpoint of another arm list".into());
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
        document::document(
            &self.table,
            &self.learned.arms,
            self.learned.stored.is_some(),
        )
    }
}

#[cfg(test)]
mod tests;
