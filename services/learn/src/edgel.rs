//! Seed 004's edgels and edgel constellations.
//!
//! An edgel is an edge pixel described by its orientation and magnitude (the paper, §2.1): here
//! a pixel whose gradient at scale σ is at least a threshold and at least its two neighbours
//! along the gradient (non-maximum suppression, so that an edge is one pixel wide), with the
//! gradient's direction as its orientation. An [`EdgelMap`] keeps only that, one byte per pixel,
//! so that a learner can hold a couple of thousand images at once.
//!
//! A constellation ([`EdgelChain`]) is a rigid set of edgels: every element after the first
//! is placed by its distance from the first, the direction of that offset and its turn, both
//! relative to the first element's orientation, so it is rotation-invariant in the image
//! plane. Matching places the first element on an edgel and looks for the second near where
//! it should be; the second's *position* then fixes the constellation's rotation (a baseline
//! of many pixels measures it far better than one edgel's orientation, whose error of a few
//! degrees would move a far element by pixels), and every further element must lie within a
//! pixel of its place. An element scores max(0, cos(orientation error)), a placement its
//! least element, and the constellation's degree of match in an image is its best placement:
//! 1 when every edgel lies exactly where and as the constellation expects.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::circular::wrap;
use crate::constellation::{Link, MAX_LINK};
use crate::error::LearnError;
use crate::steerable::{Gray, gradient};

/// A pixel that is no edgel.
const NO_EDGE: u8 = 255;
/// Orientation levels over 2π (255 of them, about 1.4° each; 255 itself means no edgel).
const LEVELS: f64 = 255.0;

/// How edgels are found: the gradient's scale (σ, pixels) and the least gradient magnitude
/// (intensity units per pixel).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EdgeParams {
    pub sigma: f64,
    pub threshold: f64,
}

/// An image's edgels.
#[derive(Clone, Debug, PartialEq)]
pub struct EdgelMap {
    pub width: usize,
    pub height: usize,
    orientation: Vec<u8>,
    edges: Vec<(u16, u16)>,
}

fn quantise(theta: f64) -> u8 {
    let level = (theta.rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU * LEVELS).round();
    (level as u32 % LEVELS as u32) as u8
}

fn level_angle(level: u8) -> f64 {
    f64::from(level) * std::f64::consts::TAU / LEVELS
}

impl EdgelMap {
    /// The edgels of `img` (at most 65,535 pixels a side). Pixels within two of the border are
    /// left out: the border's repeated pixels make edges of their own.
    pub fn new(img: &Gray, p: &EdgeParams) -> Result<Self, LearnError> {
        if !(p.threshold.is_finite() && p.threshold > 0.0)
            || img.width > u16::MAX as usize
            || img.height > u16::MAX as usize
        {
            return Err(LearnError::InvalidParameter {
                name: "edgels",
                reason: "a positive finite threshold, images at most 65,535 pixels a side",
            });
        }
        let (gx, gy) = gradient(img, p.sigma)?;
        let (w, h) = (img.width, img.height);
        let magnitude: Vec<f64> = gx.iter().zip(&gy).map(|(x, y)| x.hypot(*y)).collect();
        let mut orientation = vec![NO_EDGE; w * h];
        let mut edges = Vec::new();
        for y in 2..h.saturating_sub(2) {
            for x in 2..w.saturating_sub(2) {
                let i = y * w + x;
                let m = magnitude[i];
                if m < p.threshold {
                    continue;
                }
                // The neighbours along the gradient: its cosine and sine rounded, which gives
                // 60° sectors about the axes and 30° about the diagonals (not the usual 45°).
                let theta = gy[i].atan2(gx[i]);
                let (dx, dy) = (theta.cos().round() as isize, theta.sin().round() as isize);
                let at = |sx: isize, sy: isize| {
                    magnitude[(y as isize + sy) as usize * w + (x as isize + sx) as usize]
                };
                // Strict on one side: an edge midway between two pixels keeps one.
                if m >= at(dx, dy) && m > at(-dx, -dy) {
                    orientation[i] = quantise(theta);
                    edges.push((x as u16, y as u16));
                }
            }
        }
        Ok(Self {
            width: w,
            height: h,
            orientation,
            edges,
        })
    }

    /// The edgel's orientation at (`x`, `y`), if there is one.
    pub fn orientation(&self, x: usize, y: usize) -> Option<f64> {
        let level = self.orientation[y * self.width + x];
        (level != NO_EDGE).then(|| level_angle(level))
    }

    /// Every edgel's pixel, in row order.
    pub fn edges(&self) -> &[(u16, u16)] {
        &self.edges
    }
}

