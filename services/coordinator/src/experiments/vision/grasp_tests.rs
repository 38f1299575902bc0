//! Part (a)'s state machine on made-up outcomes: the phases plan in order, the folds split the
//! prisms, the labels are each type's best grid yaw, the test grasps go to the recommended
//! yaw with the chosen type, the scores match sums done here, and a checkpoint taken at any
//! phase boundary resumes to the same state.

use std::f64::consts::TAU;

use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::grasp::{
    ContactSubset, GraspContact, GraspOutcome, GraspSpec, ObjectFamily, ObjectPose,
};
use prehend_protocol::kinds::haptic::{HapticEpisodeOutcome, HapticEpisodeSpec, Segment};
use prehend_protocol::kinds::vision::{
    GraspType, OrientationDrawOutcome, OrientationDrawing, OrientationLearnOutcome,
    OrientationLearnSpec, PolicyGraspOutcome, Recommended, ViewGraspsOutcome, ViewGraspsSpec,
    YawGrasp,
};
use prehend_protocol::trial::TrialOutcome;

use super::grasp::{DATA, LEARN, TEST, choose};
use super::*;

const SPEC: &str = r#"
name = "grasp-choice"
kind = "vision"
seed = 5

[vision]
objects = []

[vision.grasp]
objects = 4
yaws = 8
size = 48

[vision.grasp.haptic]
model_trials = 1
runs = 2
learning_trials = 3
test_trials = 2
in_flight = 1
"#;

fn fresh() -> Vision {
    Vision::new(&ExperimentSpec::from_toml(SPEC).unwrap()).unwrap()
}

/// A fresh experiment and its first plan (data items and the haptic models phase).
fn first_plan() -> (Vision, Vec<Planned>) {
    let mut v = fresh();
    let Plan::Items(first) = v
        .plan(PlanCtx::unbounded(0, 0), &mut Effects::default())
        .unwrap()
    else {
        panic!("nothing planned at first")
    };
    (v, first)
}

/// An item and its number.
type Item = (u64, Planned);

/// Plans and absorbs as the coordinator does: items numbered in planning order, the haptic
/// experiment's absorbed as soon as they are planned (its own tests cover it), part (a)'s
/// handed to the test.
struct Driver {
    v: Vision,
    next: u64,
    outstanding: u64,
    out: Effects,
}

enum Step {
    Items(Vec<Item>),
    Wait,
    Done,
}

impl Driver {
    fn new() -> Self {
        Self::resumed(fresh(), 0, 0)
    }

    fn resumed(v: Vision, next: u64, outstanding: u64) -> Self {
        Self {
            v,
            next,
            outstanding,
            out: Effects::default(),
        }
    }

    /// Plans until part (a) plans items, absorbing the haptic experiment's at once.
    fn plan(&mut self) -> Step {
        loop {
            let ctx = PlanCtx::unbounded(self.next, self.outstanding);
            let items = match self.v.plan(ctx, &mut self.out).unwrap() {
                Plan::Items(items) => items,
                Plan::Wait => return Step::Wait,
                Plan::Done => return Step::Done,
            };
            let numbered: Vec<Item> = (self.next..).zip(items).collect();
            self.next += numbered.len() as u64;
            self.outstanding += numbered.len() as u64;
            let (haptic, mine): (Vec<Item>, Vec<Item>) = numbered
                .into_iter()
                .partition(|(_, p)| HapticPart::is_mine(p.phase));
            self.absorb(&haptic);
            if !mine.is_empty() {
                return Step::Items(mine);
            }
        }
    }

    fn items(&mut self) -> Vec<Item> {
        match self.plan() {
            Step::Items(items) => items,
            Step::Wait => panic!("expected items, got Wait"),
            Step::Done => panic!("expected items, got Done"),
        }
    }

