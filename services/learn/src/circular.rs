//! Seed 000's orientation statistics: von Mises densities and their mixtures, fitted by maximum
//! likelihood with the number of components chosen by ICL, and the Kolmogorov–Smirnov distance
//! with the threshold that attains it (a feature's KSD_f and t_f).
//!
//! f_vM(θ | μ, κ) = exp(κ cos(θ − μ)) / (2π I₀(κ)). The ML fit of one component has the closed
//! form μ = atan2(Σ sin θ, Σ cos θ) and A(κ) = I₁(κ)/I₀(κ) = R̄ (the mean resultant length),
//! solved here by Newton's method on the exponentially scaled Bessel functions.

use crate::numerics::log_sum_exp;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

use crate::error::LearnError;

/// e^(−x) I₀(x) and e^(−x) I₁(x) for x ≥ 0: the power series below 30 (its terms peak near
/// e^x and stay well inside f64), the asymptotic series above (its error is then below 1e-16).
pub fn bessel_i01_scaled(x: f64) -> (f64, f64) {
    let x = x.abs();
    if x < 30.0 {
        let q = 0.25 * x * x;
        let (mut t0, mut s0, mut t1, mut s1) = (1.0, 1.0, 0.5 * x, 0.5 * x);
        for k in 1..200 {
            let k = k as f64;
            t0 *= q / (k * k);
            t1 *= q / (k * (k + 1.0));
            s0 += t0;
            s1 += t1;
            if t0 < 1e-17 * s0 && t1 < 1e-17 * s1 {
                break;
            }
        }
        let e = (-x).exp();
        (s0 * e, s1 * e)
    } else {
        // I_ν(x) e^(−x) ≈ (2πx)^(−½) Σ_k (−1)^k a_k(ν) / x^k, a_k = Π_{j ≤ k} (4ν² − (2j−1)²) / (8j).
        let series = |nu: f64| {
            let mu = 4.0 * nu * nu;
            let (mut term, mut sum) = (1.0, 1.0);
            for j in 1..30 {
                let jf = j as f64;
                term *= -(mu - (2.0 * jf - 1.0).powi(2)) / (8.0 * jf * x);
                sum += term;
                if term.abs() < 1e-17 {
                    break;
                }
            }
            sum / (TAU * x).sqrt()
        };
        (series(0.0), series(1.0))
    }
}

/// A(κ) = I₁(κ)/I₀(κ), the mean resultant length of a von Mises with concentration κ.
pub fn mean_resultant(kappa: f64) -> f64 {
    let (i0, i1) = bessel_i01_scaled(kappa);
    i1 / i0
}

/// The κ with A(κ) = `r` (0 ≤ r < 1): Newton's method from Fisher's approximation, using
/// A′(κ) = 1 − A/κ − A².
pub fn kappa_for(r: f64) -> f64 {
    if r <= 0.0 {
        return 0.0;
    }
    let r = r.min(1.0 - 1e-12);
    let mut k = if r < 0.53 {
        2.0 * r + r.powi(3) + 5.0 * r.powi(5) / 6.0
    } else if r < 0.85 {
        -0.4 + 1.39 * r + 0.43 / (1.0 - r)
    } else {
        1.0 / (r.powi(3) - 4.0 * r * r + 3.0 * r)
    };
    for _ in 0..100 {
        let a = mean_resultant(k);
        let slope = 1.0 - a / k - a * a;
        if slope.is_nan() || slope <= 0.0 {
            break;
        }
        let next = (k - (a - r) / slope).max(0.5 * k);
        if (next - k).abs() <= 1e-13 * k.max(1.0) {
            k = next;
            break;
        }
        k = next;
    }
    k
}

/// Wraps an angle to (−π, π].
pub fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI { w + TAU } else { w }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VonMises {
    pub mu: f64,
    pub kappa: f64,
}

impl VonMises {
    pub fn ln_pdf(&self, theta: f64) -> f64 {
        self.ln_pdf_given(self.ln_normaliser(), theta)
    }

