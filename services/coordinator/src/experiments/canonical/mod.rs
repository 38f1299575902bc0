//! `canonical`: seed 004's canonical grasps, with the model selection spread over the workers.
//!
//! Data sets: one per (difficulty, replicate, object) of the table (`CanonicalTable::data_sets`);
//! an experiment of one difficulty and one replicate has one per object, named by it.
//!
//! Phase `demonstrate`: one teleoperation trial per data set (a worker runs the scripted
//! teleoperator). When every record is in, the coordinator splits each into training and two
//! validation sets and fits eigengrasps to the training postures. It stores the result as the
//! model `data/<data set>`.
//!
//! Phase `select`: one fit item per (data set, finger model on/off, candidate, restart). Absorbing
//! in item order keeps, per candidate and criterion (ICL, BIC), the restart with the best score
//! on validation set 1, the earlier on a tie. The selections ([`SELECTIONS`]) then pick among
//! the kept candidates on validation set 2. Both steps depend only on the scores, so the result
//! is the same however the fits were spread.
//!
//! Phase `grasp` ([`grasps`]): reach-and-grasp trials in rapier from every selected cluster,
//! and random grasps; the served policy `canonical-grasps` ranks clusters by their measured
//! success.

mod checkpoint;
mod document;
mod grasps;
mod sweep;

use std::collections::BTreeMap;

use prehend_learn::canonical::{self, Candidate, RestartScore, SELECTIONS};
use prehend_learn::kinds::canonical as canonical_job;
use prehend_protocol::ErrorReply;
use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::kinds::canonical::CanonicalTable;
use prehend_protocol::kinds::canonical::{
    CanonicalFitOutcome, CanonicalFitSpec, DataSet, GraspDataset, ReachGraspSpec, TeleopSpec,
    WireComponent,
};
use prehend_protocol::public::CurvePoint;
use prehend_protocol::report::Document;
use prehend_protocol::work::ModelRef;
use serde::Serialize;

use super::{
    Committed, Effects, Endpoint, Experiment, Plan, PlanCtx, Planned, Served, Snapshot, mix,
};

impl super::Kind for prehend_protocol::kinds::canonical::CanonicalParams {
    fn create(&self, spec: &ExperimentSpec) -> Result<Box<dyn Experiment>, String> {
        Ok(Box::new(Canonical::new(spec)?))
    }
}

/// The seed stream of the training/validation splits (mixed onto a data set's seed).
const SPLIT_STREAM: u64 = 0x5_0117;

/// A candidate's best restart under one criterion, with its mixture.
#[derive(Debug, Clone)]
struct Kept {
    score: RestartScore,
    outcome: CanonicalFitOutcome,
}

/// The best restarts, per (data set index, finger model, BIC?, candidate).
type Best = BTreeMap<(usize, bool, bool, Candidate), Kept>;

pub struct Canonical {
    table: CanonicalTable,
    /// Every demonstration's data set, in plan order (`CanonicalTable::data_sets`).
    sets: Vec<DataSet>,
    seed: u64,
    /// The coordinator's secret (`Experiment::keyed`): the demonstrations' and splits' seeds
    /// come from it, so that a fit worker, which gets the public spec and the training split,
    /// cannot regenerate the validation sets.
    secret: u64,
    teleops_planned: u64,
    fits_planned: u64,
    grasps_planned: u64,
    failed: u64,
    datasets: Vec<Option<GraspDataset>>,
    teleops_absorbed: usize,
    fits_absorbed: u64,
    best: Best,
    /// What each rule chose, per data set: computed once, when the last fit is absorbed (empty
    /// until then).
    selections: Vec<Vec<Option<Chosen>>>,
    grasps: grasps::Grasps,
}

/// What a selection chose on one data set.
#[derive(Debug, Clone, Serialize)]
pub struct Chosen {
    pub selection: &'static str,
    pub fingers: bool,
    pub clusters: usize,
    pub girdles: usize,
    pub restart: u32,
    /// Adjusted Rand index against the scripted families on validation set 2 (transition
    /// samples left out).
    pub ari: f64,
    pub icl_or_bic: f64,
    pub weights: Vec<f64>,
    /// The chosen mixture (served as `canonical_grasps` for the paper's rule).
    #[serde(skip)]
    pub components: Vec<WireComponent>,
}

impl Canonical {
    pub fn new(spec: &ExperimentSpec) -> Result<Self, String> {
        let p: &prehend_protocol::kinds::canonical::CanonicalParams = spec
            .params
            .view()
            .ok_or_else(|| format!("not a canonical experiment: {}", spec.kind()))?;
        let sets = p.canonical.data_sets();
        let n = sets.len();
        Ok(Self {
            table: p.canonical.clone(),
            sets,
            seed: spec.seed,
            secret: 0,
            teleops_planned: 0,
            fits_planned: 0,
            grasps_planned: 0,
            failed: 0,
            datasets: vec![None; n],
            teleops_absorbed: 0,
            fits_absorbed: 0,
            best: Best::new(),
            selections: Vec::new(),
            grasps: grasps::Grasps::default(),
        })
    }

    /// How many data sets (demonstrations) the experiment fits.
    fn objects(&self) -> usize {
        self.sets.len()
    }

    /// Data set `i`'s name: the object alone when there is one data set per object.
    pub fn set_name(&self, i: usize) -> String {
        self.sets[i].name(self.sets.len() == self.table.objects.len())
    }

