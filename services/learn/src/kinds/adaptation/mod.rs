//! The run-time policy of grasp adaptation (seed 003): a mixture over (θ, s, ζ) queried by GMR
//! with the reliability augmentation, the membership function and its projection (Eq. 3–7).
//! The hand's controller on the workers and the coordinator's served policy both use this.

use nalgebra::{DMatrix, DVector};
use prehend_protocol::kinds::adaptation::{DIM, Mixture, PRESSURE, THETA, ZETA};

use crate::error::LearnError;
use crate::gmm::Gmm;
use crate::gmr::{Gmr, ProjectionConfig, group_reliabilities, reliability};

/// Eq. 3's `s_min`: a fingertip's summed taxel response at or below this (N) is no contact.
/// The paper leaves it to the sensor; ours is 5× the mean summed rest noise of 12 taxels at
/// σ = 0.002 N ([`REST_NOISE`]), so noise alone never reads as contact.
pub const S_MIN: f64 = 0.1;
/// Eq. 3's `s_max`: full reliability from this summed response (N), a quarter of the
/// demonstration's nominal pressure.
pub const S_MAX: f64 = 0.5;
/// Rest noise of one taxel (σ of `|N(0, σ)|`, N), the simulation's sensor model.
pub const REST_NOISE: f64 = 0.002;

/// The mixture as the learn crate's [`Gmm`], checked.
pub fn gmm_from_mixture(m: &Mixture) -> Result<Gmm, LearnError> {
    let k = m.weights.len();
    if m.means.len() != k || m.covariances.len() != k {
        return Err(LearnError::InvalidParameter {
            name: "mixture",
            reason: "weights, means and covariances differ in count",
        });
    }
    let d = m.means.first().map_or(0, Vec::len);
    let shapes_ok =
        m.means.iter().all(|v| v.len() == d) && m.covariances.iter().all(|c| c.len() == d * d);
    if !shapes_ok {
        return Err(LearnError::InvalidParameter {
            name: "mixture",
            reason: "means or covariances have inconsistent sizes",
        });
    }
    let g = Gmm {
        weights: m.weights.clone(),
        means: m
            .means
            .iter()
            .map(|v| DVector::from_column_slice(v))
            .collect(),
        covariances: m
            .covariances
            .iter()
            .map(|c| DMatrix::from_row_slice(d, d, c))
            .collect(),
    };
    g.validate()?;
    Ok(g)
}

/// The learn crate's [`Gmm`] in the stored form (row-major covariances).
pub fn mixture_from_gmm(g: &Gmm) -> Mixture {
    Mixture {
        weights: g.weights.clone(),
        means: g
            .means
            .iter()
            .map(|m| m.iter().copied().collect())
            .collect(),
        covariances: g
            .covariances
            .iter()
            .map(|c| c.transpose().iter().copied().collect())
            .collect(),
    }
}

/// The rows of a (θ, s, ζ) sample sequence that show a valid grasp (the paper trains on valid
/// grasps only): every fingertip pressing above [`S_MIN`] and every normal of unit length.
pub fn valid_rows(values: &[f64]) -> Vec<f64> {
    values
        .chunks_exact(DIM)
        .filter(|r| {
            let s = &r[THETA..THETA + PRESSURE];
            let z = &r[THETA + PRESSURE..];
            s.iter().all(|v| *v > S_MIN)
                && z.chunks(3)
                    .all(|n| ((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() - 1.0).abs() < 1e-6)
        })
        .flatten()
        .copied()
        .collect()
}

/// A mixture chosen by BIC in this process (tests and tuning; experiments spread the same
/// sweep over the workers as fit items).
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    pub gmm: Gmm,
    pub k: usize,
    pub bic: f64,
    pub log_likelihood: f64,
    pub samples: usize,
}

