//! Part (a) of the vision experiment: seed 000's choice of hand orientation and grasp type
//! from an image (Sec. 6.2, Fig. 16), with 2-fold cross-validation.
//!
//! Three phases. **Data**: per prism (rect and tri, `objects` each), a worker draws it and
//! grasps it with both grasp types' native controllers from every wrist yaw of a grid over a
//! full turn. **Learn**: per fold, a worker renders the prisms from above and trains one
//! orientation learner per grasp type on the other fold's images, labelled per type with the
//! grid yaw whose neighbourhood scores best and with the μ₀ from every yaw (so that a
//! feature's μ₀ statistics are those of the grasps it recommends), and recommends for the
//! fold's prisms; a last item trains on every prism (the served model). **Test**: per prism,
//! three real grasps from the recommended yaw: of the grasp type with the lower expected μ₀
//! (the vision-chosen arm), and of each type.
//!
//! The native arms need no new trials: the data's grid is the native controller from a
//! uniformly random yaw (every yaw once). The oracle is the best grid grasp of either type.
//! Scores use the unit-force μ₀ (the paper's controller; docs/notes/two-finger-premise.md),
//! with the free-force μ₀ of the haptic experiment beside it.

use std::collections::HashMap;
use std::f64::consts::TAU;
use std::sync::Arc;

use prehend_learn::kinds::vision::{graded, yaw_grasp};
use prehend_learn::quality;
use prehend_protocol::grasp::{GraspSpec, ObjectFamily, ObjectPose, ObjectSpec};
use prehend_protocol::kinds::haptic::{Chooser, HapticEpisodeSpec};
use prehend_protocol::kinds::vision::{
    FAMILIES, GraspType, MAX_DRAWN_VIEWS, OrientationDrawSpec, OrientationDrawing,
    OrientationLearnSpec, OrientationModel, PolicyGraspSpec, PrismView, Recommended, TrainView,
    ViewGraspsOutcome, ViewGraspsSpec, YawGrasp, grasp_spec, image_seed,
};
use prehend_protocol::kinds::vision::{GRASP_FOLDS, GraspVisionTable};
use prehend_protocol::trial::TrialSpec;
use prehend_protocol::work::ModelRef;
use serde::{Deserialize, Serialize};

use super::super::haptic::Haptic;
use super::super::nested::Nested;
use super::super::{Committed, Effects, Planned, Snapshot, mix};
use super::orientation_serve::Served;

/// Phase numbers within the vision kind.
pub const DATA: u32 = 1;
pub const LEARN: u32 = 2;
pub const TEST: u32 = 3;

/// Part (a)'s blind learned policy: the haptic experiment, nested as phases 4–6 and streams
/// from 2000 (after the aspect objects' and part (a)'s own streams).
pub type HapticPart = Nested<Haptic, 4, 3, 2000>;
pub const HAPTIC_PHASES: [&str; 3] = ["haptic models", "haptic learning", "haptic test"];

/// The arms that run test trials, in test-item order: three real grasps from the recommended
/// yaw (vision's choice of type, and each type), then the learned haptic policy blind and
/// primed by vision (its type first, from its yaw).
pub const VISION_ARMS: [&str; 5] = [
    "vision",
    "vision-2f",
    "vision-3f",
    "learned-blind",
    "learned-primed",
];
const BLIND: usize = 3;
const PRIMED: usize = 4;
const _: () = assert!(VISION_ARMS.len() as u64 == prehend_protocol::kinds::vision::TEST_ARMS);
/// Every arm in report order.
pub const ARMS: [&str; 8] = [
    "native-2f",
    "native-3f",
    "vision",
    "vision-2f",
    "vision-3f",
    "learned-blind",
    "learned-primed",
    "oracle",
];

/// The served model's name: its snapshot (version 1, once learned), model and policy.
pub const MODEL: &str = "orientation";

/// Grid steps either side of a yaw that its label score sums over (15° at 24 yaws).
pub const LABEL_HALF_WINDOW: usize = 1;

/// μ₀ where there is no equilibrium, for the learner's statistics (scores count it −1).
const NO_EQUILIBRIUM: f64 = 2.0;

/// One graded grasp.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Graded {
    /// 1 − μ₀ under the unit-force and the free-force readings (−1 without equilibrium).
    pub score: f64,
    pub score_free: f64,
    pub probes: u32,
}