    /// ln(2π e^(−κ) I₀(κ)): the normaliser less the κ that the density's exponent leaves out.
    fn ln_normaliser(&self) -> f64 {
        let (i0e, _) = bessel_i01_scaled(self.kappa);
        (TAU * i0e).ln()
    }

    /// ln f_vM(θ) with [`Self::ln_normaliser`] already known (it costs a Bessel series).
    fn ln_pdf_given(&self, ln_normaliser: f64, theta: f64) -> f64 {
        // ln I₀(κ) = ln(e^(−κ) I₀(κ)) + κ.
        self.kappa * ((theta - self.mu).cos() - 1.0) - ln_normaliser
    }

    pub fn pdf(&self, theta: f64) -> f64 {
        self.ln_pdf(theta).exp()
    }

    /// The maximum-likelihood von Mises of weighted angles (weights ≥ 0, not all 0).
    pub fn fit_weighted(angles: &[f64], weights: &[f64]) -> Result<Self, LearnError> {
        let (mut c, mut s, mut w) = (0.0, 0.0, 0.0);
        for (a, wi) in angles.iter().zip(weights) {
            if !a.is_finite() || !wi.is_finite() || *wi < 0.0 {
                return Err(LearnError::NonFinite("angle or weight"));
            }
            c += wi * a.cos();
            s += wi * a.sin();
            w += wi;
        }
        if w <= 0.0 || angles.len() != weights.len() {
            return Err(LearnError::InvalidParameter {
                name: "von Mises fit",
                reason: "needs angles with positive total weight, one weight each",
            });
        }
        let r = (c * c + s * s).sqrt() / w;
        Ok(Self {
            mu: s.atan2(c),
            kappa: kappa_for(r),
        })
    }

    pub fn fit(angles: &[f64]) -> Result<Self, LearnError> {
        Self::fit_weighted(angles, &vec![1.0; angles.len()])
    }
}

/// A mixture of von Mises densities on the circle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VonMisesMixture {
    pub weights: Vec<f64>,
    pub components: Vec<VonMises>,
}

/// Concentrations are capped here: a component on a single repeated angle has κ → ∞.
pub const MAX_KAPPA: f64 = 1e5;

impl VonMisesMixture {
    pub fn ln_pdf(&self, theta: f64) -> f64 {
        log_sum_exp(&self.ln_weighted(&self.ln_normalisers(), theta))
    }

    pub fn log_likelihood(&self, angles: &[f64]) -> f64 {
        let norms = self.ln_normalisers();
        angles
            .iter()
            .map(|a| log_sum_exp(&self.ln_weighted(&norms, *a)))
            .sum()
    }

    /// Every component's normaliser, once per pass over the angles.
    fn ln_normalisers(&self) -> Vec<f64> {
        self.components
            .iter()
            .map(VonMises::ln_normaliser)
            .collect()
    }

    /// ln(p_k f_k(θ)) for every component k.
    fn ln_weighted(&self, ln_normalisers: &[f64], theta: f64) -> Vec<f64> {
        self.weights
            .iter()
            .zip(&self.components)
            .zip(ln_normalisers)
            .map(|((w, c), n)| w.ln() + c.ln_pdf_given(*n, theta))
            .collect()
    }

    /// Responsibilities, one row per angle.
    fn responsibilities(&self, angles: &[f64]) -> Vec<Vec<f64>> {
        let norms = self.ln_normalisers();
        angles
            .iter()
            .map(|a| {
                let t = self.ln_weighted(&norms, *a);
                let z = log_sum_exp(&t);
                t.iter().map(|v| (v - z).exp()).collect()
            })
            .collect()
    }

