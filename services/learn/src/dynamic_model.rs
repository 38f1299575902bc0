//! Dynamic models of grasp controllers in the (ε, ε̇) phase plane (seed 000 Sec. 4.2).
//!
//! A model `θ = (K, ε₀, σ²)` predicts `ε̇ = −K (ε − ε₀)` with Gaussian noise of variance σ², and
//! is valid only in a bounded domain `D_k`. Models are fitted one per controller run, and a new
//! model closer than δ to an existing one of the same controller is merged into it.
//!
//! # Choices (the paper leaves them open)
//! * **Pieces** (optional, [`MergeConfig::bands_per_decade`]): a run is cut where ε crosses a
//!   band edge (decades of ε by default in the haptic experiment), and each piece is fitted,
//!   bounded and merged as its own model — the paper's "union of models, each valid only in a
//!   bounded domain". A whole-run model's domain spans the run's whole ε range, so membership
//!   says which kind of run this is but not how far along it is; pieces say both. Pieces of
//!   different bands never merge.
//! * **Fit**: ordinary least squares of ε̇ on ε (`ε̇ = a + b ε`, `K = −b`, `ε₀ = a/K`), from
//!   running co-moments (Welford), so that runs merge exactly by pooling statistics (Chan et al.).
//!   `σ² = SSR/(n − 2)`, floored at [`SIGMA2_MIN`]. A run with fewer than 3 points, no spread in
//!   ε (variance below 1e-18), or `|K| <` [`K_MIN`] gives an **equilibrium model**: `K = 0`,
//!   `ε₀ = mean ε`, `σ² = mean ε̇²` — the paper's native "ε̇ ≈ 0" convergence model.
//! * **Domain** `D_k`: the bounding box of the fitted observations, widened on each side by
//!   [`DOMAIN_MARGIN`] (10%) of its width, plus [`EPS_MARGIN_ABS`] in ε and `3σ` in ε̇ (so that
//!   the noise band of the fit lies inside). Outside `D_k` the membership density is 0.
//! * **Normaliser** `L = ∫_{D_k} (2πσ²)^{-1/2} exp(−ξ²/2σ²) dε dε̇` (closed form through
//!   `∫Φ = xΦ(x) + φ(x)`), so that each model's membership is a probability density over its
//!   own domain and integrates to 1: a model with a wide domain pays for it (Bayesian Occam), and
//!   densities of different models are comparable in [`crate::membership`].
//! * **Merging**: distance `d(θ_j, θ_k) = √((ΔK / s_K)² + (Δε₀ / s_ε)²)` with the scales of
//!   [`MergeConfig`] (defaults `s_K = 0.1`, `s_ε = 0.1`, `δ = 1`: models whose rate differs by
//!   less than 0.1 per probe and equilibrium by less than 0.1 in ε are one model). σ² is left out
//!   on purpose: it measures noise, not dynamics. A candidate is merged into the nearest existing
//!   model of its controller with `d < δ` (ties: the lower id); merged statistics are pooled and
//!   refitted, the domain is refitted from the pooled bounding box, and merging repeats while the
//!   grown model is within δ of another (the lower id survives). Order of absorption is commit
//!   order, so a library is a pure function of the run sequence.

use nalgebra::Vector2;
use prehend_protocol::grasp::{ContactSubset, TracePoint};
use serde::{Deserialize, Serialize};

use crate::error::LearnError;

/// Floor of σ² (σ ≥ 1e-4 in ε̇ units), so that noiseless runs keep a finite density.
pub const SIGMA2_MIN: f64 = 1e-8;
/// Rates below this count as zero (equilibrium model).
pub const K_MIN: f64 = 1e-9;
/// Relative widening of the domain box on each side.
pub const DOMAIN_MARGIN: f64 = 0.1;
/// Absolute widening of the domain's ε-interval on each side.
pub const EPS_MARGIN_ABS: f64 = 1e-3;

