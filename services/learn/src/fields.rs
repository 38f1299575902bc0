//! Seed 002's potential fields on ECV descriptors (`methods/002-dmp-ecvd-reactive-grasping.md`,
//! "Repelling fields" and "Goals"): short 3D edge segments push the hand away from clutter and
//! open the fingers past the object's edges, and fit the local contact line that sets each
//! finger's goal.
//!
//! Every field is a Nadaraya–Watson blend, u = −s(x) Σ_i r_i c_i / Σ_j r_j, with weights
//! r_i = exp(−½ Σ_k (v_ik − p_k)² / σ_k²) around the point p the field acts on. The paper writes
//! r_i = exp(−(v_i − p)ᵀ h (v_i − p)) with "h = 2[w, l, l]" (finger width w, length l); read
//! literally in metres that weights every descriptor alike, so the widths here are the finger's
//! width and length as standard deviations (a departure in notation, documented in
//! `docs/reactive.md`). The blend is computed relative to the largest weight, so far-away
//! descriptors give a well-defined (and, through the kernels, vanishing) field.
//!
//! The transformation system adds −τ⁻² u; [`FingerField::push`] and [`ReachField::push`]
//! return −u / s(x) (the term's sign as it acts on the motion), so a finger push is ≥ 0 and
//! always opens, and a reach push points away from the edges.

use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

use crate::dmp::Basis;

/// An early-cognitive-vision descriptor: a short edge segment at `position` along the unit
/// `direction` (its sign carries no meaning).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ecvd {
    pub position: Vector3<f64>,
    pub direction: Vector3<f64>,
}

impl Ecvd {
    /// The same segment in another frame: `to_frame` maps this one's coordinates into it.
    pub fn transformed(&self, to_frame: &Isometry3<f64>) -> Self {
        Self {
            position: to_frame.transform_point(&self.position.into()).coords,
            direction: to_frame.transform_vector(&self.direction),
        }
    }

    /// The offset from the edge's line to `p`, perpendicular to the edge:
    /// d = (p − v) − (eᵀ(p − v)) e.
    pub fn offset_to(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let r = p - self.position;
        r - self.direction * self.direction.dot(&r)
    }
}

/// The Nadaraya–Watson weights of `ecvds` around `p`, normalised to sum to one (empty when
/// there are no descriptors).
fn blend_weights(ecvds: &[Ecvd], p: &Vector3<f64>, sigma: &Vector3<f64>) -> Vec<f64> {
    let log_r: Vec<f64> = ecvds
        .iter()
        .map(|e| {
            let d = e.position - p;
            -0.5 * (0..3).map(|k| (d[k] / sigma[k]).powi(2)).sum::<f64>()
        })
        .collect();
    crate::numerics::softmax(&log_r).unwrap_or_default()
}

/// The finger field: logistic-sigmoid potentials about each edge, whose derivative
/// c_i = ρ exp(d_i σ_c⁻²) (1 + exp(d_i σ_c⁻²))⁻², with d_i the fingertip's distance to edge
/// i's line, is ≥ 0, so the fingers only ever open further.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FingerField {
    pub rho: f64,
    /// σ_c; σ_c² is the distance over which the push decays (the paper's form).
    pub sigma_c: f64,
    /// The blend's widths along the finger frame's axes: [finger width, length, length].
    pub widths: Vector3<f64>,
}

impl FingerField {
    /// The opening push on a finger whose tip is at `tip` (finger-frame coordinates, as are
    /// the descriptors), before the schedule's strength.
    pub fn push(&self, tip: &Vector3<f64>, ecvds: &[Ecvd]) -> f64 {
        let w = blend_weights(ecvds, tip, &self.widths);
        ecvds
            .iter()
            .zip(w)
            .map(|(e, w)| {
                let z = e.offset_to(tip).norm() / (self.sigma_c * self.sigma_c);
                // exp(z)/(1 + exp(z))² = exp(−z)/(1 + exp(−z))², which does not overflow.
                let c = self.rho * (-z).exp() / (1.0 + (-z).exp()).powi(2);
                w * c
            })
            .sum()
    }
}

/// The reaching field: Gaussian potentials about each edge, c_i = ϱ d_i σ_d⁻² exp(−½ d_iᵀ d_i
/// σ_d⁻²), d_i from the edge's line to the point the field acts on. The paper acts on the
/// end-effector only and keeps only the component along the task frame's Y ([`Self::push`]).
/// Here it acts on every point of the hand that can meet clutter ([`Self::hand_push`]): the
/// palm, the finger bases, the finger links and the fingertips, in 3D, and the hand, one rigid
/// body on a floating wrist, moves by the points' summed push across the approach (the
/// approach, the task frame's X, is never slowed, as in the paper).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReachField {
    pub rho: f64,
    pub sigma_d: f64,
    /// The blend's widths along the task frame's axes.
    pub widths: Vector3<f64>,
}

