//! Seed 000's visual primitives: a steerable basis of oriented 2-D Gaussian derivatives.
//!
//! The n-th derivative of an isotropic Gaussian G along the direction u = (cos θ, sin θ) is
//! (u·∇)ⁿG = Σₖ C(n,k) cosⁿ⁻ᵏθ sinᵏθ ∂ₓⁿ⁻ᵏ∂ᵧᵏG, so the n + 1 separable partial derivatives of
//! order n steer it to any θ (Freeman & Adelson's steerability, in its binomial form). An image is
//! convolved once with every partial derivative of orders 1–3 at every scale ([`Responses`]);
//! any oriented response is then a weighted sum.
//!
//! Primitives ([`Responses::texel`], [`Responses::edgel`]) are read at a pixel in its own frame:
//! the local orientation θ is the gradient's direction at the finest scale, and every order is
//! steered to θ and to its n further angles θ + jπ/(n + 1). Turning the image turns θ with it and
//! leaves the vector unchanged, which makes the primitives rotation-invariant.
//!
//! Images are row-major, x along a row (to the right), y down the rows; borders repeat the edge
//! pixel. Scales are the Gaussian's σ in pixels.

use serde::{Deserialize, Serialize};

use crate::error::LearnError;

/// The highest derivative order.
pub const MAX_ORDER: usize = 3;
/// Values per scale in a texel: orders 1, 2 and 3 steered to 2, 3 and 4 angles.
pub const TEXEL_LEN: usize = 2 + 3 + 4;

/// A grey image, row-major.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gray {
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<f32>,
}

impl Gray {
    pub fn new(width: usize, height: usize, pixels: Vec<f32>) -> Result<Self, LearnError> {
        if width == 0 || height == 0 || pixels.len() != width * height {
            return Err(LearnError::Dimension {
                what: "image pixels",
                expected: width * height,
                got: pixels.len(),
            });
        }
        if pixels.iter().any(|p| !p.is_finite()) {
            return Err(LearnError::NonFinite("image pixel"));
        }
        Ok(Self {
            width,
            height,
            pixels,
        })
    }

    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.pixels[y * self.width + x]
    }
}

/// The 1-D Gaussian's derivatives of orders 0..=3 at x, for σ.
pub fn gaussian_derivative(order: usize, sigma: f64, x: f64) -> f64 {
    let s2 = sigma * sigma;
    let g = (-0.5 * x * x / s2).exp() / ((2.0 * std::f64::consts::PI).sqrt() * sigma);
    match order {
        0 => g,
        1 => -x / s2 * g,
        2 => (x * x / (s2 * s2) - 1.0 / s2) * g,
        3 => (3.0 * x / (s2 * s2) - x * x * x / (s2 * s2 * s2)) * g,
        _ => panic!("Gaussian derivatives are tabulated to order 3"),
    }
}

/// Taps either side of a kernel's centre at σ: 4σ keeps derivatives to order 3 within 0.1% of
/// their mass.
pub fn kernel_radius(sigma: f64) -> usize {
    (4.0 * sigma).ceil() as usize
}

fn kernel(order: usize, sigma: f64) -> Vec<f64> {
    let r = kernel_radius(sigma) as isize;
    (-r..=r)
        .map(|i| gaussian_derivative(order, sigma, i as f64))
        .collect()
}

fn binomial(n: usize, k: usize) -> f64 {
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}

/// The weights that steer the order-`n` partials ∂ₓⁿ⁻ᵏ∂ᵧᵏ (k = 0..=n) to the direction θ.
pub fn steering_weights(n: usize, theta: f64) -> Vec<f64> {
    let (s, c) = theta.sin_cos();
    (0..=n)
        .map(|k| binomial(n, k) * c.powi((n - k) as i32) * s.powi(k as i32))
        .collect()
}

/// The 2-D kernel of the order-`n` derivative along θ, built by steering the separable
/// partials: `out[(y + r) * (2r + 1) + (x + r)]`.
pub fn steered_kernel(n: usize, sigma: f64, theta: f64) -> Vec<f64> {
    let r = kernel_radius(sigma) as isize;
    let w = steering_weights(n, theta);
    let mut out = Vec::new();
    for y in -r..=r {
        for x in -r..=r {
            out.push(
                (0..=n)
                    .map(|k| {
                        w[k] * gaussian_derivative(n - k, sigma, x as f64)
                            * gaussian_derivative(k, sigma, y as f64)
                    })
                    .sum(),
            );
        }
    }
    out
}

