//! Densities of hand orientations as unit quaternions, with q ≡ −q (seed 004, part B, Eq. 3–7).
//!
//! - Dimroth–Watson: f(q | u, κ) = exp(κ (qᵀu)²) / (2π² ₁F₁(½; 2; κ)), one preferred
//!   orientation ±u.
//! - Girdle: f(q | u₁, u₂, κ) = κ exp(κ [(qᵀu₁)² + (qᵀu₂)²]) / (2π² (e^κ − 1)), a circle of
//!   orientations: every rotation of the hand about one axis (the plane of u₁, u₂ in S³).
//!
//! Both normalisers are exact. For uniform q on S³, t = (qᵀu)² follows Beta(½, 3/2), whose
//! moment generating function is ₁F₁(½; 2; κ). And s = (qᵀu₁)² + (qᵀu₂)² follows Beta(1, 1),
//! the uniform law on [0, 1].
//!
//! Maximum likelihood (Eq. 5–7) uses the eigen-decomposition of the (weighted) scatter matrix
//! A = Σ wᵢ qᵢqᵢᵀ / Σ wᵢ. The axes are its top eigenvectors. κ solves a monotone equation in one
//! variable: E[t] = λ₁ for the Watson density, and E[s] = λ₁ + λ₂ for the girdle.

use nalgebra::{Matrix4, SymmetricEigen, Vector4};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::LearnError;

/// ln(2π²), the log area of S³.
fn ln_area_s3() -> f64 {
    (2.0 * std::f64::consts::PI * std::f64::consts::PI).ln()
}

/// Concentrations are capped here. Data on one exact orientation would otherwise give κ = ∞.
/// At this cap the angular spread is about 0.3° (for the Watson density, a rotation angle θ
/// near the mode has density ∝ exp(−κθ²/4)).
pub const KAPPA_MAX: f64 = prehend_protocol::kinds::canonical::KAPPA_MAX;

/// ln Γ(x) for x > 0 (Lanczos, g = 7, 9 terms; relative error below 1e-15 in this use).
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Γ(x)Γ(1−x) = π / sin(πx).
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut sum = C[0];
    for (i, &c) in C.iter().enumerate().skip(1) {
        sum += c / (x + i as f64);
    }
    let t = x + G + 0.5;
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + sum.ln()
}

/// ln ₁F₁(a; b; x), Kummer's confluent hypergeometric function, for a, b > 0 and any finite x.
///
/// For x ≥ 0 it sums the power series, whose terms are all positive, or for x > 60 uses the
/// asymptotic series Γ(b)/Γ(a) eˣ x^(a−b) Σ (b−a)ₙ(1−a)ₙ / (n! xⁿ), which is exact to rounding
/// there. Negative x goes through Kummer's transformation ₁F₁(a; b; x) = eˣ ₁F₁(b−a; b; −x).
pub fn ln_kummer(a: f64, b: f64, x: f64) -> f64 {
    if x < 0.0 {
        return x + ln_kummer(b - a, b, -x);
    }
    if x > 60.0 {
        let (mut term, mut sum) = (1.0f64, 1.0f64);
        for n in 0..200 {
            let n = n as f64;
            let next = term * (b - a + n) * (1.0 - a + n) / ((n + 1.0) * x);
            if next.abs() >= term.abs() || next.abs() < 1e-17 * sum.abs() {
                break;
            }
            term = next;
            sum += term;
        }
        return ln_gamma(b) - ln_gamma(a) + x + (a - b) * x.ln() + sum.ln();
    }
    let (mut term, mut sum) = (1.0f64, 1.0f64);
    let mut n = 0.0;
    loop {
        term *= (a + n) / (b + n) * x / (n + 1.0);
        sum += term;
        n += 1.0;
        if term < 1e-17 * sum && n > x {
            break;
        }
    }
    sum.ln()
}

