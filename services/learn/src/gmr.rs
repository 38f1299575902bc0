//! Gaussian mixture regression (GMR) with the reliability augmentation, membership function and
//! input projection of seed 003 (iterative grasp adaptation, `shared/methods/003-…`).
//!
//! A [`Gmr`] splits a joint [`Gmm`] over `x = (x_in, x_out)` into input and output dimensions
//! (any disjoint index sets of the joint vector; for grasp adaptation the inputs are the contact
//! normals ζ ∈ R⁹ and the outputs the joint angles θ ∈ R⁷ and pressures s ∈ R³) and gives:
//!
//! * [`Gmr::condition`]: the conditional mixture `p(x_out | x_in) = Σ_k h_k N(μ_k(x_in), Σ_k^c)`
//!   with `μ_k(x_in) = μ_out,k + Σ_out,in,k Σ_in,k⁻¹ (x_in − μ_in,k)`,
//!   `Σ_k^c = Σ_out,k − Σ_out,in,k Σ_in,k⁻¹ Σ_in,out,k` and responsibilities
//!   `h_k ∝ w_k N(x_in; μ_in,k, Σ_in,k)` (normalised by log-sum-exp). Its [`Conditional::mean`] is
//!   the GMR prediction `Σ_k h_k μ_k(x_in)` and [`Conditional::covariance`] the exact covariance of
//!   the conditional mixture (law of total covariance). The same semantics as the Python `gmr`
//!   package's `GMM.condition` / `GMM.predict` (checked by `tests/gmr_reference.rs`).
//! * [`Gmr::condition_reliable`]: the same with the **reliability augmentation** (Eq. 3–4):
//!   every input dimension `i` has a reliability `λ_i ∈ [0, 1]` and the input block of every
//!   component becomes `Σ̃_in,k = Σ_in,k + diag(−ln λ)`, used everywhere `Σ_in,k` was (the
//!   responsibilities, the regression and the conditional covariances; Eq. 4 changes only that
//!   block, the cross-covariances stay). This is conditioning on a noisy reading of the input with
//!   independent noise of variance `−ln λ_i`: `λ = 1` is plain GMR, and as `λ_i → 0` the noise
//!   variance grows without bound and dimension `i` stops informing the prediction. `λ_i = 0`
//!   (variance ∞) is taken **exactly** as that limit: the dimension is dropped from the input
//!   (the result is the conditioning on the remaining inputs only; with every `λ_i = 0` it is the
//!   output marginal of the mixture, the "mean hand posture" of the paper).
//!   [`reliability`] is Eq. 3 and [`group_reliabilities`] repeats one `λ_j` per group of inputs
//!   (one per fingertip's 3 normal components, the paper's "λ appears in triplicate").
//! * [`Gmr::membership`] (Eq. 5) `f(x_in; λ) = Σ_k N̄(x_in; μ_in,k, Σ̃_in,k)` with the unnormalised
//!   Gaussian `N̄(x; μ, Σ) = exp(−½ (x − μ)ᵀ Σ⁻¹ (x − μ))` (no priors, so `f(μ_in,k) ≥ 1`), its
//!   analytic gradient [`Gmr::membership_gradient`] (Eq. 6,
//!   `∂f/∂x = −Σ_k N̄_k Σ̃_in,k⁻¹ (x − μ_in,k)`), and [`Gmr::project`]: gradient ascent from the
//!   query to a point `x*` with `f(x*) ≥ τ = exp(−½ δ²)` ([`ProjectionConfig`]).
//! * [`Gmr::adapt`]: Eq. 7 — project the query, then condition the augmented model at `x*`. The
//!   Eq. 7 mean **is** [`Conditional::mean`] of the augmented conditional (not exposed twice); the
//!   Eq. 7 covariance `Σ̂ = Σ_k β_k² Σ_k^c` is *not* the covariance of the conditional mixture (it
//!   treats the components' predictions as independent and ignores the spread of the component
//!   means), so it is exposed separately as [`Conditional::eq7_covariance`]; the paper's control
//!   law uses it (its θθ block).
//!
//! # Numerics and determinism
//! Every input block is factorised by Cholesky (`Σ̃ = L Lᵀ`); `Σ̃⁻¹ r` is two triangular solves,
//! `ln N(x; μ, Σ̃) = −½ (m ln 2π + ‖L⁻¹ r‖²) − Σ_j ln L_jj`, and the conditional covariance is
//! `Σ_out − Wᵀ W` with `W = L⁻¹ Σ_in,out` (symmetric by construction). Plain Rust loops in a
//! fixed order (no threads, no BLAS): the same inputs give the same bits with a given binary.
//! Components with weight exactly 0 take no part in anything (responsibility 0, and they are left
//! out of the membership function, whose Eq. 5 has no priors: a component with no data is not
//! part of the demonstrated set).

