//! An experiment's curve history, bounded per series: every distinct point until a series
//! holds more than [`CAP`], then an even subsample of them: the points whose hash (of x and y)
//! is a multiple of a power-of-two stride that doubles as needed. Which points are kept
//! depends only on the points, not on the order they came in (so not on commit timing when
//! several absorption streams feed one series), and they are real points: a dashboard that
//! merges this history with live points by equal (x, y) draws none twice. The full series
//! stays in the trial log (`results`).

use std::collections::{BTreeMap, BTreeSet};

use prehend_protocol::public::CurvePoint;
use serde::{Deserialize, Serialize};

use crate::experiments::mix;

/// Points kept per series at most.
pub const CAP: usize = 2048;

/// A stride no set of distinct points needs (their hashes would have to agree in 40 bits).
const MAX_STRIDE: u64 = 1 << 40;

#[derive(Debug, Default, Clone, PartialEq, Serialize, Deserialize)]
pub struct Curves {
    series: BTreeMap<String, Series>,
}

#[derive(Debug, Default, Clone, PartialEq, Serialize, Deserialize)]
struct Series {
    /// 1: every point is kept.
    stride: u64,
    points: Vec<(f64, f64)>,
    /// The kept points' bits: a point that is there already is not added again.
    kept: BTreeSet<(u64, u64)>,
}

fn hash(x: f64, y: f64) -> u64 {
    mix(x.to_bits(), y.to_bits())
}

impl Curves {
    pub fn extend<'a>(&mut self, points: impl IntoIterator<Item = &'a CurvePoint>) {
        for p in points {
            self.push(p);
        }
    }

    pub fn push(&mut self, p: &CurvePoint) {
        let s = self.series.entry(p.series.clone()).or_default();
        s.stride = s.stride.max(1);
        if !hash(p.x, p.y).is_multiple_of(s.stride)
            || !s.kept.insert((p.x.to_bits(), p.y.to_bits()))
        {
            return;
        }
        s.points.push((p.x, p.y));
        while s.points.len() > CAP && s.stride < MAX_STRIDE {
            s.stride *= 2;
            let stride = s.stride;
            s.points.retain(|&(x, y)| hash(x, y).is_multiple_of(stride));
            s.kept = s
                .points
                .iter()
                .map(|(x, y)| (x.to_bits(), y.to_bits()))
                .collect();
        }
    }

    /// Every kept point, series by series, each in the order it came.
    pub fn points(&self) -> Vec<CurvePoint> {
        self.series
            .iter()
            .flat_map(|(name, s)| {
                s.points.iter().map(|&(x, y)| CurvePoint {
                    series: name.clone(),
                    x,
                    y,
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(series: &str, x: f64, y: f64) -> CurvePoint {
        CurvePoint {
            series: series.into(),
            x,
            y,
        }
    }

    fn sorted(c: &Curves) -> Vec<(String, u64, u64)> {
        let mut v: Vec<_> = c
            .points()
            .into_iter()
            .map(|p| (p.series, p.x.to_bits(), p.y.to_bits()))
            .collect();
        v.sort();
        v
    }

    #[test]
    fn short_series_are_kept_whole() {
        let mut c = Curves::default();
        c.extend(&[
            point("a", 0.5, 1.0),
            point("a", 1.5, 2.0),
            point("b", 3.0, 4.0),
        ]);
        assert_eq!(c.points().len(), 3);
    }

    /// Against a brute-force rule written here: the smallest power-of-two stride s for which
    /// at most CAP distinct points have a hash that is a multiple of s, applied to all points
    /// at once.
    #[test]
    fn a_long_series_keeps_the_same_subsample_whatever_the_order() {
        // 3 runs publishing episodes 0..5000 on one series (some values repeat across runs),
        // fractional and negative x, and a short series beside it.
        let mut all = Vec::new();
        for run in 0..3u64 {
            for e in 0..5000u64 {
                all.push(point(
                    "score",
                    e as f64 * 0.5 - 100.0,
                    ((e * 7) % 50 + run % 2) as f64,
                ));
            }
        }
        all.push(point("other", 2.5, 1.0));
        let distinct: BTreeSet<(u64, u64)> = all
            .iter()
            .filter(|p| p.series == "score")
            .map(|p| (p.x.to_bits(), p.y.to_bits()))
            .collect();
        let stride = (0..)
            .map(|k| 1u64 << k)
            .find(|s| {
                let n = distinct
                    .iter()
                    .filter(|(x, y)| {
                        hash(f64::from_bits(*x), f64::from_bits(*y)).is_multiple_of(*s)
                    })
                    .count();
                n <= CAP
            })
            .unwrap();
        let mut expected: Vec<(String, u64, u64)> = distinct
            .iter()
            .filter(|(x, y)| hash(f64::from_bits(*x), f64::from_bits(*y)).is_multiple_of(stride))
            .map(|&(x, y)| ("score".to_string(), x, y))
            .collect();
        expected.push(("other".into(), 2.5f64.to_bits(), 1.0f64.to_bits()));
        expected.sort();
        let mut in_order = Curves::default();
        in_order.extend(&all);
        let mut shuffled = Curves::default();
        let mut order: Vec<usize> = (0..all.len()).collect();
        order.sort_by_key(|&i| (i % 97, std::cmp::Reverse(i)));
        shuffled.extend(order.iter().map(|&i| &all[i]));
        assert_eq!(sorted(&in_order), expected);
        assert_eq!(sorted(&shuffled), expected);
        let kept = in_order.points().len() - 1;
        assert!(
            kept <= CAP && kept > CAP / 4,
            "{kept} of {} distinct points kept at stride {stride}",
            distinct.len()
        );
    }

    #[test]
    fn repeated_points_are_kept_once_and_never_emptied() {
        let mut c = Curves::default();
        for i in 0..(3 * CAP) {
            c.push(&point("flat", 1.0, 0.5));
            c.push(&point("steps", 1.0, (i % 3) as f64));
        }
        assert_eq!(c.points().len(), 1 + 3);
    }
}