/// Running first and second moments of (ε, ε̇) and their bounding box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitStats {
    pub n: u64,
    pub mean_e: f64,
    pub mean_d: f64,
    /// Σ (ε − mean ε)²
    pub m2_ee: f64,
    /// Σ (ε − mean ε)(ε̇ − mean ε̇)
    pub m2_ed: f64,
    /// Σ (ε̇ − mean ε̇)²
    pub m2_dd: f64,
    pub e_min: f64,
    pub e_max: f64,
    pub d_min: f64,
    pub d_max: f64,
}

impl Default for FitStats {
    fn default() -> Self {
        Self {
            n: 0,
            mean_e: 0.0,
            mean_d: 0.0,
            m2_ee: 0.0,
            m2_ed: 0.0,
            m2_dd: 0.0,
            e_min: f64::INFINITY,
            e_max: f64::NEG_INFINITY,
            d_min: f64::INFINITY,
            d_max: f64::NEG_INFINITY,
        }
    }
}

impl FitStats {
    /// Statistics of a sequence of observations `(ε, ε̇)`. Non-finite observations are an error.
    pub fn from_observations(obs: &[Vector2<f64>]) -> Result<Self, LearnError> {
        let mut s = Self::default();
        for o in obs {
            s.push(o.x, o.y)?;
        }
        Ok(s)
    }

    /// Add one observation (Welford's update).
    pub fn push(&mut self, e: f64, d: f64) -> Result<(), LearnError> {
        if !e.is_finite() || !d.is_finite() {
            return Err(LearnError::NonFinite("observation (ε, ε̇)"));
        }
        self.n += 1;
        let n = self.n as f64;
        let de = e - self.mean_e;
        let dd = d - self.mean_d;
        self.mean_e += de / n;
        self.mean_d += dd / n;
        self.m2_ee += de * (e - self.mean_e);
        self.m2_ed += de * (d - self.mean_d);
        self.m2_dd += dd * (d - self.mean_d);
        self.e_min = self.e_min.min(e);
        self.e_max = self.e_max.max(e);
        self.d_min = self.d_min.min(d);
        self.d_max = self.d_max.max(d);
        Ok(())
    }

    /// Pool two sets of statistics (Chan et al.'s parallel update).
    pub fn merge(&self, o: &Self) -> Self {
        if self.n == 0 {
            return *o;
        }
        if o.n == 0 {
            return *self;
        }
        let (na, nb) = (self.n as f64, o.n as f64);
        let n = na + nb;
        let de = o.mean_e - self.mean_e;
        let dd = o.mean_d - self.mean_d;
        Self {
            n: self.n + o.n,
            mean_e: self.mean_e + de * nb / n,
            mean_d: self.mean_d + dd * nb / n,
            m2_ee: self.m2_ee + o.m2_ee + de * de * na * nb / n,
            m2_ed: self.m2_ed + o.m2_ed + de * dd * na * nb / n,
            m2_dd: self.m2_dd + o.m2_dd + dd * dd * na * nb / n,
            e_min: self.e_min.min(o.e_min),
            e_max: self.e_max.max(o.e_max),
            d_min: self.d_min.min(o.d_min),
            d_max: self.d_max.max(o.d_max),
        }
    }
}

/// The bounded domain `D_k` of a model: an axis-aligned box in (ε, ε̇).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Domain {
    pub eps_lo: f64,
    pub eps_hi: f64,
    pub eps_dot_lo: f64,
    pub eps_dot_hi: f64,
}

impl Domain {
    pub fn contains(&self, e: f64, d: f64) -> bool {
        e >= self.eps_lo && e <= self.eps_hi && d >= self.eps_dot_lo && d <= self.eps_dot_hi
    }
}

/// Fitted parameters `θ = (K, ε₀, σ²)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Theta {
    pub k: f64,
    pub eps0: f64,
    pub sigma2: f64,
}