use crate::numerics;
use nalgebra::{Cholesky, DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::LearnError;
use crate::gmm::Gmm;

/// `ln 2π`.
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// Eq. 3: the reliability of a fingertip's contact signature from its summed pressure `s`:
/// 0 at or below `s_min`, 1 at or above `s_max`, linear in between.
///
/// The paper leaves `s_min` and `s_max` open ("strongly sensor dependent": `s_min` slightly above
/// the sensor's residual no-contact response, `s_max` a decent contact pressure), so they have no
/// default here: the caller passes its sensor's values.
///
/// Errors: a non-finite argument, or `s_min ≥ s_max`.
pub fn reliability(s: f64, s_min: f64, s_max: f64) -> Result<f64, LearnError> {
    if !(s.is_finite() && s_min.is_finite() && s_max.is_finite()) {
        return Err(LearnError::NonFinite("reliability pressure or thresholds"));
    }
    if s_min >= s_max {
        return Err(LearnError::InvalidParameter {
            name: "s_min",
            reason: "must be below s_max",
        });
    }
    Ok(((s - s_min) / (s_max - s_min)).clamp(0.0, 1.0))
}

/// Per-input-dimension reliabilities from one `λ_j` per group: `groups[j]` lists positions in the
/// regressor's input list (`0..n_inputs`, not joint indices) that take `lambdas[j]`; positions in
/// no group take 1 (fully reliable). For the grasp model with inputs ζ = (ζ_thumb, ζ_index,
/// ζ_middle) the groups are `[0, 1, 2]`, `[3, 4, 5]`, `[6, 7, 8]`.
///
/// Errors: `groups` and `lambdas` of different lengths, a position out of range or in two groups,
/// a `λ` that is NaN or outside `[0, 1]`.
pub fn group_reliabilities(
    n_inputs: usize,
    groups: &[&[usize]],
    lambdas: &[f64],
) -> Result<Vec<f64>, LearnError> {
    if groups.len() != lambdas.len() {
        return Err(LearnError::Dimension {
            what: "reliabilities (one per group)",
            expected: groups.len(),
            got: lambdas.len(),
        });
    }
    check_lambdas(lambdas)?;
    let mut out = vec![1.0; n_inputs];
    let mut seen = vec![false; n_inputs];
    for (group, &lambda) in groups.iter().zip(lambdas) {
        for &i in *group {
            if i >= n_inputs {
                return Err(LearnError::InvalidParameter {
                    name: "groups",
                    reason: "a position is not below the number of inputs",
                });
            }
            if std::mem::replace(&mut seen[i], true) {
                return Err(LearnError::InvalidParameter {
                    name: "groups",
                    reason: "a position appears twice",
                });
            }
            out[i] = lambda;
        }
    }
    Ok(out)
}

/// Settings of [`Gmr::project`]. The paper gives δ = 2 and leaves the ascent itself open.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProjectionConfig {
    /// Mahalanobis radius δ of the threshold `τ = exp(−½ δ²)`: a point within δ standard
    /// deviations of one component (alone) belongs to the model. Default 2 (the paper's value,
    /// τ ≈ 0.135).
    pub delta: f64,
    /// Maximum number of accepted ascent steps. Default 1000 (ours; the adaptive step below
    /// reaches τ in a few tens of steps from tens of standard deviations away, so the limit
    /// only bounds the cost of pathological cases).
    pub max_iter: u32,
    /// Armijo constant `c` of the backtracking line search: a step `t` along `g = ∇ln f` is
    /// accepted when `ln f` rises by at least `c t ‖g‖²`. Default 1e-4 (ours; the textbook value).
    pub armijo: f64,
    /// Maximum halvings of the step within one iteration before the ascent gives up (a
    /// stationary point of `f` below τ). Default 60 (ours; `2⁻⁶⁰` of a variance-sized step).
    pub max_halvings: u32,
}

impl Default for ProjectionConfig {
    fn default() -> Self {
        ProjectionConfig {
            delta: 2.0,
            max_iter: 1000,
            armijo: 1e-4,
            max_halvings: 60,
        }
    }
}

impl ProjectionConfig {
    /// The threshold `τ = exp(−½ δ²)`.
    pub fn tau(&self) -> f64 {
        (-0.5 * self.delta * self.delta).exp()
    }

    /// Checks that `delta` is finite and positive and `armijo` in `(0, 1)`.
    pub fn validate(&self) -> Result<(), LearnError> {
        if !(self.delta.is_finite() && self.delta > 0.0) {
            return Err(LearnError::InvalidParameter {
                name: "delta",
                reason: "must be finite and positive",
            });
        }
        if !(self.armijo > 0.0 && self.armijo < 1.0) {
            return Err(LearnError::InvalidParameter {
                name: "armijo",
                reason: "must be in (0, 1)",
            });
        }
        Ok(())
    }
}

/// The result of [`Gmr::project`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Projection {
    /// The projected input `x*` (the query itself when it already belonged to the model).
    pub point: DVector<f64>,
    /// `f(x*; λ)`.
    pub membership: f64,
    /// Ascent steps taken (0 when the query already had `f ≥ τ`).
    pub iterations: u32,
    /// Whether `f(x*) ≥ τ`. `false` only when the iteration limit was hit or the ascent stalled
    /// at a stationary point below τ; `point` is then the best point found.
    pub reached: bool,
}

/// A conditional mixture `p(x_out | x_in) = Σ_k h_k N(means[k], covariances[k])`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Conditional {
    /// The responsibilities `h_k(x_in)` (the paper's β_k), summing to 1.
    pub responsibilities: Vec<f64>,
    /// Per-component conditional means `μ_k(x_in)`, in the order of the regressor's outputs.
    pub means: Vec<DVector<f64>>,
    /// Per-component conditional covariances `Σ_k^c` (independent of `x_in`).
    pub covariances: Vec<DMatrix<f64>>,
}

impl Conditional {
    /// The GMR prediction (and Eq. 7's mean): `Σ_k h_k μ_k(x_in)`.
    pub fn mean(&self) -> DVector<f64> {
        let p = self.means[0].len();
        let mut out = DVector::zeros(p);
        for (h, m) in self.responsibilities.iter().zip(&self.means) {
            out.axpy(*h, m, 1.0);
        }
        out
    }