impl Graded {
    fn of(y: &YawGrasp) -> Self {
        let s = |m: Option<f64>| quality::score(m.unwrap_or(f64::NAN));
        Self {
            score: s(y.mu0_unit),
            score_free: s(y.mu0),
            probes: y.probes,
        }
    }
}

/// What the data phase found on one prism.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrismData {
    pub view: PrismView,
    pub pose: ObjectPose,
    /// Per grasp type, per grid yaw.
    pub grasps: Vec<Vec<Graded>>,
    pub mu0_unit: Vec<Vec<f64>>,
}

impl PrismData {
    fn yaw(&self, k: usize) -> f64 {
        k as f64 * TAU / self.grasps[0].len() as f64
    }

    /// The best grid yaw of a grasp type (the first of equals).
    pub fn best(&self, g: GraspType) -> (f64, Graded) {
        let k = self.best_index(g, 0);
        (self.yaw(k), self.grasps[g.index()][k])
    }

    /// The training label of a grasp type: the grid yaw whose neighbourhood (it and the yaws
    /// `LABEL_HALF_WINDOW` steps either side) scores best in sum, ties to the better yaw itself,
    /// then to the first: the middle of a broad good region rather than a lucky single yaw.
    pub fn label(&self, g: GraspType) -> f64 {
        self.yaw(self.best_index(g, LABEL_HALF_WINDOW))
    }

    /// The grid index whose scores summed over `half_window` steps either side are highest,
    /// ties to the better score of its own, then to the first (with no window: the best yaw).
    fn best_index(&self, g: GraspType, half_window: usize) -> usize {
        let row = &self.grasps[g.index()];
        let n = row.len() as i64;
        let w = half_window as i64;
        let key = |k: i64| {
            let around: f64 = (-w..=w)
                .map(|d| row[(k + d).rem_euclid(n) as usize].score)
                .sum();
            (around, row[k as usize].score)
        };
        let mut best = 0;
        for k in 1..n {
            let (a, b) = (key(k), key(best));
            if a.0 > b.0 || (a.0 == b.0 && a.1 > b.1) {
                best = k;
            }
        }
        best as usize
    }

    fn train_view(&self) -> TrainView {
        let best = GraspType::ALL.map(|g| self.label(g));
        TrainView {
            view: self.view.clone(),
            hand: best,
            mu0: [0, 1].map(|g| self.mu0_unit[g].clone()),
        }
    }
}

/// A prism's vision arms: the learners' recommendations and the three test grasps.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PrismTest {
    pub recommended: Vec<Option<Recommended>>,
    pub chosen: Option<GraspType>,
    pub grasps: Vec<Option<Graded>>,
}

/// What one learning item reported, per grasp type: the features kept, and its training
/// cases correct at once, corrected by a refit, and adding features.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Learned {
    pub features: Vec<u32>,
    pub steps: Vec<[u32; 3]>,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GraspState {
    /// Per phase: whether it is planned, and its items planned, absorbed and failed.
    pub started: [bool; 3],
    pub planned: [u64; 3],
    pub absorbed: [u64; 3],
    pub failed: [u64; 3],
    pub prisms: Vec<Option<PrismData>>,
    pub tests: Vec<PrismTest>,
    /// Per learning item (folds, then the model).
    pub learned: Vec<Option<Learned>>,
    pub model: Option<OrientationModel>,
    /// The model's recommendations drawn on sample prisms (with each prism's family), for
    /// the report.
    pub drawings: Vec<(ObjectFamily, OrientationDrawing)>,
}

pub struct GraspPart {
    pub table: GraspVisionTable,
    seed: u64,
    pub state: GraspState,
    /// The haptic experiment whose learned policies run the `learned-*` arms.
    pub haptic: HapticPart,
    /// A test grasp's seed → (prism, vision arm); a prism's seed, and its image's, → prism.
    test_of: HashMap<u64, (usize, usize)>,
    prism_of: HashMap<u64, usize>,
    image_of: HashMap<u64, usize>,
    /// The `orientation` policy's learners, built once from the model.
    pub served: Option<Arc<Served>>,
}

