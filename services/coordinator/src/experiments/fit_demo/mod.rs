//! `fit-demo`: a Gaussian-mixture model selection spread over the workers as fit work items.
//!
//! Planning stores the seeded data set once (model `dataset`, version 0) and plans one fit item
//! per (K, restart), K = 1..=max_k; each refers to the data set. Absorbing keeps each K's best
//! restart (highest log-likelihood; the earlier restart on a tie), and the selection is the K
//! of lowest BIC. Absorption in item order makes the result independent of how the fits were
//! spread over the workers.

use std::collections::BTreeMap;

use prehend_learn::kinds::adaptation::gmm_from_mixture;
use prehend_learn::{LearnError, fit_job, gmm};
use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::fit::{Dataset, GmmFitOutcome, GmmFitSpec};
use prehend_protocol::kinds::fit_demo::FitDemoTable;
use prehend_protocol::public::CurvePoint;
use prehend_protocol::report::{Block, Document, Figure, Panel, Series, Style, Table, palette};
use prehend_protocol::work::ModelRef;
use serde::Serialize;

use super::{
    Committed, Effects, Endpoint, Experiment, Plan, PlanCtx, Planned, Served, Snapshot, mix,
};

impl super::Kind for prehend_protocol::kinds::fit_demo::FitDemoParams {
    fn create(&self, spec: &ExperimentSpec) -> Result<Box<dyn Experiment>, String> {
        Ok(Box::new(FitDemo::new(spec)?))
    }
}

const DATASET: &str = "dataset";
/// Salt of the data set's seed.
const SALT_DATA: u64 = 0x6461_7461;

pub struct FitDemo {
    table: FitDemoTable,
    seed: u64,
    planned: u64,
    failed: u64,
    absorbed: u64,
    /// The best restart of each K so far.
    best: BTreeMap<u32, GmmFitOutcome>,
}

/// One candidate of the selection.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Candidate {
    pub k: u32,
    pub restart: u32,
    pub log_likelihood: f64,
    pub bic: f64,
    pub converged: bool,
}

impl FitDemo {
    pub fn new(spec: &ExperimentSpec) -> Result<Self, String> {
        let p: &prehend_protocol::kinds::fit_demo::FitDemoParams = spec
            .params
            .view()
            .ok_or_else(|| format!("not a fit-demo: {}", spec.kind()))?;
        Ok(Self {
            table: p.fit.clone(),
            seed: spec.seed,
            planned: 0,
            failed: 0,
            absorbed: 0,
            best: BTreeMap::new(),
        })
    }

    /// The data set every fit of this experiment runs on.
    pub fn dataset(&self) -> Dataset {
        let t = &self.table;
        fit_job::planted_dataset(self.seed ^ SALT_DATA, t.samples, t.dim, t.planted)
    }

    /// The fit spec of item `i`: K = i / restarts + 1, restart i % restarts.
    pub fn fit_spec(&self, i: u64) -> GmmFitSpec {
        let t = &self.table;
        let r = u64::from(t.restarts);
        GmmFitSpec {
            data: ModelRef {
                name: DATASET.into(),
                version: 0,
            },
            k: (i / r) as u32 + 1,
            restart: (i % r) as u32,
            seed: mix(self.seed, i),
            max_iter: t.max_iter,
            tol: t.tol,
            reg_covar: t.reg_covar,
        }
    }

    /// Every fit run straight through the learn crate in this process, in item order: K →
    /// (best log-likelihood, its restart). What the distributed reduction must equal (tests).
    pub fn fits_in_one_process(&self) -> Result<BTreeMap<u32, (f64, u32)>, LearnError> {
        let x = fit_job::matrix(&self.dataset())?;
        let mut best: BTreeMap<u32, (f64, u32)> = BTreeMap::new();
        for i in 0..self.total() {
            let s = self.fit_spec(i);
            let cfg = gmm::EmConfig {
                max_iter: s.max_iter,
                tol: s.tol,
                reg_covar: s.reg_covar,
            };
            let f = gmm::fit_restart(&x, s.k as usize, s.seed, &cfg)?;
            let e = best.entry(s.k).or_insert((f64::NEG_INFINITY, 0));
            if f.log_likelihood > e.0 {
                *e = (f.log_likelihood, s.restart);
            }
        }
        Ok(best)
    }

