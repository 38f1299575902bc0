//! Trial-level tests of the grasp simulation (hand computations and closed forms where they
//! exist; see docs/simulation.md for the bounds used here).

use nalgebra::{Point3, Vector3};
use prehend_protocol::grasp::{
    ContactSubset, GraspSpec, ObjectFamily, ObjectPose, ObjectSpec, WristPose,
};

use crate::grasp::{run, run_full};

fn spec(family: ObjectFamily, params: Vec<f64>, yaw: f64, c: ContactSubset) -> GraspSpec {
    let mut s = GraspSpec::seed000(11, family, c);
    s.object = ObjectSpec {
        family,
        params: Some(params),
        pose: Some(ObjectPose {
            x: 0.0,
            y: 0.0,
            yaw,
        }),
        material: None,
    };
    s
}

#[test]
fn same_spec_gives_bit_identical_outcomes() {
    for family in ObjectFamily::SEED000 {
        for c in [ContactSubset::T1, ContactSubset::T12] {
            let mut s = GraspSpec::seed000(42, family, c);
            s.physical_test = true;
            let a = run(&s).unwrap();
            let b = run(&s).unwrap();
            assert_eq!(
                postcard::to_allocvec(&a).unwrap(),
                postcard::to_allocvec(&b).unwrap()
            );
        }
    }
}

#[test]
fn different_seeds_draw_different_objects() {
    let a = run(&GraspSpec::seed000(
        1,
        ObjectFamily::TriPrism,
        ContactSubset::T1,
    ))
    .unwrap();
    let b = run(&GraspSpec::seed000(
        2,
        ObjectFamily::TriPrism,
        ContactSubset::T1,
    ))
    .unwrap();
    assert_ne!(a.object_params, b.object_params);
}

#[test]
fn rapier_fingertips_sit_where_the_hand_model_puts_them() {
    let run = run_full(&GraspSpec::seed000(
        5,
        ObjectFamily::Cylinder,
        ContactSubset::T12,
    ))
    .unwrap();
    let scene = &run.scene;
    let palm = scene.palm_pose();
    for f in 0..3 {
        let model = palm * Point3::from(scene.hand.tip(f, scene.hand.finger_q(f, &scene.q)));
        assert!((scene.tip_world(f) - model.coords).norm() < 1e-5);
    }
}

/// Bound for (T,1,2) on a cube, documented in docs/simulation.md: three unit normals on a
/// square's faces leave |Σ n| ≥ 1 (ε ≥ 1) unless contacts roll onto the rounded edges; the
/// controller must get well below that face-only floor.
const CUBE_T12_EPS_BOUND: f64 = 0.5;

#[test]
fn t12_on_a_cube_converges_below_the_documented_bound() {
    for k in 0..6 {
        let yaw = k as f64 * 0.26;
        let o = run(&spec(
            ObjectFamily::RectPrism,
            vec![0.05, 0.05, 0.05],
            yaw,
            ContactSubset::T12,
        ))
        .unwrap();
        assert!(
            o.converged,
            "yaw {yaw}: did not converge in {} probes",
            o.probes
        );
        assert_eq!(o.contacts.len(), 3);
        assert!(
            o.epsilon < CUBE_T12_EPS_BOUND,
            "yaw {yaw}: ε = {}",
            o.epsilon
        );
        assert!(
            o.mu0.is_some_and(|m| m < 0.5),
            "yaw {yaw}: μ₀ = {:?}",
            o.mu0
        );
    }
}

#[test]
fn epsilon_decreases_along_the_trace_on_a_cylinder() {
    for c in ContactSubset::ALL {
        for k in 0..4 {
            let yaw = 0.4 + k as f64 * 0.7;
            let s = spec(ObjectFamily::Cylinder, vec![0.03, 0.08], yaw, c);
            let o = run(&s).unwrap();
            assert!(o.converged, "{c:?} yaw {yaw}");
            for w in o.trace.windows(2) {
                assert!(
                    w[1].epsilon <= w[0].epsilon + s.convergence_delta,
                    "{c:?} yaw {yaw}: ε rose {} → {}",
                    w[0].epsilon,
                    w[1].epsilon
                );
            }
            let first = o.trace[0].epsilon;
            assert!(
                o.epsilon < 0.01 + 0.05 * first,
                "{c:?}: ε {first} → {}",
                o.epsilon
            );
            // Antipodal (or 120°) contacts on a cylinder need next to no friction.
            assert!(o.mu0.is_some_and(|m| m < 0.1), "{c:?}: μ₀ {:?}", o.mu0);
        }
    }
}

