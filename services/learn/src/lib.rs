//! Prehend's learning algorithms: pure, deterministic, no I/O.
//!
//! * [`contact`], [`wrench`], [`quality`], [`control`]: the control-basis grasp math of seeds
//!   000/001 — wrench residuals and their gradients, the subject-to null-space composition,
//!   virtual fingers, and the grasp-quality measures μ₀ and Ferrari–Canny.
//! * [`dynamic_model`], [`membership`], [`qlearning`], [`supervisor`]: the haptic-category
//!   learning loop of seed 000 (dynamic models of (ε, ε̇), Bayesian membership, sparse Q-learning
//!   with Boltzmann exploration, and a DEDS-style supervisor restricting exploration), and
//!   [`policy`]: the policy snapshot workers run and the coordinator serves.
//! * [`gmm`], [`gmr`]: the GMM/GMR grasp adaptation of seed 003 — full-covariance mixtures fitted
//!   by EM, and Gaussian mixture regression with the reliability augmentation, the membership
//!   function and its projection by gradient ascent (Eq. 3–7).
//! * [`dmp`], [`task_frame`], [`fields`]: the reactive reaching of seed 002 — dynamic movement
//!   primitives learned from one demonstration by locally weighted regression, the task frame
//!   and amplitude that generalise it, and the potential fields on ECV descriptors (finger and
//!   reaching pushes, their strength schedule, and the finger's contact line), and
//!   [`finger_goal`]: the fingers' preshape goals from the object's contact planes.
//!
//! Every parameter the papers leave open is documented at its definition and in
//! `docs/learning.md`.

pub mod aspect_learning;
pub mod axial;
pub mod canonical;
pub mod circular;
pub mod constellation;
pub mod contact;
pub mod control;
pub mod dmp;
pub mod dynamic_model;
pub mod edgel;
pub mod eigengrasp;
mod em_kernels;
pub mod error;
pub mod fields;
pub mod finger_goal;
pub mod fit_job;
pub mod gmm;
pub mod gmr;
pub mod interval;
pub mod kinds;
pub mod mcnemar;
pub mod membership;
pub mod nelder_mead;
pub mod numerics;
pub mod orientation_learning;
pub mod qlearning;
pub mod quality;
pub mod reach;
pub mod seed;
pub mod small_circle;
pub mod steerable;
pub mod supervisor;
pub mod task_frame;
#[cfg(test)]
mod test_hand;
#[cfg(test)]
mod test_sampling;
pub mod ttest;
pub mod wrench;

pub use contact::Contact;
pub use error::LearnError;
