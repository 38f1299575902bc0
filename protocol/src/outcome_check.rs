//! Range checks of a reported outcome against the spec it answers. The coordinator runs
//! [`check`] on every report before the outcome reaches the trial log: a worker can send
//! anything, and a finite but absurd value (1e308) would otherwise reach a learner. An outcome
//! that fails is logged as a failed trial with the reason (as a NaN is), never as data.

use crate::finite;
use crate::grasp::{GraspOutcome, GraspSpec, GraspUntilSpec, ShakeResult, TracePoint};
use crate::trial::{SmokeOutcome, TrialOutcome, TrialSpec};

/// No number in any outcome is larger in magnitude (positions are metres, angles radians,
/// pressures taxel units, log-likelihoods at most ~1e6 for our data sets).
pub const MAGNITUDE: f64 = 1e9;

/// `Err` says which value is out of its range, or that the outcome answers another trial type.
/// Every number is checked against [`MAGNITUDE`] first; then the trial type's own
/// [`TrialType::check`](crate::trial::TrialType::check) runs.
pub fn check(spec: &TrialSpec, outcome: &TrialOutcome) -> Result<(), String> {
    finite::check_within(outcome, MAGNITUDE).map_err(|e| e.to_string())?;
    spec.check(outcome)
}

pub(crate) fn ensure(ok: bool, what: impl FnOnce() -> String) -> Result<(), String> {
    if ok { Ok(()) } else { Err(what()) }
}

pub(crate) fn in_range(name: &str, v: f64, lo: f64, hi: f64) -> Result<(), String> {
    ensure((lo..=hi).contains(&v), || {
        format!("{name} is {v}, outside [{lo}, {hi}]")
    })
}

/// A unit vector or quaternion, within 1e-6 of norm 1.
pub(crate) fn unit_norm(name: &str, v: &[f64]) -> Result<(), String> {
    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    in_range(name, norm, 1.0 - 1e-6, 1.0 + 1e-6)
}

pub(crate) fn smoke(o: &SmokeOutcome) -> Result<(), String> {
    ensure(
        ["box", "cylinder", "prism"].contains(&o.shape.as_str()),
        || format!("shape '{:.40}' is not box, cylinder or prism", o.shape),
    )?;
    unit_norm("rest_rotation's norm", &o.rest_rotation)?;
    for p in o.rest_position {
        in_range("rest_position", p, -10.0, 10.0)?;
    }
    in_range("settle_time_s", o.settle_time_s, 0.0, 1e4)?;
    ensure(o.contacts <= 1024, || format!("{} contacts", o.contacts))
}

/// What a grasp and a haptic episode share: probes within the budget, a trace as long as the
/// probes (plus one first point per controller or segment), non-negative residuals and μ₀.
pub(crate) fn probes_and_trace(
    budget: u32,
    probes: u32,
    controllers: usize,
    trace: &[TracePoint],
    mu0: Option<f64>,
    shake: Option<&ShakeResult>,
) -> Result<(), String> {
    ensure(probes <= budget, || {
        format!("{probes} probes, beyond the budget of {budget}")
    })?;
    ensure(trace.len() <= 2 * budget as usize + controllers, || {
        format!("a trace of {} points for {budget} probes", trace.len())
    })?;
    for p in trace {
        ensure(
            p.probe <= budget && usize::from(p.controller) < controllers,
            || {
                format!(
                    "a trace point at probe {} of controller {}",
                    p.probe, p.controller
                )
            },
        )?;
        in_range("trace epsilon", p.epsilon, 0.0, MAGNITUDE)?;
    }
    if let Some(m) = mu0 {
        in_range("mu0", m, 0.0, MAGNITUDE)?;
    }
    if let Some(s) = shake {
        in_range("shake max_slip_m", s.max_slip_m, 0.0, 100.0)?;
        in_range("shake final_slip_m", s.final_slip_m, 0.0, 100.0)?;
        if let Some(t) = s.failed_at_s {
            in_range("shake failed_at_s", t, 0.0, 1e4)?;
        }
    }
    Ok(())
}

