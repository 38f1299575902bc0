//! `vision`: seed 004's aspect recognition (part A), spread over the workers.
//!
//! One phase, `aspect`. Per object, item 0 learns the filtered model on the whole rendered
//! data set (the served `constellations` model and the `aspect` policy) and items 1..=splits
//! each learn on one split's training images and score the filtered, unfiltered and random
//! methods on its test images. A worker renders the object's images itself: image k depends
//! on the object's data seed and k alone, so every split (on any worker) sees the same data
//! set. Outcomes of one object are absorbed in item order (one stream per object), so the
//! results do not depend on which worker finished first.
//!
//! Scores per object and method: the share of test images covered, and the mean and SD of the
//! error modulo symmetry over the covered ones; per object the paired two-tailed t-test of
//! filtered against unfiltered over the test images both covered (the paper's test).

mod document;
pub mod grasp;
mod grasp_report;
mod orientation_serve;
mod serve;

use std::collections::BTreeMap;
use std::sync::Arc;

use prehend_learn::ttest::{self, TTest};
use prehend_protocol::ErrorReply;
use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::kinds::vision::VisionTable;
use prehend_protocol::kinds::vision::{
    AspectModel, AspectObject, AspectSpec, Drawing, MethodResult,
};
use prehend_protocol::public::CurvePoint;
use prehend_protocol::report::Document;
use prehend_protocol::trial::TrialSpec;
use serde::{Deserialize, Serialize};

use grasp::HapticPart;

use super::{
    Committed, Effects, Endpoint, Experiment, Plan, PlanCtx, Planned, Served, Snapshot, mix,
};

/// Changed whenever the checkpoint's layout changes: an older one is refused and the whole log
/// replayed. A large tag ("VIS" 2: part (a)'s haptic experiment), since the first layout began
/// with a small count where this stands.
const CHECKPOINT_FORMAT: u32 = 0x5649_5302;

impl super::Kind for prehend_protocol::kinds::vision::VisionParams {
    fn create(&self, spec: &ExperimentSpec) -> Result<Box<dyn Experiment>, String> {
        Ok(Box::new(Vision::new(spec)?))
    }
}

/// The methods compared, in report order.
pub const METHODS: [&str; 3] = ["filtered", "unfiltered", "random"];

/// One split's results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitResult {
    pub split: u32,
    pub filtered: MethodResult,
    pub unfiltered: MethodResult,
    pub random: Vec<f64>,
}

impl SplitResult {
    /// A method's errors per test image (`None`: not covered; the random guess covers all).
    pub fn errors(&self, method: &str) -> Vec<Option<f64>> {
        match method {
            "filtered" => self.filtered.errors.clone(),
            "unfiltered" => self.unfiltered.errors.clone(),
            _ => self.random.iter().map(|e| Some(*e)).collect(),
        }
    }
}

/// Everything learned about one object.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectResults {
    pub model: Option<AspectModel>,
    pub drawings: Vec<Drawing>,
    pub splits: Vec<SplitResult>,
    pub failed: u32,
}