    /// The seed of data set `i`'s demonstration: a keyed one-way function of the secret, the
    /// experiment's seed and `i`, so that the seeds workers see do not give the secret back.
    fn demo_seed(&self, i: usize) -> u64 {
        prehend_learn::seed::keyed(self.secret, self.seed, i as u64)
    }

    /// The teleoperation trial of data set `i`.
    fn teleop_spec(&self, i: usize) -> TeleopSpec {
        TeleopSpec {
            object: self.sets[i].object,
            samples_per_family: self.table.samples_per_family,
            transitions: self.table.transitions,
            seed: self.demo_seed(i),
            difficulty: self.sets[i].difficulty,
        }
    }

    fn per_object(&self) -> u64 {
        2 * prehend_protocol::kinds::canonical::candidate_count(self.table.max_clusters)
            * u64::from(self.table.restarts)
    }

    /// The seed of data set `i`'s split into training and validation sets.
    fn split_seed(&self, i: usize) -> u64 {
        mix(self.demo_seed(i), SPLIT_STREAM)
    }

    fn data_ref(&self, i: usize) -> ModelRef {
        ModelRef {
            name: format!("data/{}", self.set_name(i)),
            version: 0,
        }
    }

    /// The fit of index `j` of the `select` phase: data set, then finger model (on, off), then
    /// candidate, then restart.
    pub fn fit_spec(&self, j: u64) -> (usize, CanonicalFitSpec) {
        let candidates = canonical::candidates(self.table.max_clusters as usize);
        let q = u64::from(self.table.restarts);
        let per_variant = candidates.len() as u64 * q;
        let object = (j / (2 * per_variant)) as usize;
        let rest = j % (2 * per_variant);
        let fingers = rest < per_variant;
        let c = candidates[((rest % per_variant) / q) as usize];
        (
            object,
            CanonicalFitSpec {
                data: self.data_ref(object),
                clusters: c.clusters as u32,
                girdles: c.girdles as u32,
                restart: (rest % q) as u32,
                seed: self.seed,
                fingers,
                lambda: self.table.lambda,
                max_iter: self.table.max_iter,
                tol: self.table.tol,
            },
        )
    }

    /// Validates a reported fit and scores it here, on validation sets the workers never see
    /// (no worker-sent score is trusted). Returns the ICL on validation set 1 when it improved
    /// its candidate's best, `Err` for a report that is not a fit of its candidate.
    fn absorb_fit(
        &mut self,
        object: usize,
        spec: &CanonicalFitSpec,
        o: &CanonicalFitOutcome,
    ) -> Result<Option<f64>, ()> {
        let Some(data) = &self.datasets[object] else {
            return Err(());
        };
        o.validate(spec, Some(data.finger_dim)).map_err(|_| ())?;
        let scored = canonical_job::score(o, data, self.table.lambda).map_err(|_| ())?;
        let mut improved = None;
        for bic in [false, true] {
            let score = scored.score(bic);
            let candidate = score.candidate;
            let key = (object, o.fingers, bic, candidate);
            let better = self
                .best
                .get(&key)
                .is_none_or(|k| score.validation1 < k.score.validation1);
            if better && score.validation1.is_finite() {
                if !bic {
                    improved = Some(score.validation1);
                }
                self.best.insert(
                    key,
                    Kept {
                        score,
                        outcome: o.clone(),
                    },
                );
            }
        }
        Ok(improved)
    }

    /// What each selection chose on data set `object` from the fits absorbed so far.
    pub fn chosen(&self, object: usize) -> Vec<Option<Chosen>> {
        let Some(data) = &self.datasets[object] else {
            return SELECTIONS.iter().map(|_| None).collect();
        };
        SELECTIONS
            .iter()
            .map(|s| {
                let kept: Vec<&Kept> = self
                    .best
                    .iter()
                    .filter(|((o, f, b, c), _)| {
                        *o == object && *f == s.fingers && *b == s.bic && (s.keep)(c)
                    })
                    .map(|(_, k)| k)
                    .collect();
                let scores: Vec<RestartScore> = kept.iter().map(|k| k.score).collect();
                let winner = canonical::select(&scores, s.filter)?;
                let k = kept.iter().find(|k| k.score == winner)?;
                let mixture = canonical_job::from_wire(&k.outcome.components).ok()?;
                let ari = canonical_job::ari_against_script(&mixture, data, s.fingers).ok()?;
                Some(Chosen {
                    selection: s.name,
                    fingers: s.fingers,
                    clusters: winner.candidate.clusters,
                    girdles: winner.candidate.girdles,
                    restart: winner.restart,
                    ari,
                    icl_or_bic: winner.validation2,
                    weights: k.outcome.components.iter().map(|c| c.weight).collect(),
                    components: k.outcome.components.clone(),
                })
            })
            .collect()
    }

