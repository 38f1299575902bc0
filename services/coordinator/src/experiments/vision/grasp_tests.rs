//! Part (a)'s state machine on made-up outcomes: the phases plan in order, the folds split the
//! prisms, the labels are each type's best grid yaw, the test grasps go to the recommended
//! yaw with the chosen type, the scores match sums done here, and a checkpoint taken at any
//! phase boundary resumes to the same state.

use std::f64::consts::TAU;

use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::grasp::{ContactSubset, GraspOutcome, GraspSpec, ObjectFamily, ObjectPose};
use prehend_protocol::vision_grasp::{
    GraspType, OrientationLearnOutcome, OrientationLearnSpec, Recommended, ViewGraspsOutcome,
    ViewGraspsSpec, YawGrasp,
};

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
"#;

fn fresh() -> Vision {
    Vision::new(&ExperimentSpec::from_toml(SPEC).unwrap()).unwrap()
}

fn plan(v: &mut Vision, outstanding: u64) -> Plan {
    v.plan(PlanCtx::unbounded(0, outstanding), &mut Effects::default())
        .unwrap()
}

fn items(v: &mut Vision) -> Vec<Planned> {
    match plan(v, 0) {
        Plan::Items(items) => items,
        Plan::Wait => panic!("expected items, got Wait"),
        Plan::Done => panic!("expected items, got Done"),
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
            .then(|| prehend_protocol::vision_grasp::OrientationModel {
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

fn outcome(spec: &TrialSpec) -> TrialOutcome {
    match spec {
        TrialSpec::ViewGrasps(s) => TrialOutcome::ViewGrasps(data_outcome(s)),
        TrialSpec::OrientationLearn(s) => TrialOutcome::OrientationLearn(learn_outcome(s)),
        TrialSpec::Grasp(g) => TrialOutcome::Grasp(test_outcome(g)),
        other => panic!("part (a) planned a {} item", other.kind()),
    }
}

fn absorb(v: &mut Vision, items: &[Planned], out: &mut Effects) {
    for (i, p) in items.iter().enumerate() {
        let result = Ok(outcome(&p.spec));
        assert_eq!(
            prehend_protocol::outcome_check::check(&p.spec, result.as_ref().unwrap()),
            Ok(()),
            "the made-up outcome is a valid one"
        );
        v.absorb(
            &Committed {
                item: i as u64,
                phase: p.phase,
                spec: &p.spec,
                result: &result,
            },
            out,
        );
    }
}

/// Runs every phase, checking each plan; returns the experiment and each phase's checkpoint.
fn run() -> (Vision, Vec<Vec<u8>>) {
    let mut v = fresh();
    let mut checkpoints = vec![v.checkpoint().unwrap()];
    let mut out = Effects::default();

    let data = items(&mut v);
    assert_eq!(data.len(), 8, "a data item per prism");
    assert!(data.iter().all(|p| p.phase == DATA));
    assert!(matches!(plan(&mut v, 8), Plan::Wait));
    absorb(&mut v, &data[..7], &mut out);
    assert!(
        matches!(plan(&mut v, 1), Plan::Wait),
        "learning waits for all data"
    );
    absorb(&mut v, &data[7..], &mut out);
    checkpoints.push(v.checkpoint().unwrap());

    let learn = items(&mut v);
    assert_eq!(learn.len(), 3, "two folds and the model");
    let specs: Vec<&OrientationLearnSpec> = learn
        .iter()
        .map(|p| match &p.spec {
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
    absorb(&mut v, &learn, &mut out);
    assert_eq!(
        out.snapshots
            .iter()
            .map(|s| s.name.as_str())
            .collect::<Vec<_>>(),
        vec!["orientation"]
    );
    checkpoints.push(v.checkpoint().unwrap());

    let tests = items(&mut v);
    // Per prism three grasps, but two for each fold's first prism (no 2-finger
    // recommendation: the chosen type is then 3-finger, and vision-2f has no grasp).
    assert_eq!(tests.len(), 8 * 3 - 2);
    for p in &tests {
        let TrialSpec::Grasp(g) = &p.spec else {
            panic!()
        };
        assert_eq!(p.phase, TEST);
        let yaw = if g.controllers == [ContactSubset::T1] {
            1.0
        } else {
            2.0
        };
        assert_eq!(g.wrist.yaw, yaw);
        assert!(g.object.params.is_some() && g.object.pose.is_some());
    }
    absorb(&mut v, &tests, &mut out);
    assert!(matches!(plan(&mut v, 0), Plan::Done));
    assert_eq!(v.phase(), TEST);
    checkpoints.push(v.checkpoint().unwrap());
    (v, checkpoints)
}

#[test]
fn part_a_plans_learns_tests_and_scores() {
    let (v, _) = run();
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
    let (version, body) = v.model("orientation").unwrap();
    assert_eq!(version, 1);
    assert!(body.contains("\"features\""));
    v.document().validate().unwrap();
}

/// A checkpoint at every phase boundary, resumed and run on, ends where the whole run ended.
#[test]
fn part_a_resumes_from_a_checkpoint_at_every_boundary() {
    let (whole, checkpoints) = run();
    for (k, cp) in checkpoints.iter().enumerate() {
        let mut v = fresh();
        v.resume(cp).unwrap();
        let mut out = Effects::default();
        loop {
            match plan(&mut v, 0) {
                Plan::Items(items) => absorb(&mut v, &items, &mut out),
                Plan::Done => break,
                Plan::Wait => panic!("nothing outstanding, yet waiting (checkpoint {k})"),
            }
        }
        assert_eq!(v.checkpoint(), whole.checkpoint(), "checkpoint {k}");
        assert_eq!(v.scores(), whole.scores());
    }
    // A checkpoint of a spec without part (a) is refused.
    let (_, mut plain) = super::tests::quick();
    plain.grasp = None;
    assert!(fresh().resume(&plain.checkpoint().unwrap()).is_err());
}

/// Restoring planned items (a restart before any checkpoint) counts them per phase, so the
/// replay plans nothing twice.
#[test]
fn part_a_restores_planned_items() {
    let mut v = fresh();
    let data = items(&mut v);
    let mut again = fresh();
    for (i, p) in data.iter().enumerate() {
        again.restore(i as u64, p);
    }
    assert!(matches!(plan(&mut again, 8), Plan::Wait));
    absorb(&mut again, &data, &mut Effects::default());
    assert!(
        matches!(plan(&mut again, 0), Plan::Items(ref l) if l.len() == 3 && l[0].phase == LEARN)
    );
}

/// A bad outcome is a failure, never data: rows of the wrong length or a prism the simulator
/// would not build are refused by the outcome check (and logged as a failed trial, which is
/// counted), and an answer for another item is not absorbed.
#[test]
fn part_a_counts_bad_outcomes_as_failures() {
    let mut v = fresh();
    let data = items(&mut v);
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
        view: prehend_protocol::vision_grasp::PrismView {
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