    /// The covariance of the conditional mixture (law of total covariance):
    /// `Σ_k h_k (Σ_k^c + (μ_k − μ̄)(μ_k − μ̄)ᵀ)` with `μ̄` = [`Conditional::mean`].
    pub fn covariance(&self) -> DMatrix<f64> {
        let mean = self.mean();
        let p = mean.len();
        let mut out = DMatrix::zeros(p, p);
        for ((h, m), c) in self
            .responsibilities
            .iter()
            .zip(&self.means)
            .zip(&self.covariances)
        {
            let dev = m - &mean;
            out += c * *h;
            out.ger(*h, &dev, &dev, 1.0);
        }
        out
    }

    /// Eq. 7's covariance `Σ̂ = Σ_k h_k² Σ_k^c` (the paper's, used by its control law; not the
    /// covariance of the mixture, see the module documentation).
    pub fn eq7_covariance(&self) -> DMatrix<f64> {
        let p = self.means[0].len();
        let mut out = DMatrix::zeros(p, p);
        for (h, c) in self.responsibilities.iter().zip(&self.covariances) {
            out += c * (h * h);
        }
        out
    }

    /// The conditional as a [`Gmm`] over the outputs.
    pub fn to_gmm(&self) -> Gmm {
        Gmm {
            weights: self.responsibilities.clone(),
            means: self.means.clone(),
            covariances: self.covariances.clone(),
        }
    }
}

/// The result of [`Gmr::adapt`] (Eq. 5–7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Adaptation {
    /// The projection of the query onto `f ≥ τ`.
    pub projection: Projection,
    /// The augmented conditional at the projected input: `mean()` is `[θ̂; ŝ]`,
    /// `eq7_covariance()` is Σ̂, `responsibilities` are the β_k(ζ*).
    pub conditional: Conditional,
}

/// One component's blocks.
#[derive(Debug, Clone, PartialEq)]
struct Blocks {
    weight: f64,
    mu_in: DVector<f64>,
    mu_out: DVector<f64>,
    /// `Σ_in` (m × m).
    s_in: DMatrix<f64>,
    /// `Σ_in,out` (m × p).
    s_in_out: DMatrix<f64>,
    /// `Σ_out` (p × p).
    s_out: DMatrix<f64>,
}

/// One component's input block restricted to the active inputs and augmented, factorised.
struct Factor {
    /// Lower Cholesky factor of `Σ̃_in` over the active inputs.
    l: DMatrix<f64>,
    /// `Σ_j ln L_jj`.
    ln_det_l: f64,
}

/// A joint mixture split into input and output dimensions. See the module documentation.
#[derive(Debug, Clone, PartialEq)]
pub struct Gmr {
    inputs: Vec<usize>,
    outputs: Vec<usize>,
    blocks: Vec<Blocks>,
}

impl Gmr {
    /// Splits `gmm` (over the joint vector) into the `inputs` and `outputs` dimensions, given as
    /// indices of the joint vector in the order the inputs are passed and the outputs returned.
    /// `inputs` may be empty (then the conditional is the output marginal); dimensions in
    /// neither list are marginalised out.
    ///
    /// Errors: an invalid mixture ([`Gmm::validate`]), no outputs, an index `≥ gmm.dim()`, or an
    /// index listed twice (within or across the two lists).
    pub fn new(gmm: &Gmm, inputs: &[usize], outputs: &[usize]) -> Result<Self, LearnError> {
        gmm.validate()?;
        let d = gmm.dim();
        if outputs.is_empty() {
            return Err(LearnError::InvalidParameter {
                name: "outputs",
                reason: "at least one output dimension is needed",
            });
        }
        let mut seen = vec![false; d];
        for &i in inputs.iter().chain(outputs) {
            if i >= d {
                return Err(LearnError::InvalidParameter {
                    name: "indices",
                    reason: "an input or output index is not below the mixture's dimension",
                });
            }
            if std::mem::replace(&mut seen[i], true) {
                return Err(LearnError::InvalidParameter {
                    name: "indices",
                    reason: "an index is listed twice (inputs and outputs must be disjoint)",
                });
            }
        }
        let blocks = (0..gmm.k())
            .map(|c| {
                let (mu, s) = (&gmm.means[c], &gmm.covariances[c]);
                Blocks {
                    weight: gmm.weights[c],
                    mu_in: DVector::from_fn(inputs.len(), |i, _| mu[inputs[i]]),
                    mu_out: DVector::from_fn(outputs.len(), |i, _| mu[outputs[i]]),
                    s_in: DMatrix::from_fn(inputs.len(), inputs.len(), |a, b| {
                        s[(inputs[a], inputs[b])]
                    }),
                    s_in_out: DMatrix::from_fn(inputs.len(), outputs.len(), |a, b| {
                        s[(inputs[a], outputs[b])]
                    }),
                    s_out: DMatrix::from_fn(outputs.len(), outputs.len(), |a, b| {
                        s[(outputs[a], outputs[b])]
                    }),
                }
            })
            .collect();
        Ok(Gmr {
            inputs: inputs.to_vec(),
            outputs: outputs.to_vec(),
            blocks,
        })
    }

    /// The input indices (of the joint vector).
    pub fn inputs(&self) -> &[usize] {
        &self.inputs
    }

    /// The output indices (of the joint vector).
    pub fn outputs(&self) -> &[usize] {
        &self.outputs
    }

    /// Plain GMR: the conditional mixture at `x_in` (every `λ = 1`).
    ///
    /// Errors: `x_in` not of length `inputs().len()`, or with a NaN or infinite entry.
    pub fn condition(&self, x_in: &[f64]) -> Result<Conditional, LearnError> {
        self.condition_reliable(x_in, &vec![1.0; self.inputs.len()])
    }