    fn absorb(&mut self, items: &[Item]) {
        for (i, p) in items {
            let result = Ok(outcome(&p.spec));
            assert_eq!(
                prehend_protocol::outcome_check::check(&p.spec, result.as_ref().unwrap()),
                Ok(()),
                "the made-up outcome is a valid one"
            );
            self.v.absorb(
                &Committed {
                    item: *i,
                    phase: p.phase,
                    spec: &p.spec,
                    result: &result,
                },
                &mut self.out,
            );
            self.outstanding -= 1;
        }
    }

    /// What a restart needs besides the checkpoint: the next item's number.
    fn checkpoint(&self) -> (Vec<u8>, u64) {
        assert_eq!(self.outstanding, 0, "checkpoints are taken between phases");
        (self.v.checkpoint().unwrap(), self.next)
    }
}

/// μ₀ from wrist yaw k of 8: 2-finger grasps good (0.05) at k = 2 on rect prisms and poor
/// elsewhere; 3-finger grasps 0.3 everywhere except 0.1 at k = 5; no equilibrium for 2-finger
/// grasps at k = 7.
fn mu0(family: ObjectFamily, g: GraspType, k: usize) -> Option<f64> {
    match (g, family, k) {
        (GraspType::TwoFinger, _, 7) => None,
        (GraspType::TwoFinger, ObjectFamily::RectPrism, 2) => Some(0.05),
        (GraspType::TwoFinger, _, _) => Some(0.6),
        (GraspType::ThreeFinger, _, 5) => Some(0.1),
        (GraspType::ThreeFinger, _, _) => Some(0.3),
    }
}

fn data_outcome(s: &ViewGraspsSpec) -> ViewGraspsOutcome {
    ViewGraspsOutcome {
        params: if s.family == ObjectFamily::RectPrism {
            vec![0.05, 0.04, 0.08]
        } else {
            vec![0.03, 0.0, -0.015, 0.026, -0.015, -0.026, 0.07]
        },
        pose: ObjectPose {
            x: 0.0,
            y: 0.0,
            yaw: (s.seed % 100) as f64 / 100.0,
        },
        grasps: GraspType::ALL
            .iter()
            .map(|g| {
                (0..s.yaws as usize)
                    .map(|k| YawGrasp {
                        mu0: mu0(s.family, *g, k).map(|m| m / 2.0),
                        mu0_unit: mu0(s.family, *g, k),
                        probes: k as u32 + 1,
                    })
                    .collect()
            })
            .collect(),
    }
}

/// Recommends yaw 1.0 (2-finger, expecting μ₀ 0.2) and 2.0 (3-finger, 0.25) for every prism
/// but the test fold's first, which gets none from the 2-finger learner.
fn learn_outcome(s: &OrientationLearnSpec) -> OrientationLearnOutcome {
    let rec = |yaw, m| Recommended {
        yaw,
        strength: 0.9,
        ksd: 0.5,
        kappa: 10.0,
        expected_mu0: Some(m),
    };
    OrientationLearnOutcome {
        recommended: (0..s.test.len())
            .map(|i| vec![(i > 0).then(|| rec(1.0, 0.2)), Some(rec(2.0, 0.25))])
            .collect(),
        features: vec![0, 0],
        steps: vec![[s.train.len() as u32 * s.learn.passes, 0, 0]; 2],
        model: s
            .fold
            .is_none()
            .then(|| prehend_protocol::kinds::vision::OrientationModel {
                size: s.size,
                learn: s.learn.clone(),
                features: vec![Vec::new(), Vec::new()],
            }),
    }
}

fn test_outcome(g: &GraspSpec) -> GraspOutcome {
    let mut o = prehend_sim_free_outcome();
    o.mu0 = Some(if g.controllers == [ContactSubset::T1] {
        0.2
    } else {
        0.4
    });
    o.probes = 3;
    o
}

/// A grasp outcome with no contacts (its unit-force μ₀ is then "no equilibrium").
fn prehend_sim_free_outcome() -> GraspOutcome {
    GraspOutcome {
        object_params: vec![0.04; 3],
        object_pose: ObjectPose::default(),
        contacts: Vec::new(),
        mu0: None,
        epsilon: 0.1,
        ferrari_canny: 0.0,
        probes: 1,
        converged: true,
        timed_out: false,
        trace: Vec::new(),
        first_contact_probe: vec![0; 3],
        final_joints: vec![0.0; 9],
        shake: None,
    }
}

