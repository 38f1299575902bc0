//! Bayesian membership of a running (ε, ε̇) history in a controller's model set (seed 000 Eq. 3,
//! Sec. 4.2), giving the discrete state (controller, membership pattern q).
//!
//! # Rule
//! * Only the **last [`WINDOW`] = 4 observations** of the current controller's run count: the
//!   trajectory moves from transient models to convergence models, and a whole-history product
//!   would keep voting for where the run started.
//! * Every model `m` of the controller gets the likelihood `ℓ_m = Π_{o ∈ window} M(θ_m, o)`
//!   (Eq. 3; 0 as soon as one observation lies outside its domain `D_m`).
//! * Priors are uniform over the controller's models, so the posterior is `ℓ_m / Σ ℓ`.
//! * The pattern is every model whose posterior is at least [`POSTERIOR_RATIO`] = 0.1 times the
//!   largest posterior, i.e. within a Bayes factor of 10 of the best explanation. Overlapping
//!   models therefore give combined labels such as {A, B}; a history that no model's domain
//!   covers gives the empty pattern ∅ ("unknown context", itself a state).
//!
//! Patterns are sorted id lists (postcard- and JSON-friendly).

use nalgebra::Vector2;
use prehend_protocol::grasp::ContactSubset;
use serde::{Deserialize, Serialize};

use crate::dynamic_model::{ModelId, ModelLibrary};

/// Number of most recent observations that the membership estimate uses.
pub const WINDOW: usize = 4;
/// A model is in the pattern when its posterior is at least this fraction of the best one's.
pub const POSTERIOR_RATIO: f64 = 0.1;

/// A membership pattern q: the sorted ids of the models compatible with the recent history.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Default, Serialize, Deserialize)]
pub struct Pattern(pub Vec<ModelId>);

impl Pattern {
    /// A pattern from ids in any order (sorted, deduplicated).
    pub fn from_ids(mut ids: Vec<ModelId>) -> Self {
        ids.sort_unstable();
        ids.dedup();
        Self(ids)
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    pub fn contains(&self, id: ModelId) -> bool {
        self.0.binary_search(&id).is_ok()
    }
}

/// Posterior probability of every model of `controller` given the last [`WINDOW`]
/// observations of `history`, as `(id, posterior)` sorted by id. Empty when no model's
/// likelihood is positive (or the set is empty). Non-finite observations have zero likelihood.
pub fn posterior(
    library: &ModelLibrary,
    controller: ContactSubset,
    history: &[Vector2<f64>],
) -> Vec<(ModelId, f64)> {
    let start = history.len().saturating_sub(WINDOW);
    let window = &history[start..];
    let logs: Vec<(ModelId, f64)> = library
        .set(controller)
        .map(|m| {
            let l = window
                .iter()
                .map(|o| m.log_membership(o.x, o.y))
                .sum::<f64>();
            (m.id, l)
        })
        .filter(|(_, l)| *l > f64::NEG_INFINITY && !l.is_nan())
        .collect();
    let values: Vec<f64> = logs.iter().map(|(_, l)| *l).collect();
    let Some(p) = crate::numerics::softmax(&values) else {
        return Vec::new();
    };
    let mut out: Vec<(ModelId, f64)> = logs.into_iter().map(|(id, _)| id).zip(p).collect();
    out.sort_by_key(|(id, _)| *id);
    out
}

/// The membership pattern q of `history` in `controller`'s model set (see the module docs).
/// An empty history gives ∅.
pub fn pattern(
    library: &ModelLibrary,
    controller: ContactSubset,
    history: &[Vector2<f64>],
) -> Pattern {
    let post = posterior(library, controller, history);
    let best = post.iter().map(|(_, p)| *p).fold(0.0, f64::max);
    Pattern(
        post.into_iter()
            .filter(|(_, p)| *p >= POSTERIOR_RATIO * best && best > 0.0)
            .map(|(id, _)| id)
            .collect(),
    )
}

/// Follows one controller run probe by probe and says when the pattern changes (the moments at
/// which seed 000's policy decides).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MembershipTracker {
    pub controller: ContactSubset,
    pub history: Vec<Vector2<f64>>,
    pub current: Pattern,
}

impl MembershipTracker {
    /// Start tracking a new run of `controller` (pattern ∅, no history).
    pub fn new(controller: ContactSubset) -> Self {
        Self {
            controller,
            history: Vec::new(),
            current: Pattern::default(),
        }
    }

    /// Add an observation; returns the new pattern if it differs from the previous one.
    pub fn observe(&mut self, library: &ModelLibrary, eps: f64, eps_dot: f64) -> Option<&Pattern> {
        self.history.push(Vector2::new(eps, eps_dot));
        // Only the window matters; keep the buffer bounded.
        if self.history.len() > 4 * WINDOW {
            self.history.drain(..self.history.len() - WINDOW);
        }
        let q = pattern(library, self.controller, &self.history);
        if q != self.current {
            self.current = q;
            Some(&self.current)
        } else {
            None
        }
    }
}