    /// Reliability-augmented GMR (Eq. 4): the conditional mixture at `x_in` with
    /// `Σ̃_in,k = Σ_in,k + diag(−ln λ)`; `lambda[i]` is the reliability of input `i` (see
    /// [`group_reliabilities`]); `λ_i = 0` drops input `i` (the exact limit).
    ///
    /// Errors: wrong lengths, non-finite `x_in`, a `λ` that is NaN or outside `[0, 1]`.
    pub fn condition_reliable(
        &self,
        x_in: &[f64],
        lambda: &[f64],
    ) -> Result<Conditional, LearnError> {
        let active = self.check_query(x_in, lambda)?;
        let factors = self.factors(&active, lambda)?;
        let p = self.outputs.len();
        let n = active.len();
        let mut log_joint = Vec::with_capacity(self.blocks.len());
        let mut means = Vec::with_capacity(self.blocks.len());
        let mut covariances = Vec::with_capacity(self.blocks.len());
        for (b, f) in self.blocks.iter().zip(&factors) {
            let r = DVector::from_fn(n, |i, _| x_in[active[i]] - b.mu_in[active[i]]);
            let s_ao = DMatrix::from_fn(n, p, |i, j| b.s_in_out[(active[i], j)]);
            let z = solve_lower(&f.l, &r);
            // Σ̃⁻¹ r = L⁻ᵀ z; W = L⁻¹ Σ_in,out.
            let alpha = solve_upper_t(&f.l, &z);
            let w = solve_lower_m(&f.l, &s_ao);
            means.push(&b.mu_out + s_ao.tr_mul(&alpha));
            covariances.push(&b.s_out - w.tr_mul(&w));
            log_joint.push(if b.weight > 0.0 {
                b.weight.ln() - 0.5 * (n as f64 * LN_2PI + z.norm_squared()) - f.ln_det_l
            } else {
                f64::NEG_INFINITY
            });
        }
        let responsibilities = softmax(&log_joint);
        Ok(Conditional {
            responsibilities,
            means,
            covariances,
        })
    }

    /// Eq. 5: the membership `f(x_in; λ) = Σ_k N̄(x_in; μ_in,k, Σ̃_in,k)` (components of weight
    /// 0 left out). With every `λ = 0` (no active input) every `N̄ = 1` and `f` is the number of
    /// components of positive weight.
    ///
    /// Errors: as [`Gmr::condition_reliable`].
    pub fn membership(&self, x_in: &[f64], lambda: &[f64]) -> Result<f64, LearnError> {
        Ok(self.log_membership(x_in, lambda)?.exp())
    }

    /// `ln f(x_in; λ)`, by log-sum-exp (finite far from the model where `f` underflows).
    ///
    /// Errors: as [`Gmr::condition_reliable`].
    pub fn log_membership(&self, x_in: &[f64], lambda: &[f64]) -> Result<f64, LearnError> {
        let active = self.check_query(x_in, lambda)?;
        let factors = self.factors(&active, lambda)?;
        let x = DVector::from_vec(x_in.to_vec());
        Ok(self.ln_f_and_grad(&x, &active, &factors).0)
    }

    /// Eq. 6: `∂f/∂x_in = −Σ_k N̄_k Σ̃_in,k⁻¹ (x_in − μ_in,k)`, a vector of length
    /// `inputs().len()` (0 along inputs with `λ = 0`, which `f` does not depend on).
    ///
    /// Errors: as [`Gmr::condition_reliable`].
    pub fn membership_gradient(
        &self,
        x_in: &[f64],
        lambda: &[f64],
    ) -> Result<DVector<f64>, LearnError> {
        let active = self.check_query(x_in, lambda)?;
        let factors = self.factors(&active, lambda)?;
        let x = DVector::from_vec(x_in.to_vec());
        let (ln_f, grad_ln_f) = self.ln_f_and_grad(&x, &active, &factors);
        Ok(grad_ln_f * ln_f.exp())
    }

