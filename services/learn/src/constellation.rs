//! Seed 000's and 004's constellations: chains of primitives (texels or edgels) in a fixed
//! relative arrangement, found in an image whatever its rotation.
//!
//! A chain of n primitives has n − 1 links; a link from element k to k + 1 holds the distance
//! d_k (pixels), the direction of the step relative to element k's orientation (α_k), and the
//! turn of element k + 1's orientation relative to element k's (β_k): 2(n − 1) angles and
//! n − 1 distances, all relative, so a turned image holds the same chain turned with it.
//!
//! The response at a placement of the first element at pixel l: walking the chain from l with
//! each element's own orientation, element k scores its pattern's similarity there times
//! max(0, cos(orientation error)), best within one pixel of where the step lands (the steps
//! round to pixels); the placement scores the least of its elements' scores (all must be
//! found). s_f is the best placement's score, θ_f its first element's orientation.

use serde::{Deserialize, Serialize};

use crate::error::LearnError;
use crate::steerable::{PrimitiveKind, Response, Responses, best_response, similarity};

/// Every pixel's primitive vector and orientation, computed once per image and kind.
pub struct PrimitiveField {
    pub kind: PrimitiveKind,
    pub width: usize,
    pub height: usize,
    vectors: Vec<Vec<f64>>,
    orientations: Vec<f64>,
}

impl PrimitiveField {
    pub fn new(kind: PrimitiveKind, r: &Responses) -> Self {
        let n = r.width * r.height;
        let (vectors, orientations) = (0..n).map(|i| r.primitive(kind, i)).unzip();
        Self {
            kind,
            width: r.width,
            height: r.height,
            vectors,
            orientations,
        }
    }

