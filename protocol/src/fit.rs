//! Fit work items: model-fitting jobs that a worker runs with `services/learn` instead of a
//! simulation (one EM restart, one model-selection candidate). They are leased, committed and
//! replayed like every trial.
//!
//! The fit types are listed once, in [`fit_types!`] below, like the trial types: each is a
//! [`FitType`] with its own outcome type, and a kind reads its own through
//! [`TrialSpec::view`](crate::trial::TrialSpec::view) without naming [`FitSpec`]. They share the
//! one `Fit` trial variant so that the postcard encoding of stored items stays as it was.

use crate::outcome_check::{ensure, in_range};
use serde::{Deserialize, Serialize};

use crate::trial::{OutcomeVariant, SpecVariant, TrialOutcome, TrialResult, TrialSpec, TrialType};
use crate::work::ModelRef;

/// A fit type: a [`TrialType`] that runs on one data set of its experiment.
pub trait FitType: TrialType {
    /// The data set the fit runs on.
    fn data(&self) -> &ModelRef;
}

/// The fit types, listed once: `Variant(SpecType) => OutcomeType`. It generates [`FitSpec`],
/// [`FitOutcome`], the views and `From` impls that make each type a trial type of its own, and
/// [`for_each_fit_type!`](crate::for_each_fit_type) for the worker's dispatch. Postcard stores
/// the variant's index, so new types go at the end.
macro_rules! fit_types {
    (
        $d:tt;
        $( $(#[$m:meta])* $v:ident($sty:ty) => $oty:ty, )*
    ) => {
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(rename_all = "kebab-case")]
        pub enum FitSpec {
            $( $(#[$m])* $v($sty), )*
        }

        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(rename_all = "kebab-case")]
        pub enum FitOutcome {
            $( $v($oty), )*
        }

        $(
            impl From<$sty> for TrialSpec {
                fn from(s: $sty) -> Self {
                    TrialSpec::Fit(FitSpec::$v(s))
                }
            }
            impl SpecVariant for $sty {
                fn view(spec: &TrialSpec) -> Option<&Self> {
                    match spec.view::<FitSpec>()? {
                        FitSpec::$v(s) => Some(s),
                        #[allow(unreachable_patterns)]
                        _ => None,
                    }
                }
            }
            impl From<$oty> for TrialOutcome {
                fn from(o: $oty) -> Self {
                    TrialOutcome::Fit(FitOutcome::$v(o))
                }
            }
            impl OutcomeVariant for $oty {
                fn view(outcome: &TrialOutcome) -> Option<&Self> {
                    match outcome.view::<FitOutcome>()? {
                        FitOutcome::$v(o) => Some(o),
                        #[allow(unreachable_patterns)]
                        _ => None,
                    }
                }
            }
        )*

        impl FitSpec {
            /// The data set the fit runs on.
            pub fn data(&self) -> &ModelRef {
                match self {
                    $( FitSpec::$v(s) => s.data(), )*
                }
            }
        }

        impl TrialType for FitSpec {
            const NAME: &'static str = "fit";
            type Outcome = FitOutcome;
            fn check(&self, o: &FitOutcome) -> Result<(), String> {
                match (self, o) {
                    $( (FitSpec::$v(s), FitOutcome::$v(o)) => s.check(o), )*
                    #[allow(unreachable_patterns)]
                    _ => Err("a fit outcome of another model answers this fit".into()),
                }
            }
            fn model_refs(&self) -> Vec<&ModelRef> {
                vec![self.data()]
            }
        }

        impl TrialResult for FitOutcome {
            const NAME: &'static str = "fit";
            fn category(&self) -> String {
                match self {
                    $( FitOutcome::$v(o) => o.category(), )*
                }
            }
        }

        /// Calls `m! { Variant, … }` with every [`FitSpec`] variant, so that the crate that
        /// runs fits (`services/learn`) generates its dispatch from the one list.
        #[macro_export]
        macro_rules! for_each_fit_type {
            ($d m:ident) => {
                $d m! { $( $v, )* }
            };
        }
    };
}

fit_types! {
    $;
    /// One EM restart of a full-covariance Gaussian mixture (`fit-demo`, `adaptation`).
    Gmm(GmmFitSpec) => GmmFitOutcome,
    /// One (candidate, restart) of seed 004's canonical-grasp selection.
    Canonical(crate::kinds::canonical::CanonicalFitSpec)
        => crate::kinds::canonical::CanonicalFitOutcome,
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

impl TrialType for GmmFitSpec {
    const NAME: &'static str = "gmm-fit";
    type Outcome = GmmFitOutcome;
    fn check(&self, o: &GmmFitOutcome) -> Result<(), String> {
        check_gmm_fit(self, o)
    }
    fn model_refs(&self) -> Vec<&ModelRef> {
        vec![&self.data]
    }
}

impl FitType for GmmFitSpec {
    fn data(&self) -> &ModelRef {
        &self.data
    }
}

impl TrialResult for GmmFitOutcome {
    const NAME: &'static str = "gmm-fit";
    fn category(&self) -> String {
        format!("K = {}", self.k)
    }
}

fn check_gmm_fit(f: &GmmFitSpec, o: &GmmFitOutcome) -> Result<(), String> {
    ensure((o.k, o.restart) == (f.k, f.restart), || {
        format!(
            "K = {} restart {} answers K = {} restart {}",
            o.k, o.restart, f.k, f.restart
        )
    })?;
    ensure(o.iterations <= f.max_iter, || {
        format!(
            "{} iterations, beyond max_iter {}",
            o.iterations, f.max_iter
        )
    })?;
    for &w in &o.weights {
        in_range("weight", w, 0.0, 1.0)?;
    }
    Ok(())
}
