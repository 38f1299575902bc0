//! Seed 000's visual context (Sec. 6.1): constellations whose orientation in an image predicts
//! the hand orientation of a good grasp, learned case by case.
//!
//! A feature f is a [`Constellation`]; on an image it responds with s_f and the orientation θ_f
//! of its strongest occurrence. Its case list holds the offsets Δθ = θ_h − θ_f of the training
//! images where it was present (s_f ≥ `presence`), θ_h the hand orientation of the grasp;
//! a von Mises mixture over them, K by ICL, models them. Angles are folded by the object's
//! symmetry: with period P = 2π/n, every angle is multiplied by n, so orientations P apart are
//! one.
//!
//! **Recommend.** Among features responding above both their threshold t_f and `presence`,
//! the one of highest KSD_f; of its mixture's modes with at least `min_support` offsets (each
//! offset supports its most probable mode), the one of largest κ; θ = θ_f + μ_k.
//!
//! **KSD_f** is the Kolmogorov–Smirnov distance between f's responses on the past cases where
//! its recommendation was correct and where it was wrong, taken one-sided (wrong ones below,
//! correct ones above: f is consulted only when s_f > t_f), t_f the threshold attaining it. The
//! paper counts "recommendations made in the past"; here every feature that could recommend is
//! scored on every case (what it would have recommended, before the case enters its list), so a
//! feature earns its KSD without having to be chosen first. A feature never wrong so far has
//! KSD 1 − 1/(c + 1) after c correct cases, so longer records rank higher.
//!
//! **Learn one case** (the paper's loop): recommend; if the error modulo symmetry exceeds
//! `correct_within`, refit every mixture from the case lists and recommend again; if still
//! wrong, add two features: a random primitive of the image (one of its strongest-response
//! pixels) and an existing feature extended by a random strong pixel near its last element.
//! Every `discard_every` cases, the features not chosen within that many cases are dropped
//! (except those added within them).

use rand::SeedableRng;
use rand::seq::IndexedRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::circular::{VonMisesMixture, wrap};
use crate::constellation::{Constellation, PrimitiveField};
use crate::error::LearnError;

/// The loop's settings; the paper leaves every one open (docs/vision.md gives our choices).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OrientationParams {
    /// A recommendation is correct within this error modulo symmetry, rad.
    pub correct_within: f64,
    /// The object's symmetry order n: hand orientations 2π/n apart are equivalent.
    pub symmetry: u32,
    /// Offsets a mode needs to be recommended from.
    pub min_support: usize,
    /// Largest number of mixture components tried by ICL.
    pub max_k: usize,
    /// A feature is present in an image from this response on.
    pub presence: f64,
    /// Cases between discards of unused features.
    pub discard_every: usize,
    /// Features kept at most (the oldest unused go first).
    pub max_features: usize,
    /// A new element of an extended feature lies this far from its last element, pixels.
    pub extend_radius: (f64, f64),
    /// New primitives come from the strongest pixels: this fraction of them.
    pub strong_fraction: f64,
    /// Placements this close to the border are not scored, pixels.
    pub margin: usize,
    pub seed: u64,
}

impl Default for OrientationParams {
    fn default() -> Self {
        Self {
            correct_within: 15f64.to_radians(),
            symmetry: 1,
            min_support: 3,
            max_k: 3,
            presence: 0.7,
            discard_every: 25,
            max_features: 200,
            extend_radius: (5.0, 16.0),
            strong_fraction: 0.05,
            margin: 3,
            seed: 0,
        }
    }
}

/// A learned feature and its record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Feature {
    pub constellation: Constellation,
    /// Folded offsets n·(θ_h − θ_f) of the cases where the feature was present.
    pub offsets: Vec<f64>,
    pub mixture: Option<VonMisesMixture>,
    /// Responses on the cases where its recommendation was correct, and wrong.
    pub correct: Vec<f64>,
    pub wrong: Vec<f64>,
    pub ksd: f64,
    pub threshold: f64,
    /// The last case it was chosen as the recommendation on, and the case it was added on.
    pub last_chosen: Option<usize>,
    pub born: usize,
    /// The utilities (seed 000: the grasp's μ₀) of its recommendations on past cases.
    #[serde(default)]
    pub utilities: Vec<f64>,
}