impl GraspPart {
    pub fn new(table: GraspVisionTable, seed: u64) -> Result<Self, String> {
        let n = 2 * table.objects as usize;
        let mut part = Self {
            haptic: HapticPart::new(Haptic::from_params(table.haptic.clone(), mix(seed, 0x4a7))?),
            table,
            seed,
            state: GraspState {
                prisms: vec![None; n],
                tests: vec![
                    PrismTest {
                        grasps: vec![None; VISION_ARMS.len()],
                        ..PrismTest::default()
                    };
                    n
                ],
                learned: vec![None; GRASP_FOLDS as usize + 1],
                ..GraspState::default()
            },
            test_of: HashMap::new(),
            prism_of: HashMap::new(),
            image_of: HashMap::new(),
            served: None,
        };
        for i in 0..n {
            part.prism_of.insert(part.prism_seed(i), i);
            part.image_of.insert(image_seed(part.prism_seed(i)), i);
            for arm in 0..VISION_ARMS.len() {
                part.test_of.insert(part.test_seed(i, arm), (i, arm));
            }
        }
        Ok(part)
    }

    pub fn prisms(&self) -> usize {
        2 * self.table.objects as usize
    }

    pub fn family_of(&self, i: usize) -> prehend_protocol::grasp::ObjectFamily {
        FAMILIES[i / self.table.objects as usize]
    }

    /// Odd and even prisms of each family make the two folds.
    pub fn fold_of(&self, i: usize) -> u32 {
        (i % self.table.objects as usize) as u32 % GRASP_FOLDS
    }

    fn prism_seed(&self, i: usize) -> u64 {
        mix(self.seed, 0x6a5f_0000 + i as u64)
    }

    fn test_seed(&self, i: usize, arm: usize) -> u64 {
        match arm.checked_sub(BLIND) {
            None => mix(self.seed, 0x7e57_0000 + 4 * i as u64 + arm as u64),
            Some(k) => mix(self.seed, 0x7e58_0000 + 2 * i as u64 + k as u64),
        }
    }

    pub fn total(&self) -> u64 {
        self.table.total()
    }

    pub fn phase(&self) -> u32 {
        match self.state.started {
            [_, _, true] => TEST,
            [_, true, _] => LEARN,
            _ => DATA,
        }
    }

    pub fn restore(&mut self, planned: &Planned) {
        if let Some(stage) = planned.phase.checked_sub(DATA)
            && stage < 3
        {
            self.state.started[stage as usize] = true;
            self.state.planned[stage as usize] += 1;
        }
    }

    /// Data and learning are absorbed, and the test waits for the haptic experiment's final
    /// policies.
    pub fn waits_for_policies(&self) -> bool {
        let s = &self.state;
        s.started[1] && s.absorbed[1] == s.planned[1] && !s.started[2]
    }

    /// Every phase planned and absorbed.
    pub fn done(&self) -> bool {
        let s = &self.state;
        s.started == [true; 3] && s.absorbed == s.planned
    }

    fn data_item(&self, i: usize) -> TrialSpec {
        TrialSpec::ViewGrasps(ViewGraspsSpec {
            family: self.family_of(i),
            seed: self.prism_seed(i),
            yaws: self.table.yaws,
        })
    }

    /// The learning item for `fold` (`None`: every prism trains), when any prism can train.
    fn trainable(&self, item: usize) -> Option<TrialSpec> {
        let fold = (item < GRASP_FOLDS as usize).then_some(item as u32);
        let mut train = Vec::new();
        let mut test = Vec::new();
        for (i, p) in self.state.prisms.iter().enumerate() {
            let Some(p) = p else { continue };
            if fold == Some(self.fold_of(i)) {
                test.push(p.view.clone());
            } else {
                train.push(p.train_view());
            }
        }
        (!train.is_empty()).then(|| {
            TrialSpec::OrientationLearn(OrientationLearnSpec {
                fold,
                size: self.table.size,
                train,
                test,
                learn: self.table.learn.clone(),
                seed: mix(self.seed, 0x1ea7_0000 + item as u64),
            })
        })
    }

    /// The three test grasps of prism `i` from its recommendations (none: no test).
    fn test_items(&self, i: usize) -> Vec<TrialSpec> {
        let (Some(p), t) = (&self.state.prisms[i], &self.state.tests[i]) else {
            return Vec::new();
        };
        let object = ObjectSpec {
            family: p.view.family,
            params: Some(p.view.params.clone()),
            pose: Some(p.pose),
            material: None,
        };
        let Some(chosen) = t.chosen else {
            // No recommendation: only the blind policy runs.
            return vec![self.policy_item(i, BLIND, &object, None)];
        };
        let types = [chosen, GraspType::TwoFinger, GraspType::ThreeFinger];
        let mut items: Vec<TrialSpec> = types
            .iter()
            .enumerate()
            .filter_map(|(arm, g)| {
                let r = t.recommended[g.index()]?;
                let spec = grasp_spec(self.test_seed(i, arm), &object, *g, r.yaw);
                Some(TrialSpec::Grasp(spec))
            })
            .collect();
        let primed = t.recommended[chosen.index()].map(|r| (chosen, r.yaw));
        items.push(self.policy_item(i, BLIND, &object, None));
        if let Some(primed) = primed {
            items.push(self.policy_item(i, PRIMED, &object, Some(primed)));
        }
        items
    }