impl ReachField {
    /// The field's push at one point `p` (task-frame coordinates, as are the descriptors),
    /// before the schedule's strength: all three components, pointing away from the edges.
    pub fn point_push(&self, p: &Vector3<f64>, ecvds: &[Ecvd]) -> Vector3<f64> {
        let w = blend_weights(ecvds, p, &self.widths);
        let s2 = self.sigma_d * self.sigma_d;
        ecvds
            .iter()
            .zip(w)
            .map(|(e, w)| {
                let d = e.offset_to(p);
                d * (w * self.rho / s2 * (-0.5 * d.norm_squared() / s2).exp())
            })
            .sum()
    }

    /// The paper's push on the end-effector at `hand`: [`Self::point_push`]'s Y component.
    pub fn push(&self, hand: &Vector3<f64>, ecvds: &[Ecvd]) -> Vector3<f64> {
        Vector3::new(0.0, self.point_push(hand, ecvds).y, 0.0)
    }

    /// The push on the whole hand whose clutter-meeting points are `points` (task frame): the
    /// sum of their pushes, without the component along the approach (X).
    pub fn hand_push(&self, points: &[Vector3<f64>], ecvds: &[Ecvd]) -> Vector3<f64> {
        let total: Vector3<f64> = points.iter().map(|p| self.point_push(p, ecvds)).sum();
        Vector3::new(0.0, total.y, total.z)
    }
}

/// A field's strength over the motion, s(x) = Σ ψ_i w_i x / Σ ψ_j on the DMP's own basis, so
/// it vanishes with the phase and the goal attractor wins at the end.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Schedule {
    pub weights: Vec<f64>,
}

impl Schedule {
    /// Strength about 1 while the motion is between fractions `from` and `to` of τ, and about
    /// 0 elsewhere: the basis functions peaking in that window get w_i = 1 / c_i (undoing the
    /// factor x there), the others 0. The paper: reaching in the first 70%, fingers in the
    /// last 30%.
    pub fn window(basis: &Basis, from: f64, to: f64) -> Self {
        let weights = (0..basis.centers.len())
            .map(|i| {
                let when = basis.center_time(i);
                if when >= from && when <= to {
                    1.0 / basis.centers[i]
                } else {
                    0.0
                }
            })
            .collect();
        Self { weights }
    }

    pub fn strength(&self, basis: &Basis, x: f64) -> f64 {
        basis.weighted(&self.weights, x)
    }
}

/// The local contact line in a finger's frame (origin at the finger's base, y along the
/// extended finger, z normal to the palm): y = offset + tan(angle) · x.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactLine {
    /// φ = Σ w_i arctan(e_iy / e_ix) / Σ w_i.
    pub angle: f64,
    /// p̃_y = Σ w_i (v_iy − tan φ · v_ix) / Σ w_i: where the finger's own line meets it.
    pub offset: f64,
}