/// How far (radians) the second element may lie off the direction its link gives: the slack
/// the first element's own orientation error needs.
pub const ROTATION_SLACK: f64 = 0.2;

/// A constellation of edgels: the first element, and one placement per further element
/// relative to it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EdgelChain {
    pub links: Vec<Link>,
}

impl EdgelChain {
    /// The constellation of the edgels at `pixels` (the first 1 to [`MAX_LINK`] pixels from
    /// every other, at least two elements).
    pub fn from_pixels(map: &EdgelMap, pixels: &[(usize, usize)]) -> Result<Self, LearnError> {
        let bad = LearnError::InvalidParameter {
            name: "edgel constellation",
            reason: "two edgels or more inside the image, 1 to 256 pixels from the first",
        };
        if pixels.len() < 2 {
            return Err(bad);
        }
        let mut thetas = Vec::with_capacity(pixels.len());
        for &(x, y) in pixels {
            if x >= map.width || y >= map.height {
                return Err(bad);
            }
            thetas.push(map.orientation(x, y).ok_or(bad.clone())?);
        }
        let (x0, y0) = (pixels[0].0 as f64, pixels[0].1 as f64);
        let mut links = Vec::with_capacity(pixels.len() - 1);
        for (k, &(x, y)) in pixels.iter().enumerate().skip(1) {
            let (dx, dy) = (x as f64 - x0, y as f64 - y0);
            let distance = dx.hypot(dy);
            if !(1.0..=MAX_LINK).contains(&distance) {
                return Err(bad);
            }
            links.push(Link {
                distance,
                direction: dy.atan2(dx) - thetas[0],
                turn: thetas[k] - thetas[0],
            });
        }
        Ok(Self { links })
    }

    /// A constellation of `elements` (≥ 2) edgels drawn from `map`: the first anywhere, the
    /// others `link_range` pixels from it and more than 2 from each other. `None` when the
    /// image has too few edgels for it (after a few tries).
    pub fn sample(
        map: &EdgelMap,
        elements: usize,
        link_range: (f64, f64),
        rng: &mut ChaCha8Rng,
    ) -> Option<(Self, Vec<(usize, usize)>)> {
        let edges = map.edges();
        if edges.is_empty() || elements < 2 {
            return None;
        }
        let (lo2, hi2) = (link_range.0.powi(2), link_range.1.powi(2));
        let d2 = |(x, y): (usize, usize), (ex, ey): (u16, u16)| {
            (ex as f64 - x as f64).powi(2) + (ey as f64 - y as f64).powi(2)
        };
        for _ in 0..8 {
            let (x, y) = edges[rng.random_range(0..edges.len())];
            let first = (x as usize, y as usize);
            let mut options: Vec<(u16, u16)> = edges
                .iter()
                .copied()
                .filter(|&e| (lo2..=hi2).contains(&d2(first, e)))
                .collect();
            let mut pixels = vec![first];
            while pixels.len() < elements && !options.is_empty() {
                let (ex, ey) = options.swap_remove(rng.random_range(0..options.len()));
                pixels.push((ex as usize, ey as usize));
                options.retain(|&o| d2((ex as usize, ey as usize), o) > 4.0);
            }
            if pixels.len() == elements {
                return Self::from_pixels(map, &pixels).ok().map(|c| (c, pixels));
            }
        }
        None
    }

    pub fn elements(&self) -> usize {
        self.links.len() + 1
    }

