//! `grasp-demo`: grasp trials over the three seed-000 object families (cylinder, rectangular
//! prism, irregular triangular prism) with each of the four controllers (T,1), (T,2), (1,2),
//! (T,1,2), every trial with the lift/shake test. Item `i` runs family `i % 3` with controller
//! `(i / 3) % 4` and seed `mix(seed, i)`, so cells fill evenly and a spec determines its items.
//!
//! Scores per `<family>/<controller>`: `mu0_median` (trials without an equilibrium count as
//! +∞ in the median; reported as 1e9 if the median is one; kept as a histogram of 0.001-wide
//! bins over [0, 2], so memory does not grow with the trials: the median is the midpoint of its
//! bin, values above 2 share one bin and report 2), `score_mean` (mean 1 − μ₀ clamped to
//! [−1, 1], −1 without an equilibrium, seed 000's reward), `shake_success` (fraction that held
//! through lift and shake), `probes_mean`, `converged` (fraction), and `n`.

use std::collections::BTreeMap;

use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::grasp::{ContactSubset, GraspSpec, ObjectFamily};
use prehend_protocol::public::CurvePoint;
use serde::{Deserialize, Serialize};

use super::{Committed, Effects, Experiment, Plan, PlanCtx, Planned, mix};

impl super::Kind for prehend_protocol::kinds::trials::GraspDemoParams {
    fn create(&self, spec: &ExperimentSpec) -> Result<Box<dyn Experiment>, String> {
        Ok(Box::new(GraspDemo::new(spec)?))
    }
}

/// The grasp spec of item `index`.
pub fn spec_for(seed: u64, index: u64) -> GraspSpec {
    let family = ObjectFamily::SEED000[(index % 3) as usize];
    let controller = ContactSubset::ALL[((index / 3) % 4) as usize];
    let mut g = GraspSpec::seed000(mix(seed, index), family, controller);
    g.physical_test = true;
    g
}

/// μ₀ histogram bins of [`BIN`] over [0, 2]; one more for values above, one for "none".
const BIN: f64 = 1e-3;
const BINS: usize = 2000;

#[derive(Clone, Serialize, Deserialize)]
struct Cell {
    n: u64,
    /// Counts per μ₀ bin: [0, BINS) in range, BINS above 2, BINS + 1 no equilibrium.
    mu0: Vec<u64>,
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

impl Default for Cell {
    fn default() -> Self {
        Self {
            n: 0,
            mu0: vec![0; BINS + 2],
            score_sum: 0.0,
            shake_ok: 0,
            probes: 0,
            converged: 0,
        }
    }
}

impl Cell {
    fn add_mu0(&mut self, mu0: Option<f64>) {
        let bin = match mu0 {
            None => BINS + 1,
            Some(m) if m.is_nan() => BINS + 1,
            Some(m) => ((m.max(0.0) / BIN) as usize).min(BINS),
        };
        self.mu0[bin] += 1;
        self.n += 1;
    }

    /// The median μ₀ (the lower median for an even count, as the sorted list gave): a bin's
    /// midpoint, 2 above the range, +∞ when it has no equilibrium.
    fn median(&self) -> f64 {
        let rank = self.n / 2;
        let mut seen = 0;
        for (b, count) in self.mu0.iter().enumerate() {
            seen += count;
            if seen > rank {
                return match b {
                    b if b < BINS => (b as f64 + 0.5) * BIN,
                    BINS => 2.0,
                    _ => f64::INFINITY,
                };
            }
        }
        f64::NAN
    }
}

impl GraspDemo {
    pub fn new(spec: &ExperimentSpec) -> Result<Self, String> {
        let p: &prehend_protocol::kinds::trials::GraspDemoParams = spec
            .params
            .view()
            .ok_or_else(|| format!("not a grasp-demo: {}", spec.kind()))?;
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
            |i| spec_for(self.seed, i).into(),
        ))
    }
    fn windowed(&self) -> bool {
        true
    }
    fn checkpoint(&self) -> Option<Vec<u8>> {
        Some(prehend_protocol::codec::to_postcard(&(
            self.planned,
            self.failed,
            &self.cells,
        )))
    }
    fn resume(&mut self, bytes: &[u8]) -> Result<(), String> {
        (self.planned, self.failed, self.cells) =
            prehend_protocol::codec::from_postcard(bytes).map_err(|e| e.to_string())?;
        Ok(())
    }
    fn absorb(&mut self, c: &Committed, out: &mut Effects) {
        let Some((g, Ok(o))) = c.view::<GraspSpec>() else {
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
        cell.add_mu0(o.mu0);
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
            let n = cell.n.max(1) as f64;
            let median = cell.median();
            let key = |what: &str| format!("{what}/{family}/{controller}");
            out.insert(
                key("mu0_median"),
                if median.is_finite() { median } else { 1e9 },
            );
            out.insert(key("score_mean"), cell.score_sum / n);
            out.insert(key("shake_success"), cell.shake_ok as f64 / n);
            out.insert(key("probes_mean"), cell.probes as f64 / n);
            out.insert(key("converged"), cell.converged as f64 / n);
            out.insert(key("n"), cell.n as f64);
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

    /// The histogram's median is the sorted list's lower median to within half a bin.
    #[test]
    fn the_median_is_kept_in_constant_memory() {
        let values = [0.31, 0.05, 1.7, 0.2999, 5.0, 0.9];
        let mut cell = Cell::default();
        for v in values {
            cell.add_mu0(Some(v));
        }
        cell.add_mu0(None);
        let mut sorted: Vec<f64> = values.to_vec();
        sorted.push(f64::INFINITY);
        sorted.sort_by(f64::total_cmp);
        let exact = sorted[sorted.len() / 2];
        assert!(
            (cell.median() - exact).abs() <= BIN / 2.0 + 1e-12,
            "{} vs {exact}",
            cell.median()
        );
        let mut none = Cell::default();
        none.add_mu0(None);
        assert_eq!(none.median(), f64::INFINITY);
        let mut high = Cell::default();
        high.add_mu0(Some(7.0));
        assert_eq!(high.median(), 2.0);
    }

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
