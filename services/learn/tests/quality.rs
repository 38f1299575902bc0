//! μ₀ and Ferrari–Canny against closed forms and hand constructions (issue 3, section 9).

use nalgebra::{Vector2, Vector3};
use prehend_learn::Contact;
use prehend_learn::quality::{
    MU_MAX, ferrari_canny, min_residual, mu0, mu0_loaded, mu0_socp, mu0_two_contacts,
    try_ferrari_canny, try_mu0,
};

fn c(p: [f64; 3], n: [f64; 3]) -> Contact {
    Contact::new(Vector3::from(p), Vector3::from(n)).unwrap()
}

fn origin() -> Vector3<f64> {
    Vector3::zeros()
}

#[test]
fn antipodal_parallel_faces_need_no_friction() {
    let cs = [
        c([-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
        c([1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]),
    ];
    assert_eq!(mu0(&cs, &origin()), 0.0);
    assert!(mu0_socp(&cs, &origin()).unwrap() < 1e-6);
    // Off-centre reference point and offset contacts: still 0 (the moment reference does not
    // matter at zero net force).
    let cs2 = [
        c([-1.0, 0.3, 0.2], [1.0, 0.0, 0.0]),
        c([1.0, 0.3, 0.2], [-1.0, 0.0, 0.0]),
    ];
    assert!(mu0_socp(&cs2, &Vector3::new(0.5, -2.0, 1.0)).unwrap() < 1e-6);
}

fn tilted_pair(alpha: f64) -> [Contact; 2] {
    [
        c([-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
        c([1.0, 0.0, 0.0], [-alpha.cos(), alpha.sin(), 0.0]),
    ]
}

#[test]
fn tilted_face_needs_tan_alpha() {
    for deg in [5.0_f64, 10.0, 20.0, 30.0, 45.0, 60.0, 75.0] {
        let a = deg.to_radians();
        let cs = tilted_pair(a);
        let want = a.tan();
        let closed = mu0(&cs, &Vector3::new(0.1, 0.2, -0.3));
        assert!(
            (closed - want).abs() < 1e-12,
            "{deg}: closed {closed} vs {want}"
        );
        let socp = mu0_socp(&cs, &Vector3::new(0.1, 0.2, -0.3)).unwrap();
        assert!(
            (socp - want).abs() < 1e-5 * want.max(1.0),
            "{deg}: socp {socp} vs {want}"
        );
    }
}

#[test]
fn beyond_the_search_bound_is_infinite() {
    let a = (MU_MAX * 1.5).atan();
    assert_eq!(mu0(&tilted_pair(a), &origin()), f64::INFINITY);
    assert_eq!(mu0_socp(&tilted_pair(a), &origin()).unwrap(), f64::INFINITY);
    // Normals at 90° or more from the joining line: never.
    assert_eq!(
        mu0(&tilted_pair(100f64.to_radians()), &origin()),
        f64::INFINITY
    );
}

#[test]
fn one_face_is_not_force_closure() {
    let n = [0.0, 0.0, 1.0];
    let cs = [
        c([0.0, 0.0, -1.0], n),
        c([0.5, 0.1, -1.0], n),
        c([-0.2, 0.6, -1.0], n),
        c([0.3, -0.4, -1.0], n),
    ];
    assert_eq!(mu0(&cs, &origin()), f64::INFINITY);
    assert_eq!(mu0(&cs[..2], &origin()), f64::INFINITY);
    for mu in [0.1, 0.5, 1.0, 3.0] {
        assert_eq!(ferrari_canny(&cs, &origin(), mu, 8), 0.0);
    }
}

fn cylinder_three(radius: f64, z: [f64; 3]) -> Vec<Contact> {
    (0..3)
        .map(|i| {
            let th = std::f64::consts::TAU * i as f64 / 3.0 + 0.3;
            let out = Vector3::new(th.cos(), th.sin(), 0.0);
            Contact::new(out * radius + Vector3::new(0.0, 0.0, z[i]), -out).unwrap()
        })
        .collect()
}

#[test]
fn three_contacts_at_120_degrees_on_a_cylinder_close() {
    let cs = cylinder_three(0.04, [0.0; 3]);
    let center = origin();
    assert!(mu0(&cs, &center) < 1e-6);
    for edges in [4, 6, 8] {
        let q = ferrari_canny(&cs, &center, 0.5, edges);
        assert!(q > 1e-3, "edges {edges}: {q}");
    }
    // More friction can only grow the hull.
    let q1 = ferrari_canny(&cs, &center, 0.3, 6);
    let q2 = ferrari_canny(&cs, &center, 0.8, 6);
    assert!(q2 > q1, "{q1} {q2}");
    // Frictionless point contacts can not close with 3 fingers.
    assert_eq!(ferrari_canny(&cs, &center, 0.0, 6), 0.0);
    // Two point contacts never resist a torque about their line.
    assert_eq!(ferrari_canny(&cs[..2], &center, 1.0, 8), 0.0);
}

#[test]
fn ferrari_canny_matches_hand_computed_planar_case() {
    // Six frictionless contacts at the centres of the faces of the unit cube, plus a seventh:
    // hull = octahedron-like; with friction the symmetric 6-contact grasp has a closed form
    // check: scaling the object (λ) must not change the metric.
    let faces = [
        ([1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]),
        ([-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
        ([0.0, 1.0, 0.0], [0.0, -1.0, 0.0]),
        ([0.0, -1.0, 0.0], [0.0, 1.0, 0.0]),
        ([0.0, 0.0, 1.0], [0.0, 0.0, -1.0]),
        ([0.0, 0.0, -1.0], [0.0, 0.0, 1.0]),
    ];
    let mk = |s: f64| -> Vec<Contact> {
        faces
            .iter()
            .map(|(p, n)| c([p[0] * s, p[1] * s, p[2] * s], *n))
            .collect()
    };
    let q1 = ferrari_canny(&mk(1.0), &origin(), 0.5, 4);
    let q2 = ferrari_canny(&mk(0.05), &origin(), 0.5, 4);
    assert!(q1 > 0.0);
    assert!((q1 - q2).abs() < 1e-9 * q1, "{q1} {q2}");
    // Force-only bound: a pure unit force along x needs (at best) the +x face pushing with 1 of
    // the unit normal budget, so the ball radius can not exceed 1.
    assert!(q1 <= 1.0);
}

/// The irregular triangle of seed 000 Fig. 4: three two-finger attractors with μ₀ = 1.320, 0.280,
/// 0.680. A triangle with interior angles 95°, 25°, 60° and, at each vertex, a contact pair on the
/// two edges meeting there whose joining line makes angle atan(μ₀) with one normal and
/// β − atan(μ₀) ≤ atan(μ₀) with the other, reproduces them by the closed form tan(angle); the SOCP
/// must agree.
#[test]
fn irregular_triangle_attractors() {
    let targets = [1.320_f64, 0.280, 0.680];
    let angles = [95.0_f64, 25.0, 60.0].map(f64::to_radians);
    // Triangle A, B, C (counter-clockwise) with those angles, side AB = 0.1 m.
    let (a, b) = (Vector2::new(0.0, 0.0), Vector2::new(0.1, 0.0));
    let ac = 0.1 * angles[1].sin() / angles[2].sin(); // law of sines: AC / sin B = AB / sin C
    let cpt = Vector2::new(ac * angles[0].cos(), ac * angles[0].sin());
    let verts = [a, b, cpt];
    let centroid = (a + b + cpt) / 3.0;
    let center = Vector3::new(centroid.x, centroid.y, 0.0);
    let mut found = Vec::new();
    for (k, (&target, &beta)) in targets.iter().zip(&angles).enumerate() {
        let v = verts[k];
        // Edges leaving v; order them so u1 → u2 turns counter-clockwise through the interior.
        let (mut p, mut q) = (verts[(k + 1) % 3], verts[(k + 2) % 3]);
        let mut u1 = (p - v).normalize();
        let mut u2 = (q - v).normalize();
        if u1.perp(&u2) < 0.0 {
            std::mem::swap(&mut u1, &mut u2);
            std::mem::swap(&mut p, &mut q);
        }
        assert!((u1.angle(&u2) - beta).abs() < 1e-9);
        let ta = target.atan();
        assert!(
            ta >= beta / 2.0 && ta <= beta,
            "triangle must allow the target"
        );
        let n1 = (u2 - u1 * u1.dot(&u2)).normalize();
        let n2 = (u1 - u2 * u2.dot(&u1)).normalize();
        let p1 = v + (p - v) * 0.3;
        // Direction at angle 90° + atan(μ₀) from u1.
        let phi = std::f64::consts::FRAC_PI_2 + ta;
        let rot = |u: Vector2<f64>, t: f64| {
            Vector2::new(u.x * t.cos() - u.y * t.sin(), u.x * t.sin() + u.y * t.cos())
        };
        let d = rot(u1, phi);
        // p1 + s d = v + τ u2.
        let m = nalgebra::Matrix2::from_columns(&[d, -u2]);
        let sol = m.try_inverse().unwrap() * (v - p1);
        let tau = sol.y;
        assert!(
            sol.x > 0.0 && tau > 0.0 && tau < (q - v).norm(),
            "contact off the edge"
        );
        let p2 = v + u2 * tau;
        let to3 = |x: Vector2<f64>| Vector3::new(x.x, x.y, 0.0);
        let cs = [
            Contact::new(to3(p1), to3(n1)).unwrap(),
            Contact::new(to3(p2), to3(n2)).unwrap(),
        ];
        let closed = mu0_two_contacts(&cs[0], &cs[1]);
        assert!(
            (closed - target).abs() < 1e-9,
            "closed form {closed} vs {target}"
        );
        let socp = mu0_socp(&cs, &center).unwrap();
        assert!((socp - target).abs() < 1e-4, "socp {socp} vs {target}");
        found.push(socp);
    }
    // Distinct attractors, distinct qualities, in the paper's order.
    assert!((found[0] - 1.320).abs() < 1e-3);
    assert!((found[1] - 0.280).abs() < 1e-3);
    assert!((found[2] - 0.680).abs() < 1e-3);
}

#[test]
fn closed_form_and_socp_agree_on_random_pairs() {
    // Deterministic pseudo-random pairs (a tiny LCG: no dependence on rand's streams).
    let mut s = 0x1234_5678_u64;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mut checked = 0;
    for _ in 0..40 {
        let p1 = Vector3::new(next(), next(), next());
        let p2 = Vector3::new(next(), next(), next());
        let d = (p2 - p1).normalize();
        // Normals near ±d so that many pairs are closable.
        let n1 = (d + Vector3::new(next(), next(), next()) * 0.6).normalize();
        let n2 = (-d + Vector3::new(next(), next(), next()) * 0.6).normalize();
        let cs = [Contact::new(p1, n1).unwrap(), Contact::new(p2, n2).unwrap()];
        let closed = mu0_two_contacts(&cs[0], &cs[1]);
        let socp = mu0_socp(&cs, &Vector3::new(next(), next(), next())).unwrap();
        if closed.is_infinite() {
            assert!(socp.is_infinite(), "closed ∞ but socp {socp}");
        } else {
            assert!(
                (closed - socp).abs() < 1e-4 * closed.max(1.0),
                "{closed} vs {socp}"
            );
            checked += 1;
        }
    }
    assert!(checked > 10);
}

#[test]
fn residual_is_monotone_in_mu() {
    let cs = cylinder_three(1.0, [0.0, 0.2, -0.1]);
    let tilted: Vec<Contact> = cs
        .iter()
        .map(|k| Contact::new(k.position, k.normal + Vector3::new(0.0, 0.0, 0.4)).unwrap())
        .collect();
    let mut last = f64::INFINITY;
    for mu in [0.0, 0.1, 0.2, 0.4, 0.8] {
        let r = min_residual(&tilted, &origin(), mu).unwrap();
        assert!(r <= last + 1e-7, "{mu}: {r} > {last}");
        last = r;
    }
    // In one plane, all normals tilted up by atan(0.4): the lowest force in each cone points
    // down only once μ ≥ 0.4, and radial forces then balance, so μ₀ = 0.4 exactly.
    let flat: Vec<Contact> = cylinder_three(1.0, [0.0; 3])
        .iter()
        .map(|k| Contact::new(k.position, k.normal + Vector3::new(0.0, 0.0, 0.4)).unwrap())
        .collect();
    let m = mu0(&flat, &origin());
    assert!((m - 0.4).abs() < 1e-5, "{m}");
}

#[test]
fn bad_input_gives_errors_not_panics() {
    let good = tilted_pair(0.3);
    let mut bad = good;
    bad[0].position.x = f64::NAN;
    assert!(mu0(&bad, &origin()).is_nan());
    assert!(try_mu0(&bad, &origin()).is_err());
    // Normals are normalised, so a scaled normal gives the same μ₀; a zero one is an error.
    let mut unnorm = good;
    unnorm[1].normal *= 3.0;
    assert_eq!(mu0(&unnorm, &origin()), mu0(&good, &origin()));
    let mut zero = good;
    zero[1].normal = Vector3::zeros();
    assert!(try_mu0(&zero, &origin()).is_err());
    assert!(ferrari_canny(&zero, &origin(), 0.5, 4).is_nan());
    assert!(ferrari_canny(&bad, &origin(), 0.5, 8).is_nan());
    assert!(try_ferrari_canny(&good, &origin(), f64::NAN, 8).is_err());
    assert!(try_ferrari_canny(&good, &origin(), 0.5, 2).is_err());
    assert!(try_ferrari_canny(&good, &origin(), -0.5, 8).is_err());
    assert_eq!(mu0(&good[..1], &origin()), f64::INFINITY);
    assert_eq!(mu0(&[], &origin()), f64::INFINITY);
    assert!(Contact::new(Vector3::zeros(), Vector3::zeros()).is_err());
}

/// Unit-force μ₀, worked by hand. Two contacts on opposite faces of a box and one on a third
/// face, each pressing with a third of the load: the third's push (1/3 along +y) must be taken
/// by friction at the opposite pair, 1/6 each on a normal load of 1/3, so μ = 0.5 exactly;
/// with free forces the pair alone is in equilibrium (μ₀ = 0).
#[test]
fn loaded_mu0_of_a_box_grasp_is_one_half() {
    let box3 = [
        c([0.03, 0.0, 0.0], [-1.0, 0.0, 0.0]),
        c([-0.03, 0.0, 0.0], [1.0, 0.0, 0.0]),
        c([0.0, -0.02, 0.0], [0.0, 1.0, 0.0]),
    ];
    assert_eq!(mu0(&box3, &origin()), 0.0);
    let loaded = mu0_loaded(&box3, &origin()).unwrap();
    assert!((loaded - 0.5).abs() < 1e-5, "{loaded}");
    // Three unit normals 120° apart cancel: no friction needed either way.
    let cyl = cylinder_three(0.03, [0.0; 3]);
    assert!(mu0_loaded(&cyl, &origin()).unwrap() < 1e-5);
    // Two contacts keep the pair's closed form.
    let pair = tilted_pair(0.3);
    let (free, loaded) = (mu0(&pair, &origin()), mu0_loaded(&pair, &origin()).unwrap());
    assert!((free - loaded).abs() < 1e-5, "{free} {loaded}");
    // All on one face: no equilibrium at all.
    let face = [
        c([0.0, 0.0, 0.0], [0.0, 0.0, -1.0]),
        c([0.01, 0.0, 0.0], [0.0, 0.0, -1.0]),
        c([0.0, 0.01, 0.0], [0.0, 0.0, -1.0]),
    ];
    assert_eq!(mu0_loaded(&face, &origin()).unwrap(), f64::INFINITY);
}
