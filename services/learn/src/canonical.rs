//! Canonical grasps (seed 004, part B, Eq. 11–15): mixtures whose components are products of a
//! position Gaussian, an orientation density (Watson or girdle, [`crate::axial`]) and an
//! eigengrasp Gaussian. They are fitted by EM from a seeded restart, and scored by ICL or BIC on
//! held-out data. One call of [`fit`] is one (candidate, restart) of the model selection. The
//! coordinator spreads these calls over workers and reduces them with [`select`].
//!
//! Conventions the paper leaves open (docs/canonical.md):
//! - ICL = BIC + 2·EN, with BIC = −2 ln L + p ln N and EN = −Σᵢⱼ rᵢⱼ ln rᵢⱼ, the entropy of
//!   the responsibilities. Lower is better. Both are computed on the data they score.
//! - Free parameters per component: position 3 + 6, Watson 4 (the axis ±u on S³ and κ), girdle
//!   5 (a plane in R⁴ and κ), fingers K + K(K+1)/2. There are M − 1 weights.
//! - A restart seeds M centres by k-means++ under a distance drawn from its seed: position (in
//!   units of the data's spread) plus 1 − (qᵀq′)², position alone, or orientation alone. Up to
//!   10 Lloyd rounds refine the hard clusters under that distance (centres: mean position,
//!   principal orientation axis), and EM starts from them. The G clusters where a girdle gains most likelihood over a Watson
//!   density become the girdle components.

use nalgebra::{Cholesky, DMatrix, DVector, Dyn, Matrix3, Vector3, Vector4};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::axial::{Girdle, Watson, scatter};

/// The demonstrated grasps, in the object's frame: one position, orientation and (optionally)
/// eigengrasp coordinate vector per sample.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspData {
    pub positions: Vec<Vector3<f64>>,
    pub orientations: Vec<Vector4<f64>>,
    /// One row of K eigengrasp coordinates per sample; `None` fits no finger model.
    pub fingers: Option<DMatrix<f64>>,
}

impl GraspData {
    pub fn len(&self) -> usize {
        self.positions.len()
    }
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
    /// K, the eigengrasp dimension (0 without a finger model).
    pub fn finger_dim(&self) -> usize {
        self.fingers.as_ref().map_or(0, |f| f.ncols())
    }

    fn check(&self) -> Result<(), LearnError> {
        let n = self.len();
        if self.orientations.len() != n {
            return Err(LearnError::Dimension {
                what: "orientations per position",
                expected: n,
                got: self.orientations.len(),
            });
        }
        if let Some(f) = &self.fingers
            && f.nrows() != n
        {
            return Err(LearnError::Dimension {
                what: "finger rows per position",
                expected: n,
                got: f.nrows(),
            });
        }
        let finite = self
            .positions
            .iter()
            .all(|x| x.iter().all(|v| v.is_finite()))
            && self
                .fingers
                .as_ref()
                .is_none_or(|f| f.iter().all(|v| v.is_finite()));
        if !finite {
            return Err(LearnError::NonFinite("grasp positions or fingers"));
        }
        // scatter() checks the orientations.
        scatter(&self.orientations, &vec![1.0; n]).map(|_| ())
    }

