//! Full-covariance Gaussian mixtures fitted by expectation–maximisation, with scikit-learn's
//! `GaussianMixture(covariance_type="full")` semantics, for the distributed "fit" work items (one
//! EM restart = one work item, [`fit_restart`]) and GMM/GMR grasp adaptation.
//!
//! Data are a `DMatrix<f64>` whose **rows are samples** and columns features (`n × d`).
//!
//! # Semantics (those of scikit-learn 1.x, checked by `tests/gmm_sklearn.rs`)
//! * One iteration is an E-step on the current parameters, then an M-step. The *lower bound* of
//!   an iteration is the mean per-sample log-likelihood of the parameters its E-step used (for
//!   maximum-likelihood EM the lower bound is the log-likelihood itself). EM stops after the first
//!   iteration whose lower bound changed by less than [`EmConfig::tol`] in absolute value
//!   (`converged`), or after [`EmConfig::max_iter`] iterations. The first iteration compares
//!   with −∞, so it never converges.
//! * M-step: `N_c = Σ_i r_ic + 10 ε` (ε = `f64::EPSILON`, as scikit-learn, so that a
//!   component with no responsibility gets a finite mean), `μ_c = Σ_i r_ic x_i / N_c`,
//!   `Σ_c = Σ_i r_ic (x_i − μ_c)(x_i − μ_c)ᵀ / N_c + reg_covar · I`, `w_c = N_c / Σ_c' N_c'`.
//! * The returned model is the one after the last M-step, and [`EmFit::log_likelihood`] is the
//!   total log-likelihood of that model (scikit-learn's `score(X) · n`), not the last lower
//!   bound. With `max_iter = 0` the initial model is returned unchanged (0 iterations, not
//!   converged).
//! * Log densities use the Cholesky factor `L` of each covariance:
//!   `ln N(x; μ, Σ) = −½ (d ln 2π + ‖L⁻¹(x − μ)‖²) − Σ_j ln L_jj`, combined across components by
//!   log-sum-exp.
//! * A covariance that is no longer positive definite after an M-step (an ill-defined empirical
//!   covariance, e.g. a component collapsed on fewer than `d + 1` points with `reg_covar = 0`) is
//!   an error, as in scikit-learn: increase `reg_covar`.
//!
//! # Initialisation (ours; scikit-learn's `init_params="k-means++"` differs)
//! [`kmeans_pp`] draws `k` data points by k-means++ (the first uniformly, each next one with
//! probability proportional to its squared distance to the nearest point drawn so far; no
//! greedy local trials) from a caller-seeded ChaCha8 stream. [`init_from_means`] hard-assigns
//! each sample to its nearest mean and takes the clusters' weights, means and (biased)
//! covariances, plus `reg_covar · I` — scikit-learn's own k-means initialisation step. Passing
//! that model's weights, means and inverse covariances to scikit-learn as `weights_init`,
//! `means_init` and `precisions_init` reproduces our fit.
//!
//! # Determinism
//! Every loop runs in a fixed order (no BLAS, no threads), so the same data, initial model and
//! configuration give the same fit bit for bit on one machine; [`fit_restart`] is a pure
//! function of `(data, k, seed, cfg)` there. The inner loops (`em_kernels`) use AVX2 and fused
//! multiply–add when the CPU has them, so machines with and without them (and machines with
//! different libm builds, for `exp` and `ln`) may differ in the last bits (about 1e-13).

use nalgebra::{Cholesky, DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::em_kernels::{self, Blocked, Scratch};
use crate::error::LearnError;

/// `ln 2π`.
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// scikit-learn's floor on each component's responsibility mass (`10 · eps`).
const NK_FLOOR: f64 = 10.0 * f64::EPSILON;

/// Tolerance on `Σ w_c = 1` in [`Gmm::validate`].
const WEIGHT_SUM_TOL: f64 = 1e-9;

/// Relative tolerance on covariance symmetry in [`Gmm::validate`].
const SYMMETRY_TOL: f64 = 1e-9;

/// A Gaussian mixture with full covariances: `p(x) = Σ_c w_c N(x; μ_c, Σ_c)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gmm {
    /// Mixing weights `w_c ≥ 0`, summing to 1.
    pub weights: Vec<f64>,
    /// Component means, each of length `d`.
    pub means: Vec<DVector<f64>>,
    /// Component covariances, each `d × d`, symmetric positive definite.
    pub covariances: Vec<DMatrix<f64>>,
}

impl Gmm {
    /// The dimension `d` of the samples (that of the first mean; 0 for an empty mixture).
    pub fn dim(&self) -> usize {
        self.means.first().map_or(0, |m| m.len())
    }

    /// The number of components `k`.
    pub fn k(&self) -> usize {
        self.weights.len()
    }