impl Theta {
    /// Predicted ε̇ at ε: `−K (ε − ε₀)`.
    pub fn predict(&self, e: f64) -> f64 {
        -self.k * (e - self.eps0)
    }
}

/// Least-squares fit of θ from statistics; errors on empty statistics.
pub fn fit(stats: &FitStats) -> Result<Theta, LearnError> {
    if stats.n == 0 {
        return Err(LearnError::NotEnough("no observations to fit"));
    }
    let n = stats.n as f64;
    let equilibrium = || Theta {
        k: 0.0,
        eps0: stats.mean_e,
        sigma2: (stats.m2_dd / n + stats.mean_d * stats.mean_d).max(SIGMA2_MIN),
    };
    if stats.n < 3 || stats.m2_ee <= 1e-18 {
        return Ok(equilibrium());
    }
    let b = stats.m2_ed / stats.m2_ee;
    let a = stats.mean_d - b * stats.mean_e;
    let k = -b;
    if k.abs() < K_MIN {
        return Ok(equilibrium());
    }
    let ssr = (stats.m2_dd - b * stats.m2_ed).max(0.0);
    Ok(Theta {
        k,
        eps0: a / k,
        sigma2: (ssr / (n - 2.0)).max(SIGMA2_MIN),
    })
}

/// The domain of a fit (see the module docs for the margins).
pub fn domain_of(stats: &FitStats, theta: &Theta) -> Domain {
    let we = (stats.e_max - stats.e_min).max(0.0);
    let wd = (stats.d_max - stats.d_min).max(0.0);
    let me = DOMAIN_MARGIN * we + EPS_MARGIN_ABS;
    let md = DOMAIN_MARGIN * wd + 3.0 * theta.sigma2.sqrt();
    Domain {
        eps_lo: stats.e_min - me,
        eps_hi: stats.e_max + me,
        eps_dot_lo: stats.d_min - md,
        eps_dot_hi: stats.d_max + md,
    }
}

/// Standard normal CDF via erfc (Numerical Recipes' Chebyshev fit, |relative error| < 1.2e-7 —
/// ample for a normaliser; std has no erf).
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