    /// Absorbs one teleoperation record or fit.
    fn absorb_one(&mut self, c: &Committed, out: &mut Effects) {
        if let Some((spec, result)) = c.view::<TeleopSpec>() {
            self.teleops_absorbed += 1;
            // By its seed: a spec rebuilt from the stored JSON need not repeat every float bit.
            let object = (0..self.objects()).find(|&i| self.demo_seed(i) == spec.seed);
            let data = match (object, result) {
                (Some(i), Ok(record)) => canonical_job::dataset(record, self.split_seed(i))
                    .ok()
                    .map(|d| (i, d)),
                _ => None,
            };
            match data {
                Some((i, d)) => self.datasets[i] = Some(d),
                None => self.failed += 1,
            }
        } else if let Some((spec, result)) = c.view::<CanonicalFitSpec>() {
            self.fits_absorbed += 1;
            let object = (0..self.objects()).find(|&i| self.data_ref(i) == spec.data);
            let (Some(i), Ok(o)) = (object, result) else {
                self.failed += 1;
                return;
            };
            match self.absorb_fit(i, spec, o) {
                Err(()) => self.failed += 1,
                // One curve point per improvement of a candidate's best, not per fit.
                Ok(Some(icl)) => out.points.push(CurvePoint {
                    series: format!(
                        "{}/icl{}",
                        self.set_name(i),
                        if o.fingers { "" } else { "/no-fingers" }
                    ),
                    x: f64::from(o.clusters) + f64::from(o.girdles) / (f64::from(o.clusters) + 1.0),
                    y: icl,
                }),
                Ok(None) => {}
            }
        } else if let Some((_, result)) = c.view::<ReachGraspSpec>() {
            self.grasps.absorb(result.ok());
        } else {
            self.failed += 1;
        }
    }

    /// The grasp phase's plan from the selections (it depends on nothing else); returns its
    /// trials in item order.
    fn build_grasp_plan(&mut self) -> Vec<ReachGraspSpec> {
        self.grasps.build(
            &self.table,
            &self.sets,
            self.seed,
            &self.selections,
            &self.datasets,
        )
    }

    /// Every fit is in: the selections can be made.
    fn fits_done(&self) -> bool {
        self.teleops_absorbed == self.objects()
            && self.fits_absorbed == self.fits_planned
            && self.fits_planned > 0
    }
}

impl Experiment for Canonical {
    fn keyed(&mut self, secret: u64) {
        self.secret = secret;
    }
    fn phases(&self) -> Vec<String> {
        vec!["demonstrate".into(), "select".into(), "grasp".into()]
    }
    fn phase(&self) -> u32 {
        match (self.fits_planned, self.grasps.built) {
            (0, _) => 0,
            (_, false) => 1,
            _ => 2,
        }
    }
    /// Until the selections are known, the grasp phase counts at its upper bound (every rule
    /// choosing a different mixture of the most clusters), as the spec's total does.
    fn total(&self) -> u64 {
        let objects = self.objects() as u64;
        let grasps = if self.grasps.built {
            self.grasps.groups.len() as u64
        } else {
            objects * prehend_protocol::kinds::canonical::most_grasp_trials(&self.table)
        };
        // Once planned, the fits are counted as planned (none for a failed demonstration).
        let fits = match self.fits_planned {
            0 => objects * self.per_object(),
            n => n,
        };
        objects + fits + grasps
    }
    fn restore(&mut self, _item: u64, planned: &Planned) {
        let spec = &planned.spec;
        if spec.view::<TeleopSpec>().is_some() {
            self.teleops_planned += 1;
        } else if spec.view::<CanonicalFitSpec>().is_some() {
            self.fits_planned += 1;
        } else {
            self.grasps_planned += 1;
            // Resumed from a checkpoint taken between the selection and the grasp plan:
            // the plan depends only on the selections, so rebuild it for these items.
            if !self.grasps.built && !self.selections.is_empty() {
                self.build_grasp_plan();
            }
        }
    }
    fn checkpoint(&self) -> Option<Vec<u8>> {
        Some(self.checkpoint_bytes())
    }
    fn resume(&mut self, bytes: &[u8]) -> Result<(), String> {
        self.resume_from(bytes)
    }
    fn plan(&mut self, ctx: PlanCtx, out: &mut Effects) -> Result<Plan, String> {
        let outstanding = ctx.outstanding;
        let n = self.objects() as u64;
        if self.teleops_planned == 0 {
            let items = (0..self.objects())
                .map(|i| Planned {
                    phase: 0,
                    spec: self.teleop_spec(i).into(),
                })
                .collect();
            self.teleops_planned = n;
            return Ok(Plan::Items(items));
        }
        if self.fits_planned == 0 {
            if self.teleops_absorbed < self.objects() {
                return Ok(Plan::Wait);
            }
            for (i, data) in self.datasets.iter().enumerate() {
                if let Some(d) = data {
                    out.snapshots.push(Snapshot {
                        name: self.data_ref(i).name,
                        version: 0,
                        bytes: prehend_protocol::codec::to_postcard(&canonical_job::training_only(
                            d,
                        )),
                    });
                }
            }
            let items: Vec<Planned> = (0..n * self.per_object())
                .map(|j| self.fit_spec(j))
                .filter(|(object, _)| self.datasets[*object].is_some())
                .map(|(_, spec)| Planned {
                    phase: 1,
                    spec: spec.into(),
                })
                .collect();
            self.fits_planned = items.len() as u64;
            if items.is_empty() {
                return Ok(Plan::Done);
            }
            return Ok(Plan::Items(items));
        }
        if self.grasps_planned == 0 && !self.grasps.built {
            if !self.fits_done() {
                return Ok(Plan::Wait);
            }
            let specs = self.build_grasp_plan();
            self.grasps_planned = specs.len() as u64;
            if !specs.is_empty() {
                return Ok(Plan::Items(
                    specs
                        .into_iter()
                        .map(|spec| Planned {
                            phase: 2,
                            spec: spec.into(),
                        })
                        .collect(),
                ));
            }
        }
        Ok(if outstanding > 0 {
            Plan::Wait
        } else {
            Plan::Done
        })
    }
    fn absorb(&mut self, c: &Committed, out: &mut Effects) {
        self.absorb_one(c, out);
        if self.selections.is_empty() && self.fits_done() {
            self.selections = (0..self.objects()).map(|i| self.chosen(i)).collect();
            // The grasp plan depends only on the selections: a replay rebuilds it before
            // absorbing the grasp trials it planned.
            if self.grasps_planned > 0 {
                self.build_grasp_plan();
            }
            // The store keeps what was selected, and every candidate's scores (version 0), and
            // the selection with its grasp tallies once they are all in (version 1).
            out.snapshots
                .push(self.json_snapshot("candidates", 0, self.candidates_json()));
            out.snapshots
                .push(self.json_snapshot("selection", 0, self.selection_json()));
        }
        if c.spec.view::<ReachGraspSpec>().is_some()
            && self.grasps.absorbed == self.grasps.groups.len()
        {
            out.snapshots
                .push(self.json_snapshot("selection", 1, self.selection_json()));
        }
    }
    fn scores(&self) -> BTreeMap<String, f64> {
        let mut out = BTreeMap::new();
        out.insert("failed".into(), (self.failed + self.grasps.failed) as f64);
        for (i, chosen) in self.selections.iter().enumerate() {
            if let Some(Some(c)) = chosen.first() {
                let name = self.set_name(i);
                out.insert(format!("{name}/clusters"), c.clusters as f64);
                out.insert(format!("{name}/girdles"), c.girdles as f64);
                out.insert(format!("{name}/ari"), c.ari);
            }
        }
        for i in 0..self.objects() {
            let name = self.set_name(i);
            let paper = self
                .selections
                .get(i)
                .and_then(|c| c.first().cloned().flatten());
            if let Some(rate) = paper.and_then(|c| {
                self.grasps
                    .mixture_tally(i, grasps::MixtureKey::of(&c))
                    .rate()
            }) {
                out.insert(format!("{name}/success"), rate);
            }
            if let Some(rate) = self.grasps.random_tally(i).rate() {
                out.insert(format!("{name}/random_success"), rate);
            }
        }
        out
    }
    fn served(&self) -> Vec<Served> {
        vec![
            Served {
                name: "selection",
                endpoint: Endpoint::Model,
            },
            Served {
                name: "candidates",
                endpoint: Endpoint::Model,
            },
            Served {
                name: "canonical-grasps",
                endpoint: Endpoint::Policy,
            },
        ]
    }
    fn model(&self, name: &str) -> Option<(u64, String)> {
        let version = self.fits_absorbed + self.grasps.absorbed as u64;
        let body = match name {
            "selection" => self.selection_json(),
            "candidates" => self.candidates_json(),
            _ => return None,
        };
        Some((version, body.to_string()))
    }
    fn policy(&self, name: &str, query: &[u8]) -> Result<Vec<u8>, ErrorReply> {
        if name != "canonical-grasps" {
            return Err(ErrorReply::not_found(format!(
                "this experiment serves the policy 'canonical-grasps', not '{}'",
                prehend_protocol::experiment::excerpt(name)
            )));
        }
        let names: Vec<String> = (0..self.objects()).map(|i| self.set_name(i)).collect();
        let reply = grasps::answer(
            &self.sets,
            &names,
            &self.selections,
            &self.datasets,
            &self.grasps,
            query,
        )?;
        Ok(reply.to_string().into_bytes())
    }
    fn document(&self) -> Document {
        document::document(self)
    }
}