    /// Checks the model: at least one component, `d ≥ 1`, consistent lengths and shapes, finite
    /// entries, weights non-negative and summing to 1 within 1e-9, covariances symmetric
    /// (within 1e-9 of their largest entry) and positive definite (a Cholesky factorisation
    /// exists).
    pub fn validate(&self) -> Result<(), LearnError> {
        self.validate_shapes()?;
        for cov in &self.covariances {
            cholesky_factor(cov).ok_or(LearnError::InvalidParameter {
                name: "covariances",
                reason: "a covariance is not positive definite (Cholesky failed)",
            })?;
        }
        Ok(())
    }

    /// Everything [`Gmm::validate`] checks except positive definiteness.
    fn validate_shapes(&self) -> Result<(), LearnError> {
        let k = self.k();
        if k == 0 {
            return Err(LearnError::InvalidParameter {
                name: "gmm",
                reason: "a mixture needs at least one component",
            });
        }
        if self.means.len() != k {
            return Err(LearnError::Dimension {
                what: "gmm means (one per weight)",
                expected: k,
                got: self.means.len(),
            });
        }
        if self.covariances.len() != k {
            return Err(LearnError::Dimension {
                what: "gmm covariances (one per weight)",
                expected: k,
                got: self.covariances.len(),
            });
        }
        let d = self.dim();
        if d == 0 {
            return Err(LearnError::InvalidParameter {
                name: "gmm",
                reason: "the means have dimension 0",
            });
        }
        for m in &self.means {
            if m.len() != d {
                return Err(LearnError::Dimension {
                    what: "gmm mean length",
                    expected: d,
                    got: m.len(),
                });
            }
        }
        for c in &self.covariances {
            for got in [c.nrows(), c.ncols()] {
                if got != d {
                    return Err(LearnError::Dimension {
                        what: "gmm covariance rows/columns",
                        expected: d,
                        got,
                    });
                }
            }
        }
        if self.weights.iter().any(|w| !w.is_finite()) {
            return Err(LearnError::NonFinite("gmm weights"));
        }
        if self.means.iter().any(|m| m.iter().any(|v| !v.is_finite())) {
            return Err(LearnError::NonFinite("gmm means"));
        }
        if self
            .covariances
            .iter()
            .any(|c| c.iter().any(|v| !v.is_finite()))
        {
            return Err(LearnError::NonFinite("gmm covariances"));
        }
        if self.weights.iter().any(|&w| w < 0.0) {
            return Err(LearnError::InvalidParameter {
                name: "weights",
                reason: "mixing weights must be non-negative",
            });
        }
        if (self.weights.iter().sum::<f64>() - 1.0).abs() > WEIGHT_SUM_TOL {
            return Err(LearnError::InvalidParameter {
                name: "weights",
                reason: "mixing weights must sum to 1 (within 1e-9)",
            });
        }
        for c in &self.covariances {
            let scale = c.amax().max(f64::MIN_POSITIVE);
            for a in 0..d {
                for b in 0..a {
                    if (c[(a, b)] - c[(b, a)]).abs() > SYMMETRY_TOL * scale {
                        return Err(LearnError::InvalidParameter {
                            name: "covariances",
                            reason: "a covariance is not symmetric",
                        });
                    }
                }
            }
        }
        Ok(())
    }
}

/// EM settings; the defaults are scikit-learn's `GaussianMixture` defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmConfig {
    /// Maximum number of EM iterations (E-step + M-step). Default 100.
    pub max_iter: u32,
    /// Convergence threshold on the absolute change of the mean per-sample log-likelihood lower
    /// bound between iterations. Default 1e-3. 0 runs all `max_iter` iterations.
    pub tol: f64,
    /// Added to every covariance diagonal in each M-step (and by [`init_from_means`]), keeping
    /// covariances positive definite. Default 1e-6 (in the data's units squared).
    pub reg_covar: f64,
}

impl Default for EmConfig {
    fn default() -> Self {
        EmConfig {
            max_iter: 100,
            tol: 1e-3,
            reg_covar: 1e-6,
        }
    }
}

impl EmConfig {
    /// Checks that `tol` and `reg_covar` are finite and non-negative.
    pub fn validate(&self) -> Result<(), LearnError> {
        if !(self.tol.is_finite() && self.tol >= 0.0) {
            return Err(LearnError::InvalidParameter {
                name: "tol",
                reason: "must be finite and non-negative",
            });
        }
        check_reg_covar(self.reg_covar)
    }
}

/// The result of one EM run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EmFit {
    /// The model after the last M-step.
    pub gmm: Gmm,
    /// Total (summed over samples) log-likelihood of `gmm` on the data.
    pub log_likelihood: f64,
    /// EM iterations run (the converging one included).
    pub iterations: u32,
    /// Whether the lower bound changed by less than `tol` before `max_iter` was reached.
    pub converged: bool,
}

