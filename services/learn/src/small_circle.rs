//! Seed 004's aspect densities: Bingham–Mardia small-circle distributions on S² (Eq. 1) and the
//! aspect estimate that maximises the product of the matched constellations' densities (Eq. 2).
//!
//! b(a | τ, ν, μ) = exp(−τ (μᵀa − ν)²) / F(τ, ν), with
//! F(τ, ν) = ∫_{S²} exp(−τ (μᵀa − ν)²) da = 2π ∫₋₁¹ exp(−τ (t − ν)²) dt
//!         = (π^{3/2} / √τ) [erf(√τ (1 − ν)) + erf(√τ (1 + ν))]
//! (the area element is 2π dt in t = μᵀa). ν ∈ (−1, 1) puts the mode on a small circle about
//! μ, ν = 0 on a great circle, |ν| ≥ 1 makes it unimodal at ±μ.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::error::LearnError;
use crate::nelder_mead::minimize;

/// ln erfc(x), accurate where erfc underflows (x > 25: the asymptotic series).
fn ln_erfc(x: f64) -> f64 {
    if x < 25.0 {
        libm::erfc(x).ln()
    } else {
        let r = 1.0 / (2.0 * x * x);
        -x * x - (x * PI.sqrt()).ln() + (1.0 - r + 3.0 * r * r - 15.0 * r * r * r).ln()
    }
}