/// A policy episode: one T12 segment of 4 probes (the forced first controller when primed),
/// μ₀ 0.1 free; its final contacts an opposing pair through the centre (unit-force μ₀ 0).
fn episode_outcome(h: &HapticEpisodeSpec, first: Option<ContactSubset>) -> HapticEpisodeOutcome {
    HapticEpisodeOutcome {
        run: h.run,
        index: h.index,
        family: h.grasp.object.family,
        object_params: vec![],
        object_pose: ObjectPose::default(),
        segments: vec![Segment {
            controller: first.unwrap_or(ContactSubset::T12),
            probes: 4,
            converged: true,
        }],
        mu0: Some(0.1),
        score: 0.9,
        probes: 4,
        timed_out: false,
        trace: vec![],
        transitions: vec![],
        shake: None,
    }
}

fn contact(finger: u8, x: f64) -> GraspContact {
    GraspContact {
        finger,
        position: [x, 0.0, 0.0],
        normal: [-x.signum(), 0.0, 0.0],
        position_hand: [0.0; 3],
        normal_force: 0.0,
    }
}

fn outcome(spec: &TrialSpec) -> TrialOutcome {
    match spec {
        TrialSpec::ViewGrasps(s) => TrialOutcome::ViewGrasps(data_outcome(s)),
        TrialSpec::OrientationLearn(s) => TrialOutcome::OrientationLearn(learn_outcome(s)),
        TrialSpec::Grasp(g) => TrialOutcome::Grasp(test_outcome(g)),
        TrialSpec::GraspUntil(g) => TrialOutcome::Grasp(test_outcome(&g.grasp)),
        TrialSpec::Haptic(h) => TrialOutcome::Haptic(episode_outcome(h, None)),
        TrialSpec::PolicyGrasp(p) => TrialOutcome::PolicyGrasp(Box::new(PolicyGraspOutcome {
            episode: episode_outcome(&p.episode, p.first),
            contacts: vec![contact(0, 0.03), contact(1, -0.03)],
        })),
        // Each view's 3-finger recommendation, by a two-element feature.
        TrialSpec::OrientationDraw(d) => TrialOutcome::OrientationDraw(OrientationDrawOutcome {
            drawings: (0..d.views.len() as u32)
                .map(|view| OrientationDrawing {
                    grasp: GraspType::ThreeFinger,
                    view,
                    size: 48,
                    feature: 0,
                    strength: 0.8,
                    theta_f: 0.5,
                    hand: 2.0,
                    edgels: vec![[10, 10], [11, 10]],
                    elements: vec![[10, 10], [20, 30]],
                })
                .collect(),
        }),
        other => panic!("part (a) planned a {} item", other.kind()),
    }
}

