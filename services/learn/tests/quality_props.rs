//! μ₀ is a property of the grasp, not of the frame: invariant under rotation, translation,
//! scaling and the choice of torque reference point; and the solver never fails on valid input,
//! including degenerate grasps.

use nalgebra::{Rotation3, Vector3};
use prehend_learn::Contact;
use prehend_learn::quality::{try_ferrari_canny, try_mu0};
use proptest::prelude::*;

fn arb_unit() -> impl Strategy<Value = Vector3<f64>> {
    (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)
        .prop_filter("non-zero", |(x, y, z)| x * x + y * y + z * z > 1e-3)
        .prop_map(|(x, y, z)| Vector3::new(x, y, z).normalize())
}

/// 3–5 contacts on a sphere of radius 1 with inward normals perturbed by up to `tilt`.
fn arb_grasp() -> impl Strategy<Value = Vec<Contact>> {
    proptest::collection::vec((arb_unit(), arb_unit(), 0.0f64..0.8), 3..6).prop_map(|v| {
        v.into_iter()
            .map(|(out, perturb, tilt)| {
                Contact::new(out, (-out + perturb * tilt).normalize()).unwrap()
            })
            .collect()
    })
}

fn close(a: f64, b: f64) -> bool {
    if a.is_infinite() || b.is_infinite() {
        // Right at the search bound the two may fall on either side.
        return a.is_infinite() && b.is_infinite() || a.min(b) > 9.9;
    }
    (a - b).abs() < 2e-4 * a.max(1.0)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, .. ProptestConfig::default() })]

    #[test]
    fn mu0_is_frame_and_reference_invariant(
        grasp in arb_grasp(),
        axis in arb_unit(),
        angle in -3.0f64..3.0,
        shift in (-5.0f64..5.0, -5.0f64..5.0, -5.0f64..5.0),
        scale in 0.01f64..10.0,
        reference in (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0),
    ) {
        let center = Vector3::zeros();
        let base = try_mu0(&grasp, &center).unwrap();
        let rot = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle);
        let t = Vector3::new(shift.0, shift.1, shift.2);
        let moved: Vec<Contact> = grasp
            .iter()
            .map(|c| Contact::new(rot * c.position * scale + t, rot * c.normal).unwrap())
            .collect();
        let m2 = try_mu0(&moved, &t).unwrap();
        prop_assert!(close(base, m2), "rigid+scale: {base} vs {m2}");
        let r = Vector3::new(reference.0, reference.1, reference.2);
        let m3 = try_mu0(&grasp, &r).unwrap();
        prop_assert!(close(base, m3), "reference point: {base} vs {m3}");
        // Ferrari–Canny: translation and scaling (rotation would turn the linearised cones).
        let shifted: Vec<Contact> = grasp
            .iter()
            .map(|c| Contact::new(c.position * scale + t, c.normal).unwrap())
            .collect();
        let f1 = try_ferrari_canny(&grasp, &center, 0.5, 4).unwrap();
        let f2 = try_ferrari_canny(&shifted, &t, 0.5, 4).unwrap();
        prop_assert!((f1 - f2).abs() < 1e-7 * (1.0 + f1), "{f1} vs {f2}");
        // Closure needs friction ≥ μ₀ at least: with μ below μ₀ no equilibrium, so no closure.
        if base > 0.05 && base.is_finite() {
            let below = try_ferrari_canny(&grasp, &center, base * 0.9, 6).unwrap();
            prop_assert_eq!(below, 0.0);
        }
    }
}

#[test]
fn degenerate_grasps_do_not_trip_the_solver() {
    let x = Vector3::x();
    let c = |p: Vector3<f64>, n: Vector3<f64>| Contact::new(p, n).unwrap();
    let cases: Vec<Vec<Contact>> = vec![
        // Duplicated contacts.
        vec![c(x, -x), c(x, -x), c(-x, x)],
        // Coincident points, opposed normals.
        vec![c(x, -x), c(x, x), c(x, Vector3::y())],
        // All normals equal.
        vec![c(x, -x), c(Vector3::y(), -x), c(Vector3::z(), -x)],
        // Exactly antipodal plus a third.
        vec![c(x, -x), c(-x, x), c(Vector3::y(), -Vector3::y())],
        // All contacts at the centre.
        vec![
            c(Vector3::zeros(), x),
            c(Vector3::zeros(), -x),
            c(Vector3::zeros(), Vector3::y()),
        ],
        // Tiny object.
        vec![
            c(x * 1e-6, -x),
            c(-x * 1e-6, x),
            c(Vector3::y() * 1e-6, -Vector3::y()),
        ],
    ];
    for (i, g) in cases.iter().enumerate() {
        let m = try_mu0(g, &Vector3::zeros());
        assert!(m.is_ok(), "case {i}: {m:?}");
        let f = try_ferrari_canny(g, &Vector3::zeros(), 0.5, 6);
        assert!(f.is_ok(), "case {i}: {f:?}");
    }
    assert_eq!(try_mu0(&cases[0], &Vector3::zeros()).unwrap(), 0.0);
    assert_eq!(
        try_mu0(&cases[2], &Vector3::zeros()).unwrap(),
        f64::INFINITY
    );
}