impl Canonical {
    /// The served `selection`: what each rule chose, with the reach-and-grasp tallies of its
    /// clusters, and the random baseline's.
    fn selection_json(&self) -> serde_json::Value {
        let objects: Vec<serde_json::Value> = self
            .sets
            .iter()
            .enumerate()
            .map(|(i, set)| {
                let chosen = self.selections.get(i).cloned().unwrap_or_default();
                let selections: Vec<serde_json::Value> = chosen
                    .iter()
                    .map(|c| {
                        let Some(c) = c else {
                            return serde_json::Value::Null;
                        };
                        let key = grasps::MixtureKey::of(c);
                        let per_cluster: Vec<grasps::Tally> = (0..c.components.len())
                            .map(|j| {
                                self.grasps.tally(&grasps::Group::Cluster {
                                    object: i,
                                    mixture: key,
                                    component: j,
                                })
                            })
                            .collect();
                        serde_json::json!({
                            "chosen": c,
                            "grasps": self.grasps.mixture_tally(i, key),
                            "grasps_per_cluster": per_cluster,
                        })
                    })
                    .collect();
                let components = chosen
                    .first()
                    .and_then(|c| c.as_ref())
                    .map(|c| c.components.clone());
                serde_json::json!({
                    "object": set.object.name(),
                    "data_set": self.set_name(i),
                    "difficulty": set.difficulty,
                    "replicate": set.replicate,
                    "selections": selections,
                    "canonical_grasps": components,
                    "random_grasps": self.grasps.random_tally(i),
                })
            })
            .collect();
        serde_json::json!({
            "fits_absorbed": self.fits_absorbed,
            "fits": self.fits_planned,
            "grasps_absorbed": self.grasps.absorbed,
            "grasps": self.grasps_planned,
            "objects": objects,
        })
    }

    fn json_snapshot(&self, name: &str, version: u64, body: serde_json::Value) -> Snapshot {
        Snapshot {
            name: name.into(),
            version,
            bytes: body.to_string().into_bytes(),
        }
    }

