//! Wrench gradients against finite differences, subject-to against its closed form, virtual
//! fingers against Eq. 4–5.

use nalgebra::{DVector, Vector3};
use prehend_learn::Contact;
use prehend_learn::control::{
    subject_to, subject_to_cascade, subject_to3, try_subject_to, try_virtual_finger, virtual_finger,
};
use prehend_learn::wrench::{
    epsilon, epsilon_gradient, epsilon_gradient_tangent, force_potential, force_potential_gradient,
    from_tangent, moment_potential, moment_potential_gradient, sphere_curvatures, stack,
    wrench_residual,
};

fn sphere_contact(center: &Vector3<f64>, radius: f64, dir: Vector3<f64>) -> Contact {
    let out = dir.normalize();
    Contact::new(center + out * radius, -out).unwrap()
}

#[test]
fn epsilon_is_sum_of_force_and_moment_potentials() {
    let cs = [
        Contact::new(Vector3::new(1.0, 0.2, 0.0), Vector3::new(-1.0, 0.1, 0.0)).unwrap(),
        Contact::new(Vector3::new(-0.9, 0.0, 0.3), Vector3::new(0.8, 0.0, -0.2)).unwrap(),
    ];
    let c = Vector3::new(0.05, -0.1, 0.0);
    let rho = wrench_residual(&cs, &c);
    // Hand computation of Eq. 1 for the first component.
    assert!((rho[0] - (cs[0].normal.x + cs[1].normal.x)).abs() < 1e-15);
    let e = epsilon(&cs, &c);
    assert!((e - force_potential(&cs) - moment_potential(&cs, &c)).abs() < 1e-12);
    assert!((e - rho.dot(&rho)).abs() < 1e-12);
}

/// Moving a contact over a sphere (re-deriving position and normal exactly) must change ε at the
/// rate the analytic sphere-model gradient predicts.
#[test]
fn gradients_match_finite_differences_on_a_sphere() {
    let obj = Vector3::new(0.1, -0.2, 0.05);
    let radius = 0.07;
    let dirs = [
        Vector3::new(1.0, 0.2, 0.1),
        Vector3::new(-0.7, 0.9, -0.2),
        Vector3::new(-0.2, -1.0, 0.5),
    ];
    let cs: Vec<Contact> = dirs
        .iter()
        .map(|d| sphere_contact(&obj, radius, *d))
        .collect();
    // Reference point off the sphere centre, so the moment residual is not identically zero.
    let center = obj + Vector3::new(0.01, 0.02, -0.015);
    let kappa = vec![1.0 / radius; 3];
    let grad_e = epsilon_gradient(&cs, &center, &kappa);
    let grad_f = force_potential_gradient(&cs, &kappa);
    let grad_m = moment_potential_gradient(&cs, &center, &kappa);
    let h = 1e-6;
    for i in 0..3 {
        let n = cs[i].normal;
        assert!(grad_e[i].dot(&n).abs() < 1e-12, "gradient must be tangent");
        let (t1, t2) = prehend_learn::contact::tangent_basis(&n);
        for t in [t1, t2] {
            let mv = |s: f64| {
                let mut moved = cs.clone();
                let p = cs[i].position + t * s;
                moved[i] = sphere_contact(&obj, radius, p - obj);
                moved
            };
            let fd = |f: &dyn Fn(&[Contact]) -> f64| (f(&mv(h)) - f(&mv(-h))) / (2.0 * h);
            let fe = fd(&|k| epsilon(k, &center));
            let ff = fd(&|k| force_potential(k));
            let fm = fd(&|k| moment_potential(k, &center));
            assert!(
                (fe - grad_e[i].dot(&t)).abs() < 1e-6,
                "ε {i}: {fe} vs {}",
                grad_e[i].dot(&t)
            );
            assert!((ff - grad_f[i].dot(&t)).abs() < 1e-6, "φf {i}");
            assert!((fm - grad_m[i].dot(&t)).abs() < 1e-6, "φm {i}");
        }
    }
    // Tangent-coordinate form is the same gradient.
    let gt = epsilon_gradient_tangent(&cs, &center, &kappa);
    let back = from_tangent(&cs, &gt);
    for i in 0..3 {
        assert!((back[i] - grad_e[i]).norm() < 1e-12);
    }
    assert_eq!(sphere_curvatures(&cs, &obj).len(), 3);
}

#[test]
fn planar_moment_gradient_matches_finite_differences() {
    // On a plane the normal is constant while the contact slides.
    let cs = vec![
        Contact::new(Vector3::new(0.0, 0.0, -1.0), Vector3::z()).unwrap(),
        Contact::new(Vector3::new(0.3, 0.1, 1.0), -Vector3::z()).unwrap(),
        Contact::new(Vector3::new(1.0, 0.4, 0.0), -Vector3::x()).unwrap(),
    ];
    let center = Vector3::zeros();
    let g = moment_potential_gradient(&cs, &center, &[]);
    let ge = epsilon_gradient(&cs, &center, &[]);
    let h = 1e-6;
    for i in 0..3 {
        assert!((g[i] - ge[i]).norm() < 1e-15, "no force part on planes");
        for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
            let t = axis - cs[i].normal * cs[i].normal.dot(&axis);
            let at = |s: f64| {
                let mut k = cs.clone();
                k[i].position += t * s;
                moment_potential(&k, &center)
            };
            let fd = (at(h) - at(-h)) / (2.0 * h);
            assert!((fd - g[i].dot(&t)).abs() < 1e-6);
        }
    }
    assert_eq!(stack(&g).len(), 9);
}