    /// EM for `k` components from `restarts` seeded starts (means at k of the angles, spread
    /// by farthest-point selection from a seeded first pick), keeping the most likely.
    pub fn fit(angles: &[f64], k: usize, restarts: usize, seed: u64) -> Result<Self, LearnError> {
        if k == 0 || angles.len() < k || angles.iter().any(|a| !a.is_finite()) {
            return Err(LearnError::InvalidParameter {
                name: "von Mises mixture",
                reason: "needs k ≥ 1 and at least k finite angles",
            });
        }
        let mut best: Option<(f64, Self)> = None;
        let mut state = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        for _ in 0..restarts.max(1) {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let first = (state >> 33) as usize % angles.len();
            let mut means = vec![angles[first]];
            while means.len() < k {
                let far = angles
                    .iter()
                    .copied()
                    .max_by(|a, b| {
                        let d = |x: f64| {
                            means
                                .iter()
                                .map(|m| wrap(x - m).abs())
                                .fold(f64::INFINITY, f64::min)
                        };
                        d(*a).total_cmp(&d(*b))
                    })
                    .unwrap();
                means.push(far);
            }
            let mut m = Self {
                weights: vec![1.0 / k as f64; k],
                components: means
                    .iter()
                    .map(|&mu| VonMises { mu, kappa: 1.0 })
                    .collect(),
            };
            let mut last = f64::NEG_INFINITY;
            for _ in 0..500 {
                let r = m.responsibilities(angles);
                for j in 0..k {
                    let w: Vec<f64> = r.iter().map(|row| row[j]).collect();
                    let total: f64 = w.iter().sum();
                    m.weights[j] = (total / angles.len() as f64).max(1e-12);
                    if total > 1e-9 {
                        let mut c = VonMises::fit_weighted(angles, &w)?;
                        c.kappa = c.kappa.min(MAX_KAPPA);
                        m.components[j] = c;
                    }
                }
                let sum: f64 = m.weights.iter().sum();
                m.weights.iter_mut().for_each(|w| *w /= sum);
                let ll = m.log_likelihood(angles);
                if (ll - last).abs() <= 1e-10 * ll.abs().max(1.0) {
                    break;
                }
                last = ll;
            }
            let ll = m.log_likelihood(angles);
            if best.as_ref().is_none_or(|(b, _)| ll > *b) {
                best = Some((ll, m));
            }
        }
        Ok(best.expect("one restart at least").1)
    }

    /// The integrated classification likelihood criterion (lower is better): BIC with (3K − 1)
    /// free parameters, plus twice the entropy of the responsibilities, which penalises
    /// components that overlap.
    pub fn icl(&self, angles: &[f64]) -> f64 {
        let n = angles.len() as f64;
        let params = (3 * self.components.len() - 1) as f64;
        let entropy: f64 = self
            .responsibilities(angles)
            .iter()
            .flatten()
            .filter(|r| **r > 0.0)
            .map(|r| -r * r.ln())
            .sum();
        -2.0 * self.log_likelihood(angles) + params * n.ln() + 2.0 * entropy
    }

    /// The mixture with 1..=`max_k` components that minimises ICL.
    pub fn fit_icl(angles: &[f64], max_k: usize, seed: u64) -> Result<Self, LearnError> {
        let mut best: Option<(f64, Self)> = None;
        for k in 1..=max_k.min(angles.len()).max(1) {
            let m = Self::fit(angles, k, 5, seed.wrapping_add(k as u64))?;
            let icl = m.icl(angles);
            if best.as_ref().is_none_or(|(b, _)| icl < *b) {
                best = Some((icl, m));
            }
        }
        Ok(best.expect("k = 1 at least").1)
    }
}

