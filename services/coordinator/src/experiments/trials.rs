//! Single-phase experiments: `smoke` (real rapier drops) and `null` (dispatch benchmarks).

use std::collections::BTreeMap;

use prehend_protocol::experiment::{ExperimentKind, ExperimentSpec};
use prehend_protocol::public::CurvePoint;
use prehend_protocol::trial::{SmokeSpec, TrialOutcome, TrialSpec};

use super::{Committed, Experiment, Plan, Planned};

pub struct Trials {
    kind: ExperimentKind,
    seed: u64,
    total: u64,
    planned: u64,
    summary: Summary,
}

#[derive(Default)]
struct Summary {
    committed: u64,
    failed: u64,
    settled: u64,
    settle_time_sum: f64,
    contacts_sum: u64,
    shapes: BTreeMap<String, u64>,
}

impl Trials {
    pub fn new(spec: &ExperimentSpec) -> Self {
        Self {
            kind: spec.kind,
            seed: spec.seed,
            total: spec.trials(),
            planned: 0,
            summary: Summary::default(),
        }
    }
}

fn spec_for(kind: ExperimentKind, seed: u64, index: u64) -> TrialSpec {
    match kind {
        // Haptic and grasp-demo experiments have their own planners; never built as `Trials`.
        ExperimentKind::Null | ExperimentKind::Haptic | ExperimentKind::GraspDemo => {
            TrialSpec::Null
        }
        // A per-trial seed that differs between experiments with different master seeds.
        ExperimentKind::Smoke => TrialSpec::Smoke(SmokeSpec {
            seed: mix(seed, index),
        }),
    }
}

/// SplitMix64 of (seed, index): independent-looking per-trial seeds.
pub fn mix(seed: u64, index: u64) -> u64 {
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(index)
        .wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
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
    fn plan(&mut self, next_item: u64, outstanding: u64) -> Result<Plan, String> {
        let (kind, seed) = (self.kind, self.seed);
        Ok(super::plan_single_phase(
            &mut self.planned,
            self.total,
            next_item,
            outstanding,
            |i| spec_for(kind, seed, i),
        ))
    }
    fn absorb(&mut self, c: &Committed) -> Vec<CurvePoint> {
        let s = &mut self.summary;
        s.committed += 1;
        match c.result {
            Ok(TrialOutcome::Smoke(o)) => {
                s.settled += u64::from(o.settled);
                s.settle_time_sum += o.settle_time_s;
                s.contacts_sum += u64::from(o.contacts);
                *s.shapes.entry(o.shape.clone()).or_default() += 1;
                vec![CurvePoint {
                    series: format!("settle_time_s/{}", o.shape),
                    x: c.seq as f64,
                    y: o.settle_time_s,
                }]
            }
            Ok(_) => Vec::new(),
            Err(_) => {
                s.failed += 1;
                Vec::new()
            }
        }
    }
    fn scores(&self) -> BTreeMap<String, f64> {
        let s = &self.summary;
        let mut out = BTreeMap::new();
        if self.kind == ExperimentKind::Smoke {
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