/// The BIC sweep K = 1..=max_k × `restarts` (seeds `1000 K + r`) on the valid rows of `values`.
pub fn select_by_bic(
    values: &[f64],
    max_k: usize,
    restarts: u64,
    cfg: &crate::gmm::EmConfig,
) -> Result<Selection, LearnError> {
    let rows = valid_rows(values);
    let n = rows.len() / DIM;
    let x = DMatrix::from_row_slice(n, DIM, &rows);
    let mut best: Option<Selection> = None;
    for k in 1..=max_k.min(n) {
        for r in 0..restarts {
            let f = crate::gmm::fit_restart(&x, k, 1000 * k as u64 + r, cfg)?;
            let bic = crate::gmm::bic(f.log_likelihood, n, k, DIM);
            if best.as_ref().is_none_or(|b| bic < b.bic) {
                best = Some(Selection {
                    gmm: f.gmm,
                    k,
                    bic,
                    log_likelihood: f.log_likelihood,
                    samples: n,
                });
            }
        }
    }
    best.ok_or(LearnError::NotEnough("valid samples to fit a mixture"))
}

/// One answer of the policy.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// θ̂ (7).
    pub theta: DVector<f64>,
    /// ŝ (3).
    pub s: DVector<f64>,
    /// Σ̂ over (θ, s) (Eq. 7), 10 × 10.
    pub covariance: DMatrix<f64>,
    /// λ per fingertip (all 1 for the plain model).
    pub lambda: [f64; 3],
    /// f(ζ; λ) at the query.
    pub membership: f64,
    /// f(ζ*; λ) at the projection.
    pub projected_membership: f64,
    /// ζ* (9).
    pub zeta_star: DVector<f64>,
}

/// GMR from ζ to (θ, s) over a 19-D mixture.
#[derive(Debug, Clone)]
pub struct AdaptPolicy {
    gmr: Gmr,
    cfg: ProjectionConfig,
}

impl AdaptPolicy {
    pub fn new(gmm: &Gmm) -> Result<Self, LearnError> {
        if gmm.dim() != DIM {
            return Err(LearnError::Dimension {
                what: "adaptation mixture (θ, s, ζ)",
                expected: DIM,
                got: gmm.dim(),
            });
        }
        let inputs: Vec<usize> = (THETA + PRESSURE..DIM).collect();
        let outputs: Vec<usize> = (0..THETA + PRESSURE).collect();
        Ok(Self {
            gmr: Gmr::new(gmm, &inputs, &outputs)?,
            cfg: ProjectionConfig::default(),
        })
    }

    pub fn from_mixture(m: &Mixture) -> Result<Self, LearnError> {
        Self::new(&gmm_from_mixture(m)?)
    }

    /// τ of the membership test.
    pub fn tau(&self) -> f64 {
        self.cfg.tau()
    }

    /// Eq. 3 per fingertip, or all 1 without the augmentation.
    pub fn lambda(s: &[f64], augmented: bool) -> Result<[f64; 3], LearnError> {
        let mut out = [1.0; 3];
        if augmented {
            for (o, v) in out.iter_mut().zip(s) {
                *o = reliability(*v, S_MIN, S_MAX)?;
            }
        }
        Ok(out)
    }

    /// f(ζ; λ) (Eq. 5) of a query, without projecting it.
    pub fn membership(&self, s: &[f64], zeta: &[f64], augmented: bool) -> Result<f64, LearnError> {
        check_lengths(s, zeta)?;
        let lambda = Self::lambda(s, augmented)?;
        self.gmr.membership(zeta, &expand(&lambda)?)
    }

    /// Eq. 3–7: reliabilities from `s`, projection of `zeta`, GMR at ζ*.
    pub fn predict(
        &self,
        s: &[f64],
        zeta: &[f64],
        augmented: bool,
    ) -> Result<Prediction, LearnError> {
        check_lengths(s, zeta)?;
        let lambda = Self::lambda(s, augmented)?;
        let lam9 = expand(&lambda)?;
        let membership = self.gmr.membership(zeta, &lam9)?;
        let a = self.gmr.adapt(zeta, &lam9, &self.cfg)?;
        let mean = a.conditional.mean();
        Ok(Prediction {
            theta: mean.rows(0, THETA).into_owned(),
            s: mean.rows(THETA, PRESSURE).into_owned(),
            covariance: a.conditional.eq7_covariance(),
            lambda,
            membership,
            projected_membership: a.projection.membership,
            zeta_star: a.projection.point,
        })
    }
}

