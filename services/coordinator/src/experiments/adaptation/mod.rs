//! `adaptation` (seed 003): grasp adaptation from a teleoperated demonstration, tactile
//! corrections and self-demonstration (DRR), with the reuse and sensor-corruption studies.
//!
//! The experiment is a set of lanes ([`lane::Lane`]): one per (object, repetition) of DRR and
//! one per (reuse pair, repetition). Each lane is its own absorption stream and a deterministic
//! sequence of items: episodes (simulated on the workers) and the fit items of every data set
//! (one EM restart each, reduced here by BIC). Every mixture is a versioned model in the store
//! with its lineage ([`StoredMixture`]); episodes refer to models and data sets by
//! [`ModelRef`](prehend_protocol::work::ModelRef). See docs/adaptation.md.

mod document;
pub mod lane;
mod serve;
#[cfg(test)]
mod tests;

use std::collections::BTreeMap;

use prehend_protocol::ErrorReply;
use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::fit::GmmFitSpec;
use prehend_protocol::kinds::adaptation::{AdaptEpisodeSpec, AdaptObject, AdaptationTable};
use prehend_protocol::public::CurvePoint;
use prehend_protocol::report::Document;
use prehend_protocol::trial::TrialSpec;

use super::{Committed, Effects, Endpoint, Experiment, Plan, PlanCtx, Planned, Served};
use lane::Lane;

impl super::Kind for prehend_protocol::kinds::adaptation::AdaptationParams {
    fn create(&self, spec: &ExperimentSpec) -> Result<Box<dyn Experiment>, String> {
        Ok(Box::new(Adaptation::new(spec)?))
    }
}

/// Bumped whenever the checkpoint's layout changes: an older one is refused and the whole log
/// replayed.
const CHECKPOINT_FORMAT: u32 = 1;

pub struct Adaptation {
    table: AdaptationTable,
    lanes: Vec<Lane>,
    absorbed: u64,
    rejected: u64,
}

impl Adaptation {
    pub fn new(spec: &ExperimentSpec) -> Result<Self, String> {
        let p: &prehend_protocol::kinds::adaptation::AdaptationParams = spec
            .params
            .view()
            .ok_or_else(|| format!("not an adaptation experiment: {}", spec.kind()))?;
        let table = p.adaptation.clone();
        let mut lanes = Vec::new();
        for rep in 1..=table.repetitions {
            for &o in &table.objects {
                lanes.push(Lane::new(
                    lanes.len() as u32,
                    o,
                    rep,
                    None,
                    spec.seed,
                    &table,
                ));
            }
        }
        for rep in 1..=table.repetitions {
            for (a, b) in table.reuse_pairs() {
                lanes.push(Lane::new(
                    lanes.len() as u32,
                    b,
                    rep,
                    Some(a),
                    spec.seed,
                    &table,
                ));
            }
        }
        Ok(Self {
            table,
            lanes,
            absorbed: 0,
            rejected: 0,
        })
    }

    /// The lane an item belongs to: episodes carry it, fits name it in their data set.
    fn lane_of(&self, spec: &TrialSpec) -> Option<usize> {
        let id = if let Some(a) = spec.view::<AdaptEpisodeSpec>() {
            a.lane as usize
        } else {
            let g = spec.view::<GmmFitSpec>()?;
            g.data
                .name
                .strip_prefix('L')?
                .split('/')
                .next()?
                .parse()
                .ok()?
        };
        (id < self.lanes.len()).then_some(id)
    }

    /// Starts the reuse lanes waiting for lane `l`'s final model, once it has one. Called at
    /// absorption (not planning), so a replay of the log starts them at the same point.
    fn start_reuse_from(&mut self, l: usize) {
        let (object, rep) = (self.lanes[l].object, self.lanes[l].repetition);
        let Some(src) = self.lanes[l].final_model().cloned() else {
            return;
        };
        for lane in &mut self.lanes {
            if lane.waits_for_source() && lane.reused_from == Some(object) && lane.repetition == rep
            {
                lane.start_reuse(&src);
            }
        }
    }

    /// The DRR lane of (object, repetition).
    fn drr_lane(&self, object: AdaptObject, repetition: u32) -> Option<&Lane> {
        self.lanes
            .iter()
            .find(|l| l.reused_from.is_none() && l.object == object && l.repetition == repetition)
    }
}