#[test]
fn probe_budget_times_out() {
    let mut s = spec(
        ObjectFamily::Cylinder,
        vec![0.03, 0.08],
        0.3,
        ContactSubset::T1,
    );
    s.max_probes = 2;
    let o = run(&s).unwrap();
    assert_eq!(o.probes, 2);
    assert!(o.timed_out && !o.converged);
}

/// An irregular triangle (angles ≈ 70°, 60°, 50°) has three two-finger face-pair attractors,
/// whose μ₀ differ. Runs every two-finger controller from many wrist yaws and clusters μ₀.
#[test]
fn irregular_triangular_prism_has_three_two_finger_attractors_with_distinct_mu0() {
    let corners = [0.042, 0.0, -0.018, 0.036, -0.024, -0.03];
    let mut params = corners.to_vec();
    params.push(0.08);
    let mut mus: Vec<f64> = Vec::new();
    for c in [ContactSubset::T1, ContactSubset::T2, ContactSubset::OneTwo] {
        for k in 0..12 {
            let mut s = spec(ObjectFamily::TriPrism, params.clone(), 0.0, c);
            s.wrist = WristPose {
                yaw: k as f64 * std::f64::consts::TAU / 12.0,
                dx: 0.0,
                dy: 0.0,
            };
            let o = run(&s).unwrap();
            if let (true, 2, Some(m)) = (o.converged, o.contacts.len(), o.mu0) {
                mus.push(m);
            }
        }
    }
    mus.sort_by(f64::total_cmp);
    let mut clusters: Vec<Vec<f64>> = Vec::new();
    for m in mus {
        match clusters.last_mut() {
            Some(cl) if m - cl[cl.len() - 1] < 0.05 => cl.push(m),
            _ => clusters.push(vec![m]),
        }
    }
    // Attractors reached at least twice.
    let centres: Vec<f64> = clusters
        .iter()
        .filter(|c| c.len() >= 2)
        .map(|c| c.iter().sum::<f64>() / c.len() as f64)
        .collect();
    assert!(centres.len() >= 3, "attractor μ₀ clusters: {clusters:?}");
}

#[test]
fn a_converged_low_friction_grasp_passes_the_shake_test_and_one_finger_fails() {
    let mut s = spec(
        ObjectFamily::Cylinder,
        vec![0.03, 0.08],
        0.3,
        ContactSubset::T12,
    );
    s.physical_test = true;
    let o = run(&s).unwrap();
    assert!(o.converged && o.mu0.is_some_and(|m| m < 0.2));
    let shake = o.shake.unwrap();
    assert!(shake.success, "{shake:?}");

    // The same grasp held by one finger only: the object drops.
    s.physical_test = false;
    let mut r = run_full(&s).unwrap();
    let contact = r.scene.sense_tip(0).unwrap();
    let one = crate::physical::lift_and_shake(&mut r.scene, &[contact], &r.object).unwrap();
    assert!(!one.success && one.max_slip_m > 0.02, "{one:?}");
}

#[test]
fn motor_targets_beyond_the_limits_are_clamped_and_the_hand_stays_finite() {
    // Regression: rapier 0.36 multibodies with limits and a position motor produced NaN when the
    // target left the limits. Drive every joint far past both limits and simulate.
    let r = run_full(&GraspSpec::seed000(
        3,
        ObjectFamily::Cylinder,
        ContactSubset::T1,
    ))
    .unwrap();
    let mut scene = r.scene;
    for sign in [1.0, -1.0] {
        let q = vec![sign * 10.0; scene.hand.ndofs];
        scene.set_motor_targets(&q).unwrap();
        for _ in 0..120 {
            scene.world.step();
        }
        let joints = scene.read_joints();
        assert!(joints.iter().all(|x| x.is_finite()), "{joints:?}");
        for f in &scene.hand.fingers {
            for (k, j) in f.joints.iter().enumerate() {
                let q = joints[f.offset + k];
                assert!(
                    q > j.lo - 0.1 && q < j.hi + 0.1,
                    "joint left its limits: {q}"
                );
            }
        }
        let tip: Vector3<f64> = scene.tip_world(0);
        assert!(tip.iter().all(|x| x.is_finite()));
    }
}

