//! Dynamic movement primitives, as seed 002 uses them (`methods/002-dmp-ecvd-reactive-grasping.md`,
//! "DMP" and "Generalisation"): one phase shared by every degree of freedom, a transformation
//! system per degree of freedom, a forcing term learned from one demonstration by locally
//! weighted regression, and an amplitude that lets one demonstration serve new goals.
//!
//! Transformation system (seed 002, Eq. 1, with the fields' term added by the caller):
//!
//! ```text
//! ÿ = α_z (β_z τ⁻² (g − y) − τ⁻¹ ẏ) + a τ⁻² f(x) − τ⁻² u
//! τ ẋ = −α_x x,  x(0) = 1                     (so x(t) = exp(−α_x t / τ))
//! f(x) = Σ_i ψ_i(x) w_i x / Σ_j ψ_j(x),  ψ_i(x) = exp(−h_i (x − c_i)²)
//! ```
//!
//! Parameters the paper leaves open, and the values chosen (see `docs/reactive.md`): α_z = 25,
//! β_z = α_z / 4 (critically damped; the methods' default), α_x = ln 100 (the phase is 0.01 at
//! t = τ), 30 basis functions whose centres are spaced evenly in *time* (the scheme of the
//! `movement_primitives` package) and whose widths make each Gaussian 0.1 at its neighbours'
//! centres. That package makes them 0.8, which suits its global least-squares fit; locally
//! weighted regression needs local basis functions: on the test demonstration (0.45 m) the
//! worst deviation of the reproduction is 23 mm with 20 at 0.8, 2.9 mm with 20 at 0.1 and
//! 1.4 mm with 30 at 0.1 (2026-12-18, by a throw-away scan of `Dmp::fit` and `rollout_free`
//! over those settings, not kept; `dmp::tests` asserts < 2 mm for the defaults).
//!
//! The demonstration's velocity and acceleration are taken by central differences (one-sided
//! at the ends, like `numpy.gradient`); its final velocity and acceleration are set to zero,
//! since a DMP comes to rest at its goal.

use serde::{Deserialize, Serialize};

use crate::error::LearnError;

/// The constants of the canonical and transformation systems.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DmpParams {
    pub alpha_z: f64,
    pub beta_z: f64,
    /// Decay of the phase: x(τ) = exp(−α_x).
    pub alpha_x: f64,
    pub n_basis: usize,
    /// Value of each basis function at its neighbours' centres.
    pub overlap: f64,
}

impl Default for DmpParams {
    fn default() -> Self {
        Self {
            alpha_z: 25.0,
            beta_z: 25.0 / 4.0,
            alpha_x: 100f64.ln(),
            n_basis: 30,
            overlap: 0.1,
        }
    }
}

impl DmpParams {
    fn check(&self) -> Result<(), LearnError> {
        let positive = |v: f64, name| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(LearnError::InvalidParameter {
                    name,
                    reason: "must be finite and > 0",
                })
            }
        };
        positive(self.alpha_z, "alpha_z")?;
        positive(self.beta_z, "beta_z")?;
        positive(self.alpha_x, "alpha_x")?;
        if self.n_basis < 2 {
            return Err(LearnError::InvalidParameter {
                name: "n_basis",
                reason: "at least 2 basis functions",
            });
        }
        if !(self.overlap > 0.0 && self.overlap < 1.0) {
            return Err(LearnError::InvalidParameter {
                name: "overlap",
                reason: "must be in (0, 1)",
            });
        }
        Ok(())
    }
}

/// The phase at time `t` of a motion of duration `tau`.
pub fn phase(alpha_x: f64, t: f64, tau: f64) -> f64 {
    (-alpha_x * t / tau).exp()
}

/// Gaussian basis functions over the phase.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Basis {
    pub centers: Vec<f64>,
    pub widths: Vec<f64>,
}