/// Fits the contact line to the descriptors near the finger (finger-frame coordinates), with
/// w_i = exp(−Σ_k v_ik² / σ_k²). The paper averages arctan(e_y / e_x) as numbers; that is 0/0
/// for an edge along the finger frame's z and wraps at ±90°, so the angle here is the weighted
/// mean *axis* of the edges' in-plane directions (½ atan2 of the doubled angles' weighted sums,
/// each edge weighted also by its in-plane length), which equals the paper's mean when the
/// edges agree. `None` without descriptors with an in-plane direction, or when the line runs
/// along the finger (no intercept).
pub fn contact_line(ecvds: &[Ecvd], sigma: &Vector3<f64>) -> Option<ContactLine> {
    if ecvds.is_empty() {
        return None;
    }
    // exp(−Σ v²/σ²) = the blend's weights with widths σ/√2.
    let w = blend_weights(ecvds, &Vector3::zeros(), &(sigma / 2f64.sqrt()));
    let (mut sin2, mut cos2, mut total) = (0.0, 0.0, 0.0);
    for (e, w) in ecvds.iter().zip(&w) {
        let in_plane = e.direction.xy().norm();
        if in_plane.is_nan() || in_plane <= 1e-9 {
            continue;
        }
        let theta = e.direction.y.atan2(e.direction.x);
        sin2 += w * in_plane * (2.0 * theta).sin();
        cos2 += w * in_plane * (2.0 * theta).cos();
        total += w * in_plane;
    }
    if total.is_nan() || total <= 1e-300 {
        return None;
    }
    let angle = 0.5 * sin2.atan2(cos2);
    if angle.cos().abs() < 1e-6 {
        return None;
    }
    let offset = ecvds
        .iter()
        .zip(&w)
        .map(|(e, w)| w * (e.position.y - angle.tan() * e.position.x))
        .sum();
    Some(ContactLine { angle, offset })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dmp::{DmpParams, phase};
    use proptest::prelude::*;

    fn edge(p: [f64; 3], d: [f64; 3]) -> Ecvd {
        Ecvd {
            position: Vector3::from(p),
            direction: Vector3::from(d).normalize(),
        }
    }

    fn finger() -> FingerField {
        FingerField {
            rho: 1.0,
            sigma_c: 0.1,
            widths: Vector3::new(0.02, 0.08, 0.08),
        }
    }

    fn reach() -> ReachField {
        ReachField {
            rho: 1.0,
            sigma_d: 0.05,
            widths: Vector3::new(0.1, 0.1, 0.1),
        }
    }

    proptest! {
        #[test]
        fn finger_pushes_are_never_negative(
            tip in prop::array::uniform3(-0.3f64..0.3),
            edges in prop::collection::vec(
                (prop::array::uniform3(-0.3f64..0.3), prop::array::uniform3(-1.0f64..1.0)), 0..12),
        ) {
            let ecvds: Vec<Ecvd> = edges
                .iter()
                .filter(|(_, d)| Vector3::from(*d).norm() > 1e-3)
                .map(|(p, d)| edge(*p, *d))
                .collect();
            let push = finger().push(&Vector3::from(tip), &ecvds);
            prop_assert!(push >= 0.0 && push.is_finite());
            prop_assert!(push <= finger().rho * 0.25 + 1e-12);
        }
    }

    #[test]
    fn the_finger_push_is_the_logistic_derivative_of_the_distance_to_the_edge() {
        // One edge along x through the origin; the tip at height h above it.
        let e = [edge([0.0, 0.0, 0.0], [1.0, 0.0, 0.0])];
        let f = finger();
        for h in [0.0, 0.005, 0.01, 0.05] {
            let z: f64 = h / 0.01;
            let expected = z.exp() / (1.0 + z.exp()).powi(2);
            let got = f.push(&Vector3::new(0.3, 0.0, h), &e);
            assert!((got - expected).abs() < 1e-12, "h {h}: {got} vs {expected}");
        }
        assert_eq!(f.push(&Vector3::zeros(), &[]), 0.0);
    }

    #[test]
    fn the_reach_push_points_away_from_the_edge_along_y_only() {
        let r = reach();
        let e = [edge([0.0, 0.0, 0.0], [0.0, 0.0, 1.0])];
        let left = r.push(&Vector3::new(0.02, -0.03, 0.0), &e);
        let right = r.push(&Vector3::new(0.02, 0.03, 0.0), &e);
        assert!(left.y < 0.0 && right.y > 0.0);
        assert_eq!((left.x, left.z), (0.0, 0.0));
        // ϱ (d·Y) σ_d⁻² exp(−½ |d|² σ_d⁻²) for d = (0.02, 0.03, 0).
        let expected = 0.03 / 0.0025 * (-0.5 * 0.0013 / 0.0025f64).exp();
        assert!((right.y - expected).abs() < 1e-12);
        // Far from every edge, nothing: the field decays with the kernel, not the blend.
        assert!(r.push(&Vector3::new(5.0, 5.0, 0.0), &e).y.abs() < 1e-100);
    }

    /// One descriptor placed by hand, a vertical edge through (0.1, 0.02, 0): a point at
    /// (0.12, 0.05, 0.3) is offset d = (0.02, 0.03, 0) from its line (the height along the edge
    /// does not count), so with ϱ = 1 and σ_d = 0.05 the push is d / 0.0025 · exp(−½ · 0.0013 /
    /// 0.0025) in all three components; a second point on the far side pushes the other way,
    /// and the hand's push is the two summed, X dropped.
    #[test]
    fn the_hand_push_sums_each_points_3d_push_across_the_approach() {
        let r = reach();
        let e = [edge([0.1, 0.02, 0.0], [0.0, 0.0, 1.0])];
        let p = Vector3::new(0.12, 0.05, 0.3);
        let k = (-0.5 * 0.0013 / 0.0025f64).exp() / 0.0025;
        let got = r.point_push(&p, &e);
        for (g, want) in got.iter().zip([0.02 * k, 0.03 * k, 0.0]) {
            assert!((g - want).abs() < 1e-9, "{got:?}");
        }
        // A slanted edge: the offset is perpendicular to it, so it has a Z component too.
        let slant = [edge([0.0, 0.0, 0.0], [1.0, 0.0, 1.0])];
        let q = Vector3::new(0.0, 0.0, 0.02);
        // d = q − (e·q) e = (0, 0, 0.02) − 0.01·(1, 0, 1) = (−0.01, 0, 0.01).
        let d: Vector3<f64> = Vector3::new(-0.01, 0.0, 0.01);
        let want = d / 0.0025 * (-0.5 * d.norm_squared() / 0.0025f64).exp();
        assert!((r.point_push(&q, &slant) - want).norm() < 1e-9);
        // Two points on either side of the vertical edge, 1 and 4 cm off in Y.
        let near = Vector3::new(0.1, 0.03, 0.1);
        let far = Vector3::new(0.1, -0.02, 0.1);
        let each = |y: f64| y / 0.0025 * (-0.5 * y * y / 0.0025).exp();
        let hand = r.hand_push(&[near, far], &e);
        assert!(
            (hand.y - (each(0.01) + each(-0.04))).abs() < 1e-9,
            "{hand:?}"
        );
        assert_eq!((hand.x, hand.z), (0.0, 0.0));
        assert_eq!(r.hand_push(&[], &e), Vector3::zeros());
    }

    #[test]
    fn schedules_vanish_with_the_phase_and_sit_where_they_are_asked_to() {
        let p = DmpParams::default();
        let b = Basis::spaced_in_time(p.n_basis, p.alpha_x, p.overlap);
        let reach = Schedule::window(&b, 0.0, 0.7);
        let fingers = Schedule::window(&b, 0.7, 0.95);
        let at = |s: &Schedule, t: f64| s.strength(&b, phase(p.alpha_x, t, 1.0));
        assert!(at(&reach, 0.2) > 0.8 && at(&reach, 0.95) < 0.05);
        assert!(at(&fingers, 0.85) > 0.5 && at(&fingers, 0.2) < 0.05);
        // s(x) ≤ max_i w_i · x: it vanishes with the phase.
        for s in [&reach, &fingers] {
            let top = s.weights.iter().copied().fold(0.0, f64::max);
            for x in [1e-2, 1e-3, 1e-4, 1e-6, 0.0] {
                let v = s.strength(&b, x);
                assert!((0.0..=top * x).contains(&v), "s({x}) = {v}");
            }
        }
    }

    #[test]
    fn contact_lines_are_recovered_from_flat_and_slanted_edges() {
        let sigma = Vector3::new(0.05, 0.1, 0.1);
        for (angle, offset) in [(0.0, 0.06), (0.35, 0.05), (-0.6, 0.08)] {
            let dir = [f64::cos(angle), f64::sin(angle), 0.0];
            let ecvds: Vec<Ecvd> = (-4..=4)
                .map(|k| {
                    let x = 0.01 * k as f64;
                    // Alternate the directions' signs: they carry no meaning.
                    let s = if k % 2 == 0 { 1.0 } else { -1.0 };
                    edge(
                        [x, offset + angle.tan() * x, 0.01 * (k % 3) as f64],
                        [s * dir[0], s * dir[1], 0.0],
                    )
                })
                .collect();
            let line = contact_line(&ecvds, &sigma).unwrap();
            assert!((line.angle - angle).abs() < 1e-12, "{line:?}");
            assert!((line.offset - offset).abs() < 1e-12, "{line:?}");
        }
        assert!(contact_line(&[], &sigma).is_none());
        // Edges along the finger frame's z have no in-plane direction: ignored, not NaN.
        let mut mixed = vec![edge([0.0, 0.05, 0.0], [0.0, 0.0, 1.0])];
        assert!(contact_line(&mixed, &sigma).is_none());
        mixed.push(edge([0.01, 0.05, 0.0], [1.0, 0.0, 0.0]));
        let line = contact_line(&mixed, &sigma).unwrap();
        assert!(line.angle.abs() < 1e-12 && line.offset.is_finite());
        // An edge along the finger (90°): no intercept.
        assert!(contact_line(&[edge([0.0, 0.05, 0.0], [0.0, 1.0, 0.0])], &sigma).is_none());
    }
}
