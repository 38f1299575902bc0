//! `fit-demo`: a Gaussian-mixture model selection spread over the workers as fit work items.
//! A seeded synthetic data set (`planted` Gaussians in `dim` dimensions) is stored once; every
//! (K, restart) pair for K = 1..=`max_k` is one EM fit, run by a worker; the coordinator keeps
//! each K's best restart and selects K by BIC.

use serde::{Deserialize, Serialize};

use super::{Builtin, KindParams, Params, check_int, check_real};
use crate::ProtocolError;

/// The `[fit-demo]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FitDemoTable {
    /// Samples in the data set.
    pub samples: u32,
    /// Dimensions.
    pub dim: u32,
    /// Gaussians the data set is drawn from.
    pub planted: u32,
    /// Candidates K = 1..=max_k.
    pub max_k: u32,
    /// EM restarts per candidate (k-means++ seeds).
    pub restarts: u32,
    /// EM iterations at most.
    pub max_iter: u32,
    /// Convergence threshold on the change of the mean log-likelihood per sample.
    pub tol: f64,
    /// Added to every covariance's diagonal.
    pub reg_covar: f64,
}

impl Default for FitDemoTable {
    fn default() -> Self {
        Self {
            samples: 600,
            dim: 2,
            planted: 3,
            max_k: 6,
            restarts: 5,
            max_iter: 100,
            tol: 1e-3,
            reg_covar: 1e-6,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitDemoParams {
    #[serde(default, rename = "fit-demo")]
    pub fit: FitDemoTable,
}

impl Params for FitDemoParams {
    fn validate(&self) -> Result<(), ProtocolError> {
        let t = &self.fit;
        let range = |name: &str, v: u32, lo: u32, hi: u32| check_int("fit-demo", name, v, lo, hi);
        range("samples", t.samples, 2, 1_000_000)?;
        range("dim", t.dim, 1, 64)?;
        range("planted", t.planted, 1, 64)?;
        range("max_k", t.max_k, 1, 64)?;
        range("restarts", t.restarts, 1, 10_000)?;
        range("max_iter", t.max_iter, 1, 100_000)?;
        if t.max_k > t.samples {
            return Err(ProtocolError::Spec(format!(
                "[fit-demo] max_k = {} exceeds samples = {}",
                t.max_k, t.samples
            )));
        }
        check_real("fit-demo", "tol", t.tol, 0.0, 1.0, true)?;
        check_real("fit-demo", "reg_covar", t.reg_covar, 0.0, 1.0, true)
    }
    fn total(&self) -> u64 {
        u64::from(self.fit.max_k) * u64::from(self.fit.restarts)
    }
}

pub static BUILTINS: &[Builtin] = &[Builtin {
    name: "fit-demo",
    doc: "a BIC sweep K = 1..6 × 5 EM restarts on 600 samples of 3 planted 2-D Gaussians, spread over the workers",
    params: || KindParams::FitDemo(FitDemoParams::default()),
}];