/// One pass of a separable filter over a `width`-wide row-major image: along its rows
/// (`along_rows`) or its columns, edge pixels repeated. Correlation with the kernel turned
/// round, (f * k)(x) = Σ f(x − i) k(i), so that a derivative kernel gives the derivative of f,
/// not its negative.
fn convolve_axis(src: &[f64], width: usize, kernel: &[f64], along_rows: bool) -> Vec<f64> {
    let (w, h) = (width as isize, (src.len() / width) as isize);
    let r = (kernel.len() / 2) as isize;
    let mut out = vec![0f64; src.len()];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (i, k) in kernel.iter().enumerate() {
                let d = i as isize - r;
                let (xi, yi) = if along_rows {
                    ((x - d).clamp(0, w - 1), y)
                } else {
                    (x, (y - d).clamp(0, h - 1))
                };
                acc += k * src[(yi * w + xi) as usize];
            }
            out[(y * w + x) as usize] = acc;
        }
    }
    out
}

/// The image's gradient (∂ₓ, ∂ᵧ of the Gaussian-smoothed image) at scale σ, row-major: the
/// first-order partials alone, for edgels that need no higher order.
pub fn gradient(img: &Gray, sigma: f64) -> Result<(Vec<f64>, Vec<f64>), LearnError> {
    if !(0.5..=32.0).contains(&sigma) {
        return Err(LearnError::InvalidParameter {
            name: "filter scale",
            reason: "σ in [0.5, 32] pixels",
        });
    }
    let pixels: Vec<f64> = img.pixels.iter().map(|p| *p as f64).collect();
    let (g0, g1) = (kernel(0, sigma), kernel(1, sigma));
    let gx = convolve_axis(
        &convolve_axis(&pixels, img.width, &g1, true),
        img.width,
        &g0,
        false,
    );
    let gy = convolve_axis(
        &convolve_axis(&pixels, img.width, &g0, true),
        img.width,
        &g1,
        false,
    );
    Ok((gx, gy))
}

/// The partial-derivative responses of one image at several scales.
#[derive(Clone, Debug, PartialEq)]
pub struct Responses {
    pub width: usize,
    pub height: usize,
    pub scales: Vec<f64>,
    /// `partials[scale][order - 1][k]`: the image convolved with ∂ₓⁿ⁻ᵏ∂ᵧᵏG, row-major.
    partials: Vec<Vec<Vec<Vec<f32>>>>,
}