/// Runs every phase, checking each plan; returns the experiment and a checkpoint at each phase
/// boundary.
fn run() -> (Driver, Vec<(Vec<u8>, u64)>) {
    let mut d = Driver::new();
    let mut checkpoints = vec![d.checkpoint()];

    let data = d.items();
    assert_eq!(data.len(), 8, "a data item per prism");
    assert!(data.iter().all(|(_, p)| p.phase == DATA));
    assert!(matches!(d.plan(), Step::Wait));
    d.absorb(&data[..7]);
    assert!(
        matches!(d.plan(), Step::Wait),
        "learning waits for all data"
    );
    d.absorb(&data[7..]);
    checkpoints.push(d.checkpoint());

    let learn = d.items();
    assert_eq!(learn.len(), 3, "two folds and the model");
    let specs: Vec<&OrientationLearnSpec> = learn
        .iter()
        .map(|(_, p)| match &p.spec {
            TrialSpec::OrientationLearn(s) => s,
            _ => panic!(),
        })
        .collect();
    assert_eq!(
        specs.iter().map(|s| s.fold).collect::<Vec<_>>(),
        vec![Some(0), Some(1), None]
    );
    // Folds: prisms 0, 2 of each family against 1, 3; the model trains on all eight.
    assert_eq!((specs[0].train.len(), specs[0].test.len()), (4, 4));
    assert_eq!((specs[2].train.len(), specs[2].test.len()), (8, 0));
    let fold0: Vec<u64> = specs[0].test.iter().map(|t| t.seed).collect();
    assert!(specs[0].train.iter().all(|t| !fold0.contains(&t.view.seed)));
    // Labels: the best grid yaw per type (rect 2-finger k = 2, 3-finger k = 5) and μ₀ rows
    // with "no equilibrium" as 2.
    let rect = specs[2]
        .train
        .iter()
        .find(|t| t.view.family == ObjectFamily::RectPrism)
        .unwrap();
    assert_eq!(rect.hand, [2.0 * TAU / 8.0, 5.0 * TAU / 8.0]);
    assert_eq!(rect.mu0[0][7], 2.0);
    assert_eq!(rect.mu0[1][5], 0.1);
    d.absorb(&learn);
    assert!(d.out.snapshots.iter().any(|s| s.name == "orientation"));
    checkpoints.push(d.checkpoint());

    let tests = d.items();
    // Per prism three grasps and two policy episodes, but no vision-2f grasp on each fold's
    // first prism (no 2-finger recommendation: the chosen type is then 3-finger); and the
    // report's drawing item.
    assert_eq!(tests.len(), 8 * 5 - 2 + 1);
    let (mut blind, mut primed) = (0, 0);
    for (_, p) in &tests {
        assert_eq!(p.phase, TEST);
        match &p.spec {
            TrialSpec::Grasp(g) => {
                let yaw = if g.controllers == [ContactSubset::T1] {
                    1.0
                } else {
                    2.0
                };
                assert_eq!(g.wrist.yaw, yaw);
                assert!(g.object.params.is_some() && g.object.pose.is_some());
            }
            // The learned policies: the haptic experiment's final tables, every run tested.
            TrialSpec::PolicyGrasp(pg) => {
                let e = &pg.episode;
                assert_eq!(e.chooser, prehend_protocol::kinds::haptic::Chooser::Greedy);
                assert_eq!(e.policy.table.version, 3, "the final table");
                assert_eq!(e.policy.table.name, format!("q-run{}", e.run));
                assert!(e.grasp.object.params.is_some() && e.grasp.object.pose.is_some());
                match pg.first {
                    None => {
                        blind += 1;
                        assert_eq!(e.grasp.wrist.yaw, 0.0);
                    }
                    Some(c) => {
                        primed += 1;
                        // Vision's type and its recommended yaw.
                        let yaw = if c == ContactSubset::T1 { 1.0 } else { 2.0 };
                        assert_eq!(e.grasp.wrist.yaw, yaw);
                    }
                }
            }
            // The served model (stored when the model item was absorbed) on the first prisms of
            // each family: here all four of each.
            TrialSpec::OrientationDraw(od) => {
                assert_eq!(
                    (od.model.name.as_str(), od.model.version),
                    ("orientation", 1)
                );
                let families: Vec<ObjectFamily> = od.views.iter().map(|v| v.family).collect();
                assert_eq!(families[..4], [ObjectFamily::RectPrism; 4]);
                assert_eq!(families[4..], [ObjectFamily::TriPrism; 4]);
            }
            other => panic!("a {} test item", other.kind()),
        }
    }
    assert_eq!((blind, primed), (8, 8));
    let runs: std::collections::BTreeSet<u32> = tests
        .iter()
        .filter_map(|(_, p)| match &p.spec {
            TrialSpec::PolicyGrasp(pg) => Some(pg.episode.run),
            _ => None,
        })
        .collect();
    assert_eq!(runs.len(), 2, "every learned run is tested");
    d.absorb(&tests);
    assert!(matches!(d.plan(), Step::Done));
    assert_eq!(d.v.phase(), TEST);
    checkpoints.push(d.checkpoint());
    (d, checkpoints)
}