fn expand(lambda: &[f64; 3]) -> Result<Vec<f64>, LearnError> {
    let groups: [&[usize]; 3] = [&[0, 1, 2], &[3, 4, 5], &[6, 7, 8]];
    group_reliabilities(ZETA, &groups, lambda)
}

fn check_lengths(s: &[f64], zeta: &[f64]) -> Result<(), LearnError> {
    if s.len() != PRESSURE {
        return Err(LearnError::Dimension {
            what: "pressures s (one per fingertip)",
            expected: PRESSURE,
            got: s.len(),
        });
    }
    if zeta.len() != ZETA {
        return Err(LearnError::Dimension {
            what: "contact normals ζ (three per fingertip)",
            expected: ZETA,
            got: zeta.len(),
        });
    }
    if s.iter().chain(zeta).any(|v| !v.is_finite()) {
        return Err(LearnError::NonFinite("s or ζ (NaN or infinite entry)"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A two-component mixture whose ζ block separates the components: ζ near component 0
    /// predicts its θ, and a dead fingertip's λ = 0 removes its normals from the evidence.
    fn two_postures() -> Gmm {
        let mut means = Vec::new();
        let mut covs = Vec::new();
        for c in 0..2 {
            let mut m = DVector::zeros(DIM);
            for i in 0..THETA {
                m[i] = if c == 0 { 0.2 } else { 0.8 };
            }
            for i in 0..PRESSURE {
                m[THETA + i] = 1.0;
            }
            for f in 0..3 {
                // Normals along x (component 0) or y (component 1) of the fingertip frame.
                m[THETA + PRESSURE + 3 * f + c] = 1.0;
            }
            means.push(m);
            covs.push(DMatrix::identity(DIM, DIM) * 0.01);
        }
        Gmm {
            weights: vec![0.5, 0.5],
            means,
            covariances: covs,
        }
    }

    #[test]
    fn predicts_the_posture_of_the_component_the_normals_belong_to() {
        let p = AdaptPolicy::new(&two_postures()).unwrap();
        let mut zeta = vec![0.0; ZETA];
        for f in 0..3 {
            zeta[3 * f] = 1.0;
        }
        let out = p.predict(&[1.0, 1.0, 1.0], &zeta, true).unwrap();
        assert!((out.theta[0] - 0.2).abs() < 1e-6, "{}", out.theta);
        assert!(out.membership >= p.tau());
        assert_eq!(out.lambda, [1.0; 3]);
        // The thumb's normal says "component 1", the others "component 0"; with the thumb dead
        // (s = 0, λ = 0) its normal is ignored and component 0 wins outright.
        zeta[0] = 0.0;
        zeta[1] = 1.0;
        let plain = p.predict(&[0.0, 1.0, 1.0], &zeta, false).unwrap();
        let aug = p.predict(&[0.0, 1.0, 1.0], &zeta, true).unwrap();
        assert_eq!(aug.lambda[0], 0.0);
        assert!((aug.theta[0] - 0.2).abs() < 1e-6, "{}", aug.theta);
        assert!(plain.membership < aug.membership);
    }

    #[test]
    fn bad_queries_are_errors() {
        let p = AdaptPolicy::new(&two_postures()).unwrap();
        assert!(p.predict(&[1.0; 2], &[0.0; ZETA], true).is_err());
        assert!(p.predict(&[1.0; 3], &[0.0; 8], true).is_err());
        let mut z = vec![0.0; ZETA];
        z[4] = f64::NAN;
        assert!(p.predict(&[1.0; 3], &z, true).is_err());
        let m = mixture_from_gmm(&two_postures());
        assert_eq!(gmm_from_mixture(&m).unwrap(), two_postures());
        let mut bad = m.clone();
        bad.covariances[1].pop();
        assert!(gmm_from_mixture(&bad).is_err());
    }
}