/// ln F(τ, ν), for τ > 0 and any finite ν (F is even in ν).
pub fn ln_normaliser(tau: f64, nu: f64) -> f64 {
    let (s, nu) = (tau.sqrt(), nu.abs());
    let bracket = if nu <= 1.0 {
        // Both arguments ≥ 0: a sum of positives.
        (libm::erf(s * (1.0 - nu)) + libm::erf(s * (1.0 + nu))).ln()
    } else {
        // erf(−a) + erf(b) = erfc(a) − erfc(b), a = √τ(ν − 1) < b, in logarithms.
        let (la, lb) = (ln_erfc(s * (nu - 1.0)), ln_erfc(s * (nu + 1.0)));
        la + (-(lb - la).exp()).ln_1p()
    };
    1.5 * PI.ln() - 0.5 * tau.ln() + bracket
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SmallCircle {
    /// The axis (unit).
    pub mu: Vector3<f64>,
    pub tau: f64,
    pub nu: f64,
}

/// Concentrations are kept in this range: a fit to a handful of aspects on one circle would
/// otherwise run τ to infinity.
pub const TAU_RANGE: (f64, f64) = prehend_protocol::kinds::vision::TAU_RANGE;

impl SmallCircle {
    pub fn ln_pdf(&self, a: &Vector3<f64>) -> f64 {
        self.ln_pdf_given(ln_normaliser(self.tau, self.nu), a)
    }

    /// ln b(a) with ln F(τ, ν) already known (it costs two erf calls).
    fn ln_pdf_given(&self, ln_f: f64, a: &Vector3<f64>) -> f64 {
        let d = self.mu.dot(a) - self.nu;
        -self.tau * d * d - ln_f
    }

    pub fn log_likelihood(&self, aspects: &[Vector3<f64>]) -> f64 {
        let ln_f = ln_normaliser(self.tau, self.nu);
        aspects.iter().map(|a| self.ln_pdf_given(ln_f, a)).sum()
    }

    /// The gradient of ln b at `a`, projected onto the sphere's tangent plane there.
    pub fn tangent_gradient(&self, a: &Vector3<f64>) -> Vector3<f64> {
        let g = -2.0 * self.tau * (self.mu.dot(a) - self.nu) * self.mu;
        g - a * a.dot(&g)
    }

    /// The maximum-likelihood small circle of unit aspects (at least 3): Nelder–Mead over the
    /// axis's spherical angles, ln τ and ν, started from the scatter matrix's three
    /// eigenvectors and the mean direction, each read as a circle and as a cap.
    pub fn fit(aspects: &[Vector3<f64>]) -> Result<Self, LearnError> {
        if aspects.len() < 3 {
            return Err(LearnError::InvalidParameter {
                name: "small-circle fit",
                reason: "needs at least 3 aspects",
            });
        }
        if aspects
            .iter()
            .any(|a| !a.iter().all(|v| v.is_finite()) || (a.norm() - 1.0).abs() > 1e-6)
        {
            return Err(LearnError::InvalidParameter {
                name: "small-circle fit",
                reason: "aspects must be finite unit vectors",
            });
        }
        let n = aspects.len() as f64;
        let scatter = aspects
            .iter()
            .fold(Matrix3::zeros(), |m, a| m + a * a.transpose())
            / n;
        let eigen = SymmetricEigen::new(scatter);
        let mean: Vector3<f64> = aspects.iter().sum::<Vector3<f64>>() / n;
        let mut axes: Vec<Vector3<f64>> = (0..3)
            .map(|i| eigen.eigenvectors.column(i).into())
            .collect();
        if mean.norm() > 1e-9 {
            axes.push(mean.normalize());
        }
        let angles = |m: &Vector3<f64>| [m.z.clamp(-1.0, 1.0).acos(), m.y.atan2(m.x)];
        let from = |p: &[f64]| {
            let (th, ph) = (p[0], p[1]);
            SmallCircle {
                mu: Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()),
                tau: p[2].exp(),
                nu: p[3],
            }
        };
        let mut best: Option<(f64, SmallCircle)> = None;
        for axis in &axes {
            let t: Vec<f64> = aspects.iter().map(|a| axis.dot(a)).collect();
            let mt = t.iter().sum::<f64>() / n;
            let var = t.iter().map(|v| (v - mt).powi(2)).sum::<f64>() / n;
            let tau0 = (0.5 / var.max(1e-6)).clamp(TAU_RANGE.0, TAU_RANGE.1);
            let [th, ph] = angles(axis);
            let mut nll = |p: &[f64]| {
                if !(TAU_RANGE.0.ln()..=TAU_RANGE.1.ln()).contains(&p[2])
                    || p[3].abs() > prehend_protocol::kinds::vision::NU_MAX
                {
                    return f64::INFINITY;
                }
                -from(p).log_likelihood(aspects)
            };
            // A cap about the axis is also a unimodal density with ν beyond 1 (there
            // exp(−τ(t − ν)²) ∝ exp(2τν t) near t = 1, a Fisher density of κ = 2τν): start
            // from that reading too, with κ ≈ 1 / (1 − mean t).
            let kappa = 1.0 / (1.0 - mt.abs()).max(1e-3);
            let cap = (
                3.0f64.copysign(mt),
                (kappa / 6.0).clamp(TAU_RANGE.0, TAU_RANGE.1),
            );
            for (nu0, tau) in [(mt, tau0), cap] {
                let (p, v) = minimize(
                    &mut nll,
                    &[th, ph, tau.ln(), nu0],
                    &[0.1, 0.1, 0.5, 0.1],
                    1e-10,
                    4000,
                );
                // Polish from the best point with a smaller simplex.
                let (p, v) = {
                    let (q, w) = minimize(&mut nll, &p, &[0.01, 0.01, 0.05, 0.01], 1e-12, 4000);
                    if w < v { (q, w) } else { (p, v) }
                };
                if best.as_ref().is_none_or(|(b, _)| v < *b) {
                    best = Some((v, from(&p)));
                }
            }
        }
        let mut c = best.expect("three axes at least").1;
        // One density, two spellings: (μ, ν) and (−μ, −ν). Keep ν ≥ 0.
        if c.nu < 0.0 {
            c.mu = -c.mu;
            c.nu = -c.nu;
        }
        Ok(c)
    }
}

/// Point `k` of `n` spread evenly over the sphere (a Fibonacci lattice, from z = 1 down).
pub fn fibonacci_point(k: usize, n: usize) -> Vector3<f64> {
    let golden = PI * (3.0 - 5f64.sqrt());
    let z = 1.0 - 2.0 * (k as f64 + 0.5) / n.max(1) as f64;
    let r = (1.0 - z * z).sqrt();
    Vector3::new(
        r * (golden * k as f64).cos(),
        r * (golden * k as f64).sin(),
        z,
    )
}