impl Basis {
    /// `n` centres at the phases of `n` instants spaced evenly over the motion, each Gaussian
    /// worth `overlap` at the next centre (the last takes its neighbour's width).
    pub fn spaced_in_time(n: usize, alpha_x: f64, overlap: f64) -> Self {
        let centers: Vec<f64> = (0..n)
            .map(|i| phase(alpha_x, i as f64 / (n - 1) as f64, 1.0))
            .collect();
        let mut widths: Vec<f64> = centers
            .windows(2)
            .map(|c| -overlap.ln() / (c[1] - c[0]).powi(2))
            .collect();
        widths.push(*widths.last().expect("n >= 2"));
        Self { centers, widths }
    }

    /// The basis functions' activations ψ_i(x), not normalised.
    pub fn activations(&self, x: f64) -> Vec<f64> {
        self.centers
            .iter()
            .zip(&self.widths)
            .map(|(c, h)| (-h * (x - c).powi(2)).exp())
            .collect()
    }

    /// Σ ψ_i w_i x / Σ ψ_j: the forcing term's shape, and the fields' strength schedule.
    pub fn weighted(&self, weights: &[f64], x: f64) -> f64 {
        let psi = self.activations(x);
        blend(&psi, weights, x)
    }

    /// The fraction of the motion (0 at the start, 1 at τ) at which centre `i` peaks.
    pub fn center_time(&self, i: usize) -> f64 {
        i as f64 / (self.centers.len() - 1) as f64
    }
}

/// Σ ψ_i w_i x / Σ ψ_j for activations `psi` already computed at `x`.
fn blend(psi: &[f64], weights: &[f64], x: f64) -> f64 {
    let total: f64 = psi.iter().sum();
    if total <= f64::MIN_POSITIVE {
        return 0.0;
    }
    psi.iter().zip(weights).map(|(p, w)| p * w).sum::<f64>() * x / total
}

/// A DMP for several degrees of freedom sharing one phase, learned from one demonstration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dmp {
    pub params: DmpParams,
    pub basis: Basis,
    /// The demonstration's duration.
    pub tau: f64,
    /// The demonstration's start and goal (y₀ᵀ, gᵀ), against which amplitudes are measured.
    pub demo_start: Vec<f64>,
    pub demo_goal: Vec<f64>,
    /// Forcing-term weights, one row per degree of freedom, for a unit amplitude.
    pub weights: Vec<Vec<f64>>,
}

/// A rolled-out motion: times, phases, positions and velocities, one row per step.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Rollout {
    pub t: Vec<f64>,
    pub x: Vec<f64>,
    pub y: Vec<Vec<f64>>,
    pub yd: Vec<Vec<f64>>,
}

/// Where and how a DMP runs: the new start and goal, and how much of their amplitude to take.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSpec<'a> {
    pub start: &'a [f64],
    pub goal: &'a [f64],
    /// η in a = |η (g − y₀) + (1 − η)(gᵀ − y₀ᵀ)|: 0 keeps the demonstration's amplitude (Park
    /// et al.), 1 scales the forcing term with the new one.
    pub eta: f64,
    pub dt: f64,
    /// How long to run; a DMP needs somewhat more than τ to settle at its goal.
    pub duration: f64,
}

/// The fields' term of a rollout: `(t, x, y, ẏ) ↦ u`, one entry per degree of freedom.
pub type Coupling<'a> = dyn FnMut(f64, f64, &[f64], &[f64]) -> Vec<f64> + 'a;

/// Derivative like `numpy.gradient(v) / numpy.gradient(t)`: central differences inside,
/// one-sided at the ends.
fn gradient(v: &[f64], t: &[f64]) -> Vec<f64> {
    let n = v.len();
    let diff = |a: &[f64], i: usize| match i {
        0 => a[1] - a[0],
        i if i == n - 1 => a[n - 1] - a[n - 2],
        i => (a[i + 1] - a[i - 1]) / 2.0,
    };
    (0..n).map(|i| diff(v, i) / diff(t, i)).collect()
}

fn norm(v: impl Iterator<Item = f64>) -> f64 {
    v.map(|a| a * a).sum::<f64>().sqrt()
}

fn finite(what: &'static str, values: &[f64]) -> Result<(), LearnError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(LearnError::NonFinite(what))
    }
}