    /// A greedy episode of the learned policy (run `i mod runs`, so every run is tested) on
    /// prism `i`: blind from wrist yaw 0 (the haptic experiment's own start: the prism's drawn
    /// yaw makes the relative yaw uniform), or primed with a grasp type and its yaw.
    fn policy_item(
        &self,
        i: usize,
        arm: usize,
        object: &ObjectSpec,
        primed: Option<(GraspType, f64)>,
    ) -> TrialSpec {
        let h = self.haptic.inner.params();
        let run = i as u32 % h.runs;
        let (g, yaw) = primed.unwrap_or((GraspType::ThreeFinger, 0.0));
        let mut grasp = grasp_spec(self.test_seed(i, arm), object, g, yaw);
        grasp.max_probes = h.max_probes;
        grasp.convergence_delta = h.convergence_delta;
        TrialSpec::PolicyGrasp(PolicyGraspSpec {
            episode: HapticEpisodeSpec {
                run,
                index: i as u32,
                grasp,
                chooser: Chooser::Greedy,
                policy: self.haptic.inner.final_policy(run),
                switch_mid_run: h.switch_mid_run,
            },
            first: primed.map(|(g, _)| g.controller()),
        })
    }

    /// The report's drawing item: the served model on the first prisms of each family (their
    /// images as the learner saw them), once the model is learned.
    fn draw_item(&self) -> Option<TrialSpec> {
        self.state.model.as_ref()?;
        let per_family = MAX_DRAWN_VIEWS / FAMILIES.len();
        let n = self.table.objects as usize;
        let views: Vec<PrismView> = (0..FAMILIES.len())
            .flat_map(|f| f * n..f * n + per_family.min(n))
            .filter_map(|i| Some(self.state.prisms[i].as_ref()?.view.clone()))
            .collect();
        (!views.is_empty()).then(|| {
            TrialSpec::OrientationDraw(OrientationDrawSpec {
                model: ModelRef {
                    name: MODEL.into(),
                    version: 1,
                },
                views,
            })
        })
    }

    /// Plans the next phase once the one before is absorbed (a phase with nothing to run,
    /// when no prism could be learned from or none got a recommendation, is planned empty).
    pub fn plan(&mut self, items: &mut Vec<Planned>) {
        // An empty phase is complete at once: go on to the next (nothing would ask again).
        loop {
            let s = &self.state;
            let next = s.started.iter().position(|b| !b);
            // The test phase also needs the haptic experiment's final policies.
            let learned = self.haptic.inner.policies_final();
            let ready =
                |k: usize| k == 0 || (s.absorbed[k - 1] == s.planned[k - 1] && (k < 2 || learned));
            let Some(k) = next.filter(|&k| ready(k)) else {
                return;
            };
            let specs: Vec<TrialSpec> = match k {
                0 => (0..self.prisms()).map(|i| self.data_item(i)).collect(),
                1 => (0..=GRASP_FOLDS as usize)
                    .filter_map(|f| self.trainable(f))
                    .collect(),
                _ => (0..self.prisms())
                    .flat_map(|i| self.test_items(i))
                    .chain(self.draw_item())
                    .collect(),
            };
            self.state.started[k] = true;
            self.state.planned[k] = specs.len() as u64;
            if !specs.is_empty() {
                items.extend(specs.into_iter().map(|spec| Planned {
                    phase: DATA + k as u32,
                    spec,
                }));
                return;
            }
        }
    }