fn normal_pdf(x: f64) -> f64 {
    (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

/// `∫_{ε_lo}^{ε_hi} Φ((c − ε̇̂(ε))/σ) dε` for the line `ε̇̂ = a + b ε`.
fn integral_cdf(c: f64, a: f64, b: f64, sigma: f64, e_lo: f64, e_hi: f64) -> f64 {
    let u = |e: f64| (c - a - b * e) / sigma;
    let (u_lo, u_hi) = (u(e_lo), u(e_hi));
    if (u_hi - u_lo).abs() < 1e-4 {
        // Nearly constant integrand: midpoint rule (error below 1e-4·φ relative).
        return normal_cdf(0.5 * (u_lo + u_hi)) * (e_hi - e_lo);
    }
    let g = |x: f64| x * normal_cdf(x) + normal_pdf(x);
    // du/dε = −b/σ.
    -(sigma / b) * (g(u_hi) - g(u_lo))
}

/// The normaliser `L` of a model over its domain (see the module docs). Positive for any
/// non-empty domain.
pub fn normaliser(theta: &Theta, d: &Domain) -> f64 {
    let sigma = theta.sigma2.sqrt();
    let b = -theta.k;
    let a = theta.k * theta.eps0;
    let l = integral_cdf(d.eps_dot_hi, a, b, sigma, d.eps_lo, d.eps_hi)
        - integral_cdf(d.eps_dot_lo, a, b, sigma, d.eps_lo, d.eps_hi);
    // Guard against round-off on tiny domains; never divide by zero.
    l.max(1e-300)
}

/// Identifier of a model, unique within a [`ModelLibrary`].
pub type ModelId = u32;

/// One dynamic model of one controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DynamicModel {
    pub id: ModelId,
    pub controller: ContactSubset,
    pub theta: Theta,
    pub domain: Domain,
    /// Normaliser `L` of the membership density over `domain`.
    pub normaliser: f64,
    /// Pooled statistics of every run merged into this model.
    pub stats: FitStats,
    /// Number of runs merged into this model.
    pub runs: u32,
    /// Σ μ₀ and count over the merged runs that reported a finite μ₀ (to label attractors).
    pub mu0_sum: f64,
    pub mu0_count: u32,
    /// The ε band of the pieces it was fitted from ([`band_of`]); only models of one band
    /// merge.
    #[serde(default)]
    pub band: i32,
}

impl DynamicModel {
    /// Fit a model from statistics.
    pub fn from_stats(
        id: ModelId,
        controller: ContactSubset,
        stats: FitStats,
    ) -> Result<Self, LearnError> {
        let theta = fit(&stats)?;
        let domain = domain_of(&stats, &theta);
        Ok(Self {
            id,
            controller,
            theta,
            domain,
            normaliser: normaliser(&theta, &domain),
            stats,
            runs: 1,
            mu0_sum: 0.0,
            mu0_count: 0,
            band: 0,
        })
    }

    /// `ln M(θ, o)` (seed 000 Eq. 3), `−∞` outside the domain or for non-finite `o`.
    pub fn log_membership(&self, e: f64, d: f64) -> f64 {
        if !e.is_finite() || !d.is_finite() || !self.domain.contains(e, d) {
            return f64::NEG_INFINITY;
        }
        let xi = d - self.theta.predict(e);
        let s2 = self.theta.sigma2;
        -self.normaliser.ln() - 0.5 * (2.0 * std::f64::consts::PI * s2).ln() - xi * xi / (2.0 * s2)
    }

    /// `M(θ, o) = (1/L)(2πσ²)^{-1/2} exp(−ξ²/2σ²)` inside `D_k`, else 0.
    pub fn membership(&self, e: f64, d: f64) -> f64 {
        self.log_membership(e, d).exp()
    }

    /// The prediction line `ε̇ = −K(ε − ε₀)` clipped to the domain box, as two (ε, ε̇) end points
    /// (for phase portraits); `None` when the line misses the box.
    pub fn segment(&self) -> Option<[(f64, f64); 2]> {
        let d = &self.domain;
        let (a, b) = (self.theta.k * self.theta.eps0, -self.theta.k);
        let (mut lo, mut hi) = (d.eps_lo, d.eps_hi);
        if b == 0.0 {
            if a < d.eps_dot_lo || a > d.eps_dot_hi {
                return None;
            }
        } else {
            let e1 = (d.eps_dot_lo - a) / b;
            let e2 = (d.eps_dot_hi - a) / b;
            lo = lo.max(e1.min(e2));
            hi = hi.min(e1.max(e2));
        }
        (lo <= hi).then_some([(lo, a + b * lo), (hi, a + b * hi)])
    }

    /// Mean μ₀ of the merged runs that reported one.
    pub fn mu0_mean(&self) -> Option<f64> {
        (self.mu0_count > 0).then(|| self.mu0_sum / self.mu0_count as f64)
    }

    fn absorb(&mut self, other: &DynamicModel) -> Result<(), LearnError> {
        let stats = self.stats.merge(&other.stats);
        let mut merged = DynamicModel::from_stats(self.id, self.controller, stats)?;
        merged.runs = self.runs + other.runs;
        merged.mu0_sum = self.mu0_sum + other.mu0_sum;
        merged.mu0_count = self.mu0_count + other.mu0_count;
        merged.band = self.band;
        *self = merged;
        Ok(())
    }
}

/// Merging rule parameters (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MergeConfig {
    /// Scale of K in the distance.
    pub k_scale: f64,
    /// Scale of ε₀ in the distance.
    pub eps0_scale: f64,
    /// Merge when the scaled distance is below this.
    pub delta: f64,
    /// Piecewise models: each run is cut where its ε crosses a band edge (`bands_per_decade`
    /// bands per decade of ε, see [`band_of`]) and every piece is fitted as its own model, so
    /// each model's domain is one stretch of the trajectory. 0 = one model per run.
    pub bands_per_decade: u32,
}