    /// Eq. 6: projects `x_in` onto `{f(·; λ) ≥ τ}` by gradient ascent.
    ///
    /// If `f(x_in) ≥ τ` the query is returned unchanged (0 iterations), as in the paper.
    /// Otherwise each iteration steps along `g = ∇ln f = ∇f / f` — the direction of Eq. 6's
    /// gradient; ascent on `ln f` rescales the step by `1/f`, so that it does not vanish far from
    /// the model where `f` underflows — with a backtracking (Armijo) step size `t`: start at
    /// `t₀ = min_k tr(Σ̃_in,k) / m` (the step that moves a point onto the mean of an isotropic
    /// component of that variance), halve until `ln f(x + t g) ≥ ln f(x) + c t ‖g‖²`, and double
    /// the accepted `t` for the next iteration. The step that first reaches `f ≥ τ` is shortened
    /// by 60 bisections along its segment to (just inside) the crossing of the boundary, so that
    /// `x*` is close to the nearest member point rather than wherever the step landed (the paper
    /// asks for the closest point with sufficient membership). Inputs with `λ = 0` do not move.
    /// Stops unreached after `max_iter` steps, or when no step length passes the line search
    /// (a stationary point below τ).
    ///
    /// Errors: as [`Gmr::condition_reliable`], and an invalid `cfg`.
    pub fn project(
        &self,
        x_in: &[f64],
        lambda: &[f64],
        cfg: &ProjectionConfig,
    ) -> Result<Projection, LearnError> {
        cfg.validate()?;
        let active = self.check_query(x_in, lambda)?;
        let factors = self.factors(&active, lambda)?;
        let ln_tau = -0.5 * cfg.delta * cfg.delta;
        let mut x = DVector::from_vec(x_in.to_vec());
        let (mut ln_f, mut g) = self.ln_f_and_grad(&x, &active, &factors);
        let done = |x: DVector<f64>, ln_f: f64, iterations, reached| Projection {
            point: x,
            membership: ln_f.exp(),
            iterations,
            reached,
        };
        if ln_f >= ln_tau {
            return Ok(done(x, ln_f, 0, true));
        }
        let n = active.len().max(1) as f64;
        let mut t = factors
            .iter()
            .map(|f| f.l.norm_squared() / n) // ‖L‖_F² = tr(Σ̃)
            .fold(f64::INFINITY, f64::min);
        if !t.is_finite() || t <= 0.0 {
            t = 1.0;
        }
        for it in 1..=cfg.max_iter {
            let g2 = g.norm_squared();
            if g2 == 0.0 || !g2.is_finite() {
                return Ok(done(x, ln_f, it - 1, false));
            }
            let mut accepted = None;
            for _ in 0..=cfg.max_halvings {
                let cand = &x + &g * t;
                let (lc, gc) = self.ln_f_and_grad(&cand, &active, &factors);
                if lc >= ln_f + cfg.armijo * t * g2 {
                    accepted = Some((cand, lc, gc));
                    break;
                }
                t *= 0.5;
            }
            let Some((cand, lc, gc)) = accepted else {
                return Ok(done(x, ln_f, it - 1, false));
            };
            if lc >= ln_tau {
                // Bisect the segment [x, cand] for the crossing; keep the end inside.
                let (mut lo, mut hi) = (0.0f64, 1.0f64);
                let (mut best, mut best_ln) = (cand, lc);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    let p = &x + &g * (t * mid);
                    let (lp, _) = self.ln_f_and_grad(&p, &active, &factors);
                    if lp >= ln_tau {
                        hi = mid;
                        best = p;
                        best_ln = lp;
                    } else {
                        lo = mid;
                    }
                }
                return Ok(done(best, best_ln, it, true));
            }
            x = cand;
            ln_f = lc;
            g = gc;
            t *= 2.0;
        }
        Ok(done(x, ln_f, cfg.max_iter, false))
    }

    /// Eq. 5–7: projects `zeta` ([`Gmr::project`]) and conditions the augmented model at the
    /// projected input ([`Gmr::condition_reliable`]).
    ///
    /// Errors: as [`Gmr::project`].
    pub fn adapt(
        &self,
        zeta: &[f64],
        lambda: &[f64],
        cfg: &ProjectionConfig,
    ) -> Result<Adaptation, LearnError> {
        let projection = self.project(zeta, lambda, cfg)?;
        let conditional = self.condition_reliable(projection.point.as_slice(), lambda)?;
        Ok(Adaptation {
            projection,
            conditional,
        })
    }

    /// Validates a query; returns the active input positions (`λ > 0`).
    fn check_query(&self, x_in: &[f64], lambda: &[f64]) -> Result<Vec<usize>, LearnError> {
        let m = self.inputs.len();
        if x_in.len() != m {
            return Err(LearnError::Dimension {
                what: "input vector (one entry per input index)",
                expected: m,
                got: x_in.len(),
            });
        }
        if lambda.len() != m {
            return Err(LearnError::Dimension {
                what: "reliabilities (one per input index)",
                expected: m,
                got: lambda.len(),
            });
        }
        if x_in.iter().any(|v| !v.is_finite()) {
            return Err(LearnError::NonFinite("GMR input (NaN or infinite entry)"));
        }
        check_lambdas(lambda)?;
        Ok((0..m).filter(|&i| lambda[i] > 0.0).collect())
    }

    /// Cholesky factors of every component's augmented input block over `active`.
    fn factors(&self, active: &[usize], lambda: &[f64]) -> Result<Vec<Factor>, LearnError> {
        let n = active.len();
        self.blocks
            .iter()
            .map(|b| {
                let s = DMatrix::from_fn(n, n, |i, j| {
                    let v = b.s_in[(active[i], active[j])];
                    if i == j {
                        v - lambda[active[i]].ln()
                    } else {
                        v
                    }
                });
                let l = if n == 0 {
                    DMatrix::zeros(0, 0)
                } else {
                    Cholesky::new(s).map(|c| c.l()).ok_or(not_spd())?
                };
                if l.diagonal().iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                    return Err(not_spd());
                }
                let ln_det_l = l.diagonal().iter().map(|v| v.ln()).sum();
                Ok(Factor { l, ln_det_l })
            })
            .collect()
    }

    /// `ln f(x)` and `∇ln f(x)` (length m, 0 on inactive inputs) over the components of
    /// positive weight: `∇ln f = Σ_k s_k Σ̃_k⁻¹ (μ_k − x)`, `s_k = N̄_k / Σ_j N̄_j`.
    fn ln_f_and_grad(
        &self,
        x: &DVector<f64>,
        active: &[usize],
        factors: &[Factor],
    ) -> (f64, DVector<f64>) {
        let n = active.len();
        let mut logs = Vec::with_capacity(self.blocks.len());
        let mut dirs = Vec::with_capacity(self.blocks.len());
        for (b, f) in self.blocks.iter().zip(factors) {
            if b.weight <= 0.0 {
                logs.push(f64::NEG_INFINITY);
                dirs.push(DVector::zeros(n));
                continue;
            }
            let r = DVector::from_fn(n, |i, _| b.mu_in[active[i]] - x[active[i]]);
            let z = solve_lower(&f.l, &r);
            logs.push(-0.5 * z.norm_squared());
            dirs.push(solve_upper_t(&f.l, &z));
        }
        let mut grad = DVector::zeros(x.len());
        let Some(weights) = numerics::softmax(&logs) else {
            return (f64::NEG_INFINITY, grad);
        };
        for (&s, dir) in weights.iter().zip(&dirs) {
            if s > 0.0 {
                for (i, &a) in active.iter().enumerate() {
                    grad[a] += s * dir[i];
                }
            }
        }
        (numerics::log_sum_exp(&logs), grad)
    }
}