impl Feature {
    /// The median utility of its past recommendations (the expected μ₀ that decides between
    /// grasp types; the median, so that a few grasps without equilibrium do not outweigh many
    /// good ones); `None` before any case with a utility.
    pub fn expected_utility(&self) -> Option<f64> {
        if self.utilities.is_empty() {
            return None;
        }
        let mut v = self.utilities.clone();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        Some(if n % 2 == 1 {
            v[n / 2]
        } else {
            (v[n / 2 - 1] + v[n / 2]) / 2.0
        })
    }
}

/// One training case besides its image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Case<'a> {
    /// The hand orientation of its good grasp, rad.
    pub hand: f64,
    /// The object's symmetry order for this case's correctness check (images of objects of
    /// different symmetries can train one learner whose offsets are not folded).
    pub symmetry: u32,
    /// The utility (seed 000: μ₀) of a grasp from each hand orientation of an even grid over
    /// a full turn (entry k at k · 2π / len), finite; or none. Each feature that could
    /// recommend records the utility at the orientation it recommends: its μ₀ statistics.
    pub utility: Option<&'a [f64]>,
}

/// The utility of `row` (a grid over a full turn) nearest orientation `a`.
pub fn utility_at(row: &[f64], a: f64) -> f64 {
    let n = row.len() as f64;
    let k = (a.rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU * n).round() as usize;
    row[k % row.len()]
}

/// A recommended hand orientation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Recommendation {
    /// Hand orientation, rad, in [0, 2π/n).
    pub orientation: f64,
    pub feature: usize,
    /// The feature's response, its KSD and the chosen mode's κ.
    pub strength: f64,
    pub ksd: f64,
    pub kappa: f64,
    /// The feature's expected utility ([`Feature::expected_utility`]).
    pub expected_utility: Option<f64>,
}

/// What one training case did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step {
    /// The first recommendation was within `correct_within`.
    Correct,
    /// Wrong at first, right after refitting the mixtures.
    Corrected,
    /// Still wrong (or no recommendation): new features were added (two when the image has a
    /// feature to extend, else one).
    Added,
}

#[derive(Clone, Debug)]
pub struct OrientationLearner {
    pub params: OrientationParams,
    pub features: Vec<Feature>,
    rng: ChaCha8Rng,
    cases: usize,
}

impl OrientationLearner {
    pub fn new(params: OrientationParams) -> Result<Self, LearnError> {
        let ok = params.correct_within > 0.0
            && params.correct_within.is_finite()
            && (1..=360).contains(&params.symmetry)
            && params.min_support >= 1
            && (1..=8).contains(&params.max_k)
            && (0.0..1.0).contains(&params.presence)
            && params.discard_every >= 1
            && params.max_features >= 2
            && 1.0 <= params.extend_radius.0
            && params.extend_radius.0 <= params.extend_radius.1
            && params.strong_fraction > 0.0
            && params.strong_fraction <= 1.0;
        if !ok {
            return Err(LearnError::InvalidParameter {
                name: "orientation learning",
                reason: "threshold > 0, symmetry 1..=360, support ≥ 1, K 1..=8, presence in [0, 1), discard ≥ 1, ≥ 2 features, 1 ≤ radii in order, strong fraction in (0, 1]",
            });
        }
        Ok(Self {
            rng: ChaCha8Rng::seed_from_u64(params.seed),
            params,
            features: Vec::new(),
            cases: 0,
        })
    }

    fn fold(&self) -> f64 {
        f64::from(self.params.symmetry)
    }