/// Total log-likelihood `Σ_i ln Σ_c w_c N(x_i; μ_c, Σ_c)` of the rows of `data` under `g`.
///
/// Errors: an invalid model ([`Gmm::validate`]), invalid data (see [`kmeans_pp`]), or data whose
/// column count is not `g.dim()`. A zero-weight component contributes nothing; if every
/// component has zero density at a sample the result is −∞.
pub fn log_likelihood(g: &Gmm, data: &DMatrix<f64>) -> Result<f64, LearnError> {
    let (n, d) = check_data(data)?;
    g.validate_shapes()?;
    check_model_dim(g, d)?;
    let prepared = prepare(g, not_spd_input())?;
    let mut work = Work::new(n, d, g.k());
    Ok(work.e_step(&Blocked::new(data.as_slice(), d), &g.means, &prepared))
}

/// k-means++ seeding: `k` rows of `data`, the first drawn uniformly, each next one with
/// probability proportional to its squared Euclidean distance to the nearest row drawn so far,
/// from `ChaCha8Rng::seed_from_u64(seed)`. When every remaining row coincides with a drawn one
/// (fewer than `k` distinct rows) the next is drawn uniformly, so the result may repeat a point.
///
/// Errors: `data` with no rows ([`LearnError::NotEnough`]) or no columns, NaN or infinite
/// entries ([`LearnError::NonFinite`]), `k = 0` ([`LearnError::InvalidParameter`]), `k > n`
/// ([`LearnError::NotEnough`]).
pub fn kmeans_pp(
    data: &DMatrix<f64>,
    k: usize,
    seed: u64,
) -> Result<Vec<DVector<f64>>, LearnError> {
    let (n, d) = check_data(data)?;
    check_k(k, n)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let first = rng.random_range(0..n);
    let mut centers = vec![row(data, first)];
    // Squared distance of each row to its nearest center so far.
    let mut nearest = vec![0.0; n];
    sq_distances(data, &centers[0], &mut nearest);
    let mut scratch = vec![0.0; n];
    while centers.len() < k {
        let total: f64 = nearest.iter().sum();
        let pick = if total > 0.0 && total.is_finite() {
            let target = rng.random::<f64>() * total;
            let mut acc = 0.0;
            let mut pick = None;
            for (i, &w) in nearest.iter().enumerate() {
                acc += w;
                if acc > target && w > 0.0 {
                    pick = Some(i);
                    break;
                }
            }
            // Rounding can leave `acc ≤ target` at the end: take the last row with weight.
            pick.or_else(|| nearest.iter().rposition(|&w| w > 0.0))
                .unwrap_or(0)
        } else {
            rng.random_range(0..n)
        };
        let c = row(data, pick);
        sq_distances(data, &c, &mut scratch);
        for (a, &b) in nearest.iter_mut().zip(&scratch) {
            *a = a.min(b);
        }
        centers.push(c);
    }
    debug_assert!(centers.iter().all(|c| c.len() == d));
    Ok(centers)
}

/// The mixture of the hard clusters of `means`: each row of `data` goes to its nearest mean
/// (squared Euclidean distance, ties to the lower index); each non-empty cluster gives a
/// component with scikit-learn's M-step formulas on 0/1 responsibilities (weight ∝ its count,
/// its sample mean, its biased sample covariance `+ reg_covar · I`).
///
/// An **empty cluster** keeps its given mean, takes the covariance of all the data (biased)
/// `+ reg_covar · I`, and the weight of one sample (weights `∝ max(count, 1)`, renormalised), so
/// that EM can still move it.
///
/// Errors: invalid data (see [`kmeans_pp`]), no means or more means than rows, means of the
/// wrong length or non-finite, `reg_covar` negative or non-finite.
pub fn init_from_means(
    data: &DMatrix<f64>,
    means: &[DVector<f64>],
    reg_covar: f64,
) -> Result<Gmm, LearnError> {
    let (n, d) = check_data(data)?;
    let k = means.len();
    check_k(k, n)?;
    check_reg_covar(reg_covar)?;
    for m in means {
        if m.len() != d {
            return Err(LearnError::Dimension {
                what: "initial mean length (data columns)",
                expected: d,
                got: m.len(),
            });
        }
        if m.iter().any(|v| !v.is_finite()) {
            return Err(LearnError::NonFinite("initial means"));
        }
    }
    // Hard assignment.
    let mut best = vec![f64::INFINITY; n];
    let mut label = vec![0usize; n];
    let mut dist = vec![0.0; n];
    for (c, m) in means.iter().enumerate() {
        sq_distances(data, m, &mut dist);
        for i in 0..n {
            if dist[i] < best[i] {
                best[i] = dist[i];
                label[i] = c;
            }
        }
    }
    let mut work = Work::new(n, d, k);
    work.resp.fill(0.0);
    let mut counts = vec![0usize; k];
    for (i, &c) in label.iter().enumerate() {
        work.resp[(i, c)] = 1.0;
        counts[c] += 1;
    }
    let mut g = Gmm {
        weights: vec![0.0; k],
        means: means.to_vec(),
        covariances: vec![DMatrix::zeros(d, d); k],
    };
    work.m_step(data, reg_covar, &mut g);
    if counts.contains(&0) {
        // The covariance of all the data: the same M-step with every responsibility 1.
        let mut whole = Gmm {
            weights: vec![1.0],
            means: vec![DVector::zeros(d)],
            covariances: vec![DMatrix::zeros(d, d)],
        };
        let mut all = Work::new(n, d, 1);
        all.resp.fill(1.0);
        all.m_step(data, reg_covar, &mut whole);
        for (c, &count) in counts.iter().enumerate() {
            if count == 0 {
                g.means[c] = means[c].clone();
                g.covariances[c] = whole.covariances[0].clone();
            }
            g.weights[c] = count.max(1) as f64;
        }
        let total: f64 = g.weights.iter().sum();
        for w in &mut g.weights {
            *w /= total;
        }
    }
    Ok(g)
}