fn check_lambdas(lambda: &[f64]) -> Result<(), LearnError> {
    if lambda.iter().any(|&l| !(0.0..=1.0).contains(&l)) {
        return Err(LearnError::InvalidParameter {
            name: "lambda",
            reason: "reliabilities must be in [0, 1] (and not NaN)",
        });
    }
    Ok(())
}

fn not_spd() -> LearnError {
    LearnError::InvalidParameter {
        name: "covariances",
        reason: "an input block is not positive definite (Cholesky failed)",
    }
}

/// `exp(v_k − LSE(v))`; all −∞ cannot happen (some weight is positive, densities are finite in
/// log space), but then the result would be uniform.
fn softmax(v: &[f64]) -> Vec<f64> {
    numerics::softmax(v).unwrap_or_else(|| vec![1.0 / v.len() as f64; v.len()])
}

/// `L⁻¹ b` (forward substitution, `L` lower triangular with a positive diagonal).
fn solve_lower(l: &DMatrix<f64>, b: &DVector<f64>) -> DVector<f64> {
    let n = b.len();
    let mut x = b.clone();
    for i in 0..n {
        let mut acc = x[i];
        for j in 0..i {
            acc -= l[(i, j)] * x[j];
        }
        x[i] = acc / l[(i, i)];
    }
    x
}

/// `L⁻ᵀ b` (back substitution on `Lᵀ`).
fn solve_upper_t(l: &DMatrix<f64>, b: &DVector<f64>) -> DVector<f64> {
    let n = b.len();
    let mut x = b.clone();
    for i in (0..n).rev() {
        let mut acc = x[i];
        for j in i + 1..n {
            acc -= l[(j, i)] * x[j];
        }
        x[i] = acc / l[(i, i)];
    }
    x
}