/// E[(qᵀu)²] under the Watson density with concentration κ: d/dκ ln ₁F₁(½; 2; κ), that is
/// ¼ ₁F₁(3/2; 3; κ) / ₁F₁(½; 2; κ). It rises from ¼ (uniform) toward 1.
pub fn watson_mean_t(kappa: f64) -> f64 {
    0.25 * (ln_kummer(1.5, 3.0, kappa) - ln_kummer(0.5, 2.0, kappa)).exp()
}

/// E[(qᵀu₁)² + (qᵀu₂)²] under the girdle density: 1/(1 − e^{−κ}) − 1/κ. It rises from ½
/// toward 1.
pub fn girdle_mean_s(kappa: f64) -> f64 {
    if kappa.abs() < 1e-4 {
        return 0.5 + kappa / 12.0;
    }
    1.0 / -(-kappa).exp_m1() - 1.0 / kappa
}

/// ln((e^κ − 1)/κ), the girdle's log normaliser without the area.
fn ln_girdle_integral(kappa: f64) -> f64 {
    if kappa.abs() < 1e-8 {
        return kappa / 2.0;
    }
    if kappa < 1.0 {
        return (kappa.exp_m1() / kappa).ln();
    }
    kappa + (-(-kappa).exp_m1()).ln() - kappa.ln()
}

/// The κ ≥ 0 with `mean(κ) = target`, for an increasing `mean` with `mean(0) = floor`. Targets
/// at or below the floor give 0, the uniform density; κ is capped at [`KAPPA_MAX`]. Solved by
/// regula falsi (Illinois) in ln κ, which needs about 10 evaluations.
fn solve_kappa(mean: impl Fn(f64) -> f64, floor: f64, target: f64) -> f64 {
    if target <= floor + 1e-12 {
        return 0.0;
    }
    if target >= mean(KAPPA_MAX) {
        return KAPPA_MAX;
    }
    let g = |s: f64| mean(s.exp()) - target;
    let (mut lo, mut hi) = (-20.0f64, KAPPA_MAX.ln());
    let (mut flo, mut fhi) = (g(lo), g(hi));
    if flo >= 0.0 {
        return lo.exp();
    }
    let mut side = 0;
    for _ in 0..200 {
        let s = (lo * fhi - hi * flo) / (fhi - flo);
        let fs = g(s);
        if fs.abs() < 1e-14 || (hi - lo) < 1e-13 {
            return s.exp();
        }
        if fs < 0.0 {
            lo = s;
            flo = fs;
            if side == -1 {
                fhi /= 2.0;
            }
            side = -1;
        } else {
            hi = s;
            fhi = fs;
            if side == 1 {
                flo /= 2.0;
            }
            side = 1;
        }
    }
    (0.5 * (lo + hi)).exp()
}

/// The responsibility-weighted scatter matrix Σ wᵢ qᵢqᵢᵀ / Σ wᵢ. Its trace is 1.
pub fn scatter(qs: &[Vector4<f64>], weights: &[f64]) -> Result<Matrix4<f64>, LearnError> {
    if qs.len() != weights.len() {
        return Err(LearnError::Dimension {
            what: "weights per orientation",
            expected: qs.len(),
            got: weights.len(),
        });
    }
    let mut a = Matrix4::zeros();
    let mut total = 0.0;
    for (q, &w) in qs.iter().zip(weights) {
        if !(w >= 0.0 && w.is_finite()) {
            return Err(LearnError::InvalidParameter {
                name: "weights",
                reason: "must be finite and at least 0",
            });
        }
        let off_sphere = (q.norm() - 1.0).abs();
        if off_sphere.is_nan() || off_sphere >= 1e-6 {
            return Err(LearnError::InvalidParameter {
                name: "orientations",
                reason: "must be unit quaternions",
            });
        }
        a += q * q.transpose() * w;
        total += w;
    }
    if total <= 0.0 {
        return Err(LearnError::NotEnough("weights that sum to more than zero"));
    }
    Ok(a / total)
}

