//! Eigengrasps (seed 004, Eq. 9–10): principal components of demonstrated finger postures. A
//! posture p (joint angles) becomes K coordinates â = V̂ᵀ(p − p̄), with K the fewest components
//! that explain a given share of the variance (98% in the paper, where K = 3 for a 12-joint
//! hand).

use nalgebra::{DMatrix, DVector, SymmetricEigen};

use crate::LearnError;

#[derive(Debug, Clone, PartialEq)]
pub struct Eigengrasps {
    /// The mean posture p̄.
    pub mean: DVector<f64>,
    /// The kept components V̂, one orthonormal column each, by decreasing variance.
    pub basis: DMatrix<f64>,
    /// Every component's variance (sample variance, n − 1), in decreasing order; the first
    /// `basis.ncols()` are kept.
    pub variances: Vec<f64>,
}

impl Eigengrasps {
    /// Principal components of `postures` (one row per sample), keeping the fewest whose
    /// variances sum to at least `min_explained` of the total (0 < min_explained ≤ 1).
    pub fn fit(postures: &DMatrix<f64>, min_explained: f64) -> Result<Eigengrasps, LearnError> {
        if !(min_explained > 0.0 && min_explained <= 1.0) {
            return Err(LearnError::InvalidParameter {
                name: "min_explained",
                reason: "must be in (0, 1]",
            });
        }
        let (n, d) = postures.shape();
        if n < 2 || d == 0 {
            return Err(LearnError::NotEnough("two postures of at least one joint"));
        }
        if postures.iter().any(|v| !v.is_finite()) {
            return Err(LearnError::NonFinite("postures"));
        }
        let mean = postures.row_mean().transpose();
        let mut centred = postures.clone();
        for mut row in centred.row_iter_mut() {
            row -= mean.transpose();
        }
        let covariance = centred.transpose() * &centred / (n as f64 - 1.0);
        let eigen = SymmetricEigen::new(covariance);
        let mut order: Vec<usize> = (0..d).collect();
        order.sort_by(|&i, &j| eigen.eigenvalues[j].total_cmp(&eigen.eigenvalues[i]));
        let variances: Vec<f64> = order
            .iter()
            .map(|&i| eigen.eigenvalues[i].max(0.0))
            .collect();
        let total: f64 = variances.iter().sum();
        let keep = if total > 0.0 {
            let mut sum = 0.0;
            variances
                .iter()
                .position(|v| {
                    sum += v;
                    sum >= min_explained * total * (1.0 - 1e-12)
                })
                .map_or(d, |i| i + 1)
        } else {
            1
        };
        // Eigenvectors have no sign of their own: make each one's largest entry positive, so
        // that coordinates do not depend on the eigen-solver's choice.
        let basis = DMatrix::from_columns(
            &order[..keep]
                .iter()
                .map(|&i| {
                    let v = eigen.eigenvectors.column(i).into_owned();
                    let largest = v
                        .iter()
                        .copied()
                        .fold(0.0f64, |a, b| if b.abs() > a.abs() { b } else { a });
                    if largest < 0.0 { -v } else { v }
                })
                .collect::<Vec<_>>(),
        );
        Ok(Eigengrasps {
            mean,
            basis,
            variances,
        })
    }

    /// K, the number of kept components.
    pub fn k(&self) -> usize {
        self.basis.ncols()
    }

    /// The share of the variance the kept components explain.
    pub fn explained(&self) -> f64 {
        let total: f64 = self.variances.iter().sum();
        if total > 0.0 {
            self.variances[..self.k()].iter().sum::<f64>() / total
        } else {
            1.0
        }
    }

    /// Eigengrasp coordinates â = V̂ᵀ(p − p̄) of a posture.
    pub fn project(&self, posture: &DVector<f64>) -> DVector<f64> {
        self.basis.transpose() * (posture - &self.mean)
    }

    /// The posture p̄ + V̂â of eigengrasp coordinates (a preshape).
    pub fn reconstruct(&self, coordinates: &DVector<f64>) -> DVector<f64> {
        &self.mean + &self.basis * coordinates
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn postures_on_a_plane_need_two_components() {
        // Twelve joints driven by two synergies plus a little noise.
        let synergy_a: Vec<f64> = (0..12).map(|j| (j as f64 * 0.3).sin()).collect();
        let synergy_b: Vec<f64> = (0..12)
            .map(|j| if j % 3 == 0 { 1.0 } else { -0.2 })
            .collect();
        let rows: Vec<f64> = (0..200)
            .flat_map(|i| {
                let (x, y) = ((i as f64 * 0.37).sin() * 0.8, (i as f64 * 0.11).cos() * 0.5);
                (0..12)
                    .map(|j| {
                        0.4 + x * synergy_a[j]
                            + y * synergy_b[j]
                            + 2e-3 * (((i * 12 + j) as f64 * 0.618_034).fract() - 0.5)
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        let postures = DMatrix::from_row_slice(200, 12, &rows);
        let e = Eigengrasps::fit(&postures, 0.98).unwrap();
        assert_eq!(e.k(), 2);
        assert!(e.explained() > 0.999);
        let p = postures.row(7).transpose();
        let back = e.reconstruct(&e.project(&p));
        assert!((back - &p).norm() < 0.01);
        assert_eq!(Eigengrasps::fit(&postures, 1.0).unwrap().k(), 12);
        assert!(Eigengrasps::fit(&postures, 0.0).is_err());
        assert!(Eigengrasps::fit(&DMatrix::from_element(1, 12, 0.0), 0.9).is_err());
    }
}