#[test]
fn part_a_plans_learns_tests_and_scores() {
    let (d, _) = run();
    let v = &d.v;
    let s = v.scores();
    // Native arms: every grid grasp. Rect 2-finger: scores 1 − μ₀ = 0.95 once, −1 once (no
    // equilibrium), 0.4 six times.
    let native2 = (0.95 - 1.0 + 6.0 * 0.4) / 8.0;
    assert!((s["grasp/mean_score/native-2f/rect-prism"] - native2).abs() < 1e-12);
    assert!((s["grasp/above_0.7/native-2f/rect-prism"] - 1.0 / 8.0).abs() < 1e-12);
    // Oracle: the best of either type per prism: 0.95 on rect prisms, 0.9 on tri prisms.
    assert!((s["grasp/mean_score/oracle/rect-prism"] - 0.95).abs() < 1e-12);
    assert!((s["grasp/mean_score/oracle/tri-prism"] - 0.9).abs() < 1e-12);
    // Single probe: only grid yaw 0 (1 probe) of 8.
    assert!((s["grasp/single_probe/native-3f/tri-prism"] - 1.0 / 8.0).abs() < 1e-12);
    // Vision: 2-finger chosen (expects 0.2 < 0.25) where it recommends: not on each fold's
    // first prism (rect prisms 0 and 1), so on half the rect prisms and every tri prism.
    assert!((s["grasp/chose_3f/rect-prism"] - 0.5).abs() < 1e-12);
    assert_eq!(s["grasp/chose_3f/tri-prism"], 0.0);
    // The test grasps have no contacts: their unit-force μ₀ is no equilibrium (−1); their
    // free-force scores are 0.8 (2-finger) and 0.6 (3-finger).
    assert_eq!(s["grasp/mean_score/vision/rect-prism"], -1.0);
    let free = (2.0 * 0.8 + 2.0 * 0.6) / 4.0;
    assert!((s["grasp/mean_score_free/vision/rect-prism"] - free).abs() < 1e-12);
    // Orientation error of the 2-finger yaw 1.0 against rect's label 2π/8 · 2, modulo π.
    let label = 2.0 * TAU / 8.0;
    let e = prehend_learn::orientation_learning::error_modulo(1.0, label, 2).to_degrees();
    assert!((s["grasp/orientation_error/two-finger/rect-prism"] - e).abs() < 1e-9);
    // The learned policy's episodes: free μ₀ 0.1 (0.9), unit-force μ₀ 0 from the opposing
    // pair (1.0), 4 probes.
    for arm in ["learned-blind", "learned-primed"] {
        for f in ["rect-prism", "tri-prism"] {
            assert!((s[&format!("grasp/mean_score_free/{arm}/{f}")] - 0.9).abs() < 1e-12);
            assert!((s[&format!("grasp/mean_score/{arm}/{f}")] - 1.0).abs() < 1e-9);
        }
    }
    // The haptic experiment's own scores sit under their prefix.
    assert!(s.keys().any(|k| k.starts_with("haptic/")), "{s:?}");
    // The drawings, one per view, each with its view's family, make the report's figure.
    let drawn = &v.grasp().unwrap().state.drawings;
    assert_eq!(drawn.len(), 8);
    assert_eq!(drawn[5].0, ObjectFamily::TriPrism);
    let doc = v.document();
    assert!(doc.blocks.iter().any(
        |b| matches!(b, prehend_protocol::report::Block::Figure(f) if f.file == "orientation_features.png" && f.panels.len() == 8)
    ));
    let (version, body) = v.model("orientation").unwrap();
    assert_eq!(version, 1);
    assert!(body.contains("\"features\""));
    v.document().validate().unwrap();
}