#[test]
fn invalid_specs_are_errors_not_panics() {
    let mut s = GraspSpec::seed000(1, ObjectFamily::Cylinder, ContactSubset::T1);
    s.controllers.clear();
    assert!(run(&s).is_err());
    let mut s = GraspSpec::seed000(1, ObjectFamily::Cylinder, ContactSubset::T1);
    s.convergence_delta = f64::NAN;
    assert!(run(&s).is_err());
    let mut s = GraspSpec::seed000(1, ObjectFamily::Cylinder, ContactSubset::T1);
    s.start_joints = Some(vec![0.0; 3]);
    assert!(run(&s).is_err());
    let mut s = GraspSpec::seed000(1, ObjectFamily::TriPrism, ContactSubset::T1);
    s.object.params = Some(vec![0.0, 0.0, 0.01, 0.0, 0.02, 0.0, 0.05]);
    assert!(run(&s).is_err());
}

#[test]
fn barrett_hand_grasps_a_cylinder() {
    let mut s = spec(
        ObjectFamily::Cylinder,
        vec![0.03, 0.08],
        0.3,
        ContactSubset::T12,
    );
    s.hand = prehend_protocol::grasp::HandKind::Barrett;
    let o = run(&s).unwrap();
    assert_eq!(o.contacts.len(), 3, "{o:?}");
    assert!(o.converged);
    assert!(o.mu0.is_some_and(|m| m < 0.2), "μ₀ {:?}", o.mu0);
}

#[test]
fn every_object_family_runs_a_grasp_trial() {
    for family in ObjectFamily::ALL {
        let mut s = GraspSpec::seed000(21, family, ContactSubset::T12);
        s.physical_test = true;
        let o = run(&s).unwrap_or_else(|e| panic!("{family:?}: {e}"));
        assert!(o.probes >= 1, "{family:?}");
        assert!(o.trace.iter().all(|p| p.epsilon.is_finite()), "{family:?}");
    }
}

#[test]
fn compliant_hand_taxels_answer_to_the_squeeze() {
    let mut s = spec(
        ObjectFamily::SmallCan,
        vec![0.03, 0.1],
        0.3,
        ContactSubset::T12,
    );
    s.hand = prehend_protocol::grasp::HandKind::Compliant3;
    let mut r = run_full(&s).unwrap();
    assert_eq!(r.outcome.contacts.len(), 3, "{:?}", r.outcome);
    // Probing runs no dynamics: no force, so the taxels read zero without noise.
    assert!(r.scene.taxels(0, 0.0, None).iter().all(|v| *v == 0.0));
    let contacts: Vec<_> = (0..3).filter_map(|f| r.scene.sense_tip(f)).collect();
    type Seen = (Vec<f64>, f64, Vector3<f64>, nalgebra::Isometry3<f64>);
    let mut seen: Option<Seen> = None;
    crate::physical::lift_and_shake_traced(&mut r.scene, &contacts, &r.object, &mut |sc, _| {
        if seen.is_none()
            && let Some(c) = sc.sense_tip(1)
        {
            let f = &sc.hand.fingers[1];
            let last = sc.link_bodies[f.offset + f.joints.len() - 1];
            let pose = crate::convert::pose_from_rapier(sc.world.bodies[last].position());
            seen = Some((sc.taxels(1, 0.0, None), c.force, c.normal, pose));
        }
    })
    .unwrap();
    let (taxels, force, normal, pose) = seen.expect("finger 1 touched during the squeeze");
    assert!(force > 0.5, "squeeze force {force}");
    // The strongest taxel is the one whose normal is closest to the contact direction.
    let d = pose.rotation.inverse() * normal;
    let f = &r.scene.hand.fingers[1];
    let best = (0..12)
        .max_by(|a, b| taxels[*a].total_cmp(&taxels[*b]))
        .unwrap();
    let closest = (0..12)
        .max_by(|a, b| d.dot(&f.taxels[*a]).total_cmp(&d.dot(&f.taxels[*b])))
        .unwrap();
    assert_eq!(best, closest);
    assert!(taxels[best] <= force + 1e-12 && taxels[best] > 0.0);
    // Noise is non-negative and seeded.
    use rand::SeedableRng;
    let a = r.scene.taxels(
        0,
        0.05,
        Some(&mut rand_chacha::ChaCha8Rng::seed_from_u64(1)),
    );
    let b = r.scene.taxels(
        0,
        0.05,
        Some(&mut rand_chacha::ChaCha8Rng::seed_from_u64(1)),
    );
    assert_eq!(a, b);
    assert!(a.iter().all(|v| *v >= 0.0));
}