    /// The error between two hand orientations modulo the object's symmetry, rad.
    pub fn error(&self, a: f64, b: f64) -> f64 {
        error_modulo(a, b, self.params.symmetry)
    }

    /// Every feature's response to `field`: (s_f, θ_f, pixel of the first element).
    fn respond_all(&self, field: &PrimitiveField) -> Vec<(f64, f64, (usize, usize))> {
        self.features
            .iter()
            .map(|f| {
                let r = f.constellation.respond(field, self.params.margin);
                (r.strength, r.orientation, r.pixel)
            })
            .collect()
    }

    /// What feature `i` would recommend at response (s, θ_f), with the mode's κ.
    fn feature_says(&self, i: usize, theta_f: f64) -> Option<(f64, f64)> {
        let f = &self.features[i];
        let m = f.mixture.as_ref()?;
        let mut support = vec![0usize; m.components.len()];
        for &o in &f.offsets {
            let best = (0..m.components.len()).max_by(|&a, &b| {
                let pa = m.weights[a] * m.components[a].pdf(o);
                let pb = m.weights[b] * m.components[b].pdf(o);
                pa.total_cmp(&pb)
            })?;
            support[best] += 1;
        }
        let mode = (0..m.components.len())
            .filter(|&k| support[k] >= self.params.min_support)
            .max_by(|&a, &b| m.components[a].kappa.total_cmp(&m.components[b].kappa))?;
        let c = m.components[mode];
        let n = self.fold();
        let mut folded = wrap(n * theta_f + c.mu).rem_euclid(std::f64::consts::TAU);
        if folded >= std::f64::consts::TAU {
            folded = 0.0; // rem_euclid of a tiny negative number
        }
        Some((folded / n, c.kappa))
    }

    fn choose(&self, responses: &[(f64, f64, (usize, usize))]) -> Option<Recommendation> {
        let mut best: Option<Recommendation> = None;
        for (i, &(s, theta_f, _)) in responses.iter().enumerate() {
            let f = &self.features[i];
            if s < self.params.presence || s <= f.threshold {
                continue;
            }
            let Some((orientation, kappa)) = self.feature_says(i, theta_f) else {
                continue;
            };
            let better = best.is_none_or(|b| {
                f.ksd > b.ksd
                    || (f.ksd == b.ksd && f.correct.len() > self.features[b.feature].correct.len())
            });
            if better {
                best = Some(Recommendation {
                    orientation,
                    feature: i,
                    strength: s,
                    ksd: f.ksd,
                    kappa,
                    expected_utility: f.expected_utility(),
                });
            }
        }
        best
    }

    /// The recommended hand orientation for an image, if any feature can give one.
    pub fn recommend(&self, field: &PrimitiveField) -> Option<Recommendation> {
        self.choose(&self.respond_all(field))
    }

    /// Learns from one training case: the image and the hand orientation of its good grasp.
    pub fn learn(&mut self, field: &PrimitiveField, hand: f64) -> Result<Step, LearnError> {
        let symmetry = self.params.symmetry;
        self.learn_case(
            field,
            Case {
                hand,
                symmetry,
                utility: None,
            },
        )
    }