    /// The constellation's score with its first element on the edgel at (`x`, `y`) (0 when
    /// there is none, or once the score cannot exceed `floor`), and where its elements were
    /// found.
    pub fn score_at(
        &self,
        map: &EdgelMap,
        x: usize,
        y: usize,
        floor: f64,
    ) -> (f64, Vec<(usize, usize)>) {
        let mut best = (0.0, vec![(x, y)]);
        let Some(theta0) = map.orientation(x, y) else {
            return best;
        };
        let Some((second, rest)) = self.links.split_first() else {
            return best;
        };
        let (px, py) = (x as f64, y as f64);
        let aim = theta0 + second.direction;
        let (tx, ty) = (
            px + second.distance * aim.cos(),
            py + second.distance * aim.sin(),
        );
        let reach = (second.distance * ROTATION_SLACK.sin()).max(1.0).ceil() as i64;
        let (w, h) = (map.width as i64, map.height as i64);
        for cy in (ty.round() as i64 - reach).max(0)..=(ty.round() as i64 + reach).min(h - 1) {
            for cx in (tx.round() as i64 - reach).max(0)..=(tx.round() as i64 + reach).min(w - 1) {
                let (cx, cy) = (cx as usize, cy as usize);
                let Some(theta1) = map.orientation(cx, cy) else {
                    continue;
                };
                let (dx, dy) = (cx as f64 - px, cy as f64 - py);
                if (dx.hypot(dy) - second.distance).abs() > 1.5 {
                    continue;
                }
                // The constellation's frame as the second element's position gives it.
                let turn = wrap(dy.atan2(dx) - aim);
                if turn.abs() > ROTATION_SLACK {
                    continue;
                }
                let frame = theta0 + turn;
                let mut score = turn
                    .cos()
                    .min((theta1 - frame - second.turn).cos().max(0.0));
                let mut at = vec![(x, y), (cx, cy)];
                for link in rest {
                    if score <= floor.max(best.0) {
                        break;
                    }
                    let (found, s) = self.element_near(map, (px, py), frame, link);
                    score = score.min(s);
                    at.push(found);
                }
                if score > floor.max(best.0) && at.len() == self.elements() {
                    best = (score, at);
                }
            }
        }
        best
    }

    /// The best edgel within a pixel of where `link` puts an element in the frame at `origin`
    /// turned by `frame`: its pixel and score.
    fn element_near(
        &self,
        map: &EdgelMap,
        (px, py): (f64, f64),
        frame: f64,
        link: &Link,
    ) -> ((usize, usize), f64) {
        let a = frame + link.direction;
        let (tx, ty) = (px + link.distance * a.cos(), py + link.distance * a.sin());
        let expected = frame + link.turn;
        let mut best = (
            (tx.round().max(0.0) as usize, ty.round().max(0.0) as usize),
            0.0,
        );
        for oy in -1..=1 {
            for ox in -1..=1 {
                let (cx, cy) = (tx.round() as i64 + ox, ty.round() as i64 + oy);
                if cx < 0 || cy < 0 || cx >= map.width as i64 || cy >= map.height as i64 {
                    continue;
                }
                let (cx, cy) = (cx as usize, cy as usize);
                if let Some(t) = map.orientation(cx, cy) {
                    let s = (t - expected).cos().max(0.0);
                    if s > best.1 {
                        best = ((cx, cy), s);
                    }
                }
            }
        }
        best
    }

