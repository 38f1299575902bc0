//! Fit work items: model-fitting jobs that a worker runs with `services/learn` instead of a
//! simulation (one EM restart, one model-selection candidate). They are leased, committed and
//! replayed like every trial.

use serde::{Deserialize, Serialize};

use crate::work::ModelRef;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FitSpec {
    /// One EM restart of a full-covariance Gaussian mixture.
    Gmm(GmmFitSpec),
    /// One (candidate, restart) of seed 004's canonical-grasp selection.
    Canonical(crate::kinds::canonical::CanonicalFitSpec),
}

impl FitSpec {
    /// The data set the fit runs on.
    pub fn data(&self) -> &ModelRef {
        match self {
            FitSpec::Gmm(g) => &g.data,
            FitSpec::Canonical(c) => &c.data,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GmmFitSpec {
    /// The data set (a [`Dataset`] snapshot of the experiment).
    pub data: ModelRef,
    /// Components.
    pub k: u32,
    /// Restart index within its candidate (for the reduction's tie-break).
    pub restart: u32,
    /// Seed of the k-means++ initialisation.
    pub seed: u64,
    pub max_iter: u32,
    pub tol: f64,
    pub reg_covar: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FitOutcome {
    Gmm(GmmFitOutcome),
    Canonical(crate::kinds::canonical::CanonicalFitOutcome),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GmmFitOutcome {
    pub k: u32,
    pub restart: u32,
    /// Total log-likelihood of the data under the fitted mixture.
    pub log_likelihood: f64,
    pub iterations: u32,
    pub converged: bool,
    pub weights: Vec<f64>,
    /// One mean per component.
    pub means: Vec<Vec<f64>>,
    /// One covariance per component, row-major d × d.
    pub covariances: Vec<Vec<f64>>,
}

impl GmmFitOutcome {
    /// The fitted mixture in its stored and served form.
    pub fn mixture(&self) -> crate::kinds::adaptation::Mixture {
        crate::kinds::adaptation::Mixture {
            weights: self.weights.clone(),
            means: self.means.clone(),
            covariances: self.covariances.clone(),
        }
    }
}

/// A data set as stored in the `models` tree: `values` holds `values.len() / dim` samples,
/// row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dataset {
    pub dim: u32,
    pub values: Vec<f64>,
}

impl Dataset {
    pub fn samples(&self) -> usize {
        if self.dim == 0 {
            0
        } else {
            self.values.len() / self.dim as usize
        }
    }
}

impl crate::trial::TrialType for FitSpec {
    const NAME: &'static str = "fit";
    type Outcome = FitOutcome;
    fn check(&self, o: &FitOutcome) -> Result<(), String> {
        match (self, o) {
            (FitSpec::Gmm(f), FitOutcome::Gmm(o)) => crate::outcome_check::fit(f, o),
            (FitSpec::Canonical(f), FitOutcome::Canonical(o)) => o.validate(f, None),
            (FitSpec::Gmm(_), FitOutcome::Canonical(_))
            | (FitSpec::Canonical(_), FitOutcome::Gmm(_)) => {
                Err("a fit outcome of another model answers this fit".into())
            }
        }
    }
    fn model_refs(&self) -> Vec<&ModelRef> {
        vec![self.data()]
    }
}

impl crate::trial::TrialResult for FitOutcome {
    const NAME: &'static str = "fit";
    fn category(&self) -> String {
        match self {
            FitOutcome::Gmm(o) => format!("K = {}", o.k),
            FitOutcome::Canonical(o) => format!("M = {}, {} girdles", o.clusters, o.girdles),
        }
    }
}