    /// Every candidate's best restart and BIC, K ascending.
    pub fn candidates(&self) -> Vec<Candidate> {
        let (n, d) = (self.table.samples as usize, self.table.dim as usize);
        self.best
            .values()
            .map(|o| Candidate {
                k: o.k,
                restart: o.restart,
                log_likelihood: o.log_likelihood,
                bic: gmm::bic(o.log_likelihood, n, o.k as usize, d),
                converged: o.converged,
            })
            .collect()
    }

    /// The selected mixture: the candidate of lowest BIC (the smaller K on a tie).
    pub fn selected(&self) -> Option<&GmmFitOutcome> {
        let best = self
            .candidates()
            .into_iter()
            .min_by(|a, b| a.bic.total_cmp(&b.bic).then(a.k.cmp(&b.k)))?;
        self.best.get(&best.k)
    }
}

impl Experiment for FitDemo {
    fn phases(&self) -> Vec<String> {
        vec!["fits".into()]
    }
    fn phase(&self) -> u32 {
        0
    }
    fn total(&self) -> u64 {
        u64::from(self.table.max_k) * u64::from(self.table.restarts)
    }
    fn restore(&mut self, _item: u64, _planned: &Planned) {
        self.planned += 1;
    }
    /// Counters and each K's best restart: all the selection needs.
    fn checkpoint(&self) -> Option<Vec<u8>> {
        Some(prehend_protocol::codec::to_postcard(&(
            self.planned,
            self.failed,
            self.absorbed,
            &self.best,
        )))
    }
    fn resume(&mut self, bytes: &[u8]) -> Result<(), String> {
        (self.planned, self.failed, self.absorbed, self.best) =
            prehend_protocol::codec::from_postcard(bytes).map_err(|e| e.to_string())?;
        Ok(())
    }
    fn plan(&mut self, ctx: PlanCtx, out: &mut Effects) -> Result<Plan, String> {
        if self.planned == 0 {
            out.snapshots.push(Snapshot {
                name: DATASET.into(),
                version: 0,
                bytes: prehend_protocol::codec::to_postcard(&self.dataset()),
            });
        }
        let total = self.total();
        let mut planned = self.planned;
        let plan = super::plan_single_phase(&mut planned, total, ctx, |i| self.fit_spec(i).into());
        self.planned = planned;
        Ok(plan)
    }
    fn absorb(&mut self, c: &Committed, out: &mut Effects) {
        self.absorbed += 1;
        let Some((spec, Ok(o))) = c.view::<GmmFitSpec>() else {
            self.failed += 1;
            return;
        };
        // K and the restart come from the planned spec; a report that disagrees, or whose
        // mixture is not a mixture in the data's dimension, is a failure.
        let d = self.table.dim as usize;
        if (o.k, o.restart) != (spec.k, spec.restart)
            || o.weights.len() != spec.k as usize
            || !o.log_likelihood.is_finite()
            || o.means.first().is_none_or(|m| m.len() != d)
            || gmm_from_mixture(&o.mixture()).is_err()
        {
            self.failed += 1;
            return;
        }
        let better = self
            .best
            .get(&o.k)
            .is_none_or(|b| o.log_likelihood > b.log_likelihood);
        if better {
            self.best.insert(o.k, o.clone());
        }
        out.points.push(CurvePoint {
            series: format!("log_likelihood/K{}", o.k),
            x: f64::from(o.restart),
            y: o.log_likelihood,
        });
    }
    fn scores(&self) -> BTreeMap<String, f64> {
        let mut out = BTreeMap::new();
        for c in self.candidates() {
            out.insert(format!("bic/K{}", c.k), c.bic);
            out.insert(format!("log_likelihood/K{}", c.k), c.log_likelihood);
        }
        if self.absorbed == self.total()
            && let Some(s) = self.selected()
        {
            out.insert("selected_k".into(), f64::from(s.k));
        }
        out.insert("failed".into(), self.failed as f64);
        out
    }
    fn served(&self) -> Vec<Served> {
        vec![Served {
            name: "selection",
            endpoint: Endpoint::Model,
        }]
    }
    fn document(&self) -> Document {
        let candidates = self.candidates();
        let selected = self.selected().map(|s| s.k);
        let t = &self.table;
        let table = Table {
            caption: Some("Each K's best restart; the selection is the lowest BIC.".into()),
            header: [
                "K",
                "best restart",
                "log-likelihood",
                "BIC",
                "converged",
                "selected",
            ]
            .map(String::from)
            .to_vec(),
            rows: candidates
                .iter()
                .map(|c| {
                    vec![
                        c.k.to_string(),
                        c.restart.to_string(),
                        format!("{:.3}", c.log_likelihood),
                        format!("{:.3}", c.bic),
                        c.converged.to_string(),
                        if Some(c.k) == selected { "◀" } else { "" }.into(),
                    ]
                })
                .collect(),
        };
        let points: Vec<[f64; 2]> = candidates.iter().map(|c| [f64::from(c.k), c.bic]).collect();
        let line = |style, width| Series {
            label: String::new(),
            colour: palette::BLUE,
            style,
            width,
            points: points.clone(),
        };
        let figure = Figure {
            file: "bic.png".into(),
            caption: format!(
                "BIC of each K's best restart ({} samples, {} dimensions, {} planted components).",
                t.samples, t.dim, t.planted
            ),
            columns: 1,
            panel_width: 600,
            panel_height: 400,
            panels: vec![Panel {
                title: "model selection".into(),
                x_label: "K (components)".into(),
                y_label: "BIC".into(),
                x_range: None,
                y_range: None,
                series: vec![line(Style::Line, 2), line(Style::Points, 4)],
            }],
        };
        Document {
            title: format!(
                "Gaussian-mixture model selection: K = 1..{} × {} EM restarts, selected K = {}",
                t.max_k,
                t.restarts,
                selected.map_or("–".into(), |k| k.to_string())
            ),
            summary: Some(table.clone()),
            blocks: vec![Block::Table(table), Block::Figure(figure)],
        }
    }