/// A checkpoint at every phase boundary, resumed and run on, ends where the whole run ended.
#[test]
fn part_a_resumes_from_a_checkpoint_at_every_boundary() {
    let (whole, checkpoints) = run();
    for (k, (cp, next)) in checkpoints.iter().enumerate() {
        let mut v = fresh();
        v.resume(cp).unwrap();
        let mut d = Driver::resumed(v, *next, 0);
        loop {
            match d.plan() {
                Step::Items(items) => d.absorb(&items),
                Step::Done => break,
                Step::Wait => panic!("nothing outstanding, yet waiting (checkpoint {k})"),
            }
        }
        assert_eq!(d.v.checkpoint(), whole.v.checkpoint(), "checkpoint {k}");
        assert_eq!(d.v.scores(), whole.v.scores());
    }
    // A checkpoint of a spec without part (a) is refused.
    let (_, mut plain) = super::tests::quick();
    plain.grasp = None;
    assert!(fresh().resume(&plain.checkpoint().unwrap()).is_err());
}

/// A checkpoint taken with the haptic experiment's items in flight (half of its models phase
/// absorbed, the data items not at all), resumed on a fresh experiment that absorbs the rest
/// under the same item numbers, ends where the whole run ended.
#[test]
fn part_a_resumes_with_haptic_items_in_flight() {
    let (whole, _) = run();
    let (v, first) = first_plan();
    let numbered: Vec<Item> = (0..).zip(first).collect();
    let (haptic, data): (Vec<Item>, Vec<Item>) = numbered
        .iter()
        .cloned()
        .partition(|(_, p)| HapticPart::is_mine(p.phase));
    let half = haptic.len() / 2;
    let mut d = Driver::resumed(v, numbered.len() as u64, numbered.len() as u64);
    d.absorb(&haptic[..half]);
    let mut resumed = fresh();
    resumed.resume(&d.v.checkpoint().unwrap()).unwrap();
    let mut d = Driver::resumed(resumed, d.next, d.outstanding);
    d.absorb(&haptic[half..]);
    d.absorb(&data);
    loop {
        match d.plan() {
            Step::Items(items) => d.absorb(&items),
            Step::Done => break,
            Step::Wait => panic!("nothing outstanding, yet waiting"),
        }
    }
    assert_eq!(d.v.checkpoint(), whole.v.checkpoint());
    assert_eq!(d.v.scores(), whole.v.scores());
}

/// A store written by a build without the haptic experiment inside part (a): a grasp test
/// item restored before any haptic item fails the experiment with a message, and nothing is
/// planned on top of the old layout.
#[test]
fn an_older_layout_fails_the_experiment_with_a_message() {
    let mut v = fresh();
    let old_test = Planned {
        phase: TEST,
        spec: TrialSpec::Grasp(GraspSpec::seed000(
            1,
            ObjectFamily::RectPrism,
            ContactSubset::T1,
        )),
    };
    v.restore(0, &old_test);
    let e = v
        .plan(PlanCtx::unbounded(1, 1), &mut Effects::default())
        .err()
        .expect("the old layout is refused");
    assert!(e.contains("older Prehend"), "{e}");
}

/// Restoring planned items (a restart before any checkpoint) counts them per phase, and the
/// haptic experiment's under their own numbers, so the replay plans nothing twice.
#[test]
fn part_a_restores_planned_items() {
    let (_, first) = first_plan();
    assert!(first.iter().any(|p| HapticPart::is_mine(p.phase)));
    let mut again = Driver::resumed(fresh(), first.len() as u64, first.len() as u64);
    for (i, p) in first.iter().enumerate() {
        again.v.restore(i as u64, p);
    }
    let numbered: Vec<Item> = (0..).zip(first).collect();
    again.absorb(&numbered);
    // Next: part (a)'s learning items and the haptic experiment's first learning episodes
    // (one per run), nothing of the models phase again.
    let ctx = PlanCtx::unbounded(again.next, 0);
    let Plan::Items(next) = again.v.plan(ctx, &mut Effects::default()).unwrap() else {
        panic!()
    };
    let phases: Vec<u32> = next.iter().map(|p| p.phase).collect();
    assert_eq!(phases, vec![LEARN, LEARN, LEARN, 5, 5]);
}