    /// [`OrientationLearner::learn`] with the case's own symmetry and utility.
    pub fn learn_case(&mut self, field: &PrimitiveField, case: Case) -> Result<Step, LearnError> {
        let hand = case.hand;
        if !hand.is_finite()
            || !(1..=360).contains(&case.symmetry)
            || case
                .utility
                .is_some_and(|u| u.is_empty() || u.iter().any(|x| !x.is_finite()))
        {
            return Err(LearnError::InvalidParameter {
                name: "training case",
                reason: "the hand orientation and the utilities must be finite (a nonempty row), the symmetry 1..=360",
            });
        }
        let m = self.params.margin;
        if field.width <= 2 * m || field.height <= 2 * m {
            return Err(LearnError::InvalidParameter {
                name: "image",
                reason: "must be larger than twice the margin each way",
            });
        }
        let responses = self.respond_all(field);
        // The recommendation first, from what was learned before this case.
        let first = self.choose(&responses);
        if let Some(r) = first {
            self.features[r.feature].last_chosen = Some(self.cases);
        }
        // Then score every feature that could recommend, before the case enters its list.
        for (i, &(s, theta_f, _)) in responses.iter().enumerate() {
            if s < self.params.presence {
                continue;
            }
            if let Some((says, _)) = self.feature_says(i, theta_f) {
                let right = error_modulo(says, hand, case.symmetry) <= self.params.correct_within;
                let f = &mut self.features[i];
                f.utilities
                    .extend(case.utility.map(|row| utility_at(row, says)));
                if right {
                    f.correct.push(s);
                } else {
                    f.wrong.push(s);
                }
                (f.ksd, f.threshold) = discrimination(&f.correct, &f.wrong);
            }
        }
        let n = self.fold();
        for (f, &(s, theta_f, _)) in self.features.iter_mut().zip(&responses) {
            if s >= self.params.presence {
                f.offsets.push(wrap(n * (hand - theta_f)));
            }
        }
        let right = |r: Option<Recommendation>, me: &Self| {
            r.is_some_and(|r| {
                error_modulo(r.orientation, hand, case.symmetry) <= me.params.correct_within
            })
        };
        let step = if right(first, self) {
            Step::Correct
        } else {
            self.refit()?;
            if right(self.choose(&responses), self) {
                Step::Corrected
            } else {
                self.add_features(field, &responses)?;
                Step::Added
            }
        };
        self.cases += 1;
        if self.cases.is_multiple_of(self.params.discard_every) {
            self.discard();
        }
        Ok(step)
    }