    fn model(&self, name: &str) -> Option<(u64, String)> {
        (name == "selection").then(|| {
            let body = serde_json::json!({
                "samples": self.table.samples,
                "dim": self.table.dim,
                "fits_absorbed": self.absorbed,
                "candidates": self.candidates(),
                "selected": self.selected(),
            });
            (self.absorbed, body.to_string())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prehend_learn::fit_job::RunFit;
    use prehend_protocol::trial::TrialOutcome;

    fn spec() -> ExperimentSpec {
        prehend_protocol::experiment::builtin("fit-demo").unwrap()
    }

    /// Runs every fit in this process, computed in the order of `order` (a permutation) and
    /// absorbed in item order as the coordinator does; returns the selection's JSON.
    fn select(order: impl Fn(usize) -> usize) -> (String, FitDemo) {
        select_with_checkpoint(order, None).0
    }

    /// [`select`], also resuming a fresh experiment from a checkpoint taken after `cut` items
    /// and absorbing the rest into it; returns both.
    fn select_with_checkpoint(
        order: impl Fn(usize) -> usize,
        cut: Option<usize>,
    ) -> ((String, FitDemo), Option<FitDemo>) {
        let mut exp = FitDemo::new(&spec()).unwrap();
        let mut fx = Effects::default();
        let Plan::Items(items) = exp.plan(PlanCtx::unbounded(0, 0), &mut fx).unwrap() else {
            panic!("no items")
        };
        let data: Dataset = prehend_protocol::codec::from_postcard(&fx.snapshots[0].bytes).unwrap();
        let n = items.len();
        let mut results: Vec<Option<Result<TrialOutcome, String>>> = vec![None; n];
        for j in 0..n {
            let i = order(j);
            let f = items[i].spec.view::<GmmFitSpec>().unwrap();
            results[i] = Some(f.run(&data).map(Into::into).map_err(|e| e.to_string()));
        }
        let results: Vec<_> = results.into_iter().map(Option::unwrap).collect();
        let mut resumed = None;
        for i in 0..n {
            if Some(i) == cut {
                let mut r = FitDemo::new(&spec()).unwrap();
                r.resume(&exp.checkpoint().unwrap()).unwrap();
                resumed = Some(r);
            }
            let c = Committed {
                item: i as u64,
                phase: 0,
                spec: &items[i].spec,
                result: &results[i],
            };
            exp.absorb(&c, &mut Effects::default());
            if let Some(r) = resumed.as_mut() {
                r.absorb(&c, &mut Effects::default());
            }
        }
        ((exp.model("selection").unwrap().1, exp), resumed)
    }

    /// A checkpoint mid-run and the rest absorbed after it give the same selection, scores and
    /// state as the whole run; bytes that are not a checkpoint are refused.
    #[test]
    fn a_checkpoint_and_the_rest_give_the_whole_selection() {
        let ((json, exp), resumed) = select_with_checkpoint(|i| i, Some(17));
        let r = resumed.unwrap();
        assert_eq!(r.model("selection").unwrap().1, json);
        assert_eq!(r.scores(), exp.scores());
        assert_eq!(r.checkpoint(), exp.checkpoint());
        assert!(
            FitDemo::new(&spec())
                .unwrap()
                .resume(b"\x04\x00zz")
                .is_err()
        );
    }

    /// The distributed reduction equals the same fits run in one process, and the selection
    /// recovers the planted number of components.
    #[test]
    fn selection_equals_one_process_fits_and_finds_the_planted_k() {
        let (json, exp) = select(|i| i);
        let (again, _) = select(|i| 29 - i);
        assert_eq!(json, again);
        let best = exp.fits_in_one_process().unwrap();
        let t = &exp.table;
        for c in exp.candidates() {
            assert_eq!(
                c.log_likelihood.to_bits(),
                best[&c.k].0.to_bits(),
                "K = {}",
                c.k
            );
            assert_eq!(c.restart, best[&c.k].1, "K = {}", c.k);
        }
        assert_eq!(exp.selected().unwrap().k, t.planted);
        assert_eq!(exp.scores()["selected_k"], f64::from(t.planted));
    }

    /// A worker that reports a better log-likelihood with a mixture that is not one (NaN,
    /// asymmetric or indefinite covariance, wrong dimension) gets a failed fit, never the pick.
    #[test]
    fn a_lying_fit_report_is_failed_and_never_selected() {
        let (_, honest) = select(|i| i);
        let mut fx = Effects::default();
        let mut exp = FitDemo::new(&spec()).unwrap();
        let Plan::Items(items) = exp.plan(PlanCtx::unbounded(0, 0), &mut fx).unwrap() else {
            panic!("no items")
        };
        let data: Dataset = prehend_protocol::codec::from_postcard(&fx.snapshots[0].bytes).unwrap();
        let lies: [fn(&mut GmmFitOutcome); 4] = [
            |o| o.covariances[0][0] = f64::NAN,
            |o| o.covariances[0][1] += 1.0,
            |o| o.covariances[0][0] = -1.0,
            |o| o.means[0].push(0.0),
        ];
        let mut lied = 0;
        for (i, item) in items.iter().enumerate() {
            let mut o = item.spec.view::<GmmFitSpec>().unwrap().run(&data).unwrap();
            // Every lie claims the best log-likelihood there is.
            if i % 3 == 0 {
                lies[lied % lies.len()](&mut o);
                o.log_likelihood = f64::MAX;
                lied += 1;
            }
            exp.absorb(
                &Committed {
                    item: i as u64,
                    phase: 0,
                    spec: &item.spec,
                    result: &Ok(o.into()),
                },
                &mut Effects::default(),
            );
        }
        assert!(lied >= lies.len());
        assert_eq!(exp.scores()["failed"], lied as f64);
        assert!(exp.candidates().iter().all(|c| c.log_likelihood < 0.0));
        let honest_best: BTreeMap<u32, f64> = honest
            .candidates()
            .iter()
            .map(|c| (c.k, c.log_likelihood))
            .collect();
        for c in exp.candidates() {
            assert!(c.log_likelihood <= honest_best[&c.k], "K = {}", c.k);
        }
    }
}