impl Default for MergeConfig {
    fn default() -> Self {
        Self {
            k_scale: 0.1,
            eps0_scale: 0.1,
            delta: 1.0,
            bands_per_decade: 0,
        }
    }
}

impl MergeConfig {
    /// Scaled parameter distance between two models.
    pub fn distance(&self, a: &Theta, b: &Theta) -> f64 {
        let dk = (a.k - b.k) / self.k_scale;
        let de = (a.eps0 - b.eps0) / self.eps0_scale;
        (dk * dk + de * de).sqrt()
    }

    fn validate(&self) -> Result<(), LearnError> {
        for (name, v) in [
            ("k_scale", self.k_scale),
            ("eps0_scale", self.eps0_scale),
            ("delta", self.delta),
        ] {
            if !v.is_finite() || v <= 0.0 {
                return Err(LearnError::InvalidParameter {
                    name,
                    reason: "must be finite and > 0",
                });
            }
        }
        Ok(())
    }
}

/// ε below this shares the lowest band (ε = 0 has no logarithm).
pub const BAND_FLOOR: f64 = 1e-4;

/// The ε band of an observation: `⌊log₁₀(max(ε, BAND_FLOOR)) · bands_per_decade⌋`; 0 for
/// everything when bands are off.
pub fn band_of(eps: f64, bands_per_decade: u32) -> i32 {
    if bands_per_decade == 0 {
        return 0;
    }
    log_band(eps, bands_per_decade, BAND_FLOOR) as i32
}

/// `⌊per_decade · log₁₀(max(ε, floor))⌋`: the band arithmetic shared by the model pieces
/// ([`band_of`]) and the policy state ([`crate::qlearning::eps_band`]).
pub fn log_band(eps: f64, per_decade: u32, floor: f64) -> f64 {
    (f64::from(per_decade) * eps.max(floor).log10()).floor()
}

/// One controller run's observations, ready to fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunTrace {
    pub controller: ContactSubset,
    /// `(ε, ε̇)` per probe.
    pub observations: Vec<Vector2<f64>>,
    /// μ₀ at the run's end, if it was finite (labels the model's attractor).
    pub mu0: Option<f64>,
}

/// Split a grasp trial's trace into one [`RunTrace`] per controller segment.
/// `controllers` is the trial spec's controller list (`TracePoint::controller` indexes it).
/// The first point of every segment is dropped: its ε̇ is 0 by convention (no previous probe),
/// not a measurement. `mu0` labels the last segment only (the final grasp). Points with an
/// unknown controller index are an error.
pub fn split_trace(
    trace: &[TracePoint],
    controllers: &[ContactSubset],
    mu0: Option<f64>,
) -> Result<Vec<RunTrace>, LearnError> {
    let mut runs: Vec<RunTrace> = Vec::new();
    let mut last: Option<u8> = None;
    for p in trace {
        let Some(&ctrl) = controllers.get(p.controller as usize) else {
            return Err(LearnError::Unknown {
                what: "controller index in trace",
                id: p.controller as u64,
            });
        };
        if last != Some(p.controller) {
            runs.push(RunTrace {
                controller: ctrl,
                observations: Vec::new(),
                mu0: None,
            });
            last = Some(p.controller);
            continue;
        }
        if let Some(run) = runs.last_mut() {
            run.observations
                .push(Vector2::new(p.epsilon, p.epsilon_dot));
        }
    }
    if let Some(run) = runs.last_mut() {
        run.mu0 = mu0.filter(|m| m.is_finite());
    }
    runs.retain(|r| !r.observations.is_empty());
    Ok(runs)
}

/// Every controller's model set.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ModelLibrary {
    pub config: MergeConfig,
    /// All models, in order of creation (ids ascending).
    pub models: Vec<DynamicModel>,
    pub next_id: ModelId,
    /// Runs absorbed (including merged ones).
    pub runs_absorbed: u64,
}