/// The aspects maximising Σ ln b_i(a) (Eq. 2), by projected gradient ascent on S² from
/// `starts` starting points spread over the sphere (a Fibonacci lattice); returns the distinct
/// maxima (more than `separation` radians apart) with their log-densities, best first.
pub fn estimate_aspect(
    densities: &[SmallCircle],
    starts: usize,
    separation: f64,
) -> Vec<(Vector3<f64>, f64)> {
    if densities.is_empty() {
        return Vec::new();
    }
    let ln_fs: Vec<f64> = densities
        .iter()
        .map(|d| ln_normaliser(d.tau, d.nu))
        .collect();
    let score = |a: &Vector3<f64>| {
        densities
            .iter()
            .zip(&ln_fs)
            .map(|(d, f)| d.ln_pdf_given(*f, a))
            .sum::<f64>()
    };
    let mut maxima: Vec<(Vector3<f64>, f64)> = Vec::new();
    for k in 0..starts.max(1) {
        let mut a = fibonacci_point(k, starts.max(1));
        let mut value = score(&a);
        let mut step: f64 = 0.1;
        for _ in 0..2000 {
            let g: Vector3<f64> = densities.iter().map(|d| d.tangent_gradient(&a)).sum();
            if g.norm() < 1e-12 || step < 1e-12 {
                break;
            }
            // A step of `step` radians along the gradient, halved until it climbs.
            let candidate = (a + g.normalize() * step.tan()).normalize();
            let v = score(&candidate);
            if v > value {
                (a, value) = (candidate, v);
                step *= 1.5;
            } else {
                step *= 0.5;
            }
        }
        if let Some(m) = maxima.iter_mut().find(|(m, _)| m.angle(&a) < separation) {
            if value > m.1 {
                *m = (a, value);
            }
        } else {
            maxima.push((a, value));
        }
    }
    maxima.sort_by(|x, y| y.1.total_cmp(&x.1));
    maxima
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_sampling::{GridSampler, Lcg};

    /// Samples from b(· | τ, ν, μ): t = μᵀa from exp(−τ(t − ν)²) on [−1, 1] (by inverse CDF on
    /// a fine grid), the azimuth about μ uniform.
    pub(crate) fn sample(c: &SmallCircle, n: usize, seed: u64) -> Vec<Vector3<f64>> {
        let mut lcg = Lcg(seed);
        let t_sampler =
            GridSampler::new(-1.0, 1.0, 20_000, |t| (-c.tau * (t - c.nu).powi(2)).exp());
        let u = c.mu.cross(&Vector3::x());
        let u = if u.norm() < 1e-6 {
            c.mu.cross(&Vector3::y())
        } else {
            u
        }
        .normalize();
        let v = c.mu.cross(&u);
        (0..n)
            .map(|_| {
                let t = t_sampler.draw(lcg.uniform());
                let phi = 2.0 * PI * lcg.uniform();
                let s = (1.0 - t * t).max(0.0).sqrt();
                (c.mu * t + (u * phi.cos() + v * phi.sin()) * s).normalize()
            })
            .collect()
    }

    #[test]
    fn the_papers_examples_are_recovered_from_samples() {
        for (tau, nu) in [(50.0, 1.2), (100.0, 0.8), (100.0, 0.0)] {
            let truth = SmallCircle {
                mu: Vector3::new(0.3, -0.5, 0.8).normalize(),
                tau,
                nu,
            };
            let aspects = sample(&truth, 2000, 5);
            let fit = SmallCircle::fit(&aspects).unwrap();
            // A great circle's axis is ± either way; others keep ν ≥ 0 with μ on their side.
            assert!(fit.mu.dot(&truth.mu).abs() > 0.999, "{fit:?}");
            assert!((fit.tau / tau).ln().abs() < 0.15, "{fit:?} against τ {tau}");
            assert!((fit.nu - nu).abs() < 0.03, "{fit:?} against ν {nu}");
            assert!(fit.log_likelihood(&aspects) >= truth.log_likelihood(&aspects));
        }
    }

    /// Three circles through one point: about x at 60°, about y at 60° and about z at 45°
    /// meet at (½, ½, 1/√2), where every factor peaks; the estimate finds it.
    #[test]
    fn the_aspect_is_where_the_matched_circles_meet() {
        let c = |mu: Vector3<f64>, nu: f64| SmallCircle { mu, tau: 80.0, nu };
        let densities = [
            c(Vector3::x(), 0.5),
            c(Vector3::y(), 0.5),
            c(Vector3::z(), 0.5f64.sqrt()),
        ];
        let maxima = estimate_aspect(&densities, 32, 0.05);
        let expected = Vector3::new(0.5, 0.5, 0.5f64.sqrt());
        assert!(maxima[0].0.angle(&expected) < 1e-4, "{maxima:?}");
        assert!(estimate_aspect(&[], 8, 0.1).is_empty());
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(SmallCircle::fit(&[Vector3::x(), Vector3::y()]).is_err());
        assert!(SmallCircle::fit(&[Vector3::x() * 2.0, Vector3::y(), Vector3::z()]).is_err());
        let nan = Vector3::new(f64::NAN, 0.0, 0.0);
        assert!(SmallCircle::fit(&[nan, Vector3::y(), Vector3::z()]).is_err());
    }
}