    pub fn absorb(&mut self, c: &Committed, out: &mut Effects) {
        let Some(stage) = c.phase.checked_sub(DATA).filter(|s| *s < 3) else {
            return;
        };
        let stage = stage as usize;
        self.state.absorbed[stage] += 1;
        let ok = if let Some((spec, Ok(o))) = c.view::<ViewGraspsSpec>() {
            self.absorb_data(spec, o)
        } else if let Some((spec, Ok(o))) = c.view::<OrientationLearnSpec>() {
            self.absorb_learned(spec, o, out)
        } else if let Some((spec, Ok(o))) = c.view::<GraspSpec>() {
            self.absorb_test(spec.seed, yaw_grasp(o))
        } else if let Some((spec, Ok(o))) = c.view::<OrientationDrawSpec>() {
            // The outcome check keeps every view index within the spec's views.
            self.state.drawings = o
                .drawings
                .iter()
                .map(|d| (spec.views[d.view as usize].family, d.clone()))
                .collect();
            true
        } else if let Some((spec, Ok(o))) = c.view::<PolicyGraspSpec>() {
            self.absorb_test(
                spec.episode.grasp.seed,
                graded(&o.contacts, o.episode.mu0, o.episode.probes),
            )
        } else {
            false
        };
        if !ok {
            self.state.failed[stage] += 1;
        }
    }

    fn absorb_data(&mut self, spec: &ViewGraspsSpec, o: &ViewGraspsOutcome) -> bool {
        let Some(&i) = self
            .prism_of
            .get(&spec.seed)
            .filter(|i| self.family_of(**i) == spec.family)
        else {
            return false;
        };
        let grasps: Vec<Vec<Graded>> = o
            .grasps
            .iter()
            .map(|row| row.iter().map(Graded::of).collect())
            .collect();
        let mu0_unit = o
            .grasps
            .iter()
            .map(|row| {
                row.iter()
                    .map(|y| y.mu0_unit.unwrap_or(NO_EQUILIBRIUM).min(NO_EQUILIBRIUM))
                    .collect()
            })
            .collect();
        self.state.prisms[i] = Some(PrismData {
            view: PrismView {
                family: spec.family,
                params: o.params.clone(),
                yaw: o.pose.yaw,
                seed: image_seed(spec.seed),
            },
            pose: o.pose,
            grasps,
            mu0_unit,
        });
        true
    }

    fn absorb_learned(
        &mut self,
        spec: &OrientationLearnSpec,
        o: &prehend_protocol::kinds::vision::OrientationLearnOutcome,
        out: &mut Effects,
    ) -> bool {
        let slot = spec.fold.map_or(GRASP_FOLDS as usize, |f| f as usize);
        if slot >= self.state.learned.len() {
            return false;
        }
        self.state.learned[slot] = Some(Learned {
            features: o.features.clone(),
            steps: o.steps.clone(),
        });
        if let Some(m) = &o.model {
            out.snapshots.push(Snapshot {
                name: MODEL.into(),
                version: 1,
                bytes: prehend_protocol::codec::to_postcard(m),
            });
            self.state.model = Some(m.clone());
            self.serve_model();
            return true;
        }
        for (view, recommended) in spec.test.iter().zip(&o.recommended) {
            let Some(&i) = self.image_of.get(&view.seed) else {
                continue;
            };
            let t = &mut self.state.tests[i];
            t.recommended = recommended.clone();
            t.chosen = choose(recommended);
        }
        true
    }

    /// Builds the policy's learners from the stored model (after absorbing or resuming it).
    pub fn serve_model(&mut self) {
        self.served = self
            .state
            .model
            .as_ref()
            .and_then(|m| Served::new(m).ok())
            .map(Arc::new);
    }

    fn absorb_test(&mut self, seed: u64, grasp: YawGrasp) -> bool {
        let Some(&(i, arm)) = self.test_of.get(&seed) else {
            return false;
        };
        let t = &mut self.state.tests[i];
        if t.grasps.len() != VISION_ARMS.len() {
            return false;
        }
        t.grasps[arm] = Some(Graded::of(&grasp));
        true
    }
}

/// The grasp type whose recommending feature expects the lower μ₀ (seed 000); with one
/// recommendation, its type.
pub fn choose(recommended: &[Option<Recommended>]) -> Option<GraspType> {
    let expected = |g: GraspType| {
        recommended
            .get(g.index())
            .copied()
            .flatten()
            .map(|r| r.expected_mu0.unwrap_or(NO_EQUILIBRIUM))
    };
    match (
        expected(GraspType::TwoFinger),
        expected(GraspType::ThreeFinger),
    ) {
        (Some(a), Some(b)) if a < b => Some(GraspType::TwoFinger),
        (_, Some(_)) => Some(GraspType::ThreeFinger),
        (Some(_), None) => Some(GraspType::TwoFinger),
        (None, None) => None,
    }
}