/// A bad outcome is a failure, never data: rows of the wrong length or a prism the simulator
/// would not build are refused by the outcome check (and logged as a failed trial, which is
/// counted), and an answer for another item is not absorbed.
#[test]
fn part_a_counts_bad_outcomes_as_failures() {
    let mut d = Driver::new();
    let data: Vec<Planned> = d.items().into_iter().map(|(_, p)| p).collect();
    let v = &mut d.v;
    let TrialSpec::ViewGrasps(s) = &data[0].spec else {
        panic!()
    };
    let mut short = data_outcome(s);
    short.grasps[0].pop();
    let mut flat = data_outcome(s);
    flat.params[1] = -0.04;
    for bad in [short, flat] {
        let refused =
            prehend_protocol::outcome_check::check(&data[0].spec, &TrialOutcome::ViewGrasps(bad));
        v.absorb(
            &Committed {
                item: 0,
                phase: DATA,
                spec: &data[0].spec,
                result: &Err(refused.unwrap_err()),
            },
            &mut Effects::default(),
        );
    }
    assert_eq!(v.scores()["grasp/failed/data"], 2.0);
    let mut other = s.clone();
    other.seed ^= 1;
    let result = Ok(TrialOutcome::ViewGrasps(data_outcome(&other)));
    let spec = TrialSpec::ViewGrasps(other);
    v.absorb(
        &Committed {
            item: 0,
            phase: DATA,
            spec: &spec,
            result: &result,
        },
        &mut Effects::default(),
    );
    assert_eq!(v.scores()["grasp/failed/data"], 3.0);
}

/// The type whose recommending feature expects the lower μ₀; one recommendation decides alone.
#[test]
fn the_grasp_type_with_the_lower_expected_mu0_is_chosen() {
    let rec = |m| {
        Some(Recommended {
            yaw: 0.0,
            strength: 1.0,
            ksd: 1.0,
            kappa: 1.0,
            expected_mu0: m,
        })
    };
    assert_eq!(
        choose(&[rec(Some(0.1)), rec(Some(0.2))]),
        Some(GraspType::TwoFinger)
    );
    assert_eq!(
        choose(&[rec(Some(0.3)), rec(Some(0.2))]),
        Some(GraspType::ThreeFinger)
    );
    assert_eq!(
        choose(&[rec(None), rec(Some(0.2))]),
        Some(GraspType::ThreeFinger)
    );
    assert_eq!(choose(&[rec(Some(0.9)), None]), Some(GraspType::TwoFinger));
    assert_eq!(choose(&[None, None]), None);
}

/// The label is the middle of a broad good region: a lone best yaw (0.9 at k = 0) loses to
/// three good neighbours (0.8 at k = 3, 4, 5), whose middle k = 4 is the label.
#[test]
fn the_label_is_the_yaw_whose_neighbourhood_scores_best() {
    let scores = [0.9, 0.1, 0.1, 0.8, 0.8, 0.8, 0.1, 0.1];
    let row: Vec<super::grasp::Graded> = scores
        .iter()
        .map(|&score| super::grasp::Graded {
            score,
            score_free: score,
            probes: 3,
        })
        .collect();
    let p = super::grasp::PrismData {
        view: prehend_protocol::kinds::vision::PrismView {
            family: ObjectFamily::RectPrism,
            params: vec![0.05, 0.04, 0.08],
            yaw: 0.0,
            seed: 1,
        },
        pose: ObjectPose::default(),
        grasps: vec![row.clone(), row],
        mu0_unit: vec![vec![0.5; 8]; 2],
    };
    assert_eq!(p.best(GraspType::TwoFinger).0, 0.0);
    assert_eq!(p.label(GraspType::TwoFinger), 4.0 * TAU / 8.0);
}