impl Experiment for Adaptation {
    fn phases(&self) -> Vec<String> {
        vec!["lanes".into()]
    }
    fn phase(&self) -> u32 {
        0
    }
    fn total(&self) -> u64 {
        self.table.planned_items()
    }
    fn restore(&mut self, _item: u64, planned: &Planned) {
        if let Some(l) = self.lane_of(&planned.spec) {
            self.lanes[l].restore();
        }
    }
    /// Every lane whole (its stage, fits in flight, mixtures and evaluations), and the counts.
    fn checkpoint(&self) -> Option<Vec<u8>> {
        let lanes: Vec<Lane> = self.lanes.iter().map(Lane::for_checkpoint).collect();
        Some(prehend_protocol::codec::to_postcard(&(
            CHECKPOINT_FORMAT,
            self.absorbed,
            self.rejected,
            lanes,
        )))
    }
    fn resume(&mut self, bytes: &[u8]) -> Result<(), String> {
        let (format, absorbed, rejected, lanes): (u32, u64, u64, Vec<Lane>) =
            prehend_protocol::codec::from_postcard(bytes).map_err(|e| e.to_string())?;
        let same = |a: &Lane, b: &Lane| {
            (a.id, a.object, a.repetition, a.reused_from)
                == (b.id, b.object, b.repetition, b.reused_from)
        };
        if format != CHECKPOINT_FORMAT
            || lanes.len() != self.lanes.len()
            || !lanes.iter().zip(&self.lanes).all(|(a, b)| same(a, b))
        {
            return Err(format!(
                "an adaptation checkpoint of format {format} with {} lanes; this build writes format {CHECKPOINT_FORMAT}, the spec has {} lanes",
                lanes.len(),
                self.lanes.len()
            ));
        }
        (self.absorbed, self.rejected, self.lanes) = (absorbed, rejected, lanes);
        Ok(())
    }
    fn plan(&mut self, ctx: PlanCtx, _out: &mut Effects) -> Result<Plan, String> {
        let outstanding = ctx.outstanding;
        let mut items = Vec::new();
        for l in &mut self.lanes {
            l.begin();
            items.extend(
                l.take_ready()
                    .into_iter()
                    .map(|spec| Planned { phase: 0, spec }),
            );
        }
        if !items.is_empty() {
            return Ok(Plan::Items(items));
        }
        if outstanding > 0 {
            return Ok(Plan::Wait);
        }
        // Reuse lanes whose source gave up never start.
        Ok(Plan::Done)
    }
    fn absorb(&mut self, c: &Committed, out: &mut Effects) {
        self.absorbed += 1;
        let Some(l) = self.lane_of(c.spec) else {
            self.rejected += 1;
            return;
        };
        let lane = &mut self.lanes[l];
        // A replay absorbs before any plan: the lane's first item (the demonstration) must be
        // counted as emitted first, or every later item's number and seed would be off by one.
        lane.begin();
        if let Some((a, result)) = c.view::<AdaptEpisodeSpec>() {
            let outcome = match result {
                Ok(o) if o.validate(a).is_ok() => Ok(o),
                _ => Err(()),
            };
            if let Some(m) = outcome.as_ref().ok().and_then(|o| o.metrics) {
                out.points.push(CurvePoint {
                    series: "force_closure".into(),
                    x: self.absorbed as f64,
                    y: m.force_closure,
                });
            }
            lane.absorb_episode(a, outcome, &mut out.snapshots);
        } else if let Some((g, result)) = c.view::<GmmFitSpec>() {
            lane.absorb_fit(g, result.ok(), &mut out.snapshots);
        } else {
            self.rejected += 1;
        }
        self.lanes[l].settle();
        self.start_reuse_from(l);
    }
    fn stream(&self, _phase: u32, spec: &TrialSpec) -> u32 {
        self.lane_of(spec).map_or(0, |l| l as u32)
    }
    fn scores(&self) -> BTreeMap<String, f64> {
        document::scores(self)
    }
    fn served(&self) -> Vec<Served> {
        vec![
            Served {
                name: "gmm",
                endpoint: Endpoint::Model,
            },
            Served {
                name: "adaptation",
                endpoint: Endpoint::Policy,
            },
        ]
    }
    fn model(&self, name: &str) -> Option<(u64, String)> {
        serve::model(self, name)
    }
    fn policy(&self, name: &str, query: &[u8]) -> Result<Vec<u8>, ErrorReply> {
        serve::policy(self, name, query)
    }
    fn document(&self) -> Document {
        document::document(self)
    }
}
