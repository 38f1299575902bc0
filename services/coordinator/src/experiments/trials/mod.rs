//! Single-phase experiments: `smoke` (real rapier drops) and `null` (dispatch benchmarks).

use std::collections::BTreeMap;

use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::kinds::trials::{NullParams, SmokeParams};
use prehend_protocol::public::CurvePoint;
use prehend_protocol::trial::{SmokeOutcome, SmokeSpec, TrialSpec};

use serde::{Deserialize, Serialize};

use super::{Committed, Effects, Experiment, Plan, PlanCtx, Planned, mix};

impl super::Kind for SmokeParams {
    fn create(&self, spec: &ExperimentSpec) -> Result<Box<dyn Experiment>, String> {
        Ok(Box::new(Trials::new(spec)?))
    }
}

impl super::Kind for NullParams {
    fn create(&self, spec: &ExperimentSpec) -> Result<Box<dyn Experiment>, String> {
        Ok(Box::new(Trials::new(spec)?))
    }
}

pub struct Trials {
    smoke: bool,
    seed: u64,
    total: u64,
    planned: u64,
    summary: Summary,
}

#[derive(Default, Serialize, Deserialize)]
struct Summary {
    committed: u64,
    failed: u64,
    settled: u64,
    settle_time_sum: f64,
    contacts_sum: u64,
    shapes: BTreeMap<String, u64>,
}

impl Trials {
    pub fn new(spec: &ExperimentSpec) -> Result<Self, String> {
        let (smoke, total) = if let Some(p) = spec.params.view::<SmokeParams>() {
            (true, p.trials)
        } else if let Some(p) = spec.params.view::<NullParams>() {
            (false, p.trials)
        } else {
            return Err(format!("not a trials kind: {}", spec.kind()));
        };
        Ok(Self {
            smoke,
            seed: spec.seed,
            total,
            planned: 0,
            summary: Summary::default(),
        })
    }
}

impl Experiment for Trials {
    fn phases(&self) -> Vec<String> {
        vec!["trials".into()]
    }
    fn phase(&self) -> u32 {
        0
    }
    fn total(&self) -> u64 {
        self.total
    }
    fn restore(&mut self, _item: u64, _planned: &Planned) {
        self.planned += 1;
    }
    fn plan(&mut self, ctx: PlanCtx, _: &mut Effects) -> Result<Plan, String> {
        let (smoke, seed) = (self.smoke, self.seed);
        Ok(super::plan_single_phase(
            &mut self.planned,
            self.total,
            ctx,
            |i| {
                if smoke {
                    // A per-trial seed that differs between experiments with different master
                    // seeds.
                    SmokeSpec { seed: mix(seed, i) }.into()
                } else {
                    TrialSpec::Null
                }
            },
        ))
    }
    fn windowed(&self) -> bool {
        true
    }
    fn checkpoint(&self) -> Option<Vec<u8>> {
        Some(prehend_protocol::codec::to_postcard(&(
            self.planned,
            &self.summary,
        )))
    }
    fn resume(&mut self, bytes: &[u8]) -> Result<(), String> {
        (self.planned, self.summary) =
            prehend_protocol::codec::from_postcard(bytes).map_err(|e| e.to_string())?;
        Ok(())
    }
    fn absorb(&mut self, c: &Committed, out: &mut Effects) {
        let s = &mut self.summary;
        s.committed += 1;
        match c.result {
            Ok(o) => {
                // A null trial's outcome carries nothing to count.
                if let Some(o) = o.view::<SmokeOutcome>() {
                    s.settled += u64::from(o.settled);
                    s.settle_time_sum += o.settle_time_s;
                    s.contacts_sum += u64::from(o.contacts);
                    *s.shapes.entry(o.shape.clone()).or_default() += 1;
                    out.points.push(CurvePoint {
                        series: format!("settle_time_s/{}", o.shape),
                        x: c.item as f64,
                        y: o.settle_time_s,
                    });
                }
            }
            Err(_) => s.failed += 1,
        }
    }
    fn scores(&self) -> BTreeMap<String, f64> {
        let s = &self.summary;
        let mut out = BTreeMap::new();
        if self.smoke {
            let ok = (s.committed - s.failed).max(1) as f64;
            out.insert("settled_fraction".into(), s.settled as f64 / ok);
            out.insert("mean_settle_time_s".into(), s.settle_time_sum / ok);
            out.insert("mean_contacts".into(), s.contacts_sum as f64 / ok);
            for (shape, n) in &s.shapes {
                out.insert(format!("count/{shape}"), *n as f64);
            }
        }
        out
    }
}