#[test]
fn gradient_descent_reduces_epsilon_on_a_sphere() {
    let obj = Vector3::zeros();
    let r = 0.05;
    let mut cs = vec![
        sphere_contact(&obj, r, Vector3::new(1.0, 0.3, 0.2)),
        sphere_contact(&obj, r, Vector3::new(-1.0, 0.6, -0.1)),
    ];
    let kappa = [1.0 / r, 1.0 / r];
    let mut e = epsilon(&cs, &obj);
    for _ in 0..200 {
        let g = epsilon_gradient(&cs, &obj, &kappa);
        for (c, gi) in cs.iter_mut().zip(&g) {
            *c = sphere_contact(&obj, r, c.position - gi * 1e-3 - obj);
        }
        let e2 = epsilon(&cs, &obj);
        assert!(e2 <= e + 1e-12);
        e = e2;
    }
    assert!(e < 1e-3, "converges toward antipodal: {e}");
}

#[test]
fn subject_to_lies_in_the_superior_null_space() {
    let g = DVector::from_vec(vec![1.0, -2.0, 0.5, 3.0]);
    let sup = &g * -0.1;
    let sub = DVector::from_vec(vec![0.3, 0.7, -1.1, 0.2]);
    let out = subject_to(&g, &sup, &sub);
    let projected = &out - &sup;
    assert!(projected.dot(&g).abs() < 1e-12);
    // Closed form: N v = v − g (gᵀv)/(gᵀg).
    let want = &sub - &g * (g.dot(&sub) / g.dot(&g));
    assert!((projected - want).norm() < 1e-12);
    // A subordinate already in the null space passes unchanged.
    let ortho = DVector::from_vec(vec![2.0, 1.0, 0.0, 0.0]);
    assert!((subject_to(&g, &sup, &ortho) - (&sup + &ortho)).norm() < 1e-12);
    // Converged superior (zero gradient): no projection.
    let z = DVector::zeros(4);
    assert!((subject_to(&z, &z, &sub) - &sub).norm() < 1e-15);
    // Mismatch: typed error, NaN from the infallible form.
    let short = DVector::from_vec(vec![1.0]);
    assert!(try_subject_to(&g, &sup, &short).is_err());
    assert!(subject_to(&g, &sup, &short).iter().all(|x| x.is_nan()));
}

#[test]
fn cascade_projects_onto_the_common_null_space() {
    let g1 = DVector::from_vec(vec![1.0, 0.0, 0.0, 1.0, 0.0]);
    let g2 = DVector::from_vec(vec![0.0, 1.0, 1.0, 0.0, 0.0]);
    let d1 = &g1 * -0.5;
    let d2 = &g2 * -0.2;
    let d3 = DVector::from_vec(vec![0.4, -0.3, 0.9, 0.1, 2.0]);
    let out = subject_to_cascade(
        &[g1.clone(), g2.clone()],
        &[d1.clone(), d2.clone(), d3.clone()],
    )
    .unwrap();
    // Level 3's contribution is orthogonal to both superiors; level 2's to level 1.
    let n1d2 = subject_to(&g1, &DVector::zeros(5), &d2);
    let third = &out - &d1 - &n1d2;
    assert!(third.dot(&g1).abs() < 1e-12 && third.dot(&g2).abs() < 1e-12);
    // Closed form for orthogonal g1 ⟂ g2: N12 = I − g1g1ᵀ/|g1|² − g2g2ᵀ/|g2|².
    let want = &d3 - &g1 * (g1.dot(&d3) / g1.dot(&g1)) - &g2 * (g2.dot(&d3) / g2.dot(&g2));
    assert!((third - want).norm() < 1e-12);
    // Two levels of the cascade equal subject_to.
    let two = subject_to_cascade(std::slice::from_ref(&g1), &[d1.clone(), d3.clone()]).unwrap();
    assert!((two - subject_to(&g1, &d1, &d3)).norm() < 1e-12);
    let three = subject_to3((&g1, &d1), (&g2, &d2), &d3).unwrap();
    assert!((three - &out).norm() < 1e-15);
    assert!(subject_to_cascade(&[], &[]).is_err());
}

#[test]
fn virtual_finger_is_mean_position_and_normalised_normal_sum() {
    let cs = [
        Contact::new(Vector3::new(0.0, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0)).unwrap(),
        Contact::new(Vector3::new(0.0, 2.0, 0.0), Vector3::new(0.0, 1.0, 0.0)).unwrap(),
    ];
    let vf = virtual_finger(&cs);
    assert!((vf.position - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-15);
    let s = std::f64::consts::FRAC_1_SQRT_2;
    assert!((vf.normal - Vector3::new(s, s, 0.0)).norm() < 1e-15);
    assert!(try_virtual_finger(&[]).is_err());
    assert!(virtual_finger(&[]).position.x.is_nan());
    let opposed = [cs[0], Contact::new(Vector3::x(), -Vector3::x()).unwrap()];
    assert!(try_virtual_finger(&opposed).is_err());
    assert!(virtual_finger(&opposed).normal.x.is_nan());
}