/// Eigenvalues (descending) and their eigenvectors of a symmetric 4×4 matrix.
fn sorted_eigen(a: &Matrix4<f64>) -> ([f64; 4], [Vector4<f64>; 4]) {
    let e = SymmetricEigen::new(*a);
    let mut order = [0usize, 1, 2, 3];
    order.sort_by(|&i, &j| e.eigenvalues[j].total_cmp(&e.eigenvalues[i]));
    let values = order.map(|i| e.eigenvalues[i]);
    let vectors = order.map(|i| e.eigenvectors.column(i).into_owned());
    (values, vectors)
}

/// A Dimroth–Watson density on S³: one preferred orientation ±u.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Watson {
    pub u: Vector4<f64>,
    pub kappa: f64,
}

impl Watson {
    /// Maximum likelihood from a scatter matrix ([`scatter`]).
    pub fn fit(a: &Matrix4<f64>) -> Watson {
        let (values, vectors) = sorted_eigen(a);
        Watson {
            u: vectors[0],
            kappa: solve_kappa(watson_mean_t, 0.25, values[0]),
        }
    }

    /// ln of the normalising constant F(κ) = 1 / (2π² ₁F₁(½; 2; κ)).
    pub fn ln_normaliser(&self) -> f64 {
        -ln_area_s3() - ln_kummer(0.5, 2.0, self.kappa)
    }

    pub fn ln_density(&self, q: &Vector4<f64>) -> f64 {
        self.kappa * q.dot(&self.u).powi(2) + self.ln_normaliser()
    }

    /// An exact draw: t = (qᵀu)² by rejection from its uniform-sphere law Beta(½, 3/2), with
    /// acceptance e^{κ(t−1)}, then a uniform direction orthogonal to u. It costs about
    /// 1.8 κ^{3/2} proposals per draw for large κ (900 at κ = 65, a 10° spread).
    pub fn sample(&self, rng: &mut impl Rng) -> Vector4<f64> {
        let t = loop {
            let z = gaussian4(rng);
            let t = z[0] * z[0] / z.norm_squared();
            if rng.random::<f64>() < (self.kappa * (t - 1.0)).exp() {
                break t;
            }
        };
        let basis = complement(&[self.u]);
        let v = unit_in(&basis, rng);
        let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
        (self.u * t.sqrt() * sign + v * (1.0 - t).sqrt()).normalize()
    }
}

/// A girdle density on S³: a circle of orientations in the plane of u₁ and u₂.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Girdle {
    pub u1: Vector4<f64>,
    pub u2: Vector4<f64>,
    pub kappa: f64,
}

impl Girdle {
    /// Maximum likelihood from a scatter matrix ([`scatter`]).
    pub fn fit(a: &Matrix4<f64>) -> Girdle {
        let (values, vectors) = sorted_eigen(a);
        Girdle {
            u1: vectors[0],
            u2: vectors[1],
            kappa: solve_kappa(girdle_mean_s, 0.5, values[0] + values[1]),
        }
    }

    /// ln of the normalising constant F̂(κ) = κ / (2π² (e^κ − 1)).
    pub fn ln_normaliser(&self) -> f64 {
        -ln_area_s3() - ln_girdle_integral(self.kappa)
    }

    pub fn ln_density(&self, q: &Vector4<f64>) -> f64 {
        let s = q.dot(&self.u1).powi(2) + q.dot(&self.u2).powi(2);
        self.kappa * s + self.ln_normaliser()
    }

    /// The orientation of the circle nearest to `q`: its projection on the plane of u₁, u₂,
    /// normalised (a reach target, seed 004's "nearest point on the circle").
    pub fn nearest(&self, q: &Vector4<f64>) -> Vector4<f64> {
        let p = self.u1 * q.dot(&self.u1) + self.u2 * q.dot(&self.u2);
        if p.norm() < 1e-12 {
            self.u1
        } else {
            p.normalize()
        }
    }