/// The forcing term's regression targets from a demonstration: the phase x_t at each sample
/// and, per degree of freedom, f_t = (τ² ÿ − α_z (β_z (g − y) − τ ẏ)) / a with a = |g − y₀|.
pub struct Targets {
    pub tau: f64,
    pub x: Vec<f64>,
    /// One row per degree of freedom.
    pub f: Vec<Vec<f64>>,
    pub start: Vec<f64>,
    pub goal: Vec<f64>,
}

/// Computes [`Targets`] from samples `y[k]` (one row per sample) at increasing times `t[k]`.
pub fn targets(params: &DmpParams, t: &[f64], y: &[Vec<f64>]) -> Result<Targets, LearnError> {
    params.check()?;
    if t.len() < 3 {
        return Err(LearnError::NotEnough(
            "a demonstration needs at least 3 samples",
        ));
    }
    if y.len() != t.len() {
        return Err(LearnError::Dimension {
            what: "demonstration samples",
            expected: t.len(),
            got: y.len(),
        });
    }
    finite("demonstration times", t)?;
    let dims = y[0].len();
    for row in y {
        if row.len() != dims {
            return Err(LearnError::Dimension {
                what: "degrees of freedom per sample",
                expected: dims,
                got: row.len(),
            });
        }
        finite("demonstration positions", row)?;
    }
    if t.windows(2).any(|w| w[1] <= w[0]) {
        return Err(LearnError::InvalidParameter {
            name: "demonstration times",
            reason: "must increase strictly",
        });
    }
    let tau = t[t.len() - 1] - t[0];
    let (start, goal) = (y[0].clone(), y[y.len() - 1].clone());
    let amplitude = norm(start.iter().zip(&goal).map(|(s, g)| g - s));
    if amplitude <= 1e-12 {
        return Err(LearnError::NotEnough(
            "the demonstration ends where it starts (zero amplitude)",
        ));
    }
    let (az, bz) = (params.alpha_z, params.beta_z);
    let x: Vec<f64> = t
        .iter()
        .map(|ti| phase(params.alpha_x, ti - t[0], tau))
        .collect();
    let f = (0..dims)
        .map(|d| {
            let yd_: Vec<f64> = y.iter().map(|r| r[d]).collect();
            let mut vel = gradient(&yd_, t);
            *vel.last_mut().expect("3 samples") = 0.0;
            let mut acc = gradient(&vel, t);
            *acc.last_mut().expect("3 samples") = 0.0;
            (0..t.len())
                .map(|k| {
                    (tau * tau * acc[k] - az * (bz * (goal[d] - yd_[k]) - tau * vel[k])) / amplitude
                })
                .collect()
        })
        .collect();
    Ok(Targets {
        tau,
        x,
        f,
        start,
        goal,
    })
}

/// Locally weighted regression of the forcing term: each weight minimises
/// Σ_t ψ_i(x_t) (f_t − w_i x_t)², i.e. w_i = Σ ψ_i x f / Σ ψ_i x².
pub fn lwr(basis: &Basis, x: &[f64], f: &[f64]) -> Vec<f64> {
    let mut num = vec![0.0; basis.centers.len()];
    let mut den = vec![0.0; basis.centers.len()];
    for (xt, ft) in x.iter().zip(f) {
        for (i, p) in basis.activations(*xt).iter().enumerate() {
            num[i] += p * xt * ft;
            den[i] += p * xt * xt;
        }
    }
    num.iter()
        .zip(&den)
        .map(|(n, d)| if *d > f64::MIN_POSITIVE { n / d } else { 0.0 })
        .collect()
}

impl Dmp {
    /// Learns a DMP from one demonstration: samples `y[k]` at times `t[k]`.
    pub fn fit(params: DmpParams, t: &[f64], y: &[Vec<f64>]) -> Result<Self, LearnError> {
        let targets = targets(&params, t, y)?;
        let basis = Basis::spaced_in_time(params.n_basis, params.alpha_x, params.overlap);
        let weights = targets
            .f
            .iter()
            .map(|f| lwr(&basis, &targets.x, f))
            .collect();
        Ok(Self {
            params,
            basis,
            tau: targets.tau,
            demo_start: targets.start,
            demo_goal: targets.goal,
            weights,
        })
    }