#[test]
fn clutter_stands_around_the_object_and_hand_contacts_with_it_are_counted() {
    use rand::SeedableRng;
    let mut r = run_full(&GraspSpec::seed000(
        2,
        ObjectFamily::Cylinder,
        ContactSubset::T1,
    ))
    .unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    // Far clutter (beyond the open fingers' 16 cm): placed, untouched by the hand.
    let n = r.scene.add_clutter(&mut rng, 6, 0.2, 0.28, 0.03..0.08);
    assert_eq!(n, 6);
    assert_eq!(r.scene.clutter_contacts(), 0);
    let centre = r.scene.object_pose().translation.vector;
    for c in &r.scene.clutter {
        let p = crate::convert::from_rapier(r.scene.world.colliders[*c].position().translation);
        assert!((p - centre).xy().norm() >= 0.2 - 1e-6);
    }
    // A block right under the open finger 2's tip, reaching 3 mm above the tip's lowest
    // point: the hand touches it.
    let tip = r.scene.tip_world(2);
    let r_tip = r.scene.hand.desc.fingertip_radius;
    r.scene
        .insert_clutter_item(tip.x, tip.y, 0.0, 0.03, tip.z - r_tip + 0.003, false);
    assert_eq!(r.scene.add_clutter(&mut rng, 0, 0.2, 0.28, 0.03..0.08), 0);
    assert!(r.scene.clutter_contacts() > 0);
    // It all stands on the support under gravity.
    let body = r.scene.object_body;
    r.scene.world.bodies[body].set_body_type(rapier3d::prelude::RigidBodyType::Dynamic, true);
    for _ in 0..120 {
        r.scene.world.step();
    }
    for c in &r.scene.clutter {
        let z = r.scene.world.colliders[*c].position().translation.z;
        assert!(z.is_finite() && z > 0.0 && z < 0.1, "clutter at z = {z}");
    }
}

#[test]
fn virtual_finger_of_two_contacts_is_their_mean_contact() {
    let o = run(&spec(
        ObjectFamily::Cylinder,
        vec![0.03, 0.08],
        0.3,
        ContactSubset::T12,
    ))
    .unwrap();
    assert_eq!(o.contacts.len(), 3);
    let vf = crate::grasp::virtual_fingers(&o.contacts, &[&[0], &[1, 2]]);
    assert_eq!(vf.len(), 2);
    let c1 = o.contacts.iter().find(|c| c.finger == 1).unwrap();
    let c2 = o.contacts.iter().find(|c| c.finger == 2).unwrap();
    let mean = (Vector3::from(c1.position) + Vector3::from(c2.position)) / 2.0;
    assert!((vf[1].position - mean).norm() < 1e-12);
    let n = Vector3::from(c1.normal) + Vector3::from(c2.normal);
    assert!((vf[1].normal - n.normalize()).norm() < 1e-12);
    // Three contacts at ~120° on a cylinder: T opposes the virtual finger of 1 and 2.
    assert!(vf[0].normal.dot(&vf[1].normal) < -0.95, "{vf:?}");
}

#[test]
fn physical_test_reports_the_squeeze_forces() {
    let mut s = spec(
        ObjectFamily::Cylinder,
        vec![0.03, 0.08],
        0.3,
        ContactSubset::T12,
    );
    s.physical_test = true;
    let o = run(&s).unwrap();
    // Each finger presses with about the hand's 4 N grip force.
    for c in &o.contacts {
        assert!(c.normal_force > 1.0 && c.normal_force < 10.0, "{c:?}");
    }
    s.physical_test = false;
    assert!(
        run(&s)
            .unwrap()
            .contacts
            .iter()
            .all(|c| c.normal_force == 0.0)
    );
}

/// Regression: a grasp resumed from `start_joints` (a multi-segment haptic episode) used to trip
/// rapier's debug check "touching pair not linked in the persistent islands" when lifted,
/// because its contacts were created by collision-only updates.
#[test]
fn resumed_grasps_survive_the_physical_test() {
    for seed in 0..24 {
        let family = ObjectFamily::SEED000[seed as usize % 3];
        let c1 = ContactSubset::ALL[seed as usize % 4];
        let c2 = ContactSubset::ALL[(seed as usize / 4 + 1) % 4];
        let mut first = GraspSpec::seed000(seed, family, c1);
        first.max_probes = 1 + (seed as u32 % 3);
        let a = run(&first).unwrap();
        let mut second = GraspSpec::seed000(seed, family, c2);
        second.start_joints = Some(a.final_joints.clone());
        second.object.params = Some(a.object_params.clone());
        second.object.pose = Some(a.object_pose);
        second.physical_test = true;
        let b = run(&second).unwrap();
        assert!(b.shake.is_some());
    }
}