    /// An exact draw: s = (qᵀu₁)² + (qᵀu₂)² by inversion of its law ∝ e^{κs} on [0, 1], then
    /// uniform angles in the circle's plane and in its orthogonal plane.
    pub fn sample(&self, rng: &mut impl Rng) -> Vector4<f64> {
        let u: f64 = rng.random();
        let s = if self.kappa < 1e-8 {
            u
        } else {
            (1.0 + (u + (1.0 - u) * (-self.kappa).exp()).ln() / self.kappa).clamp(0.0, 1.0)
        };
        let w = complement(&[self.u1, self.u2]);
        let (phi, psi) = (
            rng.random::<f64>() * std::f64::consts::TAU,
            rng.random::<f64>() * std::f64::consts::TAU,
        );
        let in_plane = self.u1 * phi.cos() + self.u2 * phi.sin();
        let out = w[0] * psi.cos() + w[1] * psi.sin();
        (in_plane * s.sqrt() + out * (1.0 - s).sqrt()).normalize()
    }
}

/// A standard normal draw (Box–Muller; u1 in (0, 1] keeps the log finite).
pub fn standard_normal(rng: &mut impl Rng) -> f64 {
    let u1 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn gaussian4(rng: &mut impl Rng) -> Vector4<f64> {
    Vector4::new(
        standard_normal(rng),
        standard_normal(rng),
        standard_normal(rng),
        standard_normal(rng),
    )
}

/// An orthonormal basis of the complement of the given orthonormal vectors in R⁴.
fn complement(given: &[Vector4<f64>]) -> Vec<Vector4<f64>> {
    let mut basis: Vec<Vector4<f64>> = given.to_vec();
    for axis in 0..4 {
        let mut v = Vector4::zeros();
        v[axis] = 1.0;
        for b in &basis {
            v -= b * b.dot(&v);
        }
        if v.norm() > 1e-6 {
            basis.push(v.normalize());
        }
    }
    basis.split_off(given.len())
}

/// A uniform unit vector in the span of an orthonormal basis.
fn unit_in(basis: &[Vector4<f64>], rng: &mut impl Rng) -> Vector4<f64> {
    let z = gaussian4(rng);
    let v: Vector4<f64> = basis.iter().zip(z.iter()).map(|(b, &c)| b * c).sum();
    v.normalize()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn gamma_and_kummer_closed_forms() {
        let pi = std::f64::consts::PI;
        assert!((ln_gamma(0.5) - pi.sqrt().ln()).abs() < 1e-14);
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-13);
        // ₁F₁(a; a; x) = eˣ, and ₁F₁(1; 2; x) = (eˣ − 1)/x, on both sides of the switch at 60.
        for x in [0.0, 0.3, 5.0, 59.0, 61.0, 400.0] {
            assert!(
                (ln_kummer(1.5, 1.5, x) - x).abs() < 1e-12 * x.max(1.0),
                "{x}"
            );
            let want = ln_girdle_integral(x);
            assert!(
                (ln_kummer(1.0, 2.0, x) - want).abs() < 1e-12 * x.max(1.0),
                "{x}"
            );
        }
        // Kummer's transformation for negative x: ₁F₁(1; 2; −x) = (1 − e^{−x})/x.
        let x = 7.0f64;
        assert!((ln_kummer(1.0, 2.0, -x) - ((1.0 - (-x).exp()) / x).ln()).abs() < 1e-13);
    }

    #[test]
    fn means_span_their_ranges_and_invert() {
        assert!((watson_mean_t(0.0) - 0.25).abs() < 1e-15);
        assert!((girdle_mean_s(0.0) - 0.5).abs() < 1e-15);
        for kappa in [0.01, 1.0, 10.0, 80.0, 1000.0, 20_000.0] {
            let t = watson_mean_t(kappa);
            let s = girdle_mean_s(kappa);
            assert!(t > 0.25 && t < 1.0 && s > 0.5 && s < 1.0, "{kappa}");
            let back = solve_kappa(watson_mean_t, 0.25, t);
            // dE/dκ ≈ 1.5/κ² at large κ: rounding in E limits the inverse to ~1e-8 there.
            assert!((back / kappa - 1.0).abs() < 1e-7, "{kappa} -> {back}");
            let back = solve_kappa(girdle_mean_s, 0.5, s);
            assert!((back / kappa - 1.0).abs() < 1e-7, "{kappa} -> {back}");
        }
        // Large κ: E[t] ≈ 1 − 3/(2κ), E[s] ≈ 1 − 1/κ.
        assert!((watson_mean_t(1e4) - (1.0 - 1.5e-4)).abs() < 1e-7);
        assert!((girdle_mean_s(1e4) - (1.0 - 1e-4)).abs() < 1e-12);
        assert_eq!(solve_kappa(watson_mean_t, 0.25, 0.2), 0.0);
        assert_eq!(solve_kappa(girdle_mean_s, 0.5, 1.0), KAPPA_MAX);
    }

    #[test]
    fn fits_recover_what_was_sampled() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let u = Vector4::new(0.5, -0.5, 0.5, 0.5);
        let truth = Watson { u, kappa: 40.0 };
        let qs: Vec<_> = (0..4000).map(|_| truth.sample(&mut rng)).collect();
        let fit = Watson::fit(&scatter(&qs, &vec![1.0; qs.len()]).unwrap());
        assert!(fit.u.dot(&u).abs() > 0.999, "{:?}", fit.u);
        assert!((fit.kappa / 40.0 - 1.0).abs() < 0.06, "{}", fit.kappa);

        let u1 = Vector4::new(1.0, 0.0, 0.0, 0.0);
        let u2 = Vector4::new(0.0, 0.0, 0.6, 0.8);
        let truth = Girdle {
            u1,
            u2,
            kappa: 30.0,
        };
        let qs: Vec<_> = (0..4000).map(|_| truth.sample(&mut rng)).collect();
        let fit = Girdle::fit(&scatter(&qs, &vec![1.0; qs.len()]).unwrap());
        // The fitted plane is the true one: its projector matches.
        let p = |a: &Vector4<f64>, b: &Vector4<f64>| a * a.transpose() + b * b.transpose();
        assert!((p(&fit.u1, &fit.u2) - p(&u1, &u2)).norm() < 0.05);
        assert!((fit.kappa / 30.0 - 1.0).abs() < 0.06, "{}", fit.kappa);
        // Antipodal symmetry: q and −q have one density.
        let q = qs[0];
        assert_eq!(fit.ln_density(&q), fit.ln_density(&-q));
    }

    #[test]
    fn weights_select_the_sample_they_weight() {
        let a = Vector4::new(1.0, 0.0, 0.0, 0.0);
        let b = Vector4::new(0.0, 1.0, 0.0, 0.0);
        let fit = Watson::fit(&scatter(&[a, b], &[0.0, 1.0]).unwrap());
        assert!(fit.u.dot(&b).abs() > 1.0 - 1e-12);
        assert_eq!(fit.kappa, KAPPA_MAX);
        assert!(scatter(&[a * 2.0], &[1.0]).is_err());
        assert!(scatter(&[a], &[f64::NAN]).is_err());
        assert!(scatter(&[a], &[0.0]).is_err());
    }

    #[test]
    fn girdle_nearest_point_lies_on_the_circle() {
        let g = Girdle {
            u1: Vector4::new(1.0, 0.0, 0.0, 0.0),
            u2: Vector4::new(0.0, 1.0, 0.0, 0.0),
            kappa: 10.0,
        };
        let q = Vector4::new(0.6, 0.0, 0.8, 0.0);
        assert!((g.nearest(&q) - Vector4::new(1.0, 0.0, 0.0, 0.0)).norm() < 1e-12);
    }
}
