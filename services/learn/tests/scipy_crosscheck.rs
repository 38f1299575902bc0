//! μ₀ and Ferrari–Canny against scipy (HiGHS LP on 64-edge cones; Qhull facets), run as
//! `python3 tests/reference/quality_ref.py`. Needs `pip install numpy scipy`; the test FAILS
//! (does not skip) when they are missing.

mod common;

use nalgebra::Vector3;
use prehend_learn::Contact;
use prehend_learn::contact::tangent_basis;
use prehend_learn::quality::{ferrari_canny, mu0_socp, try_mu0};

fn lcg(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

struct Case {
    contacts: Vec<Contact>,
    center: Vector3<f64>,
    mu: f64,
    edges: usize,
}

fn cases() -> Vec<Case> {
    let mut out = Vec::new();
    let mut r = lcg(99);
    // Contacts on a sphere with perturbed normals: 3 and 4 fingers.
    for k in [3usize, 3, 3, 4, 4] {
        let radius = 0.03 + 0.05 * r().abs();
        let contacts = (0..k)
            .map(|_| {
                let out = Vector3::new(r(), r(), r()).normalize();
                let n = (-out + Vector3::new(r(), r(), r()) * 0.35).normalize();
                Contact::new(out * radius, n).unwrap()
            })
            .collect();
        out.push(Case {
            contacts,
            center: Vector3::new(r(), r(), r()) * 0.01,
            mu: 0.6,
            edges: if k == 3 { 6 } else { 4 },
        });
    }
    // Three contacts at 120° on a cylinder, normals tilted up by atan(0.25).
    let contacts = (0..3)
        .map(|i| {
            let th = std::f64::consts::TAU * i as f64 / 3.0;
            let o = Vector3::new(th.cos(), th.sin(), 0.0);
            Contact::new(o * 0.05, -o + Vector3::new(0.0, 0.0, 0.25)).unwrap()
        })
        .collect();
    out.push(Case {
        contacts,
        center: Vector3::zeros(),
        mu: 0.5,
        edges: 6,
    });
    // Four contacts on a box, two per opposite face.
    out.push(Case {
        contacts: vec![
            Contact::new(Vector3::new(0.05, 0.01, 0.02), Vector3::new(-1.0, 0.1, 0.0)).unwrap(),
            Contact::new(
                Vector3::new(0.05, -0.02, -0.02),
                Vector3::new(-1.0, 0.0, 0.2),
            )
            .unwrap(),
            Contact::new(
                Vector3::new(-0.05, 0.0, 0.01),
                Vector3::new(1.0, -0.15, 0.0),
            )
            .unwrap(),
            Contact::new(
                Vector3::new(-0.05, 0.02, -0.03),
                Vector3::new(1.0, 0.0, 0.05),
            )
            .unwrap(),
        ],
        center: Vector3::zeros(),
        mu: 0.4,
        edges: 5,
    });
    out
}

#[test]
fn mu0_and_ferrari_canny_agree_with_scipy() {
    let cases = cases();
    let mut input = String::new();
    for c in &cases {
        input += &format!(
            "{} {} {} {} {}",
            c.mu, c.edges, c.center.x, c.center.y, c.center.z
        );
        for k in &c.contacts {
            let (t1, t2) = tangent_basis(&k.normal);
            for v in [k.position, k.normal, t1, t2] {
                input += &format!(" {:.17e} {:.17e} {:.17e}", v.x, v.y, v.z);
            }
        }
        input.push('\n');
    }
    let out = common::run_reference("quality_ref.py", input.as_bytes(), "numpy scipy");
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), cases.len());
    let shrink = (std::f64::consts::PI / 64.0).cos();
    let mut closures = 0;
    for (c, line) in cases.iter().zip(lines) {
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect();
        let (ref_mu, ref_fc) = (v[0], v[1]);
        let mu = mu0_socp(&c.contacts, &c.center).unwrap();
        // The production path (pair-bracketed bisection) agrees with the plain one.
        let fast = try_mu0(&c.contacts, &c.center).unwrap();
        assert!(
            (fast - mu).abs() < 2e-6 || (fast.is_infinite() && mu.is_infinite()),
            "bracketed {fast} vs plain {mu}"
        );
        if ref_mu.is_infinite() {
            // The 64-gon is an inner approximation: it may miss a closure right at the bound.
            assert!(mu.is_infinite() || mu > 10.0 * shrink, "ours {mu}, scipy ∞");
        } else {
            // mu0 ≤ mu0_lin ≤ mu0 / cos(π/64).
            assert!(mu <= ref_mu + 1e-5, "ours {mu} > scipy {ref_mu}");
            assert!(ref_mu * shrink <= mu + 1e-5, "ours {mu} ≪ scipy {ref_mu}");
        }
        let fc = ferrari_canny(&c.contacts, &c.center, c.mu, c.edges);
        assert!(
            (fc - ref_fc).abs() < 1e-7 * (1.0 + ref_fc),
            "ferrari_canny ours {fc} vs qhull {ref_fc}"
        );
        if fc > 0.0 {
            closures += 1;
        }
    }
    assert!(closures >= 2, "the cases must include real closures");
}