    pub fn at(&self, x: usize, y: usize) -> (&[f64], f64) {
        let i = y * self.width + x;
        (&self.vectors[i], self.orientations[i])
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Link {
    pub distance: f64,
    /// The step's direction relative to the previous element's orientation.
    pub direction: f64,
    /// The next element's orientation relative to the previous element's.
    pub turn: f64,
}

impl Link {
    /// The stored form: `[distance, direction, turn]`.
    pub fn to_array(&self) -> [f64; 3] {
        [self.distance, self.direction, self.turn]
    }

    pub fn from_array(l: [f64; 3]) -> Self {
        Self {
            distance: l[0],
            direction: l[1],
            turn: l[2],
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Constellation {
    pub kind: PrimitiveKind,
    /// One pattern per element.
    pub patterns: Vec<Vec<f64>>,
    /// One link fewer than patterns.
    pub links: Vec<Link>,
}

/// Links longer than this (pixels) are refused: the chain must fit in the images it is for.
pub const MAX_LINK: f64 = 256.0;

impl Constellation {
    /// The chain through `pixels` (in order, at least one) of `field`'s image.
    pub fn from_pixels(
        field: &PrimitiveField,
        pixels: &[(usize, usize)],
    ) -> Result<Self, LearnError> {
        if pixels.is_empty()
            || pixels
                .iter()
                .any(|(x, y)| *x >= field.width || *y >= field.height)
        {
            return Err(LearnError::InvalidParameter {
                name: "constellation",
                reason: "needs one pixel or more, all inside the image",
            });
        }
        let mut patterns = Vec::new();
        let mut links = Vec::new();
        for (k, &(x, y)) in pixels.iter().enumerate() {
            let (v, theta) = field.at(x, y);
            patterns.push(v.to_vec());
            if k + 1 < pixels.len() {
                let (nx, ny) = pixels[k + 1];
                let (dx, dy) = (nx as f64 - x as f64, ny as f64 - y as f64);
                let distance = dx.hypot(dy);
                if !(1.0..=MAX_LINK).contains(&distance) {
                    return Err(LearnError::InvalidParameter {
                        name: "constellation",
                        reason: "consecutive elements must be 1 to 256 pixels apart",
                    });
                }
                let (_, next_theta) = field.at(nx, ny);
                links.push(Link {
                    distance,
                    direction: dy.atan2(dx) - theta,
                    turn: next_theta - theta,
                });
            }
        }
        Ok(Self {
            kind: field.kind,
            patterns,
            links,
        })
    }

    /// The chain with one more element at `pixel`, linked from where the last element is in
    /// the image the chain was found in (`last_at`, the last element's pixel there).
    pub fn extended(
        &self,
        field: &PrimitiveField,
        last_at: (usize, usize),
        pixel: (usize, usize),
    ) -> Result<Self, LearnError> {
        let tail = Self::from_pixels(field, &[last_at, pixel])?;
        let mut out = self.clone();
        out.patterns.push(tail.patterns[1].clone());
        out.links.push(tail.links[0]);
        Ok(out)
    }

    /// The best score of the chain with its first element at (`x`, `y`), and the pixels the
    /// chain's elements were found at.
    pub fn score_at(
        &self,
        field: &PrimitiveField,
        x: usize,
        y: usize,
    ) -> (f64, Vec<(usize, usize)>) {
        let (v, theta) = field.at(x, y);
        let first = similarity(v, &self.patterns[0]);
        walk_chain(
            &self.links,
            (field.width, field.height),
            (x, y, theta),
            first,
            0.0,
            |k, cx, cy, expected| {
                let (w, t) = field.at(cx, cy);
                let s = similarity(w, &self.patterns[k + 1]) * (t - expected).cos().max(0.0);
                Some((s, t))
            },
        )
    }

    /// s_f: the best placement anywhere at least `margin` pixels from the borders.
    pub fn respond(&self, field: &PrimitiveField, margin: usize) -> Response {
        best_response(field.width, field.height, margin, |x, y| {
            (self.score_at(field, x, y).0, field.at(x, y).1)
        })
    }
}

/// Walks a chain of `links` from its first element at `start` = (x, y, orientation), which
/// scored `first`: each link's step lands relative to the element before it, and `element(k,
/// x, y, expected orientation)` scores element k + 1 at a pixel within one of the landing
/// (`None`: no element there). The walk goes on from where each element was found, along its
/// own orientation. The chain scores its least element; the walk stops with 0 as soon as
/// that falls to `floor` or below (a placement that cannot beat the best so far). Returns the
/// score and the pixels the elements were found at.
pub(crate) fn walk_chain(
    links: &[Link],
    (width, height): (usize, usize),
    start: (usize, usize, f64),
    first: f64,
    floor: f64,
    mut element: impl FnMut(usize, usize, usize, f64) -> Option<(f64, f64)>,
) -> (f64, Vec<(usize, usize)>) {
    let (x, y, mut theta) = start;
    let mut score = first;
    let mut at = vec![(x, y)];
    let (mut px, mut py) = (x as f64, y as f64);
    for (k, link) in links.iter().enumerate() {
        if score <= floor {
            return (0.0, at);
        }
        let a = theta + link.direction;
        let (tx, ty) = (px + link.distance * a.cos(), py + link.distance * a.sin());
        let expected = theta + link.turn;
        let mut best: Option<(f64, usize, usize, f64)> = None;
        for oy in -1..=1 {
            for ox in -1..=1 {
                let (cx, cy) = (tx.round() as i64 + ox, ty.round() as i64 + oy);
                if cx < 0 || cy < 0 || cx >= width as i64 || cy >= height as i64 {
                    continue;
                }
                let (cx, cy) = (cx as usize, cy as usize);
                if let Some((s, t)) = element(k, cx, cy, expected)
                    && best.is_none_or(|b| s > b.0)
                {
                    best = Some((s, cx, cy, t));
                }
            }
        }
        let Some((s, cx, cy, t)) = best else {
            return (0.0, at);
        };
        score = score.min(s);
        at.push((cx, cy));
        (px, py, theta) = (cx as f64, cy as f64, t);
    }
    if score <= floor {
        (0.0, at)
    } else {
        (score, at)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::steerable::Gray;
    use std::f64::consts::PI;

    /// Bars and a blob on a soft background, defined everywhere so that it can be sampled
    /// turned about the image's centre.
    fn scene(x: f64, y: f64) -> f32 {
        let bar = |x0: f64, y0: f64, a: f64| {
            let (s, c) = a.sin_cos();
            let (u, v) = ((x - x0) * c + (y - y0) * s, -(x - x0) * s + (y - y0) * c);
            (-(v * v) / 4.0 - (u * u) / 60.0).exp()
        };
        (0.2 + 0.6 * bar(-8.0, -5.0, 0.4)
            + 0.5 * bar(7.0, 6.0, -1.0)
            + 0.4 * (-((x - 2.0).powi(2) + (y + 10.0).powi(2)) / 12.0).exp()) as f32
    }

    fn turned(size: usize, angle: f64) -> Gray {
        let c = (size as f64 - 1.0) / 2.0;
        let (s, co) = angle.sin_cos();
        let px = (0..size)
            .flat_map(|y| (0..size).map(move |x| (x, y)))
            .map(|(x, y)| {
                let (dx, dy) = (x as f64 - c, y as f64 - c);
                scene(co * dx + s * dy, -s * dx + co * dy)
            })
            .collect();
        Gray::new(size, size, px).unwrap()
    }

    fn field(size: usize, angle: f64, kind: PrimitiveKind) -> PrimitiveField {
        PrimitiveField::new(kind, &responses(size, angle))
    }

    fn responses(size: usize, angle: f64) -> Responses {
        Responses::new(&turned(size, angle), &[1.5, 3.0]).unwrap()
    }

    /// The pixel within 3 of each of `near` with the strongest gradient: where the gradient
    /// nearly vanishes (a bar's ridge) its direction is at the mercy of a half-pixel shift.
    fn strong(r: &Responses, near: &[(usize, usize)]) -> Vec<(usize, usize)> {
        near.iter()
            .map(|&(x0, y0)| {
                (y0 - 3..=y0 + 3)
                    .flat_map(|y| (x0 - 3..=x0 + 3).map(move |x| (x, y)))
                    .max_by(|a, b| {
                        let g = |(x, y): (usize, usize)| {
                            let i = y * r.width + x;
                            r.steered(0, 1, r.orientation(i), i)
                        };
                        g(*a).total_cmp(&g(*b))
                    })
                    .unwrap()
            })
            .collect()
    }

    /// A three-element chain across the bars and the blob finds itself in its own image at
    /// full strength, and in the image turned by any angle where the chain went, its
    /// orientation turned by that angle.
    #[test]
    fn a_constellation_is_found_in_the_turned_image_and_turns_with_it() {
        let size = 51;
        let base = field(size, 0.0, PrimitiveKind::Texel);
        let pixels = strong(&responses(size, 0.0), &[(17, 19), (27, 15), (32, 30)]);
        let chain = Constellation::from_pixels(&base, &pixels).unwrap();
        assert_eq!((chain.patterns.len(), chain.links.len()), (3, 2));
        let (own, at) = chain.score_at(&base, pixels[0].0, pixels[0].1);
        assert!((own - 1.0).abs() < 1e-9, "{own}");
        assert_eq!(at, pixels);
        let home = chain.respond(&base, 6);
        assert_eq!(home.pixel, pixels[0]);
        let c = (size as f64 - 1.0) / 2.0;
        for angle in [PI / 2.0, 0.5, -2.0] {
            let f = field(size, angle, PrimitiveKind::Texel);
            let (s, co) = angle.sin_cos();
            let (dx, dy) = (pixels[0].0 as f64 - c, pixels[0].1 as f64 - c);
            let (xt, yt) = (c + co * dx - s * dy, c + s * dx + co * dy);
            // The chain placed where its first element went (best within a pixel of it: the
            // turned pixel falls between pixels).
            let (there, (bx, by)) = (-1..=1)
                .flat_map(|oy| (-1..=1).map(move |ox| (ox, oy)))
                .map(|(ox, oy)| {
                    let p = (
                        (xt.round() as i64 + ox) as usize,
                        (yt.round() as i64 + oy) as usize,
                    );
                    (chain.score_at(&f, p.0, p.1).0, p)
                })
                .max_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap();
            let exact = (angle - PI / 2.0).abs() < 1e-12;
            let floor = if exact { 1.0 - 1e-6 } else { 0.9 };
            assert!(there > floor, "turned {angle}: {there}");
            // No placement beats it by much (along a bar's edge the chain matches about as
            // well a pixel or two further on, so the best may lie there).
            let found = chain.respond(&f, 6);
            assert!(
                found.strength >= there && found.strength < there + 0.05,
                "{found:?}"
            );
            let shift = (f.at(bx, by).1 - home.orientation - angle + PI).rem_euclid(2.0 * PI) - PI;
            assert!(
                shift.abs() < if exact { 1e-6 } else { 0.1 },
                "turned {angle}: {shift}"
            );
        }
    }

    /// The same chain with one element moved scores less: the arrangement matters, not only
    /// the patterns.
    #[test]
    fn a_rearranged_chain_does_not_match_as_well() {
        let base = field(51, 0.0, PrimitiveKind::Texel);
        let chain = Constellation::from_pixels(&base, &[(17, 19), (27, 15), (32, 30)]).unwrap();
        let mut moved = chain.clone();
        moved.links[1].direction += 1.2;
        let (s, _) = moved.score_at(&base, 17, 19);
        assert!(s < 0.9, "{s}");
        let longer = chain.extended(&base, (32, 30), (36, 22)).unwrap();
        assert_eq!(longer.links.len(), 3);
        assert!((longer.score_at(&base, 17, 19).0 - 1.0).abs() < 1e-9);
    }

    #[test]
    fn bad_chains_are_errors() {
        let base = field(21, 0.0, PrimitiveKind::Edgel);
        assert!(Constellation::from_pixels(&base, &[]).is_err());
        assert!(Constellation::from_pixels(&base, &[(3, 3), (3, 3)]).is_err());
        assert!(Constellation::from_pixels(&base, &[(3, 3), (30, 3)]).is_err());
    }
}