    /// The degree of match: the best placement's score over every edgel, and that placement's
    /// first pixel (`None` when nothing matches at all).
    pub fn degree(&self, map: &EdgelMap) -> (f64, Option<(usize, usize)>) {
        let mut best = (0.0, None);
        for &(x, y) in map.edges() {
            let (s, _) = self.score_at(map, x as usize, y as usize, best.0);
            if s > best.0 {
                best = (s, Some((x as usize, y as usize)));
                if s >= 1.0 {
                    break;
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use std::f64::consts::PI;

    /// A bright L-shaped plate and a disc on a dark ground, turned by `angle` about the
    /// image's centre and shifted by `shift` pixels.
    fn plate(size: usize, angle: f64, shift: (f64, f64)) -> Gray {
        let c = (size as f64 - 1.0) / 2.0;
        let (s, co) = angle.sin_cos();
        let px = (0..size)
            .flat_map(|y| (0..size).map(move |x| (x, y)))
            .map(|(x, y)| {
                let (dx, dy) = (x as f64 - c - shift.0, y as f64 - c - shift.1);
                let (u, v) = (co * dx + s * dy, -s * dx + co * dy);
                let l = (u.abs() < 18.0 && (-18.0..-6.0).contains(&v))
                    || ((-18.0..-6.0).contains(&u) && v.abs() < 18.0);
                let disc = (u - 9.0).hypot(v - 9.0) < 6.0;
                if l || disc { 0.8 } else { 0.1 }
            })
            .collect();
        Gray::new(size, size, px).unwrap()
    }

    const EDGES: EdgeParams = EdgeParams {
        sigma: 1.5,
        threshold: 0.05,
    };

    /// Edgels lie on the plate's outline, one pixel wide, their orientation the outward
    /// normal (the gradient points from dark to bright: into the plate).
    #[test]
    fn edgels_trace_the_outline_with_its_normal() {
        let img = plate(64, 0.0, (0.0, 0.0));
        let map = EdgelMap::new(&img, &EDGES).unwrap();
        assert!(map.edges().len() > 100, "{}", map.edges().len());
        // The plate's top edge (v = −18, so y ≈ 31.5 − 18 = 13.5) away from corners: the
        // gradient points down (+y, into the plate): orientation π/2.
        let on_top: Vec<_> = (25..35)
            .filter_map(|x| (11..17).find_map(|y| map.orientation(x, y).map(|t| (y, t))))
            .collect();
        assert_eq!(on_top.len(), 10, "{on_top:?}");
        for (y, t) in on_top {
            assert!((13..=14).contains(&y), "{y}");
            assert!((t - PI / 2.0).abs() < 0.03, "{t}");
        }
        // One pixel wide: no two edgels on top of each other in that column.
        // Column 30 crosses the plate's top arm: two edges.
        assert_eq!(
            (0..64)
                .filter(|&y| map.orientation(30, y).is_some())
                .count(),
            2
        );
        assert!(map.orientation(31, 40).is_none());
    }

    /// A chain sampled from an image matches it fully; it matches the image turned by any
    /// angle and shifted nearly fully, its first element where the turn took it; a chain
    /// moved out of shape does not.
    #[test]
    fn a_chain_matches_its_image_turned_and_shifted() {
        let size = 72;
        let base = EdgelMap::new(&plate(size, 0.0, (0.0, 0.0)), &EDGES).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (chain, pixels) = EdgelChain::sample(&base, 4, (6.0, 20.0), &mut rng).unwrap();
        assert_eq!(chain.elements(), 4);
        let (own, at) = chain.score_at(&base, pixels[0].0, pixels[0].1, 0.0);
        assert!((own - 1.0).abs() < 1e-9, "{own}");
        // Along an edge a neighbouring edgel of the same orientation fits as well.
        assert_eq!(at[0], pixels[0]);
        for (f, p) in at.iter().zip(&pixels) {
            assert!(
                (f.0 as f64 - p.0 as f64).hypot(f.1 as f64 - p.1 as f64) < 2.5,
                "{at:?} {pixels:?}"
            );
        }
        assert_eq!(chain.degree(&base).0, own);
        for (angle, shift) in [
            (PI / 2.0, (0.0, 0.0)),
            (0.7, (3.0, -2.0)),
            (-2.3, (-4.0, 1.0)),
        ] {
            let map = EdgelMap::new(&plate(size, angle, shift), &EDGES).unwrap();
            let (degree, first) = chain.degree(&map);
            assert!(degree > 0.9, "turned {angle}: {degree}");
            let c = (size as f64 - 1.0) / 2.0;
            let (dx, dy) = (pixels[0].0 as f64 - c, pixels[0].1 as f64 - c);
            let (s, co) = angle.sin_cos();
            let expected = (
                c + shift.0 + co * dx - s * dy,
                c + shift.1 + s * dx + co * dy,
            );
            let (fx, fy) = first.unwrap();
            // Along a straight edge the chain fits as well a step or two further on.
            let off = (fx as f64 - expected.0).hypot(fy as f64 - expected.1);
            assert!(
                off < 4.0,
                "turned {angle}: found at {first:?}, expected {expected:?}"
            );
        }
        let mut bent = chain.clone();
        bent.links[1].direction += 0.6;
        bent.links[2].turn += 1.0;
        let (there, _) = bent.score_at(&base, pixels[0].0, pixels[0].1, 0.0);
        assert!(there < 0.5, "{there}");
        // Elsewhere the plate's many edges fit it partly, never fully.
        assert!(bent.degree(&base).0 < 0.9, "{}", bent.degree(&base).0);
    }

    #[test]
    fn bad_chains_and_maps_are_errors() {
        let img = plate(40, 0.0, (0.0, 0.0));
        let map = EdgelMap::new(&img, &EDGES).unwrap();
        assert!(EdgelChain::from_pixels(&map, &[]).is_err());
        let edge = map.edges()[0];
        assert!(EdgelChain::from_pixels(&map, &[(edge.0 as usize, edge.1 as usize)]).is_err());
        // (20, 20) is outside the plate and on no edge: no edgel.
        assert!(
            EdgelChain::from_pixels(&map, &[(edge.0 as usize, edge.1 as usize), (20, 20)]).is_err()
        );
        assert!(EdgelChain::from_pixels(&map, &[(100, 3)]).is_err());
        let bad = EdgeParams {
            sigma: 1.5,
            threshold: f64::NAN,
        };
        assert!(EdgelMap::new(&img, &bad).is_err());
        let flat = Gray::new(30, 30, vec![0.5; 900]).unwrap();
        let empty = EdgelMap::new(&flat, &EDGES).unwrap();
        assert!(empty.edges().is_empty());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert!(EdgelChain::sample(&empty, 3, (5.0, 10.0), &mut rng).is_none());
    }
}