/// `L⁻¹ B`, column by column.
fn solve_lower_m(l: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let mut out = b.clone();
    for c in 0..b.ncols() {
        let col = solve_lower(l, &b.column(c).into_owned());
        out.set_column(c, &col);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fixed 3-component mixture over 5 dimensions with correlated full covariances.
    fn mixture() -> Gmm {
        let d = 5;
        let cov = |seed: f64| {
            let a = DMatrix::from_fn(d, d, |i, j| {
                ((i * 7 + j * 3) as f64 * 0.37 + seed).sin() * 0.8
            });
            &a * a.transpose() / d as f64 + DMatrix::identity(d, d) * 0.2
        };
        Gmm {
            weights: vec![0.5, 0.3, 0.2],
            means: vec![
                DVector::from_vec(vec![0.0, 0.0, 0.0, 1.0, -1.0]),
                DVector::from_vec(vec![3.0, -1.0, 2.0, 0.0, 0.5]),
                DVector::from_vec(vec![-2.0, 2.5, 1.0, -1.5, 2.0]),
            ],
            covariances: vec![cov(0.1), cov(1.3), cov(2.7)],
        }
    }

    fn close(a: &DVector<f64>, b: &DVector<f64>, tol: f64) -> bool {
        (a - b).amax() <= tol * b.amax().max(1.0)
    }

    #[test]
    fn plain_gmr_of_one_gaussian_is_the_closed_form() {
        let g = mixture();
        let one = Gmm {
            weights: vec![1.0],
            means: vec![g.means[0].clone()],
            covariances: vec![g.covariances[0].clone()],
        };
        let r = Gmr::new(&one, &[0, 2], &[1, 3, 4]).unwrap();
        let x = [0.4, -0.7];
        let c = r.condition(&x).unwrap();
        let s = &one.covariances[0];
        let idx_in = [0, 2];
        let idx_out = [1, 3, 4];
        let s_ii = DMatrix::from_fn(2, 2, |a, b| s[(idx_in[a], idx_in[b])]);
        let s_oi = DMatrix::from_fn(3, 2, |a, b| s[(idx_out[a], idx_in[b])]);
        let s_oo = DMatrix::from_fn(3, 3, |a, b| s[(idx_out[a], idx_out[b])]);
        let inv = s_ii.try_inverse().unwrap();
        let mu = &one.means[0];
        let r_in = DVector::from_vec(vec![x[0] - mu[0], x[1] - mu[2]]);
        let mean = DVector::from_vec(vec![mu[1], mu[3], mu[4]]) + &s_oi * &inv * r_in;
        let cov = &s_oo - &s_oi * &inv * s_oi.transpose();
        assert!(close(&c.mean(), &mean, 1e-12));
        assert!((c.covariance() - &cov).amax() < 1e-12);
        assert!((c.eq7_covariance() - &cov).amax() < 1e-12);
        assert_eq!(c.responsibilities, vec![1.0]);
    }

    #[test]
    fn lambda_zero_ignores_that_group() {
        let g = mixture();
        // Inputs: joint dims 0, 1, 2 in two groups {0, 1} (positions 0, 1) and {2} (position 2).
        let full = Gmr::new(&g, &[0, 1, 2], &[3, 4]).unwrap();
        let without = Gmr::new(&g, &[2], &[3, 4]).unwrap();
        let x = [1.0, -0.5, 0.7];
        let lambda = group_reliabilities(3, &[&[0, 1], &[2]], &[0.0, 1.0]).unwrap();
        assert_eq!(lambda, vec![0.0, 0.0, 1.0]);
        let a = full.condition_reliable(&x, &lambda).unwrap();
        let b = without.condition(&x[2..]).unwrap();
        for (p, q) in a.responsibilities.iter().zip(&b.responsibilities) {
            assert!((p - q).abs() < 1e-14);
        }
        assert!(close(&a.mean(), &b.mean(), 1e-13));
        assert!((a.covariance() - b.covariance()).amax() < 1e-13);
        // The augmented model converges to that limit as λ → 0 (the added variance −ln λ grows
        // only logarithmically, so the gap shrinks like 1/(−ln λ)).
        let limit = b.mean();
        let gap = |l: f64| {
            let c = full.condition_reliable(&x, &[l, l, 1.0]).unwrap();
            (c.mean() - &limit).norm()
        };
        let gaps: Vec<f64> = [1.0, 1e-2, 1e-10, 1e-100, 1e-300]
            .iter()
            .map(|&l| gap(l))
            .collect();
        assert!(gaps[0] > 0.1, "the group matters at λ = 1: {gaps:?}");
        for w in gaps.windows(2) {
            assert!(w[1] < w[0], "{gaps:?}");
        }
        assert!(gaps[4] < 0.05 * gaps[0], "{gaps:?}");
        // Every input ignored: the output marginal.
        let none = full.condition_reliable(&x, &[0.0; 3]).unwrap();
        for (h, w) in none.responsibilities.iter().zip(&g.weights) {
            assert!((h - w).abs() < 1e-15);
        }
        let marginal: DVector<f64> = g
            .means
            .iter()
            .zip(&g.weights)
            .map(|(m, w)| DVector::from_vec(vec![m[3], m[4]]) * *w)
            .sum();
        assert!(close(&none.mean(), &marginal, 1e-14));
        // λ = 1 is plain GMR.
        assert_eq!(
            full.condition_reliable(&x, &[1.0; 3]).unwrap(),
            full.condition(&x).unwrap()
        );
        // And the membership ignores the group too.
        let fa = full.membership(&x, &lambda).unwrap();
        let fb = without.membership(&x[2..], &[1.0]).unwrap();
        assert!((fa - fb).abs() < 1e-14 * fb);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let g = mixture();
        let r = Gmr::new(&g, &[0, 1, 3], &[2, 4]).unwrap();
        for (x, lambda) in [
            ([0.5, 0.2, 0.3], [1.0, 1.0, 1.0]),
            ([1.5, -0.4, 0.1], [0.5, 1.0, 0.2]),
            ([-1.0, 1.5, -0.5], [1.0, 0.0, 0.7]),
        ] {
            let grad = r.membership_gradient(&x, &lambda).unwrap();
            let h = 1e-6;
            for i in 0..3 {
                let mut xp = x;
                let mut xm = x;
                xp[i] += h;
                xm[i] -= h;
                let fd = (r.membership(&xp, &lambda).unwrap()
                    - r.membership(&xm, &lambda).unwrap())
                    / (2.0 * h);
                assert!(
                    (fd - grad[i]).abs() < 1e-7 * grad.amax().max(1e-3),
                    "x {x:?} λ {lambda:?} dim {i}: {fd} vs {}",
                    grad[i]
                );
            }
            if lambda[1] == 0.0 {
                assert_eq!(grad[1], 0.0);
            }
        }
    }

    #[test]
    fn projection_reaches_the_threshold() {
        let g = mixture();
        let r = Gmr::new(&g, &[0, 1, 2], &[3, 4]).unwrap();
        let cfg = ProjectionConfig::default();
        let tau = cfg.tau();
        assert!((tau - (-2.0f64).exp()).abs() < 1e-15);
        for (x, lambda) in [
            ([10.0, 10.0, -10.0], [1.0, 1.0, 1.0]),
            ([40.0, -30.0, 25.0], [1.0, 0.6, 1.0]),
            ([1.5, 1.0, 1.5], [1.0, 1.0, 1.0]),
            ([8.0, 123.0, -6.0], [1.0, 0.0, 1.0]),
        ] {
            let start = r.membership(&x, &lambda).unwrap();
            assert!(start < tau, "{x:?} already a member ({start})");
            let p = r.project(&x, &lambda, &cfg).unwrap();
            assert!(p.reached, "{x:?}: {p:?}");
            assert!(p.membership >= tau);
            let f = r.membership(p.point.as_slice(), &lambda).unwrap();
            assert!(f >= tau && (f - p.membership).abs() < 1e-15);
            // Just inside the boundary, not deep inside.
            assert!(f < 1.01 * tau, "{f}");
            assert!(p.iterations >= 1 && p.iterations < 200, "{}", p.iterations);
            if lambda[1] == 0.0 {
                assert_eq!(p.point[1], x[1]);
            }
            // Deterministic.
            assert_eq!(p, r.project(&x, &lambda, &cfg).unwrap());
            // Eq. 7 at the projected point.
            let a = r.adapt(&x, &lambda, &cfg).unwrap();
            assert_eq!(a.projection, p);
            assert_eq!(
                a.conditional,
                r.condition_reliable(p.point.as_slice(), &lambda).unwrap()
            );
        }
        // A member is returned unchanged.
        let x = [0.0, 0.0, 0.0];
        let p = r.project(&x, &[1.0; 3], &cfg).unwrap();
        assert_eq!(p.iterations, 0);
        assert!(p.reached);
        assert_eq!(p.point.as_slice(), &x);
    }

    #[test]
    fn eq7_covariance_differs_from_the_mixture_covariance() {
        let g = mixture();
        let r = Gmr::new(&g, &[0], &[1, 2, 3, 4]).unwrap();
        // Where two components share the responsibility most evenly.
        let second = |x: f64| {
            let mut h = r.condition(&[x]).unwrap().responsibilities;
            h.sort_by(|a, b| b.total_cmp(a));
            h[1]
        };
        let x = (-40..=50)
            .map(|i| f64::from(i) * 0.1)
            .max_by(|a, b| second(*a).total_cmp(&second(*b)))
            .unwrap();
        assert!(second(x) > 0.2, "{}", second(x));
        let c = r.condition(&[x]).unwrap();
        let total = c.covariance();
        let eq7 = c.eq7_covariance();
        assert!((&total - &total.transpose()).amax() < 1e-15);
        // Law of total covariance ⪰ the within-component part ⪰ the β²-weighted one.
        let within: DMatrix<f64> = c
            .responsibilities
            .iter()
            .zip(&c.covariances)
            .map(|(h, s)| s * *h)
            .sum();
        for m in [&total - &within, &within - &eq7] {
            let eig = m.symmetric_eigen().eigenvalues;
            assert!(eig.min() > -1e-12, "{eig}");
        }
        assert!((total - eq7).amax() > 1e-3);
    }

    #[test]
    fn reliability_is_eq3() {
        assert_eq!(reliability(0.1, 0.2, 1.2).unwrap(), 0.0);
        assert_eq!(reliability(0.2, 0.2, 1.2).unwrap(), 0.0);
        assert!((reliability(0.7, 0.2, 1.2).unwrap() - 0.5).abs() < 1e-15);
        assert_eq!(reliability(1.2, 0.2, 1.2).unwrap(), 1.0);
        assert_eq!(reliability(5.0, 0.2, 1.2).unwrap(), 1.0);
        assert!(reliability(f64::NAN, 0.2, 1.2).is_err());
        assert!(reliability(0.5, 1.0, 1.0).is_err());
        assert!(reliability(0.5, 0.0, f64::INFINITY).is_err());
    }

    #[test]
    fn bad_inputs_are_errors() {
        let g = mixture();
        let dim = |r: Result<Gmr, LearnError>| {
            matches!(
                r,
                Err(LearnError::InvalidParameter {
                    name: "indices" | "outputs",
                    ..
                })
            )
        };
        assert!(dim(Gmr::new(&g, &[0, 1], &[])));
        assert!(dim(Gmr::new(&g, &[0, 5], &[1])));
        assert!(dim(Gmr::new(&g, &[0, 1], &[1, 2])));
        assert!(dim(Gmr::new(&g, &[0, 0], &[1])));
        let mut bad = g.clone();
        bad.weights[0] = 0.9;
        assert!(Gmr::new(&bad, &[0], &[1]).is_err());
        let mut nan = g.clone();
        nan.means[1][2] = f64::NAN;
        assert!(matches!(
            Gmr::new(&nan, &[0], &[1]),
            Err(LearnError::NonFinite(_))
        ));

        let r = Gmr::new(&g, &[0, 1], &[2, 3]).unwrap();
        assert!(matches!(
            r.condition(&[1.0]),
            Err(LearnError::Dimension { .. })
        ));
        assert!(matches!(
            r.condition(&[1.0, f64::NAN]),
            Err(LearnError::NonFinite(_))
        ));
        assert!(matches!(
            r.condition(&[1.0, f64::INFINITY]),
            Err(LearnError::NonFinite(_))
        ));
        assert!(matches!(
            r.condition_reliable(&[1.0, 0.0], &[1.0]),
            Err(LearnError::Dimension { .. })
        ));
        for l in [f64::NAN, -0.1, 1.5] {
            assert!(matches!(
                r.condition_reliable(&[1.0, 0.0], &[1.0, l]),
                Err(LearnError::InvalidParameter { name: "lambda", .. })
            ));
            assert!(r.membership(&[1.0, 0.0], &[l, 1.0]).is_err());
            assert!(r.membership_gradient(&[1.0, 0.0], &[l, 1.0]).is_err());
        }
        assert!(r.membership(&[f64::NAN, 0.0], &[1.0; 2]).is_err());
        let cfg = ProjectionConfig::default();
        assert!(r.project(&[f64::NAN, 0.0], &[1.0; 2], &cfg).is_err());
        for bad in [
            ProjectionConfig { delta: 0.0, ..cfg },
            ProjectionConfig {
                delta: f64::NAN,
                ..cfg
            },
            ProjectionConfig { armijo: 1.0, ..cfg },
        ] {
            assert!(matches!(
                r.project(&[9.0, 9.0], &[1.0; 2], &bad),
                Err(LearnError::InvalidParameter { .. })
            ));
        }
        assert!(group_reliabilities(3, &[&[0, 1]], &[0.5, 0.5]).is_err());
        assert!(group_reliabilities(3, &[&[0, 3]], &[0.5]).is_err());
        assert!(group_reliabilities(3, &[&[0, 1], &[1]], &[0.5, 0.5]).is_err());
        assert!(group_reliabilities(3, &[&[0]], &[f64::NAN]).is_err());
    }

    #[test]
    fn zero_weight_components_take_no_part() {
        let mut g = mixture();
        g.weights = vec![0.6, 0.4, 0.0];
        let r = Gmr::new(&g, &[0, 1], &[2]).unwrap();
        // At the zero-weight component's mean.
        let x = [g.means[2][0], g.means[2][1]];
        let c = r.condition(&x).unwrap();
        assert_eq!(c.responsibilities[2], 0.0);
        assert!((c.responsibilities.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        assert!(r.membership(&x, &[1.0; 2]).unwrap() < 1.0);
    }
}