    pub fn dims(&self) -> usize {
        self.weights.len()
    }

    /// a = |η (g − y₀) + (1 − η)(gᵀ − y₀ᵀ)| (the weights were fitted for unit amplitude, by
    /// dividing the targets by the demonstration's |gᵀ − y₀ᵀ|).
    pub fn amplitude(&self, start: &[f64], goal: &[f64], eta: f64) -> f64 {
        let demo = |d: usize| self.demo_goal[d] - self.demo_start[d];
        norm((0..self.dims()).map(|d| eta * (goal[d] - start[d]) + (1.0 - eta) * demo(d)))
    }

    /// The forcing term's acceleration a τ⁻² f(x) for each degree of freedom.
    pub fn forcing(&self, x: f64, amplitude: f64) -> Vec<f64> {
        let k = amplitude / (self.tau * self.tau);
        // One phase for every degree of freedom: the activations once.
        let psi = self.basis.activations(x);
        self.weights.iter().map(|w| k * blend(&psi, w, x)).collect()
    }

    fn check_run(&self, run: &RunSpec) -> Result<(), LearnError> {
        for (what, v) in [("start", run.start), ("goal", run.goal)] {
            if v.len() != self.dims() {
                return Err(LearnError::Dimension {
                    what,
                    expected: self.dims(),
                    got: v.len(),
                });
            }
            finite(what, v)?;
        }
        if !(0.0..=1.0).contains(&run.eta) {
            return Err(LearnError::InvalidParameter {
                name: "eta",
                reason: "must be in [0, 1]",
            });
        }
        if !(run.dt.is_finite() && run.dt > 0.0 && run.duration.is_finite() && run.duration > 0.0) {
            return Err(LearnError::InvalidParameter {
                name: "dt, duration",
                reason: "must be finite and > 0",
            });
        }
        if run.duration / run.dt > 10_000_000.0 {
            return Err(LearnError::InvalidParameter {
                name: "dt",
                reason: "more than 10^7 steps",
            });
        }
        Ok(())
    }

    /// Runs the DMP from rest at `run.start` with classical fourth-order Runge–Kutta steps.
    /// `coupling(t, x, y, ẏ)` returns the fields' u per degree of freedom (the term
    /// −τ⁻² u is added to the acceleration); it is called at every stage of every step.
    pub fn rollout(&self, run: &RunSpec, coupling: &mut Coupling) -> Result<Rollout, LearnError> {
        self.check_run(run)?;
        let a = self.amplitude(run.start, run.goal, run.eta);
        let (az, bz, tau) = (self.params.alpha_z, self.params.beta_z, self.tau);
        let mut accel = |t: f64, y: &[f64], v: &[f64]| -> Result<Vec<f64>, LearnError> {
            let x = phase(self.params.alpha_x, t, tau);
            let f = self.forcing(x, a);
            let u = coupling(t, x, y, v);
            if u.len() != y.len() {
                return Err(LearnError::Dimension {
                    what: "coupling terms",
                    expected: y.len(),
                    got: u.len(),
                });
            }
            finite("coupling terms", &u)?;
            Ok((0..y.len())
                .map(|d| {
                    az * (bz * (run.goal[d] - y[d]) / (tau * tau) - v[d] / tau) + f[d]
                        - u[d] / (tau * tau)
                })
                .collect())
        };
        let steps = (run.duration / run.dt).round() as usize;
        let mut out = Rollout::default();
        let mut y = run.start.to_vec();
        let mut v = vec![0.0; y.len()];
        let axpy = |a: &[f64], k: f64, b: &[f64]| -> Vec<f64> {
            a.iter().zip(b).map(|(p, q)| p + k * q).collect()
        };
        for step in 0..=steps {
            let t = step as f64 * run.dt;
            out.t.push(t);
            out.x.push(phase(self.params.alpha_x, t, tau));
            out.y.push(y.clone());
            out.yd.push(v.clone());
            if step == steps {
                break;
            }
            let h = run.dt;
            let k1v = accel(t, &y, &v)?;
            let k1y = v.clone();
            let (y2, v2) = (axpy(&y, h / 2.0, &k1y), axpy(&v, h / 2.0, &k1v));
            let k2v = accel(t + h / 2.0, &y2, &v2)?;
            let (y3, v3) = (axpy(&y, h / 2.0, &v2), axpy(&v, h / 2.0, &k2v));
            let k3v = accel(t + h / 2.0, &y3, &v3)?;
            let (y4, v4) = (axpy(&y, h, &v3), axpy(&v, h, &k3v));
            let k4v = accel(t + h, &y4, &v4)?;
            for d in 0..y.len() {
                y[d] += h / 6.0 * (k1y[d] + 2.0 * v2[d] + 2.0 * v3[d] + v4[d]);
                v[d] += h / 6.0 * (k1v[d] + 2.0 * k2v[d] + 2.0 * k3v[d] + k4v[d]);
            }
        }
        Ok(out)
    }

