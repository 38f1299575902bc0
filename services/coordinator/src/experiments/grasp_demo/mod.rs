//! `grasp-demo`: grasp trials over the three seed-000 object families (cylinder, rectangular
//! prism, irregular triangular prism) with each of the four controllers (T,1), (T,2), (1,2),
//! (T,1,2), every trial with the lift/shake test. Item `i` runs family `i % 3` with controller
//! `(i / 3) % 4` and seed `mix(seed, i)`, so cells fill evenly and a spec determines its items.
//!
//! Scores per `<family>/<controller>`: `mu0_median` (trials without an equilibrium count as
//! +∞ in the median; reported as 1e9 if the median is one), `score_mean` (mean 1 − μ₀ clamped to
//! [−1, 1], −1 without an equilibrium, seed 000's reward), `shake_success` (fraction that held
//! through lift and shake), `probes_mean`, `converged` (fraction), and `n`.

use std::collections::BTreeMap;

use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::grasp::{ContactSubset, GraspSpec, ObjectFamily};
use prehend_protocol::kinds::KindParams;
use prehend_protocol::public::CurvePoint;
use prehend_protocol::trial::{TrialOutcome, TrialSpec};

use super::{Committed, Effects, Experiment, Plan, PlanCtx, Planned, Registered, mix};

pub const KIND: Registered = Registered {
    kind: "grasp-demo",
    create: |spec| Ok(Box::new(GraspDemo::new(spec)?)),
};

/// The grasp spec of item `index`.
pub fn spec_for(seed: u64, index: u64) -> GraspSpec {
    let family = ObjectFamily::SEED000[(index % 3) as usize];
    let controller = ContactSubset::ALL[((index / 3) % 4) as usize];
    let mut g = GraspSpec::seed000(mix(seed, index), family, controller);
    g.physical_test = true;
    g
}

#[derive(Default)]
struct Cell {
    mu0: Vec<f64>,
    score_sum: f64,
    shake_ok: u64,
    probes: u64,
    converged: u64,
}

pub struct GraspDemo {
    seed: u64,
    total: u64,
    planned: u64,
    failed: u64,
    cells: BTreeMap<(String, String), Cell>,
}

impl GraspDemo {
    pub fn new(spec: &ExperimentSpec) -> Result<Self, String> {
        let KindParams::GraspDemo(p) = &spec.params else {
            return Err(format!("not a grasp-demo: {}", spec.kind()));
        };
        Ok(Self {
            seed: spec.seed,
            total: p.trials,
            planned: 0,
            failed: 0,
            cells: BTreeMap::new(),
        })
    }
}

impl Experiment for GraspDemo {
    fn phases(&self) -> Vec<String> {
        vec!["grasps".into()]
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
        Ok(super::plan_single_phase(
            &mut self.planned,
            self.total,
            ctx,
            |i| TrialSpec::Grasp(spec_for(self.seed, i)),
        ))
    }
    fn absorb(&mut self, c: &Committed, out: &mut Effects) {
        let (TrialSpec::Grasp(g), Ok(TrialOutcome::Grasp(o))) = (c.spec, c.result) else {
            self.failed += 1;
            return;
        };
        let family = g.object.family.as_str().to_string();
        let controller = g
            .controllers
            .last()
            .map(|c| c.as_str())
            .unwrap_or("?")
            .to_string();
        let cell = self
            .cells
            .entry((family.clone(), controller.clone()))
            .or_default();
        let mu0 = o.mu0.unwrap_or(f64::INFINITY);
        cell.mu0.push(mu0);
        cell.score_sum += match o.mu0 {
            Some(m) => 1.0 - m.clamp(0.0, 2.0),
            None => -1.0,
        };
        cell.shake_ok += u64::from(o.shake.is_some_and(|s| s.success));
        cell.probes += u64::from(o.probes);
        cell.converged += u64::from(o.converged);
        out.points.push(CurvePoint {
            series: format!("mu0/{family}/{controller}"),
            x: c.item as f64,
            y: mu0.min(10.0),
        });
    }
    fn scores(&self) -> BTreeMap<String, f64> {
        let mut out = BTreeMap::new();
        for ((family, controller), cell) in &self.cells {
            let n = cell.mu0.len().max(1) as f64;
            let mut m = cell.mu0.clone();
            m.sort_by(f64::total_cmp);
            let median = m.get(m.len() / 2).copied().unwrap_or(f64::NAN);
            let key = |what: &str| format!("{what}/{family}/{controller}");
            out.insert(
                key("mu0_median"),
                if median.is_finite() { median } else { 1e9 },
            );
            out.insert(key("score_mean"), cell.score_sum / n);
            out.insert(key("shake_success"), cell.shake_ok as f64 / n);
            out.insert(key("probes_mean"), cell.probes as f64 / n);
            out.insert(key("converged"), cell.converged as f64 / n);
            out.insert(key("n"), cell.mu0.len() as f64);
        }
        if self.failed > 0 {
            out.insert("failed".into(), self.failed as f64);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn items_cover_every_family_and_controller() {
        let mut seen = std::collections::BTreeSet::new();
        for i in 0..12 {
            let g = spec_for(1, i);
            assert!(g.physical_test);
            seen.insert((g.object.family.as_str(), g.controllers[0].as_str()));
        }
        assert_eq!(seen.len(), 12);
    }
}