/// EM from `init` (see the module documentation for the exact semantics).
///
/// Errors: invalid data (see [`kmeans_pp`]), an invalid `init` ([`Gmm::validate`]) or one whose
/// dimension is not the data's, more components than rows, an invalid `cfg`
/// ([`EmConfig::validate`]), a covariance that loses positive definiteness during EM
/// (increase `reg_covar`), or a sample with zero density under every component.
pub fn em(data: &DMatrix<f64>, init: &Gmm, cfg: &EmConfig) -> Result<EmFit, LearnError> {
    let (n, d) = check_data(data)?;
    cfg.validate()?;
    init.validate_shapes()?;
    check_model_dim(init, d)?;
    check_k(init.k(), n)?;
    let mut g = init.clone();
    let mut work = Work::new(n, d, g.k());
    let blocked = Blocked::new(data.as_slice(), d);
    let mut prepared = prepare(&g, not_spd_input())?;
    let mut lower_bound = f64::NEG_INFINITY;
    let mut iterations = 0;
    let mut converged = false;
    for it in 1..=cfg.max_iter {
        let previous = lower_bound;
        let total = work.e_step(&blocked, &g.means, &prepared);
        if !total.is_finite() {
            return Err(zero_density());
        }
        work.m_step(data, cfg.reg_covar, &mut g);
        prepared = prepare(&g, not_spd_em())?;
        lower_bound = total / n as f64;
        iterations = it;
        if (lower_bound - previous).abs() < cfg.tol {
            converged = true;
            break;
        }
    }
    let log_likelihood = work.e_step(&blocked, &g.means, &prepared);
    Ok(EmFit {
        gmm: g,
        log_likelihood,
        iterations,
        converged,
    })
}

/// One EM restart: [`kmeans_pp`]`(data, k, seed)`, then [`init_from_means`] with
/// `cfg.reg_covar`, then [`em`]. A pure function of its arguments.
pub fn fit_restart(
    data: &DMatrix<f64>,
    k: usize,
    seed: u64,
    cfg: &EmConfig,
) -> Result<EmFit, LearnError> {
    cfg.validate()?;
    let means = kmeans_pp(data, k, seed)?;
    let init = init_from_means(data, &means, cfg.reg_covar)?;
    em(data, &init, cfg)
}

/// Free parameters of a `k`-component full-covariance mixture in `d` dimensions:
/// `k·d(d+1)/2` covariance entries, `k·d` mean entries and `k − 1` weights (0 for `k = 0`).
pub fn free_parameters(k: usize, d: usize) -> usize {
    (k * (d * (d + 1) / 2 + d + 1)).saturating_sub(1)
}

/// Bayesian information criterion `−2·ll + p·ln n` of a model with total log-likelihood
/// `total_ll` on `n` samples, `p` = [`free_parameters`]`(k, d)` (scikit-learn's
/// `GaussianMixture.bic`). Lower is better.
pub fn bic(total_ll: f64, n: usize, k: usize, d: usize) -> f64 {
    -2.0 * total_ll + free_parameters(k, d) as f64 * (n as f64).ln()
}

// ---------------------------------------------------------------------------------------------

/// Per-component quantities of one E-step.
struct Prepared {
    /// `L⁻ᵀ` (upper triangular), `L` the Cholesky factor of the covariance: scikit-learn's
    /// `precisions_cholesky_`.
    prec_chol: DMatrix<f64>,
    /// `ln w_c + ln det L⁻¹ − ½ d ln 2π`.
    offset: f64,
}