pub(crate) fn grasp(g: &GraspSpec, o: &GraspOutcome) -> Result<(), String> {
    probes_and_trace(
        g.max_probes,
        o.probes,
        g.controllers.len(),
        &o.trace,
        o.mu0,
        o.shake.as_ref(),
    )?;
    in_range("epsilon", o.epsilon, 0.0, MAGNITUDE)?;
    in_range("ferrari_canny", o.ferrari_canny, 0.0, MAGNITUDE)?;
    for &p in &o.first_contact_probe {
        ensure(p <= g.max_probes || p == u32::MAX, || {
            format!("first contact at probe {p}")
        })?;
    }
    ensure(o.final_joints.len() <= 32 && o.contacts.len() <= 64, || {
        "more joints or contacts than any hand has".into()
    })
}

/// A grasp stopped by a threshold: a plain grasp's checks, and an early stop only where the
/// rule stops (ε below the threshold at the last point), so a worker cannot invent one.
pub(crate) fn grasp_until(g: &GraspUntilSpec, o: &GraspOutcome) -> Result<(), String> {
    grasp(&g.grasp, o)?;
    if o.converged || o.timed_out {
        return Ok(());
    }
    let last = o.trace.last().map_or(f64::INFINITY, |p| p.epsilon);
    ensure(last < g.stop_epsilon, || {
        format!(
            "stopped early at ε = {last}, not below the threshold {}",
            g.stop_epsilon
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::{FitOutcome, FitSpec, GmmFitOutcome, GmmFitSpec};
    use crate::work::ModelRef;

    fn smoke_ok() -> SmokeOutcome {
        SmokeOutcome {
            shape: "box".into(),
            rest_position: [0.0, 0.1, 0.02],
            rest_rotation: [0.0, 0.0, 0.0, 1.0],
            settle_time_s: 1.5,
            contacts: 4,
            settled: true,
        }
    }

    #[test]
    fn absurd_and_mismatched_outcomes_are_named() {
        let smoke = TrialSpec::Smoke(crate::trial::SmokeSpec { seed: 1 });
        assert_eq!(check(&smoke, &TrialOutcome::Smoke(smoke_ok())), Ok(()));
        let mut huge = smoke_ok();
        huge.settle_time_s = 1e308;
        let e = check(&smoke, &TrialOutcome::Smoke(huge)).unwrap_err();
        assert!(e.contains("settle_time_s") && e.contains("1e308"), "{e}");
        let mut far = smoke_ok();
        far.rest_position[2] = 50.0;
        assert!(
            check(&smoke, &TrialOutcome::Smoke(far))
                .unwrap_err()
                .contains("rest_position")
        );
        let mut skew = smoke_ok();
        skew.rest_rotation = [0.0, 0.0, 0.0, 2.0];
        assert!(
            check(&smoke, &TrialOutcome::Smoke(skew))
                .unwrap_err()
                .contains("norm")
        );
        let e = check(&smoke, &TrialOutcome::Null).unwrap_err();
        assert_eq!(e, "a null outcome does not answer a smoke trial");
        assert_eq!(check(&TrialSpec::Null, &TrialOutcome::Null), Ok(()));
    }

    /// A threshold-stopped grasp may end early only below its threshold.
    #[test]
    fn a_grasp_until_outcome_must_have_stopped_below_its_threshold() {
        use crate::grasp::{ContactSubset, GraspUntilSpec, ObjectFamily, ObjectPose};
        let spec = TrialSpec::GraspUntil(GraspUntilSpec {
            grasp: GraspSpec::seed000(1, ObjectFamily::Cylinder, ContactSubset::T12),
            stop_epsilon: 0.1,
        });
        let point = |probe, epsilon| TracePoint {
            controller: 0,
            probe,
            epsilon,
            epsilon_dot: 0.0,
            converged: false,
        };
        let outcome = |last_epsilon: f64, converged: bool| {
            TrialOutcome::Grasp(GraspOutcome {
                object_params: vec![0.04, 0.1],
                object_pose: ObjectPose {
                    x: 0.0,
                    y: 0.0,
                    yaw: 0.0,
                },
                contacts: Vec::new(),
                mu0: Some(0.1),
                epsilon: last_epsilon,
                ferrari_canny: 0.0,
                probes: 2,
                converged,
                timed_out: false,
                trace: vec![point(1, 0.5), point(2, last_epsilon)],
                first_contact_probe: vec![1, 1, 1],
                final_joints: vec![0.0; 9],
                shake: None,
            })
        };
        assert_eq!(check(&spec, &outcome(0.05, false)), Ok(()));
        assert_eq!(check(&spec, &outcome(0.5, true)), Ok(()), "converged");
        let err = check(&spec, &outcome(0.5, false)).unwrap_err();
        assert!(err.contains("not below the threshold 0.1"), "{err}");
    }

    /// A policy episode on a part (a) prism: it must start with the controller the spec
    /// forces, and its final contacts must be ones a 3-finger hand can make.
    #[test]
    fn a_policy_grasp_outcome_is_range_checked() {
        use crate::grasp::{ContactSubset, GraspContact, ObjectFamily, ObjectPose};
        use crate::kinds::haptic::{
            Chooser, HapticEpisodeOutcome, HapticEpisodeSpec, PolicyRef, Segment,
        };
        use crate::kinds::vision::{PolicyGraspOutcome, PolicyGraspSpec};
        let model = |name: &str| ModelRef {
            name: name.into(),
            version: 0,
        };
        let spec = TrialSpec::PolicyGrasp(PolicyGraspSpec {
            episode: HapticEpisodeSpec {
                run: 0,
                index: 3,
                grasp: GraspSpec::seed000(1, ObjectFamily::RectPrism, ContactSubset::T12),
                chooser: Chooser::Greedy,
                policy: PolicyRef {
                    base: model("policy"),
                    table: model("q-run0"),
                    deltas: vec![],
                },
                switch_mid_run: true,
            },
            first: Some(ContactSubset::T1),
        });
        let contact = |finger: u8, normal: [f64; 3]| GraspContact {
            finger,
            position: [0.03, 0.0, 0.0],
            normal,
            position_hand: [0.0; 3],
            normal_force: 0.0,
        };
        let outcome = |first: ContactSubset, contacts: Vec<GraspContact>| {
            TrialOutcome::PolicyGrasp(Box::new(PolicyGraspOutcome {
                episode: HapticEpisodeOutcome {
                    run: 0,
                    index: 3,
                    family: ObjectFamily::RectPrism,
                    object_params: vec![],
                    object_pose: ObjectPose::default(),
                    segments: vec![Segment {
                        controller: first,
                        probes: 2,
                        converged: true,
                    }],
                    mu0: Some(0.2),
                    score: 0.8,
                    probes: 2,
                    timed_out: false,
                    trace: vec![],
                    transitions: vec![],
                    shake: None,
                },
                contacts,
            }))
        };
        let x = [-1.0, 0.0, 0.0];
        let ok = vec![contact(0, x), contact(1, [1.0, 0.0, 0.0])];
        assert_eq!(
            check(&spec, &outcome(ContactSubset::T1, ok.clone())),
            Ok(())
        );
        let e = check(&spec, &outcome(ContactSubset::T12, ok)).unwrap_err();
        assert!(e.contains("did not start with T1"), "{e}");
        let e = check(
            &spec,
            &outcome(ContactSubset::T1, vec![contact(0, x), contact(0, x)]),
        )
        .unwrap_err();
        assert!(e.contains("finger 0 twice"), "{e}");
        let e = check(
            &spec,
            &outcome(ContactSubset::T1, vec![contact(1, [2.0, 0.0, 0.0])]),
        )
        .unwrap_err();
        assert!(e.contains("normal's norm"), "{e}");
        let e = check(&spec, &outcome(ContactSubset::T1, vec![contact(5, x)])).unwrap_err();
        assert!(e.contains("out of range"), "{e}");
    }

    #[test]
    fn a_reach_grasp_outcome_is_range_checked() {
        use crate::kinds::canonical::{DemoObject, ReachGraspOutcome, ReachGraspSpec, ReachTarget};
        let spec = TrialSpec::ReachGrasp(ReachGraspSpec {
            object: DemoObject::Rail,
            target: ReachTarget::Random,
            seed: 3,
        });
        let ok = ReachGraspOutcome {
            success: true,
            max_slip_m: 0.004,
            contacts: 3,
            reach_error_m: 0.001,
            reach_error_rad: 0.01,
            position: [0.1, 0.0, 0.04],
            orientation: [0.0, 0.0, 0.0, 1.0],
        };
        let run = |o: &ReachGraspOutcome| check(&spec, &TrialOutcome::ReachGrasp(o.clone()));
        assert_eq!(run(&ok), Ok(()));
        let lies = [
            ReachGraspOutcome {
                max_slip_m: f64::NAN,
                ..ok.clone()
            },
            ReachGraspOutcome {
                max_slip_m: -1.0,
                ..ok.clone()
            },
            ReachGraspOutcome {
                contacts: 4,
                ..ok.clone()
            },
            ReachGraspOutcome {
                orientation: [f64::NAN, 0.0, 0.0, 1.0],
                ..ok.clone()
            },
            ReachGraspOutcome {
                position: [f64::NAN, 0.0, 0.0],
                ..ok.clone()
            },
            ReachGraspOutcome {
                reach_error_rad: 7.0,
                ..ok.clone()
            },
            ReachGraspOutcome {
                orientation: [0.0, 0.0, 0.0, 3.0],
                ..ok.clone()
            },
            ReachGraspOutcome {
                position: [5.0, 0.0, 0.0],
                ..ok.clone()
            },
        ];
        for lie in &lies {
            assert!(run(lie).is_err(), "{lie:?}");
        }
    }

    #[test]
    fn a_fit_outcome_must_answer_its_spec() {
        let spec = GmmFitSpec {
            data: ModelRef {
                name: "dataset".into(),
                version: 0,
            },
            k: 1,
            restart: 0,
            seed: 0,
            max_iter: 100,
            tol: 1e-3,
            reg_covar: 1e-6,
        };
        let o = GmmFitOutcome {
            k: 1,
            restart: 0,
            log_likelihood: -10.0,
            iterations: 3,
            converged: true,
            weights: vec![1.0],
            means: vec![vec![0.0]],
            covariances: vec![vec![1.0]],
        };
        let t = TrialSpec::Fit(FitSpec::Gmm(spec));
        let run = |o: &GmmFitOutcome| check(&t, &TrialOutcome::Fit(FitOutcome::Gmm(o.clone())));
        assert_eq!(run(&o), Ok(()));
        for (lie, needle) in [
            (GmmFitOutcome { k: 2, ..o.clone() }, "answers K = 1"),
            (
                GmmFitOutcome {
                    iterations: 101,
                    ..o.clone()
                },
                "max_iter",
            ),
            (
                GmmFitOutcome {
                    weights: vec![1.5],
                    ..o.clone()
                },
                "weight",
            ),
            (
                GmmFitOutcome {
                    log_likelihood: -1e300,
                    ..o.clone()
                },
                "bound",
            ),
        ] {
            let e = run(&lie).unwrap_err();
            assert!(e.contains(needle), "{e}");
        }
        // Another fit type's outcome, and a trial type's that is not a fit, are refused.
        let canonical = crate::kinds::canonical::CanonicalFitOutcome {
            clusters: 1,
            girdles: 0,
            restart: 0,
            fingers: false,
            log_likelihood: -1.0,
            iterations: 1,
            converged: true,
            components: Vec::new(),
        };
        assert_eq!(
            check(&t, &canonical.into()).unwrap_err(),
            "a fit outcome of another model answers this fit"
        );
        let e = check(&t, &TrialOutcome::Null).unwrap_err();
        assert!(e.contains("does not answer a fit trial"), "{e}");
        // The fit's own view sees its spec and outcome, and no other type's.
        assert!(t.view::<GmmFitSpec>().is_some());
        assert!(
            t.view::<crate::kinds::canonical::CanonicalFitSpec>()
                .is_none()
        );
        let answer: TrialOutcome = o.clone().into();
        assert_eq!(answer.view::<GmmFitOutcome>(), Some(&o));
    }
}