/// Mean and sample SD; `None` with fewer than two values (no SD).
pub fn mean_sd(v: &[f64]) -> Option<(f64, f64)> {
    if v.len() < 2 {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    Some((mean, var.sqrt()))
}

impl ObjectResults {
    /// A method's errors over every split's covered test images, and how many were tested.
    pub fn covered_errors(&self, method: &str) -> (Vec<f64>, usize) {
        let all: Vec<Option<f64>> = self.splits.iter().flat_map(|s| s.errors(method)).collect();
        (all.iter().flatten().copied().collect(), all.len())
    }

    /// The paired t-test of filtered against unfiltered over the test images both covered,
    /// and the number of pairs.
    pub fn paired_test(&self) -> (Option<TTest>, usize) {
        let (a, b): (Vec<f64>, Vec<f64>) = self
            .splits
            .iter()
            .flat_map(|s| s.filtered.errors.iter().zip(&s.unfiltered.errors))
            .filter_map(|(f, u)| Some(((*f)?, (*u)?)))
            .unzip();
        (ttest::paired(&a, &b), a.len())
    }
}

pub struct Vision {
    table: VisionTable,
    seed: u64,
    planned: u64,
    results: Vec<ObjectResults>,
    /// Each object's model as the policy serves it: shared with running queries, not copied.
    served: Vec<Option<Arc<AspectModel>>>,
    /// Part (a), when the spec has `[vision.grasp]`.
    grasp: Option<grasp::GraspPart>,
    /// Set when restored items do not follow this build's item layout (a store written by an
    /// older build): the experiment then fails with this message instead of running on.
    layout_error: Option<String>,
}

impl Vision {
    pub fn new(spec: &ExperimentSpec) -> Result<Self, String> {
        let p: &prehend_protocol::kinds::vision::VisionParams = spec
            .params
            .view()
            .ok_or_else(|| format!("not a vision experiment: {}", spec.kind()))?;
        Ok(Self {
            table: p.vision.clone(),
            seed: spec.seed,
            planned: 0,
            results: vec![ObjectResults::default(); p.vision.objects.len()],
            served: vec![None; p.vision.objects.len()],
            grasp: p
                .vision
                .grasp
                .clone()
                .map(|t| grasp::GraspPart::new(*t, mix(spec.seed, 0x6a)))
                .transpose()?,
            layout_error: None,
        })
    }

    /// The object's data seed: by the object, not its place in the list, so that naming
    /// fewer objects leaves the others' data sets as they were.
    fn data_seed(&self, object: AspectObject) -> u64 {
        let k = AspectObject::ALL
            .iter()
            .position(|o| *o == object)
            .unwrap_or(0);
        mix(self.seed, k as u64)
    }

    fn spec_for(&self, item: u64) -> TrialSpec {
        let per = self.table.per_object();
        let object = (item / per) as usize;
        let k = item % per;
        let data_seed = self.data_seed(self.table.objects[object]);
        let split = (k > 0).then(|| (k - 1) as u32);
        self.table
            .item(object, split, data_seed, mix(data_seed, k))
            .into()
    }

    fn object_index(&self, object: AspectObject) -> Option<usize> {
        self.table.objects.iter().position(|o| *o == object)
    }

    pub fn table(&self) -> &VisionTable {
        &self.table
    }

    pub fn results(&self) -> &[ObjectResults] {
        &self.results
    }

    pub fn grasp(&self) -> Option<&grasp::GraspPart> {
        self.grasp.as_ref()
    }

    fn aspect_total(&self) -> u64 {
        self.table.objects.len() as u64 * self.table.per_object()
    }

    fn models_absorbed(&self) -> u64 {
        self.results.iter().filter(|r| r.model.is_some()).count() as u64
    }
}

impl Experiment for Vision {
    fn phases(&self) -> Vec<String> {
        let mut phases = vec!["aspect".to_string()];
        if self.grasp.is_some() {
            phases.extend(["grasp data", "grasp learn", "grasp test"].map(String::from));
            phases.extend(grasp::HAPTIC_PHASES.map(String::from));
        }
        phases
    }
    /// Part (a)'s phase, or its haptic experiment's while the grasp test waits for its policies.
    fn phase(&self) -> u32 {
        match &self.grasp {
            Some(g) if g.waits_for_policies() => g.haptic.phase(),
            Some(g) => g.phase(),
            None => 0,
        }
    }
    fn total(&self) -> u64 {
        self.aspect_total() + self.grasp.as_ref().map_or(0, grasp::GraspPart::total)
    }
    fn restore(&mut self, item: u64, planned: &Planned) {
        if let Some(g) = &self.grasp
            && planned.phase == grasp::TEST
            && g.haptic.counters.planned == 0
            && self.layout_error.is_none()
        {
            self.layout_error = Some(format!(
                "item {item} is a grasp test planned before any item of the haptic experiment that this build runs inside part (a): an older Prehend planned it. Its trial log is kept as it is; submit the spec again to run it with this build"
            ));
        }
        match &mut self.grasp {
            Some(g) if HapticPart::is_mine(planned.phase) => g.haptic.restore(item, planned),
            Some(g) if planned.phase > 0 => g.restore(planned),
            _ => self.planned += 1,
        }
    }
    /// The aspect items, part (a)'s data items and its haptic experiment's at once (they do
    /// not depend on each other); part (a)'s later phases as the ones before them are absorbed.
    fn plan(&mut self, ctx: PlanCtx, out: &mut Effects) -> Result<Plan, String> {
        if let Some(e) = &self.layout_error {
            return Err(e.clone());
        }
        let total = self.aspect_total();
        let mut items: Vec<Planned> = (self.planned..total)
            .map(|i| Planned {
                phase: 0,
                spec: self.spec_for(i),
            })
            .collect();
        self.planned = total;
        if let Some(g) = &mut self.grasp {
            g.plan(&mut items);
            let haptic = g.haptic.plan(ctx.next_item + items.len() as u64, out)?;
            items.extend(haptic);
        }
        Ok(if !items.is_empty() {
            Plan::Items(items)
        } else if ctx.outstanding > 0
            || self
                .grasp
                .as_ref()
                .is_some_and(|g| !g.done() || !g.haptic.counters.done)
        {
            Plan::Wait
        } else {
            Plan::Done
        })
    }
    fn stream(&self, phase: u32, spec: &TrialSpec) -> u32 {
        match (spec.view::<AspectSpec>(), &self.grasp) {
            (_, Some(g)) if HapticPart::is_mine(phase) => g.haptic.stream(phase, spec),
            (Some(a), _) => self.object_index(a.object).unwrap_or(0) as u32,
            // Part (a): one stream per phase, after the aspect objects' streams.
            _ => 1000 + phase,
        }
    }
    fn checkpoint(&self) -> Option<Vec<u8>> {
        let grasp = match &self.grasp {
            Some(g) => Some((&g.state, g.haptic.checkpoint()?)),
            None => None,
        };
        Some(prehend_protocol::codec::to_postcard(&(
            CHECKPOINT_FORMAT,
            self.planned,
            &self.results,
            grasp,
        )))
    }
    fn resume(&mut self, bytes: &[u8]) -> Result<(), String> {
        let grasp_state: Option<(grasp::GraspState, Vec<u8>)>;
        let format: u32;
        (format, self.planned, self.results, grasp_state) =
            prehend_protocol::codec::from_postcard(bytes).map_err(|e| e.to_string())?;
        if format != CHECKPOINT_FORMAT {
            return Err(format!(
                "a vision checkpoint of format {format}; this build writes {CHECKPOINT_FORMAT}"
            ));
        }
        match (&mut self.grasp, grasp_state) {
            (Some(g), Some((state, haptic))) => {
                g.state = state;
                g.haptic.resume(&haptic)?;
                g.serve_model();
            }
            (None, None) => {}
            _ => return Err("a checkpoint of another vision spec".into()),
        }
        self.served = self
            .results
            .iter()
            .map(|r| r.model.clone().map(Arc::new))
            .collect();
        Ok(())
    }
    fn absorb(&mut self, c: &Committed, out: &mut Effects) {
        if c.phase > 0 {
            if let Some(g) = &mut self.grasp {
                if HapticPart::is_mine(c.phase) {
                    g.haptic.absorb(c, out);
                } else {
                    g.absorb(c, out);
                }
            }
            return;
        }
        let Some((spec, result)) = c.view::<AspectSpec>() else {
            return;
        };
        let Some(k) = self.object_index(spec.object) else {
            return;
        };
        let Ok(o) = result else {
            self.results[k].failed += 1;
            return;
        };
        let name = spec.object.name();
        match spec.split {
            None => {
                if let Some(model) = &o.model {
                    out.snapshots.push(Snapshot {
                        name: format!("constellations/{name}"),
                        version: 1,
                        bytes: prehend_protocol::codec::to_postcard(model),
                    });
                }
                self.results[k].model = o.model.clone();
                self.served[k] = o.model.clone().map(Arc::new);
                self.results[k].drawings = o.drawings.clone();
            }
            Some(split) => {
                let result = SplitResult {
                    split,
                    filtered: o.filtered.clone(),
                    unfiltered: o.unfiltered.clone(),
                    random: o.random.clone(),
                };
                for method in METHODS {
                    let errors: Vec<f64> = result.errors(method).into_iter().flatten().collect();
                    if let Some((mean, _)) = mean_sd(&errors) {
                        out.points.push(CurvePoint {
                            series: format!("error/{name}/{method}"),
                            x: f64::from(split),
                            y: mean,
                        });
                    }
                }
                self.results[k].splits.push(result);
            }
        }
    }
    fn scores(&self) -> BTreeMap<String, f64> {
        let mut out = BTreeMap::new();
        let mut covered = [0usize; 3];
        let mut tested = 0;
        for (object, r) in self.table.objects.iter().zip(&self.results) {
            let name = object.name();
            for (m, method) in METHODS.iter().enumerate() {
                let (errors, n) = r.covered_errors(method);
                covered[m] += errors.len();
                if m == 0 {
                    tested += n;
                }
                if let Some((mean, sd)) = mean_sd(&errors) {
                    out.insert(format!("error_mean/{name}/{method}"), mean);
                    out.insert(format!("error_sd/{name}/{method}"), sd);
                }
                if n > 0 {
                    out.insert(
                        format!("covered/{name}/{method}"),
                        errors.len() as f64 / n as f64,
                    );
                }
            }
            if let (Some(t), _) = r.paired_test() {
                out.insert(format!("t_p/{name}"), t.p);
            }
            if let Some(m) = &r.model {
                out.insert(format!("constellations/{name}"), m.chains.len() as f64);
            }
            if r.failed > 0 {
                out.insert(format!("failed/{name}"), f64::from(r.failed));
            }
        }
        if !self.table.objects.is_empty() {
            for (m, method) in METHODS.iter().enumerate().take(2) {
                out.insert(format!("covered/{method}"), covered[m] as f64);
            }
            out.insert("tested".into(), tested as f64);
        }
        if let Some(g) = &self.grasp {
            g.scores(&mut out);
        }
        out
    }
    fn served(&self) -> Vec<Served> {
        let mut served = vec![
            Served {
                name: "constellations",
                endpoint: Endpoint::Model,
            },
            Served {
                name: "aspect",
                endpoint: Endpoint::Policy,
            },
        ];
        if self.grasp.is_some() {
            served.extend([
                Served {
                    name: grasp::MODEL,
                    endpoint: Endpoint::Model,
                },
                Served {
                    name: grasp::MODEL,
                    endpoint: Endpoint::Policy,
                },
            ]);
        }
        served
    }
    fn model(&self, name: &str) -> Option<(u64, String)> {
        if name == grasp::MODEL {
            let g = self.grasp.as_ref()?;
            let m = g.state.model.as_ref();
            return Some((
                u64::from(m.is_some()),
                serde_json::json!({ "model": m }).to_string(),
            ));
        }
        (name == "constellations").then(|| {
            let models: BTreeMap<&str, &AspectModel> = self
                .table
                .objects
                .iter()
                .zip(&self.results)
                .filter_map(|(o, r)| Some((o.name(), r.model.as_ref()?)))
                .collect();
            (
                self.models_absorbed(),
                serde_json::json!({ "objects": models }).to_string(),
            )
        })
    }
    fn policy_task(&self, name: &str, query: Vec<u8>) -> Result<super::PolicyTask, ErrorReply> {
        if let (Some(g), grasp::MODEL) = (&self.grasp, name) {
            let served = g.served.clone();
            return Ok(Box::new(move || orientation_serve::answer(served, &query)));
        }
        if name != "aspect" {
            let names = if self.grasp.is_some() {
                "'aspect' and 'orientation'"
            } else {
                "'aspect'"
            };
            return Err(ErrorReply::not_found(format!(
                "this experiment serves the policies {names}, not '{}'",
                prehend_protocol::experiment::excerpt(name)
            )));
        }
        let models: Vec<(AspectObject, Option<Arc<AspectModel>>)> = self
            .table
            .objects
            .iter()
            .copied()
            .zip(self.served.iter().cloned())
            .collect();
        let learn = self.table.learn.clone();
        Ok(Box::new(move || serve::answer(&models, &learn, &query)))
    }
    fn document(&self) -> Document {
        document::document(self)
    }
}

#[cfg(test)]
mod grasp_tests;
#[cfg(test)]
mod tests;