/// Reusable buffers of one EM run (allocated once; the per-sample loops allocate nothing).
struct Work {
    /// `n × k`: weighted log densities, then responsibilities `r_ic` after an E-step.
    resp: DMatrix<f64>,
    scratch: Scratch,
}

impl Work {
    fn new(n: usize, d: usize, k: usize) -> Self {
        Work {
            resp: DMatrix::zeros(n, k),
            scratch: Scratch::new(d),
        }
    }

    /// E-step on the data in the kernels' block layout (made once per fit): leaves the
    /// responsibilities in `resp` and returns the total log-likelihood.
    fn e_step(&mut self, x: &Blocked, means: &[DVector<f64>], prepared: &[Prepared]) -> f64 {
        let n = self.resp.nrows();
        let k = means.len();
        for c in 0..k {
            em_kernels::log_densities(
                x,
                means[c].as_slice(),
                prepared[c].prec_chol.as_slice(),
                prepared[c].offset,
                self.resp.column_mut(c).as_mut_slice(),
                &mut self.scratch,
            );
        }
        em_kernels::responsibilities(self.resp.as_mut_slice(), n, &mut self.scratch)
    }

    /// M-step from the responsibilities in `resp`, written into `g` (its means and covariances
    /// are overwritten in place).
    fn m_step(&mut self, data: &DMatrix<f64>, reg_covar: f64, g: &mut Gmm) {
        let d = data.ncols();
        let k = g.k();
        for c in 0..k {
            let nk = self.resp.column(c).iter().sum::<f64>() + NK_FLOOR;
            let mean = &mut g.means[c];
            em_kernels::weighted_sums(
                data.as_slice(),
                self.resp.column(c).as_slice(),
                mean.as_mut_slice(),
            );
            *mean /= nk;
            let cov = &mut g.covariances[c];
            em_kernels::scatter(
                data.as_slice(),
                d,
                g.means[c].as_slice(),
                self.resp.column(c).as_slice(),
                cov.as_mut_slice(),
                &mut self.scratch,
            );
            *cov /= nk;
            for a in 0..d {
                cov[(a, a)] += reg_covar;
            }
            g.weights[c] = nk;
        }
        let total: f64 = g.weights.iter().sum();
        for w in &mut g.weights {
            *w /= total;
        }
    }
}

/// The lower Cholesky factor of `cov`, if it is positive definite.
fn cholesky_factor(cov: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let l = Cholesky::new(cov.clone())?.l();
    // nalgebra accepts tiny positive pivots; a zero or non-finite pivot is not positive definite.
    l.diagonal()
        .iter()
        .all(|v| v.is_finite() && *v > 0.0)
        .then_some(l)
}

/// Per-component E-step quantities of `g`; `on_fail` when a covariance is not positive definite.
fn prepare(g: &Gmm, on_fail: LearnError) -> Result<Vec<Prepared>, LearnError> {
    let d = g.dim();
    let half_d_ln_2pi = 0.5 * d as f64 * LN_2PI;
    g.covariances
        .iter()
        .zip(&g.weights)
        .map(|(cov, &w)| {
            let l = cholesky_factor(cov).ok_or_else(|| on_fail.clone())?;
            let l_inv = l
                .solve_lower_triangular(&DMatrix::identity(d, d))
                .ok_or_else(|| on_fail.clone())?;
            let ln_det_l: f64 = l.diagonal().iter().map(|v| v.ln()).sum();
            Ok(Prepared {
                prec_chol: l_inv.transpose(),
                offset: w.ln() - ln_det_l - half_d_ln_2pi,
            })
        })
        .collect()
}

fn not_spd_input() -> LearnError {
    LearnError::InvalidParameter {
        name: "covariances",
        reason: "a covariance is not positive definite (Cholesky failed)",
    }
}

fn not_spd_em() -> LearnError {
    LearnError::InvalidParameter {
        name: "reg_covar",
        reason: "a component's covariance lost positive definiteness in an M-step \
                 (ill-defined empirical covariance); increase reg_covar",
    }
}

fn zero_density() -> LearnError {
    LearnError::NonFinite("EM log-likelihood: a sample has zero density under every component")
}

/// `(n, d)` of valid data: at least one row and one column, all entries finite.
fn check_data(data: &DMatrix<f64>) -> Result<(usize, usize), LearnError> {
    let (n, d) = data.shape();
    if d == 0 {
        return Err(LearnError::InvalidParameter {
            name: "data",
            reason: "has no columns (d = 0); rows are samples, columns features",
        });
    }
    if n == 0 {
        return Err(LearnError::NotEnough("data has no rows (no samples)"));
    }
    if data.iter().any(|v| !v.is_finite()) {
        return Err(LearnError::NonFinite("data (NaN or infinite entry)"));
    }
    Ok((n, d))
}

