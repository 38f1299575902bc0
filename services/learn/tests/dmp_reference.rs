//! The DMP of `prehend_learn::dmp` against things it did not write, run as
//! `python3 tests/reference/dmp_ref.py` (needs numpy and `pip install movement-primitives`;
//! the tests FAIL, never skip, when they are missing):
//!
//! * the forcing term's targets against numpy's `gradient` on the same demonstration, and the
//!   locally weighted regression against a weighted least-squares solve per basis function
//!   (`numpy.linalg.lstsq`), to 1e-9 relative;
//! * a rollout against the `movement_primitives` package's `DMP` imitating the same
//!   demonstration and run open loop with its RK4 step, on its own basis and weights.
//!
//! Where the two formulations agree, and where not: the package's transformation system is
//! ÿ = (α (β (g − y) − τ ẏ) + f(z)) / τ², which is seed 002's Eq. 1 with a = 1; its phase is
//! exp(−α_z t / τ) as ours; its forcing term is z Σ ψ w / Σ ψ as ours. It fits the weights by
//! one global least-squares solve (ours: per-basis LWR, as the paper), so the rollout test runs
//! ours on the package's weights (divided by the demonstration's amplitude, which ours
//! multiplies back). Its RK4 step evaluates the forcing term at the phase of the step's end
//! for the step's first stage (`T = [t, t + dt/2, t + dt]`, t the step's end), so the two
//! trajectories differ by O(dt): the test checks that the difference is small and halves with
//! the step.

mod common;

use common::{floats, rows};

use prehend_learn::dmp::{Basis, Dmp, DmpParams, RunSpec, lwr, targets};
use serde_json::{Value, json};

/// A minimum-jerk reach with a sideways bump, sampled at 200 Hz over 1.2 s.
fn demonstration() -> (Vec<f64>, Vec<Vec<f64>>) {
    let t: Vec<f64> = (0..=240).map(|k| k as f64 / 200.0).collect();
    let y = t
        .iter()
        .map(|&ti| {
            let s = ti / 1.2;
            let mj = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
            vec![
                0.1 + 0.4 * mj,
                0.1 * (std::f64::consts::PI * s).sin().powi(2),
                0.3 - 0.2 * mj,
            ]
        })
        .collect();
    (t, y)
}

fn reference(request: &Value) -> Value {
    let out = common::run_reference(
        "dmp_ref.py",
        request.to_string().as_bytes(),
        "numpy movement-primitives",
    );
    serde_json::from_slice(&out).unwrap()
}

fn close(ours: &[f64], theirs: &[f64], what: &str) {
    assert_eq!(ours.len(), theirs.len(), "{what}: lengths");
    let scale = theirs.iter().fold(0f64, |m, v| m.max(v.abs())).max(1e-300);
    for (k, (a, b)) in ours.iter().zip(theirs).enumerate() {
        assert!(
            (a - b).abs() <= 1e-9 * scale,
            "{what}[{k}]: ours {a}, reference {b} (scale {scale})"
        );
    }
}

#[test]
fn targets_and_lwr_weights_match_numpy() {
    let (t, y) = demonstration();
    let params = DmpParams::default();
    let ours = targets(&params, &t, &y).unwrap();
    let basis = Basis::spaced_in_time(params.n_basis, params.alpha_x, params.overlap);
    let theirs = reference(&json!({
        "mode": "lwr",
        "t": t,
        "y": y,
        "alpha_z": params.alpha_z,
        "beta_z": params.beta_z,
        "alpha_x": params.alpha_x,
        "centers": basis.centers,
        "widths": basis.widths,
    }));
    close(&ours.x, &floats(&theirs["x"]), "phase");
    let (f, w) = (rows(&theirs["f"]), rows(&theirs["weights"]));
    for d in 0..3 {
        close(&ours.f[d], &f[d], &format!("targets of dof {d}"));
        close(
            &lwr(&basis, &ours.x, &ours.f[d]),
            &w[d],
            &format!("weights of dof {d}"),
        );
    }
    // And the fit itself uses exactly these weights.
    let dmp = Dmp::fit(params, &t, &y).unwrap();
    for (d, (ours, theirs)) in dmp.weights.iter().zip(&w).enumerate() {
        close(ours, theirs, &format!("fitted weights of dof {d}"));
    }
}

/// The largest distance between our rollout and the package's, at step `dt`.
fn rollout_gap(dt: f64) -> f64 {
    let (t, y) = demonstration();
    let n = 20;
    let theirs = reference(&json!({
        "mode": "rollout", "t": t, "y": y, "dt": dt, "n_weights": n,
    }));
    let (start, goal) = (y[0].clone(), y[y.len() - 1].clone());
    let amplitude = start
        .iter()
        .zip(&goal)
        .map(|(s, g)| (g - s).powi(2))
        .sum::<f64>()
        .sqrt();
    let alpha_x = theirs["alpha_x"].as_f64().unwrap();
    let tau = t[t.len() - 1] - t[0];
    // Their phase is ours.
    let their_t = floats(&theirs["t"]);
    let expected: Vec<f64> = their_t
        .iter()
        .map(|ti| prehend_learn::dmp::phase(alpha_x, *ti, tau))
        .collect();
    close(&expected, &floats(&theirs["phase"]), "phase");
    let dmp = Dmp {
        params: DmpParams {
            alpha_z: floats(&theirs["alpha_y"])[0],
            beta_z: floats(&theirs["beta_y"])[0],
            alpha_x,
            n_basis: n,
            overlap: 0.8,
        },
        basis: Basis {
            centers: floats(&theirs["centers"]),
            widths: floats(&theirs["widths"]),
        },
        tau,
        demo_start: start.clone(),
        demo_goal: goal.clone(),
        weights: rows(&theirs["weights"])
            .into_iter()
            .map(|w| w.into_iter().map(|v| v / amplitude).collect())
            .collect(),
    };
    let ours = dmp
        .rollout_free(&RunSpec {
            start: &start,
            goal: &goal,
            eta: 1.0,
            dt,
            duration: tau,
        })
        .unwrap();
    let their_y = rows(&theirs["y"]);
    assert_eq!(ours.y.len(), their_y.len(), "samples");
    let mut gap: f64 = 0.0;
    for (a, b) in ours.y.iter().zip(&their_y) {
        let d = (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt();
        gap = gap.max(d);
    }
    gap
}

#[test]
fn a_rollout_matches_movement_primitives_on_its_basis_and_weights() {
    let coarse = rollout_gap(0.002);
    let fine = rollout_gap(0.001);
    // 0.45 m of motion: under a millimetre at 1 ms (0.70 mm measured), and halving with the
    // step (1.40 mm at 2 ms), as their stage-timing offset predicts: first-order convergence
    // of the two onto one trajectory.
    assert!(fine < 1e-3, "gap {fine} m at dt = 1 ms");
    let ratio = fine / coarse;
    assert!(
        (0.45..0.55).contains(&ratio),
        "the gap does not halve with the step: {coarse} m at 2 ms, {fine} m at 1 ms"
    );
}