    /// Refits every feature's mixture from its case list (K by ICL).
    fn refit(&mut self) -> Result<(), LearnError> {
        let (max_k, min) = (self.params.max_k, self.params.min_support);
        for (i, f) in self.features.iter_mut().enumerate() {
            if f.offsets.len() >= min {
                let seed = self.params.seed ^ (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
                f.mixture = Some(VonMisesMixture::fit_icl(&f.offsets, max_k, seed)?);
            }
        }
        Ok(())
    }

    /// Two new features from this image: a random strong primitive, and a random existing
    /// feature extended by a strong pixel near where its last element lies here.
    fn add_features(
        &mut self,
        field: &PrimitiveField,
        responses: &[(f64, f64, (usize, usize))],
    ) -> Result<(), LearnError> {
        let strong = strong_pixels(field, self.params.margin, self.params.strong_fraction);
        let Some(&p) = strong.choose(&mut self.rng) else {
            return Ok(());
        };
        let primitive = Constellation::from_pixels(field, &[p])?;
        self.push(primitive);
        // Extend a feature present in this image, from where its whole chain was found.
        let present: Vec<usize> = (0..responses.len())
            .filter(|&i| responses[i].0 >= self.params.presence)
            .collect();
        if let Some(&i) = present.choose(&mut self.rng) {
            let (_, _, at) = responses[i];
            let (_, elements) = self.features[i].constellation.score_at(field, at.0, at.1);
            if elements.len() != self.features[i].constellation.patterns.len() {
                return Ok(());
            }
            let last = elements[elements.len() - 1];
            let (lo, hi) = self.params.extend_radius;
            let near: Vec<(usize, usize)> = strong
                .iter()
                .copied()
                .filter(|&(x, y)| {
                    let d = (x as f64 - last.0 as f64).hypot(y as f64 - last.1 as f64);
                    (lo..=hi).contains(&d)
                })
                .collect();
            if let Some(&q) = near.choose(&mut self.rng)
                && let Ok(c) = self.features[i].constellation.extended(field, last, q)
            {
                self.push(c);
            }
        }
        Ok(())
    }

    fn push(&mut self, constellation: Constellation) {
        self.features.push(Feature {
            constellation,
            offsets: Vec::new(),
            mixture: None,
            correct: Vec::new(),
            wrong: Vec::new(),
            ksd: 0.0,
            threshold: 0.0,
            last_chosen: None,
            born: self.cases,
            utilities: Vec::new(),
        });
    }

    /// Drops the features not chosen within the last discard period, except those added in
    /// it; beyond `max_features`, the least recently chosen (then oldest) go.
    fn discard(&mut self) {
        let (now, every) = (self.cases, self.params.discard_every);
        let recent =
            |f: &Feature| f.born + every > now || f.last_chosen.is_some_and(|c| c + every >= now);
        self.features.retain(recent);
        while self.features.len() > self.params.max_features {
            let Some(i) = (0..self.features.len())
                .min_by_key(|&i| (self.features[i].last_chosen, self.features[i].born))
            else {
                break;
            };
            self.features.remove(i);
        }
    }
}

/// The error between two orientations modulo an n-fold symmetry, rad, in [0, π/n].
pub fn error_modulo(a: f64, b: f64, n: u32) -> f64 {
    let n = f64::from(n.max(1));
    wrap(n * (a - b)).abs() / n
}

/// KSD and its threshold from a feature's correct and wrong responses (see the module docs).
/// One-sided: D = max_t F_wrong(t) − F_correct(t), the share of wrong cases at or below t
/// less the share of correct ones, so that "consult only when s > t" is what separates them
/// (a feature right only on its weak responses gets no credit).
fn discrimination(correct: &[f64], wrong: &[f64]) -> (f64, f64) {
    if correct.is_empty() {
        return (0.0, 0.0);
    }
    if wrong.is_empty() {
        return (1.0 - 1.0 / (correct.len() as f64 + 1.0), 0.0);
    }
    let below = |v: &[f64], t: f64| v.iter().filter(|x| **x <= t).count() as f64 / v.len() as f64;
    let mut best = (0.0, 0.0);
    for &t in correct.iter().chain(wrong) {
        let d = below(wrong, t) - below(correct, t);
        if d > best.0 || (d == best.0 && d > 0.0 && t < best.1) {
            best = (d, t);
        }
    }
    best
}

/// The `fraction` of pixels (at least `margin` from the borders) with the largest primitive
/// vectors: where the image has structure.
fn strong_pixels(field: &PrimitiveField, margin: usize, fraction: f64) -> Vec<(usize, usize)> {
    let mut all: Vec<(f64, (usize, usize))> = Vec::new();
    for y in margin..field.height.saturating_sub(margin) {
        for x in margin..field.width.saturating_sub(margin) {
            let (v, _) = field.at(x, y);
            all.push((v.iter().map(|a| a * a).sum::<f64>(), (x, y)));
        }
    }
    all.sort_by(|a, b| b.0.total_cmp(&a.0));
    let keep = ((all.len() as f64 * fraction).ceil() as usize).clamp(1, all.len().max(1));
    all.into_iter().take(keep).map(|(_, p)| p).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One-sided by hand: right on strong responses, wrong on weak ones separates fully at
    /// t = 0.3; the reverse earns nothing; a mix in between.
    #[test]
    fn ksd_credits_only_a_separation_above_the_threshold() {
        assert_eq!(discrimination(&[0.8, 0.9], &[0.2, 0.3]), (1.0, 0.3));
        assert_eq!(discrimination(&[0.2, 0.3], &[0.8, 0.9]), (0.0, 0.0));
        // Wrong {0.4, 0.7}, correct {0.5, 0.9}: at t = 0.4, 1/2 − 0 = 0.5; at 0.7, 1 − 1/2.
        assert_eq!(discrimination(&[0.5, 0.9], &[0.4, 0.7]), (0.5, 0.4));
        assert_eq!(discrimination(&[0.5, 0.6, 0.7], &[]).0, 0.75);
        assert_eq!(discrimination(&[], &[0.5]), (0.0, 0.0));
    }
}
