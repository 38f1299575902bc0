//! Fit work items as a worker runs them: one EM restart of a Gaussian mixture on a data set
//! the item refers to. Also the seeded synthetic data set of the `fit-demo` kind.

use nalgebra::{DMatrix, DVector};
use prehend_protocol::codec;
use prehend_protocol::fit::{Dataset, FitSpec, FitType, GmmFitOutcome, GmmFitSpec};
use prehend_protocol::trial::TrialOutcome;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;

use crate::LearnError;
use crate::gmm::{self, EmConfig};

/// The samples of a data set as an n × d matrix (rows are samples).
pub fn matrix(data: &Dataset) -> Result<DMatrix<f64>, LearnError> {
    let d = data.dim as usize;
    if d == 0 || data.values.is_empty() || !data.values.len().is_multiple_of(d) {
        return Err(LearnError::Dimension {
            what: "data set values (a non-zero multiple of dim)",
            expected: d,
            got: data.values.len(),
        });
    }
    Ok(DMatrix::from_row_slice(
        data.values.len() / d,
        d,
        &data.values,
    ))
}

/// A fit type as a worker runs it, on its data set decoded from the stored bytes.
pub trait RunFit: FitType {
    type Data: DeserializeOwned;
    fn run(&self, data: &Self::Data) -> Result<Self::Outcome, LearnError>;
}

macro_rules! run_fit_over {
    ($( $v:ident, )*) => {
        /// Runs one fit item on the stored bytes of its data set.
        pub fn run_fit(fit: &FitSpec, data: &[u8]) -> Result<TrialOutcome, String> {
            match fit {
                $( FitSpec::$v(f) => run_as(f, data), )*
            }
        }
    };
}
prehend_protocol::for_each_fit_type!(run_fit_over);

fn run_as<F: RunFit>(fit: &F, bytes: &[u8]) -> Result<TrialOutcome, String>
where
    F::Outcome: Into<TrialOutcome>,
{
    let data: F::Data =
        codec::from_postcard(bytes).map_err(|e| format!("undecodable data set: {e}"))?;
    fit.run(&data).map(Into::into).map_err(|e| e.to_string())
}

impl RunFit for GmmFitSpec {
    type Data = Dataset;
    /// One EM restart.
    fn run(&self, data: &Dataset) -> Result<GmmFitOutcome, LearnError> {
        let g = self;
        let x = matrix(data)?;
        let cfg = EmConfig {
            max_iter: g.max_iter,
            tol: g.tol,
            reg_covar: g.reg_covar,
        };
        let fit = gmm::fit_restart(&x, g.k as usize, g.seed, &cfg)?;
        Ok(GmmFitOutcome {
            k: g.k,
            restart: g.restart,
            log_likelihood: fit.log_likelihood,
            iterations: fit.iterations,
            converged: fit.converged,
            weights: fit.gmm.weights.clone(),
            means: fit
                .gmm
                .means
                .iter()
                .map(|m| m.iter().copied().collect())
                .collect(),
            covariances: fit
                .gmm
                .covariances
                .iter()
                .map(|c| c.transpose().iter().copied().collect())
                .collect(),
        })
    }
}

/// `samples` points from `planted` Gaussians in `dim` dimensions: means drawn uniformly in
/// [−10, 10]^dim, each covariance a random SPD matrix `A Aᵀ + 0.1 I` with entries of A in
/// [−1, 1], equal weights. Deterministic in `seed`.
pub fn planted_dataset(seed: u64, samples: u32, dim: u32, planted: u32) -> Dataset {
    let (d, k) = (dim as usize, planted.max(1) as usize);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let means: Vec<DVector<f64>> = (0..k)
        .map(|_| DVector::from_fn(d, |_, _| rng.random_range(-10.0..10.0)))
        .collect();
    let factors: Vec<DMatrix<f64>> = (0..k)
        .map(|_| {
            let a = DMatrix::from_fn(d, d, |_, _| rng.random_range(-1.0..1.0));
            let cov = &a * a.transpose() + DMatrix::identity(d, d) * 0.1;
            cov.cholesky()
                .map(|c| c.l())
                .unwrap_or_else(|| DMatrix::identity(d, d))
        })
        .collect();
    let mut values = Vec::with_capacity(samples as usize * d);
    for i in 0..samples as usize {
        let c = i % k;
        // Box–Muller standard normals.
        let z = DVector::from_fn(d, |_, _| {
            let u1: f64 = rng.random_range(f64::EPSILON..1.0);
            let u2: f64 = rng.random();
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        });
        let x = &means[c] + &factors[c] * z;
        values.extend(x.iter());
    }
    Dataset { dim, values }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planted_data_is_deterministic_and_shaped() {
        let a = planted_dataset(3, 100, 2, 3);
        assert_eq!(a, planted_dataset(3, 100, 2, 3));
        assert_ne!(a, planted_dataset(4, 100, 2, 3));
        assert_eq!(a.samples(), 100);
        assert_eq!(matrix(&a).unwrap().shape(), (100, 2));
        assert!(
            matrix(&Dataset {
                dim: 3,
                values: vec![1.0; 4]
            })
            .is_err()
        );
    }
}