    fn finger(&self, i: usize) -> Option<DVector<f64>> {
        self.fingers.as_ref().map(|f| f.row(i).transpose())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Orientation {
    Watson(Watson),
    Girdle(Girdle),
}

impl Orientation {
    fn ln_density(&self, q: &Vector4<f64>) -> f64 {
        match self {
            Orientation::Watson(w) => w.ln_density(q),
            Orientation::Girdle(g) => g.ln_density(q),
        }
    }
    pub fn is_girdle(&self) -> bool {
        matches!(self, Orientation::Girdle(_))
    }
    fn refit(&self, scatter: &nalgebra::Matrix4<f64>) -> Orientation {
        match self {
            Orientation::Watson(_) => Orientation::Watson(Watson::fit(scatter)),
            Orientation::Girdle(_) => Orientation::Girdle(Girdle::fit(scatter)),
        }
    }
}

/// One canonical grasp: where the hand is, how it is turned, how its fingers are shaped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Component {
    pub weight: f64,
    pub position_mean: Vector3<f64>,
    pub position_cov: Matrix3<f64>,
    pub orientation: Orientation,
    /// Empty without a finger model.
    pub finger_mean: DVector<f64>,
    pub finger_cov: DMatrix<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspMixture {
    pub components: Vec<Component>,
}

/// A Gaussian's log density, ready to evaluate: its Cholesky factor and log normaliser.
struct GaussianEval {
    mean: DVector<f64>,
    chol: Cholesky<f64, Dyn>,
    ln_norm: f64,
}

impl GaussianEval {
    fn new(mean: DVector<f64>, cov: DMatrix<f64>) -> Result<GaussianEval, LearnError> {
        let d = mean.len() as f64;
        let chol = Cholesky::new(cov).ok_or(LearnError::InvalidParameter {
            name: "covariance",
            reason: "must be positive definite",
        })?;
        let ln_det: f64 = chol.l_dirty().diagonal().iter().map(|v| 2.0 * v.ln()).sum();
        Ok(GaussianEval {
            mean,
            chol,
            ln_norm: -0.5 * (d * (2.0 * std::f64::consts::PI).ln() + ln_det),
        })
    }
    fn ln_density(&self, x: &DVector<f64>) -> f64 {
        let z = self
            .chol
            .l_dirty()
            .solve_lower_triangular(&(x - &self.mean))
            .unwrap_or_else(|| DVector::from_element(x.len(), f64::INFINITY));
        self.ln_norm - 0.5 * z.norm_squared()
    }
}

struct ComponentEval {
    ln_weight: f64,
    position: GaussianEval,
    orientation: Orientation,
    finger: Option<GaussianEval>,
}

impl GraspMixture {
    fn evaluators(&self) -> Result<Vec<ComponentEval>, LearnError> {
        self.components
            .iter()
            .map(|c| {
                Ok(ComponentEval {
                    ln_weight: c.weight.ln(),
                    position: GaussianEval::new(
                        DVector::from_column_slice(c.position_mean.as_slice()),
                        DMatrix::from_column_slice(3, 3, c.position_cov.as_slice()),
                    )?,
                    orientation: c.orientation.clone(),
                    finger: if c.finger_mean.is_empty() {
                        None
                    } else {
                        Some(GaussianEval::new(
                            c.finger_mean.clone(),
                            c.finger_cov.clone(),
                        )?)
                    },
                })
            })
            .collect()
    }

    /// ln(wⱼ gⱼ(sample i)) for every component j.
    fn ln_joint(evals: &[ComponentEval], data: &GraspData, i: usize, out: &mut [f64]) {
        let x = DVector::from_column_slice(data.positions[i].as_slice());
        let a = data.finger(i);
        for (o, e) in out.iter_mut().zip(evals) {
            let mut v = e.ln_weight
                + e.position.ln_density(&x)
                + e.orientation.ln_density(&data.orientations[i]);
            if let (Some(f), Some(a)) = (&e.finger, &a) {
                v += f.ln_density(a);
            }
            *o = v;
        }
    }

    /// Responsibilities (one row per sample) and the total log-likelihood of `data`.
    pub fn responsibilities(&self, data: &GraspData) -> Result<(DMatrix<f64>, f64), LearnError> {
        let evals = self.evaluators()?;
        let m = evals.len();
        let mut r = DMatrix::zeros(data.len(), m);
        let mut row = vec![0.0; m];
        let mut total = 0.0;
        for i in 0..data.len() {
            Self::ln_joint(&evals, data, i, &mut row);
            let ln_p = crate::numerics::log_sum_exp(&row);
            if !ln_p.is_finite() {
                return Err(LearnError::NonFinite(
                    "a sample has zero density under every component",
                ));
            }
            total += ln_p;
            for (j, v) in row.iter().enumerate() {
                r[(i, j)] = (v - ln_p).exp();
            }
        }
        Ok((r, total))
    }

    /// Free parameters (see the module's conventions).
    pub fn free_parameters(&self) -> usize {
        let k = self.components.first().map_or(0, |c| c.finger_mean.len());
        let per_fingers = k + k * (k + 1) / 2;
        self.components
            .iter()
            .map(|c| 9 + per_fingers + if c.orientation.is_girdle() { 5 } else { 4 })
            .sum::<usize>()
            + self.components.len().saturating_sub(1)
    }

    /// ICL, BIC and log-likelihood of the mixture on `data`.
    pub fn score(&self, data: &GraspData) -> Result<Scores, LearnError> {
        let (r, ln_l) = self.responsibilities(data)?;
        let entropy: f64 = -r
            .iter()
            .filter(|&&v| v > 0.0)
            .map(|&v| v * v.ln())
            .sum::<f64>();
        let bic = -2.0 * ln_l + self.free_parameters() as f64 * (data.len() as f64).ln();
        Ok(Scores {
            ln_likelihood: ln_l,
            bic,
            icl: bic + 2.0 * entropy,
        })
    }

    /// The most responsible component of every sample (hard labels).
    pub fn labels(&self, data: &GraspData) -> Result<Vec<usize>, LearnError> {
        let (r, _) = self.responsibilities(data)?;
        Ok((0..r.nrows())
            .map(|i| {
                (0..r.ncols())
                    .max_by(|&a, &b| r[(i, a)].total_cmp(&r[(i, b)]))
                    .unwrap_or(0)
            })
            .collect())
    }

    /// Seed 004's weight filter: keep a mixture only if min wⱼ ≥ mean wⱼ / λ.
    pub fn passes_weight_filter(&self, lambda: f64) -> bool {
        let m = self.components.len() as f64;
        let min = self
            .components
            .iter()
            .map(|c| c.weight)
            .fold(f64::INFINITY, f64::min);
        min >= 1.0 / m / lambda
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    pub ln_likelihood: f64,
    pub bic: f64,
    pub icl: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmSettings {
    pub max_iter: usize,
    /// Stop when the log-likelihood gains less than this per sample.
    pub tol: f64,
    /// Added to every position variance (m²): a floor of 1 mm standard deviation by default.
    pub position_reg: f64,
    /// Added to every eigengrasp variance.
    pub finger_reg: f64,
}

impl Default for EmSettings {
    fn default() -> Self {
        EmSettings {
            max_iter: 300,
            tol: 1e-7,
            position_reg: 1e-6,
            finger_reg: 1e-6,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct CanonicalFit {
    pub mixture: GraspMixture,
    pub ln_likelihood: f64,
    pub iterations: usize,
    pub converged: bool,
}

/// One EM fit of `clusters` components, `girdles` of them girdles, from the restart `seed`.
pub fn fit(
    data: &GraspData,
    clusters: usize,
    girdles: usize,
    seed: u64,
    settings: &EmSettings,
) -> Result<CanonicalFit, LearnError> {
    data.check()?;
    if clusters == 0 || girdles > clusters {
        return Err(LearnError::InvalidParameter {
            name: "clusters",
            reason: "need at least one cluster and at most as many girdles as clusters",
        });
    }
    if data.len() < clusters * 2 {
        return Err(LearnError::NotEnough("two samples per cluster"));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let labels = seed_labels(data, clusters, &mut rng);
    fit_from_labels(data, &labels, clusters, girdles, settings)
}

/// EM from hard initial clusters `labels` (each below `clusters`); the `girdles` clusters where
/// a girdle gains most over a Watson density become the girdles. [`fit`] draws the labels
/// from its seed; a caller can start from known ones (the script's families, for a check).
pub fn fit_from_labels(
    data: &GraspData,
    labels: &[usize],
    clusters: usize,
    girdles: usize,
    settings: &EmSettings,
) -> Result<CanonicalFit, LearnError> {
    data.check()?;
    if labels.len() != data.len() || labels.iter().any(|&l| l >= clusters) || girdles > clusters {
        return Err(LearnError::InvalidParameter {
            name: "labels",
            reason: "one label below the cluster count per sample, and at most as many girdles as clusters",
        });
    }
    let mut r = DMatrix::zeros(data.len(), clusters);
    for (i, &l) in labels.iter().enumerate() {
        r[(i, l)] = 1.0;
    }
    // Girdle components: the hard clusters where a girdle beats a Watson density most.
    let gains: Vec<f64> = (0..clusters)
        .map(|j| {
            let w: Vec<f64> = (0..data.len()).map(|i| r[(i, j)]).collect();
            let a = scatter(&data.orientations, &w).ok();
            a.map_or(f64::NEG_INFINITY, |a| {
                let (gw, gg) = (Watson::fit(&a), Girdle::fit(&a));
                (0..data.len())
                    .filter(|&i| w[i] > 0.0)
                    .map(|i| {
                        gg.ln_density(&data.orientations[i]) - gw.ln_density(&data.orientations[i])
                    })
                    .sum()
            })
        })
        .collect();
    let mut order: Vec<usize> = (0..clusters).collect();
    order.sort_by(|&a, &b| gains[b].total_cmp(&gains[a]).then(a.cmp(&b)));
    let types: Vec<bool> = (0..clusters)
        .map(|j| order[..girdles].contains(&j))
        .collect();
    let initial: Vec<Orientation> = types
        .iter()
        .map(|&g| {
            let id = nalgebra::Matrix4::identity() / 4.0;
            if g {
                Orientation::Girdle(Girdle::fit(&id))
            } else {
                Orientation::Watson(Watson::fit(&id))
            }
        })
        .collect();
    let mut mixture = m_step(data, &r, &initial, None, settings)?;
    let mut last = f64::NEG_INFINITY;
    let mut converged = false;
    let mut iterations = 0;
    for _ in 0..settings.max_iter {
        iterations += 1;
        let (resp, ll) = mixture.responsibilities(data)?;
        if (ll - last) < settings.tol * data.len() as f64 {
            converged = true;
            // The returned mixture's own likelihood (it may have fallen a hair: regularisation).
            last = ll;
            break;
        }
        last = ll;
        r = resp;
        let kinds: Vec<Orientation> = mixture
            .components
            .iter()
            .map(|c| c.orientation.clone())
            .collect();
        mixture = m_step(data, &r, &kinds, Some(&mixture), settings)?;
    }
    if !converged {
        // Out of iterations: the last M-step came after the last likelihood.
        last = mixture.responsibilities(data)?.1;
    }
    Ok(CanonicalFit {
        mixture,
        ln_likelihood: last,
        iterations,
        converged,
    })
}

/// Weighted estimates of every component from responsibilities `r`. A component that lost all
/// its samples keeps its previous parameters with weight 0 (the weight filter then rejects the
/// mixture).
fn m_step(
    data: &GraspData,
    r: &DMatrix<f64>,
    kinds: &[Orientation],
    previous: Option<&GraspMixture>,
    settings: &EmSettings,
) -> Result<GraspMixture, LearnError> {
    let n = data.len();
    let k = data.finger_dim();
    let mut components = Vec::with_capacity(kinds.len());
    for (j, kind) in kinds.iter().enumerate() {
        let w: Vec<f64> = (0..n).map(|i| r[(i, j)]).collect();
        let nj: f64 = w.iter().sum();
        if nj < 1e-9 {
            let Some(prev) = previous else {
                return Err(LearnError::NotEnough("samples in every initial cluster"));
            };
            let mut c = prev.components[j].clone();
            c.weight = 0.0;
            components.push(c);
            continue;
        }
        let mean: Vector3<f64> = (0..n)
            .map(|i| data.positions[i] * w[i])
            .sum::<Vector3<f64>>()
            / nj;
        let mut cov = Matrix3::zeros();
        for (x, wi) in data.positions.iter().zip(&w) {
            let d = x - mean;
            cov += d * d.transpose() * *wi;
        }
        cov = cov / nj + Matrix3::identity() * settings.position_reg;
        let orientation = kind.refit(&scatter(&data.orientations, &w)?);
        let (finger_mean, finger_cov) = match &data.fingers {
            Some(f) => {
                let mut m = DVector::zeros(k);
                for (row, wi) in f.row_iter().zip(&w) {
                    m += row.transpose() * *wi;
                }
                m /= nj;
                let mut c = DMatrix::zeros(k, k);
                for (row, wi) in f.row_iter().zip(&w) {
                    let d = row.transpose() - &m;
                    c += &d * d.transpose() * *wi;
                }
                (m, c / nj + DMatrix::identity(k, k) * settings.finger_reg)
            }
            None => (DVector::zeros(0), DMatrix::zeros(0, 0)),
        };
        components.push(Component {
            weight: nj / n as f64,
            position_mean: mean,
            position_cov: cov,
            orientation,
            finger_mean,
            finger_cov,
        });
    }
    Ok(GraspMixture { components })
}

/// k-means++ seeding under the mixed distance, then nearest-centre labels.
fn seed_labels(data: &GraspData, clusters: usize, rng: &mut impl Rng) -> Vec<usize> {
    let n = data.len();
    let centroid: Vector3<f64> = data.positions.iter().sum::<Vector3<f64>>() / n as f64;
    let spread = (data
        .positions
        .iter()
        .map(|x| (x - centroid).norm_squared())
        .sum::<f64>()
        / n as f64)
        .sqrt()
        .max(1e-9);
    // Restarts differ in what the seeding looks at (chosen by the seed): position and
    // orientation, position alone, or orientation alone. Families that share an orientation
    // density and differ only in place (a hammer's handle stations) or the reverse (a rail's
    // overhand and underhand grasps) each get starts that separate them.
    let (wp, wo) = match rng.random_range(0..3) {
        0 => (1.0, 1.0),
        1 => (1.0, 0.0),
        _ => (0.0, 1.0),
    };
    let dist = |i: usize, c: usize| {
        wp * (data.positions[i] - data.positions[c]).norm_squared() / (spread * spread)
            + wo * (1.0 - data.orientations[i].dot(&data.orientations[c]).powi(2))
    };
    let mut centres = vec![rng.random_range(0..n)];
    let mut nearest: Vec<f64> = (0..n).map(|i| dist(i, centres[0])).collect();
    while centres.len() < clusters {
        let total: f64 = nearest.iter().sum();
        let next = if total > 0.0 {
            let mut pick = rng.random::<f64>() * total;
            let mut chosen = n - 1;
            for (i, d) in nearest.iter().enumerate() {
                if pick < *d {
                    chosen = i;
                    break;
                }
                pick -= d;
            }
            chosen
        } else {
            rng.random_range(0..n)
        };
        centres.push(next);
        for (i, d) in nearest.iter_mut().enumerate() {
            *d = d.min(dist(i, next));
        }
    }
    // Lloyd iterations under the same distance: centres become the cluster's mean position and
    // its principal orientation axis (the Watson axis of its scatter).
    let mut centre_pos: Vec<Vector3<f64>> = centres.iter().map(|&c| data.positions[c]).collect();
    let mut centre_ori: Vec<Vector4<f64>> = centres.iter().map(|&c| data.orientations[c]).collect();
    let nearest_centre = |i: usize, pos: &[Vector3<f64>], ori: &[Vector4<f64>]| {
        let d = |c: usize| {
            wp * (data.positions[i] - pos[c]).norm_squared() / (spread * spread)
                + wo * (1.0 - data.orientations[i].dot(&ori[c]).powi(2))
        };
        (0..clusters)
            .min_by(|&a, &b| d(a).total_cmp(&d(b)))
            .unwrap_or(0)
    };
    let mut labels: Vec<usize> = (0..n)
        .map(|i| nearest_centre(i, &centre_pos, &centre_ori))
        .collect();
    for _ in 0..LLOYD_ITERATIONS {
        for c in 0..clusters {
            let members: Vec<usize> = (0..n).filter(|&i| labels[i] == c).collect();
            if members.is_empty() {
                continue;
            }
            centre_pos[c] = members
                .iter()
                .map(|&i| data.positions[i])
                .sum::<Vector3<f64>>()
                / members.len() as f64;
            let w: Vec<f64> = (0..n)
                .map(|i| f64::from(u8::from(labels[i] == c)))
                .collect();
            if let Ok(a) = scatter(&data.orientations, &w) {
                centre_ori[c] = Watson::fit(&a).u;
            }
        }
        let next: Vec<usize> = (0..n)
            .map(|i| nearest_centre(i, &centre_pos, &centre_ori))
            .collect();
        if next == labels {
            break;
        }
        labels = next;
    }
    labels
}

/// Hard-clustering rounds between the k-means++ seeding and EM.
const LLOYD_ITERATIONS: usize = 10;

/// The adjusted Rand index of two labellings (Hubert & Arabie): 1 for identical partitions, about
/// 0 for independent ones.
pub fn adjusted_rand_index(a: &[usize], b: &[usize]) -> f64 {
    assert_eq!(a.len(), b.len(), "labellings of different lengths");
    let n = a.len();
    let (ka, kb) = (
        a.iter().max().map_or(0, |m| m + 1),
        b.iter().max().map_or(0, |m| m + 1),
    );
    let mut table = vec![vec![0u64; kb]; ka];
    for (&x, &y) in a.iter().zip(b) {
        table[x][y] += 1;
    }
    let pairs = |v: u64| (v * v.saturating_sub(1) / 2) as f64;
    let index: f64 = table.iter().flatten().map(|&v| pairs(v)).sum();
    let rows: f64 = table.iter().map(|r| pairs(r.iter().sum())).sum();
    let cols: f64 = (0..kb)
        .map(|j| pairs(table.iter().map(|r| r[j]).sum()))
        .sum();
    let total = pairs(n as u64);
    let expected = rows * cols / total;
    let max = 0.5 * (rows + cols);
    if (max - expected).abs() < 1e-12 {
        return 1.0;
    }
    (index - expected) / (max - expected)
}

/// One mixture shape of the model selection: M clusters, G of them girdles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Candidate {
    pub clusters: usize,
    pub girdles: usize,
}

/// Every candidate with 1..=max_clusters clusters and any number of girdles: 65 for M = 10.
pub fn candidates(max_clusters: usize) -> Vec<Candidate> {
    (1..=max_clusters)
        .flat_map(|clusters| (0..=clusters).map(move |girdles| Candidate { clusters, girdles }))
        .collect()
}

/// What one (candidate, restart) fit reports for the selection: its criterion (ICL, or BIC for
/// that baseline) on each validation set, and whether it passes the weight filter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RestartScore {
    pub candidate: Candidate,
    pub restart: u32,
    pub validation1: f64,
    pub validation2: f64,
    pub passes_filter: bool,
}

/// Seed 004's selection: per candidate, the restart with the best (lowest) criterion on
/// validation set 1; candidates whose best restart fails the weight filter are dropped (unless
/// `filter` is off); the winner has the best criterion on validation set 2. Ties go to the
/// lower restart, then the smaller candidate, so the choice depends only on the scores, never
/// on the order they arrived in.
pub fn select(scores: &[RestartScore], filter: bool) -> Option<RestartScore> {
    let mut best: std::collections::BTreeMap<Candidate, RestartScore> = Default::default();
    for s in scores.iter().filter(|s| s.validation1.is_finite()) {
        best.entry(s.candidate)
            .and_modify(|b| {
                if (s.validation1, s.restart) < (b.validation1, b.restart) {
                    *b = *s;
                }
            })
            .or_insert(*s);
    }
    best.into_values()
        .filter(|s| !filter || s.passes_filter)
        .filter(|s| s.validation2.is_finite())
        .min_by(|a, b| {
            a.validation2
                .total_cmp(&b.validation2)
                .then(a.candidate.cmp(&b.candidate))
        })
}

/// One selection rule: the paper's and its baselines.
pub struct Selection {
    pub name: &'static str,
    pub fingers: bool,
    pub bic: bool,
    pub filter: bool,
    pub keep: fn(&Candidate) -> bool,
}

pub const SELECTIONS: [Selection; 6] = [
    Selection {
        name: "ICL + weight filter (the paper)",
        fingers: true,
        bic: false,
        filter: true,
        keep: |_| true,
    },
    Selection {
        name: "BIC instead of ICL",
        fingers: true,
        bic: true,
        filter: true,
        keep: |_| true,
    },
    Selection {
        name: "no weight filter",
        fingers: true,
        bic: false,
        filter: false,
        keep: |_| true,
    },
    Selection {
        name: "Watson only",
        fingers: true,
        bic: false,
        filter: true,
        keep: |c| c.girdles == 0,
    },
    Selection {
        name: "girdle only",
        fingers: true,
        bic: false,
        filter: true,
        keep: |c| c.girdles == c.clusters,
    },
    Selection {
        name: "no finger model",
        fingers: false,
        bic: false,
        filter: true,
        keep: |_| true,
    },
];

/// One (candidate, restart) of the selection, as a worker runs it: the fit on the training
/// set, scored on both validation sets by ICL and by BIC.
#[derive(Debug, Clone, PartialEq)]
pub struct RestartOutcome {
    pub candidate: Candidate,
    pub restart: u32,
    pub icl: [f64; 2],
    pub bic: [f64; 2],
    pub passes_filter: bool,
    pub fit: CanonicalFit,
}

impl RestartOutcome {
    /// Its score for [`select`] under ICL (`bic` false) or BIC.
    pub fn score(&self, bic: bool) -> RestartScore {
        let [v1, v2] = if bic { self.bic } else { self.icl };
        RestartScore {
            candidate: self.candidate,
            restart: self.restart,
            validation1: v1,
            validation2: v2,
            passes_filter: self.passes_filter,
        }
    }
}

/// The restart seed of (candidate, restart) in an experiment seeded `seed`: the same wherever
/// the fit runs.
pub fn restart_seed(seed: u64, candidate: Candidate, restart: u32) -> u64 {
    crate::seed::splitmix64(
        seed ^ ((candidate.clusters as u64) << 48)
            ^ ((candidate.girdles as u64) << 32)
            ^ u64::from(restart),
    )
}

/// Fits one (candidate, restart) on `train` and scores it on `validation`: the whole item in
/// one process.
pub fn run_restart(
    train: &GraspData,
    validation: [&GraspData; 2],
    candidate: Candidate,
    restart: u32,
    seed: u64,
    lambda: f64,
    settings: &EmSettings,
) -> Result<RestartOutcome, LearnError> {
    let fit = fit_restart(train, candidate, restart, seed, settings)?;
    Ok(RestartOutcome::scored(
        candidate, restart, fit, validation, lambda,
    ))
}

/// Every (candidate, restart) with at most `max_clusters` clusters, fitted and scored in this
/// process (the distributed selection's items, run one after another). Fits that fail are left
/// out, as the coordinator leaves out failed items.
pub fn run_all(
    train: &GraspData,
    validation: [&GraspData; 2],
    max_clusters: usize,
    restarts: u32,
    seed: u64,
    lambda: f64,
    settings: &EmSettings,
) -> Vec<RestartOutcome> {
    candidates(max_clusters)
        .into_iter()
        .flat_map(|c| (0..restarts).map(move |r| (c, r)))
        .filter_map(|(c, r)| run_restart(train, validation, c, r, seed, lambda, settings).ok())
        .collect()
}

/// The outcome `rule` selects among `outcomes` (its candidates, criterion and filter).
pub fn pick<'a>(outcomes: &'a [RestartOutcome], rule: &Selection) -> Option<&'a RestartOutcome> {
    let scores: Vec<RestartScore> = outcomes
        .iter()
        .filter(|o| (rule.keep)(&o.candidate))
        .map(|o| o.score(rule.bic))
        .collect();
    let winner = select(&scores, rule.filter)?;
    outcomes
        .iter()
        .find(|o| o.candidate == winner.candidate && o.restart == winner.restart)
}

/// The EM fit of (candidate, restart), from its seed ([`restart_seed`]): what a worker runs.
pub fn fit_restart(
    train: &GraspData,
    candidate: Candidate,
    restart: u32,
    seed: u64,
    settings: &EmSettings,
) -> Result<CanonicalFit, LearnError> {
    fit(
        train,
        candidate.clusters,
        candidate.girdles,
        restart_seed(seed, candidate, restart),
        settings,
    )
}

impl RestartOutcome {
    /// A fit scored on both validation sets. A mixture that fails numerically on one (a sample
    /// of zero density) scores +∞ there and never wins.
    pub fn scored(
        candidate: Candidate,
        restart: u32,
        fit: CanonicalFit,
        validation: [&GraspData; 2],
        lambda: f64,
    ) -> RestartOutcome {
        let scores = validation.map(|d| fit.mixture.score(d).ok());
        let pick = |f: fn(&Scores) -> f64| scores.map(|s| s.map_or(f64::INFINITY, |s| f(&s)));
        RestartOutcome {
            candidate,
            restart,
            icl: pick(|s| s.icl),
            bic: pick(|s| s.bic),
            passes_filter: fit.mixture.passes_weight_filter(lambda),
            fit,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::axial::{Girdle, Watson};
    use nalgebra::Vector4;
    use rand_chacha::ChaCha8Rng;

    /// Two Watson grasps at two places and a girdle grasp at a third, 150 samples each, with
    /// 2-D finger coordinates that differ by grasp.
    pub(super) fn three_grasps(seed: u64) -> (GraspData, Vec<usize>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let families = [
            (
                Vector3::new(0.0, 0.0, 0.10),
                Orientation::Watson(Watson {
                    u: Vector4::new(1.0, 0.0, 0.0, 0.0),
                    kappa: 60.0,
                }),
                [0.2, 0.1],
            ),
            (
                Vector3::new(0.15, 0.0, 0.05),
                Orientation::Watson(Watson {
                    u: Vector4::new(s, s, 0.0, 0.0),
                    kappa: 60.0,
                }),
                [0.8, -0.2],
            ),
            (
                Vector3::new(-0.15, 0.0, 0.0),
                Orientation::Girdle(Girdle {
                    u1: Vector4::new(0.0, 0.0, 1.0, 0.0),
                    u2: Vector4::new(0.0, 0.0, 0.0, 1.0),
                    kappa: 60.0,
                }),
                [-0.5, 0.6],
            ),
        ];
        let (mut positions, mut orientations, mut fingers, mut labels) =
            (vec![], vec![], vec![], vec![]);
        let noise: Vec<f64> = (0..450 * 5)
            .map(|_| crate::axial::standard_normal(&mut rng))
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 1);
        for (f, (x, o, a)) in families.iter().enumerate() {
            for _ in 0..150 {
                let k = labels.len() * 5;
                positions.push(x + Vector3::new(noise[k], noise[k + 1], noise[k + 2]) * 0.01);
                orientations.push(match o {
                    Orientation::Watson(w) => w.sample(&mut rng),
                    Orientation::Girdle(g) => g.sample(&mut rng),
                });
                fingers.extend([a[0] + 0.05 * noise[k + 3], a[1] + 0.05 * noise[k + 4]]);
                labels.push(f);
            }
        }
        let fingers = DMatrix::from_row_slice(labels.len(), 2, &fingers);
        (
            GraspData {
                positions,
                orientations,
                fingers: Some(fingers),
            },
            labels,
        )
    }

    #[test]
    fn em_recovers_three_grasps_and_their_types() {
        let (data, truth) = three_grasps(1);
        let best = (0..5)
            .map(|seed| fit(&data, 3, 1, seed, &EmSettings::default()).unwrap())
            .max_by(|a, b| a.ln_likelihood.total_cmp(&b.ln_likelihood))
            .unwrap();
        let labels = best.mixture.labels(&data).unwrap();
        assert!(adjusted_rand_index(&labels, &truth) > 0.99);
        // The girdle component is the one on the third family.
        let girdle = best
            .mixture
            .components
            .iter()
            .position(|c| c.orientation.is_girdle())
            .unwrap();
        assert_eq!(labels[400], girdle);
        assert!(best.mixture.passes_weight_filter(5.0));
        for c in &best.mixture.components {
            assert!((c.weight - 1.0 / 3.0).abs() < 0.01);
        }
    }

    #[test]
    fn em_never_lowers_the_likelihood() {
        let (data, _) = three_grasps(2);
        let mut previous = f64::NEG_INFINITY;
        for iters in [1, 2, 4, 8, 16] {
            let settings = EmSettings {
                max_iter: iters,
                tol: -1.0,
                ..EmSettings::default()
            };
            let f = fit(&data, 4, 2, 9, &settings).unwrap();
            let (_, ll) = f.mixture.responsibilities(&data).unwrap();
            assert!(ll >= previous - 1e-6, "{iters}: {ll} < {previous}");
            previous = ll;
        }
    }

    #[test]
    fn selection_picks_three_clusters_one_girdle() {
        let (train, _) = three_grasps(3);
        let (v1, _) = three_grasps(4);
        let (v2, _) = three_grasps(5);
        let mut scores = vec![];
        for c in candidates(4) {
            for restart in 0..4u32 {
                let Ok(f) = fit(
                    &train,
                    c.clusters,
                    c.girdles,
                    u64::from(restart),
                    &EmSettings::default(),
                ) else {
                    continue;
                };
                let (Ok(s1), Ok(s2)) = (f.mixture.score(&v1), f.mixture.score(&v2)) else {
                    continue;
                };
                scores.push(RestartScore {
                    candidate: c,
                    restart,
                    validation1: s1.icl,
                    validation2: s2.icl,
                    passes_filter: f.mixture.passes_weight_filter(5.0),
                });
            }
        }
        let winner = select(&scores, true).unwrap();
        assert_eq!(
            winner.candidate,
            Candidate {
                clusters: 3,
                girdles: 1
            }
        );
        // The reduction does not depend on arrival order.
        scores.reverse();
        assert_eq!(select(&scores, true), Some(winner));
        assert_eq!(candidates(10).len(), 65);
    }

    #[test]
    fn bad_data_is_an_error() {
        let (mut data, _) = three_grasps(6);
        assert!(fit(&data, 0, 0, 1, &EmSettings::default()).is_err());
        assert!(fit(&data, 2, 3, 1, &EmSettings::default()).is_err());
        data.positions[3].x = f64::NAN;
        assert!(fit(&data, 2, 1, 1, &EmSettings::default()).is_err());
    }

    #[test]
    fn rand_index_extremes() {
        assert_eq!(adjusted_rand_index(&[0, 0, 1, 1], &[1, 1, 0, 0]), 1.0);
        assert!(adjusted_rand_index(&[0, 0, 1, 1], &[0, 1, 0, 1]) < 0.0);
    }
}