    /// The served `candidates`: every candidate's best restart under ICL and BIC, per object
    /// and finger model, with its scores on both validation sets.
    fn candidates_json(&self) -> serde_json::Value {
        let rows: Vec<serde_json::Value> = self
            .best
            .iter()
            .map(|((object, fingers, bic, candidate), kept)| {
                serde_json::json!({
                    "object": self.set_name(*object),
                    "fingers": fingers,
                    "criterion": if *bic { "bic" } else { "icl" },
                    "clusters": candidate.clusters,
                    "girdles": candidate.girdles,
                    "restart": kept.score.restart,
                    "validation1": kept.score.validation1,
                    "validation2": kept.score.validation2,
                    "passes_filter": kept.score.passes_filter,
                })
            })
            .collect();
        serde_json::json!({ "fits_absorbed": self.fits_absorbed, "candidates": rows })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prehend_protocol::kinds::KindParams;
    use prehend_protocol::kinds::canonical::CanonicalParams;
    use prehend_protocol::trial::{TrialOutcome, TrialSpec};

    fn spec() -> ExperimentSpec {
        let mut spec = prehend_protocol::experiment::builtin("canonical-quick").unwrap();
        spec.params = KindParams::Canonical(CanonicalParams {
            canonical: CanonicalTable {
                samples_per_family: 30,
                max_clusters: 3,
                restarts: 2,
                grasp_trials: 1,
                random_trials: 2,
                ..CanonicalTable::default()
            },
        });
        spec
    }

    /// Every item of a run: its plan and its result, in item order.
    type Log = Vec<(Planned, Result<TrialOutcome, String>)>;

    /// Runs the experiment in this process: teleoperation by the simulator, then every fit
    /// computed in the order `order` gives and absorbed in item order, as the coordinator does,
    /// then the grasp trials.
    fn run(order: impl Fn(usize, usize) -> usize) -> Canonical {
        run_logged(order).0
    }

    /// Plans, runs (in this process) and absorbs the demonstrations, logging them; returns the
    /// fits then planned and the data sets published for them.
    fn demonstrate(exp: &mut Canonical, log: &mut Log) -> (Vec<Planned>, Effects) {
        let mut fx = Effects::default();
        let Plan::Items(teleops) = exp.plan(PlanCtx::unbounded(0, 0), &mut fx).unwrap() else {
            panic!("no demonstrations planned")
        };
        for item in &teleops {
            let t = item.spec.view::<TeleopSpec>().unwrap();
            let result = prehend_sim::kinds::canonical::teleop::run(t)
                .map(Into::into)
                .map_err(|e| e.to_string());
            absorb_logged(exp, 0, item, result, log);
        }
        let mut fx = Effects::default();
        let Plan::Items(fits) = exp
            .plan(PlanCtx::unbounded(teleops.len() as u64, 0), &mut fx)
            .unwrap()
        else {
            panic!("no fits planned")
        };
        (fits, fx)
    }

    /// Absorbs the next item of the log.
    fn absorb_logged(
        exp: &mut Canonical,
        phase: u32,
        item: &Planned,
        result: Result<TrialOutcome, String>,
        log: &mut Log,
    ) {
        exp.absorb(
            &Committed {
                item: log.len() as u64,
                phase,
                spec: &item.spec,
                result: &result,
            },
            &mut Effects::default(),
        );
        log.push((item.clone(), result));
    }

    fn run_logged(order: impl Fn(usize, usize) -> usize) -> (Canonical, Log) {
        let mut log: Log = Vec::new();
        let mut exp = Canonical::new(&spec()).unwrap();
        let (fits, fx) = demonstrate(&mut exp, &mut log);
        assert_eq!(fx.snapshots.len(), 2, "one data set per object");
        let data: Vec<GraspDataset> = fx
            .snapshots
            .iter()
            .map(|s| prehend_protocol::codec::from_postcard(&s.bytes).unwrap())
            .collect();
        // What workers get: the training split, without the scripted labels.
        for (d, object) in data.iter().zip(&exp.datasets) {
            let whole = object.as_ref().unwrap();
            let train = whole.split.iter().filter(|s| **s == 0).count();
            assert!(d.labels.is_empty() && !whole.labels.is_empty());
            assert!(d.split.iter().all(|s| *s == 0) && d.positions.len() == train);
        }
        let n = fits.len();
        let mut results = vec![None; n];
        for j in 0..n {
            let i = order(j, n);
            let f = fits[i].spec.view::<CanonicalFitSpec>().unwrap();
            let d = &data[usize::from(f.data.name.ends_with("hammer"))];
            results[i] = Some(
                canonical_job::run(f, d)
                    .map(Into::into)
                    .map_err(|e| e.to_string()),
            );
        }
        for (item, result) in fits.iter().zip(results) {
            absorb_logged(&mut exp, 1, item, result.unwrap(), &mut log);
        }
        let Plan::Items(grasps) = exp
            .plan(
                PlanCtx::unbounded(log.len() as u64, 0),
                &mut Effects::default(),
            )
            .unwrap()
        else {
            panic!("no grasp trials planned")
        };
        assert_eq!(exp.total(), (log.len() + grasps.len()) as u64);
        for item in grasps {
            let r = item.spec.view::<ReachGraspSpec>().expect("a grasp trial");
            let result = prehend_sim::kinds::canonical::reach_grasp::run(r)
                .map(Into::into)
                .map_err(|e| e.to_string());
            exp.absorb(
                &Committed {
                    item: log.len() as u64,
                    phase: 2,
                    spec: &item.spec,
                    result: &result,
                },
                &mut Effects::default(),
            );
            log.push((item, result));
        }
        assert!(matches!(
            exp.plan(
                PlanCtx::unbounded(log.len() as u64, 0),
                &mut Effects::default()
            ),
            Ok(Plan::Done)
        ));
        (exp, log)
    }

    /// A restart restores every planned item and replays the log: the selections, the grasp
    /// tallies and every served model come back identical.
    #[test]
    fn replay_rebuilds_the_selection_and_the_grasp_tallies() {
        let (live, log) = run_logged(|j, _| j);
        let mut replayed = Canonical::new(&spec()).unwrap();
        for (i, (planned, _)) in log.iter().enumerate() {
            replayed.restore(i as u64, planned);
        }
        let mut fx = Effects::default();
        for (i, (planned, result)) in log.iter().enumerate() {
            replayed.absorb(
                &Committed {
                    item: i as u64,
                    phase: planned.phase,
                    spec: &planned.spec,
                    result,
                },
                &mut fx,
            );
        }
        for name in ["selection", "candidates"] {
            assert_eq!(live.model(name), replayed.model(name), "{name}");
        }
        // The stored snapshots: candidates and selection at selection time, and the selection
        // with its tallies once every grasp trial is in (the served body).
        let stored: Vec<(&str, u64)> = fx
            .snapshots
            .iter()
            .filter(|s| !s.name.starts_with("data/"))
            .map(|s| (s.name.as_str(), s.version))
            .collect();
        assert_eq!(
            stored,
            [("candidates", 0), ("selection", 0), ("selection", 1)]
        );
        let last = fx.snapshots.last().unwrap();
        assert_eq!(
            String::from_utf8(last.bytes.clone()).unwrap(),
            live.model("selection").unwrap().1
        );
        assert_eq!(live.scores(), replayed.scores());
        assert_eq!(live.total(), replayed.total());
        assert_eq!(replayed.phase(), 2);
        assert!(matches!(
            replayed.plan(
                PlanCtx::unbounded(log.len() as u64, 0),
                &mut Effects::default()
            ),
            Ok(Plan::Done)
        ));
        // Every cluster of every distinct selected mixture, and the random grasps, ran.
        let grasp_items = log
            .iter()
            .filter(|(p, _)| p.spec.view::<ReachGraspSpec>().is_some())
            .count();
        assert!(grasp_items >= 2 * 2 + 2 * 2, "{grasp_items}");
        assert!(live.scores().contains_key("rail/random_success"));
    }

    /// A checkpoint taken after any item (before the fits are planned, among the fits, between
    /// the selection and the grasp plan, among the grasps, at the end), resumed on a fresh
    /// experiment with the rest of the log, rebuilds the whole run bit for bit: its next
    /// checkpoint, scores, served models and report.
    #[test]
    fn a_checkpoint_and_the_log_after_it_rebuild_the_run() {
        let (live, log) = run_logged(|j, _| j);
        let count = |f: fn(&TrialSpec) -> bool| log.iter().filter(|(p, _)| f(&p.spec)).count();
        let teleops = count(|s| s.view::<TeleopSpec>().is_some());
        let fits = count(|s| s.view::<CanonicalFitSpec>().is_some());
        let absorb = |exp: &mut Canonical, range: std::ops::Range<usize>| {
            for i in range {
                let (planned, result) = &log[i];
                exp.absorb(
                    &Committed {
                        item: i as u64,
                        phase: planned.phase,
                        spec: &planned.spec,
                        result,
                    },
                    &mut Effects::default(),
                );
            }
        };
        let end = log.len();
        // (items absorbed, items planned) when the checkpoint is taken.
        let cuts = [
            (0, teleops),
            (teleops, teleops),
            (teleops, teleops + fits),
            (teleops + fits / 2, teleops + fits),
            (teleops + fits, teleops + fits),
            (teleops + fits, end),
            (teleops + fits + 1, end),
            (end, end),
        ];
        for (absorbed, planned) in cuts {
            let mut before = Canonical::new(&spec()).unwrap();
            for (i, (p, _)) in log[..planned].iter().enumerate() {
                before.restore(i as u64, p);
            }
            absorb(&mut before, 0..absorbed);
            let mut after = Canonical::new(&spec()).unwrap();
            after.resume(&before.checkpoint().unwrap()).unwrap();
            for (i, (p, _)) in log.iter().enumerate().skip(planned) {
                after.restore(i as u64, p);
            }
            absorb(&mut after, absorbed..end);
            let at = format!("checkpoint after {absorbed} of {planned} planned");
            assert_eq!(after.checkpoint(), live.checkpoint(), "{at}");
            assert_eq!(after.scores(), live.scores(), "{at}");
            for name in ["selection", "candidates"] {
                assert_eq!(after.model(name), live.model(name), "{at}: {name}");
            }
            assert_eq!(after.document(), live.document(), "{at}");
            assert_eq!(after.total(), live.total(), "{at}");
        }
        // Another spec's checkpoint is refused.
        let mut other = spec();
        if let KindParams::Canonical(p) = &mut other.params {
            p.canonical.objects.truncate(1);
        }
        let e = Canonical::new(&other)
            .unwrap()
            .resume(&live.checkpoint().unwrap())
            .unwrap_err();
        assert!(e.contains("objects"), "{e}");
    }

    /// `canonical-grasps`: hand targets on the queried object pose, ranked by measured success;
    /// every malformed query gets an error that names the problem.
    #[test]
    fn the_canonical_grasps_policy_answers_and_refuses_bad_queries() {
        let exp = run(|j, _| j);
        let ask = |q: &str| exp.policy("canonical-grasps", q.as_bytes());
        let reply: serde_json::Value = serde_json::from_slice(
            &ask(r#"{"object": "rail", "position": [1.0, 2.0, 0.5], "orientation": [0, 0, 0.7071067811865476, 0.7071067811865476]}"#)
                .unwrap(),
        )
        .unwrap();
        let targets = reply["targets"].as_array().unwrap();
        assert_eq!(targets.len(), reply["clusters"].as_u64().unwrap() as usize);
        let chosen = exp.chosen(0)[0].clone().unwrap();
        // The object is turned 90° about z and moved: each target is the palm behind its
        // cluster's mean grasp centre, so moved, in the world.
        let turn = nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Vector3::z_axis(),
            std::f64::consts::FRAC_PI_2,
        );
        for t in targets {
            let c = &chosen.components[t["cluster"].as_u64().unwrap() as usize];
            let p: Vec<f64> = serde_json::from_value(t["position"].clone()).unwrap();
            let rotation = canonical_job::target_orientation(&c.axes, &turn.inverse());
            let m = canonical_job::palm_position(&c.position_mean.into(), &rotation);
            let want = [1.0 - m[1], 2.0 + m[0], 0.5 + m[2]];
            for k in 0..3 {
                assert!((p[k] - want[k]).abs() < 1e-9, "{p:?} {want:?}");
            }
            assert_eq!(t["preshape"].as_array().map(Vec::len), Some(9));
        }
        let rates: Vec<f64> = targets
            .iter()
            .map(|t| t["success_rate"].as_f64().unwrap_or(-1.0))
            .collect();
        assert!(rates.windows(2).all(|w| w[0] >= w[1]), "{rates:?}");
        for (query, needle) in [
            (
                r#"{"object": "rail", "position": [0, 0, 0], "orientation": [0, 0, 0, 2]}"#,
                "unit quaternion",
            ),
            (
                r#"{"object": "rail", "position": [0, 0, 0], "orientation": [0, 0, 0, NaN]}"#,
                "expected JSON",
            ),
            (
                r#"{"object": "rail", "position": [1e999, 0, 0], "orientation": [0, 0, 0, 1]}"#,
                "expected JSON",
            ),
            (
                r#"{"object": "teapot", "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}"#,
                "unknown object 'teapot'",
            ),
            (
                r#"{"object": "rail", "position": [0, 0], "orientation": [0, 0, 0, 1]}"#,
                "expected JSON",
            ),
            (
                r#"{"object": "rail", "position": [0, 0, 0], "orientation": [0, 0, 0, 1], "hand_orientation": [1, 1, 0, 0]}"#,
                "hand_orientation",
            ),
            ("not json", "expected JSON"),
        ] {
            let e = ask(query).unwrap_err();
            assert!(e.message.contains(needle), "{query}: {}", e.message);
        }
        let e = exp.policy("reach", b"{}").unwrap_err();
        assert!(e.message.contains("canonical-grasps"), "{}", e.message);
        // Before any selection, the policy says so.
        let fresh = Canonical::new(&spec()).unwrap();
        let e = fresh
            .policy(
                "canonical-grasps",
                br#"{"object": "rail", "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}"#,
            )
            .unwrap_err();
        assert!(e.message.contains("no mixture"), "{}", e.message);
    }

    /// The reduction does not depend on the order fits finish in, and equals the selection run
    /// straight through `canonical::run_all` in one process.
    #[test]
    fn distributed_selection_equals_one_process() {
        let forward = run(|j, _| j);
        let backward = run(|j, n| n - 1 - j);
        assert_eq!(forward.model("selection"), backward.model("selection"));
        assert_eq!(forward.failed, 0);
        for (object, data) in forward.datasets.iter().enumerate() {
            let data = data.as_ref().unwrap();
            let (train, v1, v2) = (
                canonical_job::grasp_data(data, 0, true),
                canonical_job::grasp_data(data, 1, true),
                canonical_job::grasp_data(data, 2, true),
            );
            let settings = canonical::EmSettings {
                max_iter: 300,
                tol: 1e-7,
                ..Default::default()
            };
            let outcomes =
                canonical::run_all(&train, [&v1, &v2], 3, 2, forward.seed, 5.0, &settings);
            let direct = canonical::pick(&outcomes, &SELECTIONS[0])
                .unwrap()
                .score(false);
            let chosen = forward.chosen(object)[0].clone().unwrap();
            assert_eq!(
                (chosen.clusters, chosen.girdles, chosen.restart),
                (
                    direct.candidate.clusters,
                    direct.candidate.girdles,
                    direct.restart
                )
            );
            assert_eq!(chosen.icl_or_bic.to_bits(), direct.validation2.to_bits());
        }
        assert!(forward.scores().contains_key("rail/ari"));
        assert_eq!(
            SELECTIONS.len() as u64,
            prehend_protocol::kinds::canonical::SELECTION_RULES
        );
        // The protocol's item count (progress totals) agrees with the candidates planned.
        for m in 1..=20u32 {
            let count = prehend_protocol::kinds::canonical::candidate_count(m);
            assert_eq!(count as usize, canonical::candidates(m as usize).len());
        }
    }

    /// A fit report that does not make a mixture, or answers another candidate, is failed and
    /// changes nothing; the scores are the coordinator's own, so none can be claimed.
    #[test]
    fn a_broken_fit_report_is_failed() {
        let mut exp = run(|j, _| j);
        let chosen = |e: &Canonical| serde_json::to_string(&[e.chosen(0), e.chosen(1)]).unwrap();
        let before = (exp.failed, chosen(&exp));
        let (object, spec) = exp.fit_spec(0);
        let data = canonical_job::training_only(exp.datasets[object].as_ref().unwrap());
        let good = canonical_job::run(&spec, &data).unwrap();
        let lies: [fn(&mut CanonicalFitOutcome); 5] = [
            |o| o.components[0].position_cov[0] = -1.0,
            |o| o.clusters += 1,
            |o| o.components[0].axes[0] = [2.0, 0.0, 0.0, 0.0],
            |o| o.components[0].kappa = 1e9,
            |o| o.components[0].position_cov[1] += 1.0,
        ];
        for lie in lies {
            let mut o = good.clone();
            lie(&mut o);
            o.log_likelihood = 1e8;
            let spec_t: TrialSpec = spec.clone().into();
            let result = Ok(o.into());
            exp.absorb(
                &Committed {
                    item: 0,
                    phase: 1,
                    spec: &spec_t,
                    result: &result,
                },
                &mut Effects::default(),
            );
        }
        assert_eq!(exp.failed, before.0 + 5);
        assert_eq!(chosen(&exp), before.1);
    }

    /// A sweep: one data set per (difficulty, replicate, object), each its own demonstration at
    /// its own difficulty, fitted and selected apart, named in models and scores, and reported
    /// by difficulty.
    #[test]
    fn a_sweep_fits_every_data_set_apart() {
        let mut spec = spec();
        if let KindParams::Canonical(p) = &mut spec.params {
            p.canonical.objects = vec![prehend_protocol::kinds::canonical::DemoObject::Rail];
            p.canonical.difficulties = vec![0.0, 0.5];
            p.canonical.replicates = 2;
            p.canonical.max_clusters = 2;
            p.canonical.restarts = 1;
            p.canonical.grasp_trials = 0;
            p.canonical.random_trials = 0;
        }
        let mut exp = Canonical::new(&spec).unwrap();
        let mut log = Log::new();
        let (fits, fx) = demonstrate(&mut exp, &mut log);
        let specs: Vec<&TeleopSpec> = log
            .iter()
            .map(|(t, _)| t.spec.view::<TeleopSpec>().unwrap())
            .collect();
        let difficulties: Vec<f64> = specs.iter().map(|t| t.difficulty).collect();
        assert_eq!(difficulties, [0.0, 0.0, 0.5, 0.5]);
        let mut seeds: Vec<u64> = specs.iter().map(|t| t.seed).collect();
        seeds.dedup();
        assert_eq!(seeds.len(), 4, "every data set its own demonstration");
        let names: Vec<&str> = fx.snapshots.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "data/rail/d0/r0",
                "data/rail/d0/r1",
                "data/rail/d0.5/r0",
                "data/rail/d0.5/r1"
            ]
        );
        for item in &fits {
            let f = item.spec.view::<CanonicalFitSpec>().unwrap();
            let snapshot = fx.snapshots.iter().find(|s| s.name == f.data.name).unwrap();
            let data: GraspDataset =
                prehend_protocol::codec::from_postcard(&snapshot.bytes).unwrap();
            let result = canonical_job::run(f, &data)
                .map(Into::into)
                .map_err(|e| e.to_string());
            absorb_logged(&mut exp, 1, item, result, &mut log);
        }
        assert_eq!(exp.selections.len(), 4);
        let scores = exp.scores();
        assert_eq!(scores["failed"], 0.0);
        for name in ["rail/d0/r0", "rail/d0.5/r1"] {
            assert!(scores.contains_key(&format!("{name}/ari")), "{scores:?}");
        }
        let document = exp.document();
        document.validate().unwrap();
        let doc = serde_json::to_string(&document).unwrap();
        assert!(doc.contains("Difficulty sweep") && doc.contains("canonical-sweep.png"));
        // A data set by its name, or the object's first.
        let q = |object: &str| {
            format!(
                r#"{{"object": "{object}", "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}}"#
            )
        };
        let ask = |object: &str| -> serde_json::Value {
            serde_json::from_slice(
                &exp.policy("canonical-grasps", q(object).as_bytes())
                    .unwrap(),
            )
            .unwrap()
        };
        let (first, d0) = (ask("rail"), ask("rail/d0/r0"));
        assert_eq!(first["data_set"], "rail/d0/r0");
        assert_eq!(first["targets"], d0["targets"]);
        assert_eq!(ask("rail/d0.5/r1")["data_set"], "rail/d0.5/r1");
    }

    /// The demonstrations' seeds come from the coordinator's secret: the public spec alone does
    /// not give them, the same secret gives the same ones.
    #[test]
    fn demonstration_seeds_follow_the_secret() {
        let seeds = |secret: u64| -> Vec<u64> {
            let mut exp = Canonical::new(&spec()).unwrap();
            exp.keyed(secret);
            let Plan::Items(teleops) = exp
                .plan(PlanCtx::unbounded(0, 0), &mut Effects::default())
                .unwrap()
            else {
                panic!("no demonstrations planned")
            };
            teleops
                .iter()
                .map(|t| t.spec.view::<TeleopSpec>().unwrap().seed)
                .collect()
        };
        assert_eq!(seeds(5), seeds(5));
        assert_ne!(seeds(5), seeds(6));
        let public = spec().seed;
        for (i, s) in seeds(5).iter().enumerate() {
            assert_ne!(*s, mix(public, i as u64));
        }
    }
}