/// The two-sample Kolmogorov–Smirnov distance D = sup_t |F_a(t) − F_b(t)| of the empirical
/// distributions, and the threshold t at which it is attained (the smallest such sample value:
/// "s > t" then separates the two best). `None` when either sample is empty or holds NaN.
pub fn ks_distance(a: &[f64], b: &[f64]) -> Option<(f64, f64)> {
    if a.is_empty() || b.is_empty() || a.iter().chain(b).any(|v| v.is_nan()) {
        return None;
    }
    let mut a = a.to_vec();
    let mut b = b.to_vec();
    a.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (mut i, mut j) = (0, 0);
    let (mut best, mut at) = (0.0, a[0].min(b[0]));
    while i < a.len() || j < b.len() {
        // Step past every sample equal to the next value, in both.
        let t = match (a.get(i), b.get(j)) {
            (Some(x), Some(y)) => x.min(*y),
            (Some(x), None) => *x,
            (None, Some(y)) => *y,
            (None, None) => break,
        };
        while i < a.len() && a[i] <= t {
            i += 1;
        }
        while j < b.len() && b[j] <= t {
            j += 1;
        }
        let d = (i as f64 / na - j as f64 / nb).abs();
        if d > best {
            best = d;
            at = t;
        }
    }
    Some((best, at))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_sampling::{GridSampler, Lcg};

    #[test]
    fn bessel_ratios_and_their_inverse_agree() {
        for k in [0.01, 0.5, 2.0, 10.0, 29.9, 30.1, 122.09, 700.92, 5000.0] {
            let r = mean_resultant(k);
            assert!(r > 0.0 && r < 1.0);
            let back = kappa_for(r);
            assert!((back - k).abs() < 1e-7 * k, "{k}: {back}");
        }
        // The two series meet at 30 without a step.
        let (a, b) = (
            bessel_i01_scaled(30.0 - 1e-12),
            bessel_i01_scaled(30.0 + 1e-12),
        );
        assert!(
            (a.0 - b.0).abs() < 1e-14 && (a.1 - b.1).abs() < 1e-14,
            "{a:?} {b:?}"
        );
        assert_eq!(kappa_for(0.0), 0.0);
    }

    /// The paper's Fig. 13 example, two components (μ = 0.10, κ = 122.09) and (μ = 2.17,
    /// κ = 700.92): sampled, fitted, and told apart from one and three components by ICL.
    #[test]
    fn icl_recovers_the_papers_two_component_example() {
        let truth = [
            VonMises {
                mu: 0.10,
                kappa: 122.09,
            },
            VonMises {
                mu: 2.17,
                kappa: 700.92,
            },
        ];
        let mut lcg = Lcg(99);
        let samplers: Vec<GridSampler> = truth
            .iter()
            .map(|c| GridSampler::new(-PI, PI, 20_000, |t| c.pdf(t)))
            .collect();
        let angles: Vec<f64> = (0..300)
            .map(|i| samplers[i % 2].draw(lcg.uniform()))
            .collect();
        let m = VonMisesMixture::fit_icl(&angles, 4, 1).unwrap();
        assert_eq!(m.components.len(), 2, "{m:?}");
        let mut found = m.components.clone();
        found.sort_by(|a, b| a.mu.total_cmp(&b.mu));
        for (f, t) in found.iter().zip(&truth) {
            assert!((f.mu - t.mu).abs() < 0.03, "{f:?} against {t:?}");
            assert!((f.kappa / t.kappa).ln().abs() < 0.4, "{f:?} against {t:?}");
        }
        assert!(m.weights.iter().all(|w| (w - 0.5).abs() < 0.05));
    }

    #[test]
    fn ks_distance_by_hand() {
        // F_a steps by 1/3 at 1, 2 and 3; F_b by 1/2 at 2.5 and 3.5: the gap is widest, 2/3,
        // from 2 until 2.5.
        let (d, t) = ks_distance(&[1.0, 2.0, 3.0], &[2.5, 3.5]).unwrap();
        assert!((d - 2.0 / 3.0).abs() < 1e-12, "{d}");
        assert_eq!(t, 2.0);
        assert!(ks_distance(&[], &[1.0]).is_none());
        assert!(ks_distance(&[f64::NAN], &[1.0]).is_none());
        // Ties across the samples are stepped together.
        assert_eq!(ks_distance(&[1.0, 1.0], &[1.0, 1.0]).unwrap().0, 0.0);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(VonMises::fit(&[]).is_err());
        assert!(VonMises::fit(&[f64::NAN]).is_err());
        assert!(VonMisesMixture::fit(&[0.1], 2, 1, 0).is_err());
    }
}