impl ModelLibrary {
    pub fn new(config: MergeConfig) -> Result<Self, LearnError> {
        config.validate()?;
        Ok(Self {
            config,
            models: Vec::new(),
            next_id: 0,
            runs_absorbed: 0,
        })
    }

    /// The model set `M(π)` of one controller, ids ascending.
    pub fn set(&self, controller: ContactSubset) -> impl Iterator<Item = &DynamicModel> {
        self.models
            .iter()
            .filter(move |m| m.controller == controller)
    }

    pub fn get(&self, id: ModelId) -> Option<&DynamicModel> {
        self.models.iter().find(|m| m.id == id)
    }

    /// Fit one run and add it, merging per the module docs (with bands on, each band piece is
    /// fitted and merged on its own, in trajectory order). Returns the id of the model that now
    /// holds the run's last piece (its attractor). Empty or non-finite runs are errors and
    /// change nothing.
    pub fn absorb(&mut self, run: &RunTrace) -> Result<ModelId, LearnError> {
        if run
            .observations
            .iter()
            .any(|o| !o.x.is_finite() || !o.y.is_finite())
        {
            return Err(LearnError::NonFinite("observation (ε, ε̇)"));
        }
        let bpd = self.config.bands_per_decade;
        let mut pieces: Vec<RunTrace> = Vec::new();
        let mut last_band = None;
        for o in &run.observations {
            let b = band_of(o.x, bpd);
            if last_band != Some(b) {
                pieces.push(RunTrace {
                    controller: run.controller,
                    observations: Vec::new(),
                    mu0: None,
                });
                last_band = Some(b);
            }
            if let Some(p) = pieces.last_mut() {
                p.observations.push(*o);
            }
        }
        let Some(last) = pieces.last_mut() else {
            return Err(LearnError::NotEnough("no observations to fit"));
        };
        last.mu0 = run.mu0;
        self.runs_absorbed += 1;
        let mut id = 0;
        for p in &pieces {
            id = self.absorb_piece(p, band_of(p.observations[0].x, bpd))?;
        }
        Ok(id)
    }

    fn absorb_piece(&mut self, run: &RunTrace, band: i32) -> Result<ModelId, LearnError> {
        let stats = FitStats::from_observations(&run.observations)?;
        let mut cand = DynamicModel::from_stats(self.next_id, run.controller, stats)?;
        cand.band = band;
        if let Some(m) = run.mu0.filter(|m| m.is_finite()) {
            cand.mu0_sum = m;
            cand.mu0_count = 1;
        }
        let Some(target) = self.nearest(&cand, None) else {
            let id = cand.id;
            self.models.push(cand);
            self.next_id += 1;
            return Ok(id);
        };
        self.models[target].absorb(&cand)?;
        // The grown model may now be within δ of another: merge into the lower id, repeat.
        let mut current = target;
        while let Some(other) = self.nearest(&self.models[current].clone(), Some(current)) {
            let (keep, drop) = if self.models[current].id < self.models[other].id {
                (current, other)
            } else {
                (other, current)
            };
            let dropped = self.models[drop].clone();
            self.models[keep].absorb(&dropped)?;
            self.models.remove(drop);
            current = if drop < keep { keep - 1 } else { keep };
        }
        Ok(self.models[current].id)
    }

    /// Index of the nearest model of `cand`'s controller within δ (ties: lowest id).
    fn nearest(&self, cand: &DynamicModel, skip: Option<usize>) -> Option<usize> {
        let mut best: Option<(f64, usize)> = None;
        for (i, m) in self.models.iter().enumerate() {
            if Some(i) == skip || m.controller != cand.controller || m.band != cand.band {
                continue;
            }
            let d = self.config.distance(&m.theta, &cand.theta);
            if d < self.config.delta && best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, i));
            }
        }
        best.map(|(_, i)| i)
    }
}