impl Responses {
    /// Filters `img` at every scale in `scales` (σ in pixels, each in [0.5, 32]).
    pub fn new(img: &Gray, scales: &[f64]) -> Result<Self, LearnError> {
        if scales.is_empty() || scales.iter().any(|s| !(0.5..=32.0).contains(s)) {
            return Err(LearnError::InvalidParameter {
                name: "filter scales",
                reason: "at least one, each σ in [0.5, 32] pixels",
            });
        }
        let pixels: Vec<f64> = img.pixels.iter().map(|p| *p as f64).collect();
        let partials = scales
            .iter()
            .map(|&sigma| {
                let k: Vec<Vec<f64>> = (0..=MAX_ORDER).map(|o| kernel(o, sigma)).collect();
                // Along the rows with each order once; the partial ∂ₓⁿ⁻ʲ∂ᵧʲ is then that of
                // order n − j along the columns with order j.
                let rows: Vec<Vec<f64>> = k
                    .iter()
                    .map(|kx| convolve_axis(&pixels, img.width, kx, true))
                    .collect();
                (1..=MAX_ORDER)
                    .map(|n| {
                        (0..=n)
                            .map(|j| {
                                convolve_axis(&rows[n - j], img.width, &k[j], false)
                                    .into_iter()
                                    .map(|v| v as f32)
                                    .collect()
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect();
        Ok(Self {
            width: img.width,
            height: img.height,
            scales: scales.to_vec(),
            partials,
        })
    }

    /// The order-`n` derivative along θ at pixel `i` and scale index `s`.
    pub fn steered(&self, s: usize, n: usize, theta: f64, i: usize) -> f64 {
        steering_weights(n, theta)
            .iter()
            .zip(&self.partials[s][n - 1])
            .map(|(w, p)| w * p[i] as f64)
            .sum()
    }

    /// The local orientation at pixel `i`: the finest scale's gradient direction, in (−π, π].
    pub fn orientation(&self, i: usize) -> f64 {
        let g = &self.partials[0][0];
        (g[1][i] as f64).atan2(g[0][i] as f64)
    }

    /// The texel at pixel `i`: per scale, order n steered to θ + jπ/(n + 1), j = 0..=n, for
    /// n = 1, 2, 3 ([`TEXEL_LEN`] values per scale), with θ = [`Self::orientation`].
    pub fn texel(&self, i: usize) -> (Vec<f64>, f64) {
        let theta = self.orientation(i);
        let mut v = Vec::with_capacity(TEXEL_LEN * self.scales.len());
        for s in 0..self.scales.len() {
            for n in 1..=MAX_ORDER {
                for j in 0..=n {
                    let a = theta + j as f64 * std::f64::consts::PI / (n + 1) as f64;
                    v.push(self.steered(s, n, a, i));
                }
            }
        }
        (v, theta)
    }

    /// The primitive of `kind` at pixel `i`, with its orientation.
    pub fn primitive(&self, kind: PrimitiveKind, i: usize) -> (Vec<f64>, f64) {
        match kind {
            PrimitiveKind::Texel => self.texel(i),
            PrimitiveKind::Edgel => self.edgel(i),
        }
    }

    /// The edgel at pixel `i`: the orthogonal pair of first-order derivatives along θ and
    /// θ + π/2 per scale.
    pub fn edgel(&self, i: usize) -> (Vec<f64>, f64) {
        let theta = self.orientation(i);
        let v = (0..self.scales.len())
            .flat_map(|s| {
                [
                    self.steered(s, 1, theta, i),
                    self.steered(s, 1, theta + std::f64::consts::FRAC_PI_2, i),
                ]
            })
            .collect();
        (v, theta)
    }
}

/// A primitive feature: a pattern vector, compared by normalised inner product.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Primitive {
    pub kind: PrimitiveKind,
    pub pattern: Vec<f64>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PrimitiveKind {
    Texel,
    Edgel,
}

/// A feature's response to an image: s_f = max over pixels of s_f(l), and where and at which
/// orientation the strongest occurrence lies.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Response {
    pub strength: f64,
    pub pixel: (usize, usize),
    pub orientation: f64,
}

/// s_f(l) ∈ [0, 1]: the normalised inner product, negative values counting as 0 (an opposite
/// pattern does not match); 0 where either vector is all zeros.
pub fn similarity(a: &[f64], b: &[f64]) -> f64 {
    let (mut dot, mut na, mut nb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        dot += x * y;
        na += x * x;
        nb += y * y;
    }
    if na <= 0.0 || nb <= 0.0 {
        return 0.0;
    }
    (dot / (na.sqrt() * nb.sqrt())).clamp(0.0, 1.0)
}

impl Primitive {
    /// The primitive at pixel (`x`, `y`) of the filtered image.
    pub fn at(kind: PrimitiveKind, r: &Responses, x: usize, y: usize) -> Self {
        let pattern = r.primitive(kind, y * r.width + x).0;
        Self { kind, pattern }
    }

    /// The strongest occurrence in the image, skipping `margin` pixels at the borders (where
    /// the repeated edge pixels make responses of their own). Ties go to the first in row
    /// order.
    pub fn respond(&self, r: &Responses, margin: usize) -> Response {
        best_response(r.width, r.height, margin, |x, y| {
            let (v, theta) = r.primitive(self.kind, y * r.width + x);
            (similarity(&v, &self.pattern), theta)
        })
    }
}

/// The strongest of `score(x, y) = (strength, orientation)` over the pixels at least `margin`
/// from the borders; ties go to the first in row order.
pub fn best_response(
    width: usize,
    height: usize,
    margin: usize,
    mut score: impl FnMut(usize, usize) -> (f64, f64),
) -> Response {
    let mut best = Response {
        strength: 0.0,
        pixel: (margin, margin),
        orientation: 0.0,
    };
    for y in margin..height.saturating_sub(margin) {
        for x in margin..width.saturating_sub(margin) {
            let (strength, orientation) = score(x, y);
            if strength > best.strength {
                best = Response {
                    strength,
                    pixel: (x, y),
                    orientation,
                };
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// The steered kernel of order n at θ equals the n-th derivative of the Gaussian along the
    /// turned axis, evaluated directly: G is isotropic, so in coordinates turned by θ it is
    /// g(x′) g(y′) and its n-th derivative along x′ is g⁽ⁿ⁾(x′) g(y′).
    #[test]
    fn a_steered_filter_equals_the_directly_rotated_filter() {
        for sigma in [1.0, 2.5] {
            let r = kernel_radius(sigma) as isize;
            for n in 1..=MAX_ORDER {
                for theta in [0.0, 0.3, 1.2, 2.0, -2.7, PI] {
                    let steered = steered_kernel(n, sigma, theta);
                    let (s, c) = f64::sin_cos(theta);
                    let mut k = 0;
                    let mut worst: f64 = 0.0;
                    for y in -r..=r {
                        for x in -r..=r {
                            let (x, y) = (x as f64, y as f64);
                            let along = x * c + y * s;
                            let across = -x * s + y * c;
                            let direct = gaussian_derivative(n, sigma, along)
                                * gaussian_derivative(0, sigma, across);
                            worst = worst.max((steered[k] - direct).abs());
                            k += 1;
                        }
                    }
                    assert!(worst < 1e-14, "order {n}, σ {sigma}, θ {theta}: {worst}");
                }
            }
        }
    }

    /// A smooth, textured test image: three oriented waves and a blob, defined everywhere so
    /// that it can be sampled turned by any angle about the image's centre.
    fn pattern(x: f64, y: f64) -> f32 {
        let r2 = (x - 6.0).powi(2) + (y + 4.0).powi(2);
        (0.5 + 0.2 * (0.35 * x + 0.1 * y).sin()
            + 0.15 * (0.2 * x - 0.45 * y).cos()
            + 0.1 * (0.5 * y).sin()
            + 0.3 * (-r2 / 30.0).exp()) as f32
    }

    /// The image of `pattern` turned by `angle` about the centre of a `size` × `size` image
    /// (turned content: pixel p shows the pattern at R(−angle)(p − centre)).
    fn turned(size: usize, angle: f64) -> Gray {
        let c = (size as f64 - 1.0) / 2.0;
        let (s, co) = angle.sin_cos();
        let mut px = Vec::new();
        for y in 0..size {
            for x in 0..size {
                let (dx, dy) = (x as f64 - c, y as f64 - c);
                px.push(pattern(co * dx + s * dy, -s * dx + co * dy));
            }
        }
        Gray::new(size, size, px).unwrap()
    }

    fn angle_diff(a: f64, b: f64) -> f64 {
        (a - b + PI).rem_euclid(2.0 * PI) - PI
    }

    /// A primitive taken from an image finds itself, at full strength, in the image turned by
    /// any angle, at the turned pixel, its orientation shifted by the angle.
    #[test]
    fn primitives_are_invariant_to_turning_the_image_and_their_orientation_turns_with_it() {
        let size = 49;
        let scales = [1.5, 3.0];
        let base = Responses::new(&turned(size, 0.0), &scales).unwrap();
        // A pixel off the centre with a strong gradient (where the gradient nearly vanishes,
        // its direction, and so every odd order's sign, is at the mercy of a half-pixel shift).
        let (x0, y0) = (14..35)
            .flat_map(|y| (14..35).map(move |x| (x, y)))
            .filter(|(x, y)| (*x as i32 - 24).abs() + (*y as i32 - 24).abs() > 6)
            .max_by(|a, b| {
                let g = |(x, y): (usize, usize)| {
                    let i = y * size + x;
                    base.steered(0, 1, base.orientation(i), i)
                };
                g(*a).total_cmp(&g(*b))
            })
            .unwrap();
        for kind in [PrimitiveKind::Texel, PrimitiveKind::Edgel] {
            let f = Primitive::at(kind, &base, x0, y0);
            let own = f.respond(&base, 12);
            assert!((own.strength - 1.0).abs() < 1e-9, "{kind:?}: {own:?}");
            for angle in [PI / 2.0, 0.5, -1.1] {
                let r = Responses::new(&turned(size, angle), &scales).unwrap();
                // Where the pixel went: R(angle)(p − centre).
                let c = (size as f64 - 1.0) / 2.0;
                let (s, co) = f64::sin_cos(angle);
                let (dx, dy) = (x0 as f64 - c, y0 as f64 - c);
                let (xt, yt) = (c + co * dx - s * dy, c + s * dx + co * dy);
                let xi = (xt.round() as usize, yt.round() as usize);
                let there = similarity(&r.primitive(kind, xi.1 * size + xi.0).0, &f.pattern);
                let turned_by = angle_diff(
                    r.orientation(xi.1 * size + xi.0),
                    base.orientation(y0 * size + x0),
                );
                let exact = (angle - PI / 2.0).abs() < 1e-12;
                // A quarter turn moves pixels onto pixels: exact. Otherwise the turned pixel
                // falls between pixels (up to half a pixel off).
                let (min_similarity, max_angle_error) = if exact {
                    (1.0 - 1e-6, 1e-6)
                } else {
                    (0.97, 0.05)
                };
                assert!(there > min_similarity, "{kind:?} at {angle}: {there}");
                assert!(
                    (turned_by - angle).abs() < max_angle_error,
                    "{kind:?} at {angle}: orientation moved by {turned_by}"
                );
                // A texel is distinctive: its strongest occurrence is where it went. (An
                // edgel, a gradient's magnitude over scales, matches many places.)
                if kind == PrimitiveKind::Texel {
                    let found = f.respond(&r, 12);
                    let (fx, fy) = (found.pixel.0 as f64, found.pixel.1 as f64);
                    assert!(found.strength >= there, "{found:?}");
                    assert!(
                        (fx - xt).hypot(fy - yt) < 1.5,
                        "{found:?} against ({xt}, {yt})"
                    );
                    let shift = angle_diff(found.orientation, own.orientation);
                    assert!((shift - angle).abs() < max_angle_error.max(0.05), "{shift}");
                }
            }
        }
    }

    /// On a linear ramp the first derivative along the ramp's direction is its slope, and the
    /// second and third vanish (away from the borders).
    #[test]
    fn derivatives_of_a_ramp_are_its_slope() {
        let (w, h) = (40, 40);
        let slope = (0.02, -0.01);
        let px = (0..h)
            .flat_map(|y| (0..w).map(move |x| (slope.0 * x as f64 + slope.1 * y as f64) as f32))
            .collect();
        let r = Responses::new(&Gray::new(w, h, px).unwrap(), &[2.0]).unwrap();
        let i = 20 * w + 20;
        let along = slope.1.atan2(slope.0);
        let norm = (slope.0 * slope.0 + slope.1 * slope.1).sqrt();
        // The sampled, truncated (4σ) kernel's second moment is σ² to about 0.1%.
        assert!((r.steered(0, 1, along, i) - norm).abs() < 2e-3 * norm);
        assert!((r.orientation(i) - along).abs() < 1e-4);
        // Truncated at 4σ, the even kernels do not sum to exactly zero: a constant leaks into
        // the second derivative at about 1e-4 of it (the pixel here is 0.2).
        assert!(r.steered(0, 2, along, i).abs() < 1e-2 * norm);
        assert!(r.steered(0, 3, 0.4, i).abs() < 1e-2 * norm);
    }

    #[test]
    fn bad_images_and_scales_are_errors() {
        assert!(Gray::new(3, 3, vec![0.0; 8]).is_err());
        assert!(Gray::new(0, 3, vec![]).is_err());
        assert!(Gray::new(1, 1, vec![f32::NAN]).is_err());
        let img = Gray::new(4, 4, vec![0.0; 16]).unwrap();
        assert!(Responses::new(&img, &[]).is_err());
        assert!(Responses::new(&img, &[0.1]).is_err());
        assert!(Responses::new(&img, &[f64::NAN]).is_err());
    }
}