fn check_k(k: usize, n: usize) -> Result<(), LearnError> {
    if k == 0 {
        return Err(LearnError::InvalidParameter {
            name: "k",
            reason: "a mixture needs at least one component (k = 0)",
        });
    }
    if k > n {
        return Err(LearnError::NotEnough(
            "fewer samples (data rows) than mixture components (k > n)",
        ));
    }
    Ok(())
}

fn check_reg_covar(reg_covar: f64) -> Result<(), LearnError> {
    if !(reg_covar.is_finite() && reg_covar >= 0.0) {
        return Err(LearnError::InvalidParameter {
            name: "reg_covar",
            reason: "must be finite and non-negative",
        });
    }
    Ok(())
}

fn check_model_dim(g: &Gmm, d: usize) -> Result<(), LearnError> {
    if g.dim() != d {
        return Err(LearnError::Dimension {
            what: "model dimension (data columns)",
            expected: d,
            got: g.dim(),
        });
    }
    Ok(())
}

fn row(data: &DMatrix<f64>, i: usize) -> DVector<f64> {
    data.row(i).transpose()
}

/// `out[i] = ‖x_i − c‖²`, column by column (contiguous in nalgebra's column-major storage).
fn sq_distances(data: &DMatrix<f64>, c: &DVector<f64>, out: &mut [f64]) {
    out.fill(0.0);
    for (j, &cj) in c.iter().enumerate() {
        for (o, &x) in out.iter_mut().zip(data.column(j).iter()) {
            let t = x - cj;
            *o += t * t;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Standard normal draws (Box–Muller) from a ChaCha8 stream.
    fn normals(rng: &mut ChaCha8Rng, count: usize) -> Vec<f64> {
        (0..count)
            .map(|_| {
                let u: f64 = 1.0 - rng.random::<f64>();
                let v: f64 = rng.random();
                (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
            })
            .collect()
    }

    /// Three planted 2-D clusters, 100 samples each.
    fn three_blobs(seed: u64) -> DMatrix<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let centers = [[0.0, 0.0], [4.0, 1.0], [1.0, 5.0]];
        let mut rows = Vec::new();
        for c in centers {
            let z = normals(&mut rng, 200);
            for i in 0..100 {
                rows.push(c[0] + 0.8 * z[2 * i]);
                rows.push(c[1] + 0.5 * z[2 * i] + 0.6 * z[2 * i + 1]);
            }
        }
        DMatrix::from_row_slice(300, 2, &rows)
    }

    fn single(mean: DVector<f64>, cov: DMatrix<f64>) -> Gmm {
        Gmm {
            weights: vec![1.0],
            means: vec![mean],
            covariances: vec![cov],
        }
    }

    #[test]
    fn single_gaussian_log_likelihood_matches_the_closed_form() {
        let mean = DVector::from_vec(vec![0.5, -1.0, 2.0]);
        let a = DMatrix::from_row_slice(3, 3, &[1.0, 0.2, 0.0, 0.3, 0.7, 0.1, -0.2, 0.4, 1.5]);
        let cov: DMatrix<f64> = &a * a.transpose() + DMatrix::identity(3, 3) * 0.1;
        let data = DMatrix::from_row_slice(
            4,
            3,
            &[
                0.0, 0.0, 0.0, 1.0, -2.0, 3.0, 0.5, -1.0, 2.0, -3.0, 4.0, 0.25,
            ],
        );
        let inv = cov.clone().try_inverse().unwrap();
        let det = cov.determinant();
        let expected: f64 = (0..4)
            .map(|i| {
                let x = data.row(i).transpose() - &mean;
                let q = (x.transpose() * &inv * &x)[(0, 0)];
                -0.5 * (3.0 * (2.0 * std::f64::consts::PI).ln() + det.ln() + q)
            })
            .sum();
        let got = log_likelihood(&single(mean, cov), &data).unwrap();
        assert!(
            (got - expected).abs() < 1e-12 * expected.abs(),
            "{got} vs {expected}"
        );
    }

    #[test]
    fn two_equal_components_are_one_gaussian() {
        let data = three_blobs(1);
        let mean = DVector::from_vec(vec![1.0, 2.0]);
        let cov = DMatrix::from_row_slice(2, 2, &[3.0, 0.5, 0.5, 2.0]);
        let one = log_likelihood(&single(mean.clone(), cov.clone()), &data).unwrap();
        let two = Gmm {
            weights: vec![0.25, 0.75],
            means: vec![mean.clone(), mean],
            covariances: vec![cov.clone(), cov],
        };
        let got = log_likelihood(&two, &data).unwrap();
        assert!((got - one).abs() < 1e-9 * one.abs());
    }

    #[test]
    fn em_never_decreases_the_log_likelihood() {
        // reg_covar = 0: then every M-step is the exact maximiser and EM is monotone.
        let data = three_blobs(2);
        let means = kmeans_pp(&data, 3, 7).unwrap();
        let init = init_from_means(&data, &means, 0.0).unwrap();
        let mut previous = log_likelihood(&init, &data).unwrap();
        for it in 1..=40 {
            let cfg = EmConfig {
                max_iter: it,
                tol: 0.0,
                reg_covar: 0.0,
            };
            let fit = em(&data, &init, &cfg).unwrap();
            assert_eq!(fit.iterations, it);
            assert!(!fit.converged);
            assert!(
                fit.log_likelihood >= previous - 1e-10 * previous.abs(),
                "iteration {it}: {} < {previous}",
                fit.log_likelihood
            );
            previous = fit.log_likelihood;
        }
        // And with the defaults it converges and still improves on the initial model.
        let fit = em(&data, &init, &EmConfig::default()).unwrap();
        assert!(fit.converged);
        assert!(fit.log_likelihood >= log_likelihood(&init, &data).unwrap());
        fit.gmm.validate().unwrap();
    }

    #[test]
    fn fit_restart_is_deterministic_and_finds_the_clusters() {
        let data = three_blobs(3);
        let cfg = EmConfig::default();
        let a = fit_restart(&data, 3, 11, &cfg).unwrap();
        let b = fit_restart(&data, 3, 11, &cfg).unwrap();
        assert_eq!(a, b);
        let mut found: Vec<[f64; 2]> = a.gmm.means.iter().map(|m| [m[0], m[1]]).collect();
        found.sort_by(|p, q| p[0].total_cmp(&q[0]));
        for (m, c) in found.iter().zip([[0.0, 0.0], [1.0, 5.0], [4.0, 1.0]]) {
            assert!((m[0] - c[0]).hypot(m[1] - c[1]) < 0.3, "{m:?} vs {c:?}");
        }
        // The serialised model round-trips.
        let json = serde_json::to_string(&a).unwrap();
        let back: EmFit = serde_json::from_str(&json).unwrap();
        assert_eq!(back, a);
    }

    #[test]
    fn max_iter_zero_returns_the_initial_model() {
        let data = three_blobs(4);
        let init = init_from_means(&data, &kmeans_pp(&data, 2, 0).unwrap(), 1e-6).unwrap();
        let cfg = EmConfig {
            max_iter: 0,
            ..EmConfig::default()
        };
        let fit = em(&data, &init, &cfg).unwrap();
        assert_eq!(fit.gmm, init);
        assert_eq!(fit.iterations, 0);
        assert!(!fit.converged);
        assert_eq!(fit.log_likelihood, log_likelihood(&init, &data).unwrap());
    }

    #[test]
    fn kmeans_pp_is_deterministic_and_draws_distinct_rows() {
        let data = three_blobs(5);
        let a = kmeans_pp(&data, 5, 42).unwrap();
        assert_eq!(a, kmeans_pp(&data, 5, 42).unwrap());
        assert_ne!(a, kmeans_pp(&data, 5, 43).unwrap());
        for (i, c) in a.iter().enumerate() {
            assert!((0..data.nrows()).any(|r| data.row(r).transpose() == *c));
            for o in &a[..i] {
                assert_ne!(c, o);
            }
        }
    }

    #[test]
    fn init_from_means_handles_an_empty_cluster() {
        let data = DMatrix::from_row_slice(4, 1, &[0.0, 1.0, 10.0, 11.0]);
        let means = [
            DVector::from_vec(vec![0.5]),
            DVector::from_vec(vec![10.5]),
            DVector::from_vec(vec![100.0]),
        ];
        let g = init_from_means(&data, &means, 1e-6).unwrap();
        g.validate().unwrap();
        assert_eq!(g.weights, vec![2.0 / 5.0, 2.0 / 5.0, 1.0 / 5.0]);
        assert!((g.means[0][0] - 0.5).abs() < 1e-12);
        assert!((g.covariances[0][(0, 0)] - (0.25 + 1e-6)).abs() < 1e-12);
        assert_eq!(g.means[2][0], 100.0);
        // Data variance: mean 5.5, deviations ±5.5 and ±4.5.
        let var = (2.0 * 5.5f64.powi(2) + 2.0 * 4.5f64.powi(2)) / 4.0;
        assert!((g.covariances[2][(0, 0)] - (var + 1e-6)).abs() < 1e-9);
        em(&data, &g, &EmConfig::default()).unwrap();
    }

    #[test]
    fn bic_counts_sklearn_parameters() {
        assert_eq!(free_parameters(1, 1), 2);
        assert_eq!(free_parameters(3, 2), 3 * 3 + 3 * 2 + 2);
        assert_eq!(free_parameters(4, 19), 4 * 190 + 4 * 19 + 3);
        assert_eq!(free_parameters(0, 3), 0);
        let b = bic(-100.0, 50, 2, 2);
        assert!((b - (200.0 + 11.0 * 50f64.ln())).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_an_error() {
        let data = three_blobs(6);
        let cfg = EmConfig::default();
        let mut nan = data.clone();
        nan[(5, 1)] = f64::NAN;
        let mut inf = data.clone();
        inf[(0, 0)] = f64::INFINITY;
        for bad in [&nan, &inf] {
            assert!(matches!(
                kmeans_pp(bad, 2, 0),
                Err(LearnError::NonFinite(_))
            ));
            assert!(matches!(
                fit_restart(bad, 2, 0, &cfg),
                Err(LearnError::NonFinite(_))
            ));
        }
        assert!(matches!(
            kmeans_pp(&data, 0, 0),
            Err(LearnError::InvalidParameter { name: "k", .. })
        ));
        assert!(matches!(
            kmeans_pp(&data, 301, 0),
            Err(LearnError::NotEnough(_))
        ));
        assert!(kmeans_pp(&data, 300, 0).is_ok());
        let no_columns = DMatrix::<f64>::zeros(10, 0);
        assert!(matches!(
            fit_restart(&no_columns, 1, 0, &cfg),
            Err(LearnError::InvalidParameter { name: "data", .. })
        ));
        let no_rows = DMatrix::<f64>::zeros(0, 2);
        assert!(matches!(
            fit_restart(&no_rows, 1, 0, &cfg),
            Err(LearnError::NotEnough(_))
        ));

        let good = init_from_means(&data, &kmeans_pp(&data, 2, 0).unwrap(), 1e-6).unwrap();
        // Wrong dimension.
        let wide = DMatrix::<f64>::zeros(10, 3);
        assert!(matches!(
            em(&wide, &good, &cfg),
            Err(LearnError::Dimension { .. })
        ));
        assert!(matches!(
            log_likelihood(&good, &wide),
            Err(LearnError::Dimension { .. })
        ));
        // More components than samples.
        let tiny = data.rows(0, 1).into_owned();
        assert!(matches!(
            em(&tiny, &good, &cfg),
            Err(LearnError::NotEnough(_))
        ));
        // Invalid models.
        let mut w = good.clone();
        w.weights[0] += 1e-6;
        assert!(matches!(
            w.validate(),
            Err(LearnError::InvalidParameter {
                name: "weights",
                ..
            })
        ));
        assert!(em(&data, &w, &cfg).is_err());
        let mut neg = good.clone();
        neg.covariances[1][(0, 0)] = -1.0;
        assert!(matches!(
            neg.validate(),
            Err(LearnError::InvalidParameter {
                name: "covariances",
                ..
            })
        ));
        assert!(em(&data, &neg, &cfg).is_err());
        assert!(log_likelihood(&neg, &data).is_err());
        let mut asym = good.clone();
        asym.covariances[0][(0, 1)] += 0.1;
        assert!(asym.validate().is_err());
        let mut nan_mean = good.clone();
        nan_mean.means[0][1] = f64::NAN;
        assert!(matches!(nan_mean.validate(), Err(LearnError::NonFinite(_))));
        let mut short = good.clone();
        short.covariances.pop();
        assert!(matches!(
            short.validate(),
            Err(LearnError::Dimension { .. })
        ));
        // Invalid configurations.
        for bad in [
            EmConfig { tol: -1.0, ..cfg },
            EmConfig {
                tol: f64::NAN,
                ..cfg
            },
            EmConfig {
                reg_covar: -1e-6,
                ..cfg
            },
        ] {
            assert!(matches!(
                em(&data, &good, &bad),
                Err(LearnError::InvalidParameter { .. })
            ));
        }
        assert!(init_from_means(&data, &[], 1e-6).is_err());
        assert!(init_from_means(&data, &[DVector::zeros(3)], 1e-6).is_err());
        // A collapsed component without regularisation is an error, not a panic.
        let dup = DMatrix::from_row_slice(4, 2, &[0.0, 0.0, 0.0, 0.0, 5.0, 5.0, 6.0, 7.0]);
        let init = init_from_means(
            &dup,
            &[
                DVector::from_vec(vec![0.0, 0.0]),
                DVector::from_vec(vec![5.5, 6.0]),
            ],
            1e-3,
        )
        .unwrap();
        let cfg0 = EmConfig {
            reg_covar: 0.0,
            ..cfg
        };
        assert!(matches!(
            em(&dup, &init, &cfg0),
            Err(LearnError::InvalidParameter {
                name: "reg_covar",
                ..
            })
        ));
    }
}