    /// [`Dmp::rollout`] without fields.
    pub fn rollout_free(&self, run: &RunSpec) -> Result<Rollout, LearnError> {
        let dims = self.dims();
        self.rollout(run, &mut |_, _, _, _| vec![0.0; dims])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A minimum-jerk reach with a sideways bump, sampled at 200 Hz over 1 s.
    pub(crate) fn demonstration() -> (Vec<f64>, Vec<Vec<f64>>) {
        let t: Vec<f64> = (0..=200).map(|k| k as f64 / 200.0).collect();
        let y = t
            .iter()
            .map(|&s| {
                let mj = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
                vec![
                    0.4 * mj,
                    0.1 * (std::f64::consts::PI * s).sin().powi(2),
                    -0.2 * mj,
                ]
            })
            .collect();
        (t, y)
    }

    fn run<'a>(start: &'a [f64], goal: &'a [f64], eta: f64, duration: f64) -> RunSpec<'a> {
        RunSpec {
            start,
            goal,
            eta,
            dt: 0.001,
            duration,
        }
    }

    #[test]
    fn the_phase_and_basis_are_as_specified() {
        let p = DmpParams::default();
        assert!((phase(p.alpha_x, 1.0, 1.0) - 0.01).abs() < 1e-12);
        let b = Basis::spaced_in_time(p.n_basis, p.alpha_x, p.overlap);
        assert_eq!(b.centers[0], 1.0);
        assert!((b.centers[p.n_basis - 1] - 0.01).abs() < 1e-12);
        for i in 0..p.n_basis - 1 {
            let at_next = (-b.widths[i] * (b.centers[i + 1] - b.centers[i]).powi(2)).exp();
            assert!((at_next - p.overlap).abs() < 1e-12);
        }
    }

    #[test]
    fn a_dmp_reproduces_its_demonstration() {
        let (t, y) = demonstration();
        let dmp = Dmp::fit(DmpParams::default(), &t, &y).unwrap();
        let (start, goal) = (y[0].clone(), y[y.len() - 1].clone());
        let out = dmp.rollout_free(&run(&start, &goal, 1.0, 1.0)).unwrap();
        // Compare at the demonstration's samples (every 5 ms = 5 steps).
        let mut worst: f64 = 0.0;
        for (k, row) in y.iter().enumerate() {
            for (ours, demo) in out.y[5 * k].iter().zip(row) {
                worst = worst.max((ours - demo).abs());
            }
        }
        // 0.45 m of motion: within 2 mm everywhere.
        assert!(worst < 2e-3, "worst deviation {worst} m");
    }

    #[test]
    fn a_dmp_reaches_any_goal_and_keeps_its_shape_when_scaled() {
        let (t, y) = demonstration();
        let dmp = Dmp::fit(DmpParams::default(), &t, &y).unwrap();
        let start = [0.1, -0.3, 0.2];
        for goal in [[0.9, 0.2, -0.5], [-0.3, 0.0, 0.6], [0.1, -0.3, 0.25]] {
            for eta in [0.0, 0.5, 1.0] {
                let out = dmp.rollout_free(&run(&start, &goal, eta, 2.0)).unwrap();
                let end = out.y.last().unwrap();
                let err = norm((0..3).map(|d| end[d] - goal[d]));
                assert!(err < 1e-3, "goal {goal:?} eta {eta}: ends {err} m away");
            }
        }
        // With η = 1, a goal along the demonstration's own displacement, twice as far, gives
        // the demonstration's path doubled (the transformation system is linear).
        let goal: Vec<f64> = (0..3).map(|d| 2.0 * y[200][d]).collect();
        let twice = dmp.rollout_free(&run(&y[0], &goal, 1.0, 1.0)).unwrap();
        let once = dmp.rollout_free(&run(&y[0], &y[200], 1.0, 1.0)).unwrap();
        for (a, b) in twice.y.iter().zip(&once.y) {
            for d in 0..3 {
                assert!((a[d] - 2.0 * b[d]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn the_rollout_converges_at_fourth_order() {
        let (t, y) = demonstration();
        let dmp = Dmp::fit(DmpParams::default(), &t, &y).unwrap();
        let at = |dt: f64| {
            let r = RunSpec {
                dt,
                ..run(&y[0], &y[200], 1.0, 0.4)
            };
            dmp.rollout_free(&r).unwrap().y.last().unwrap().clone()
        };
        let (a, b, c) = (at(0.004), at(0.002), at(0.001));
        let e1 = norm((0..3).map(|d| a[d] - c[d]));
        let e2 = norm((0..3).map(|d| b[d] - c[d]));
        // (e(4 ms) − e(1 ms)) / (e(2 ms) − e(1 ms)) = (256 − 1) / (16 − 1) = 17 for order 4.
        assert!((12.0..22.0).contains(&(e1 / e2)), "{e1} / {e2}");
        assert!(e2 < 1e-8, "{e2}");
    }

    #[test]
    fn a_constant_push_is_rejected_by_the_goal_attractor_at_the_end() {
        let (t, y) = demonstration();
        let dmp = Dmp::fit(DmpParams::default(), &t, &y).unwrap();
        let (start, goal) = (y[0].clone(), y[200].clone());
        // A push that fades with the phase, as the fields' schedule does.
        let out = dmp
            .rollout(&run(&start, &goal, 1.0, 2.0), &mut |_, x, _, _| {
                vec![-5.0 * x, 5.0 * x, 0.0]
            })
            .unwrap();
        let end = out.y.last().unwrap();
        assert!(norm((0..3).map(|d| end[d] - goal[d])) < 1e-3);
        let free = dmp.rollout_free(&run(&start, &goal, 1.0, 2.0)).unwrap();
        assert!(
            (free.y[300][1] - out.y[300][1]).abs() > 1e-3,
            "the push did nothing"
        );
    }

    #[test]
    fn bad_demonstrations_and_runs_are_errors() {
        let (t, y) = demonstration();
        let p = DmpParams::default();
        let mut nan = y.clone();
        nan[10][1] = f64::NAN;
        assert!(matches!(
            Dmp::fit(p, &t, &nan),
            Err(LearnError::NonFinite(_))
        ));
        let still = vec![vec![0.3, 0.3]; t.len()];
        assert!(matches!(
            Dmp::fit(p, &t, &still),
            Err(LearnError::NotEnough(_))
        ));
        let mut back = t.clone();
        back[5] = back[4];
        assert!(Dmp::fit(p, &back, &y).is_err());
        assert!(Dmp::fit(p, &t[..2], &y[..2]).is_err());
        let dmp = Dmp::fit(p, &t, &y).unwrap();
        let goal = [0.0, 0.0];
        assert!(matches!(
            dmp.rollout_free(&run(&y[0], &goal, 1.0, 1.0)),
            Err(LearnError::Dimension { .. })
        ));
        assert!(dmp.rollout_free(&run(&y[0], &y[200], 1.5, 1.0)).is_err());
        let bad = RunSpec {
            dt: 0.0,
            ..run(&y[0], &y[200], 1.0, 1.0)
        };
        assert!(dmp.rollout_free(&bad).is_err());
        assert!(
            dmp.rollout(&run(&y[0], &y[200], 1.0, 1.0), &mut |_, _, _, _| vec![
                f64::NAN;
                3
            ])
            .is_err()
        );
    }
}
