//! An experiment's curve history, bounded per series: every point until a series holds more
//! than [`CAP`], then only the points whose x is a multiple of a stride that doubles as needed.
//! Which points are kept depends only on the points, not on the order they came in (so not on
//! commit timing when several absorption streams feed one series), and they are real points:
//! a dashboard that merges this history with live points by equal (x, y) draws none twice.
//! The full series stays in the trial log (`results`).

use std::collections::BTreeMap;

use prehend_protocol::public::CurvePoint;
use serde::{Deserialize, Serialize};

/// Points kept per series at most.
pub const CAP: usize = 2048;

/// Beyond this stride every kept point has one x (it cannot be thinned by x): keep the first.
const MAX_STRIDE: u64 = 1 << 40;

#[derive(Debug, Default, Clone, PartialEq, Serialize, Deserialize)]
pub struct Curves {
    series: BTreeMap<String, Series>,
}

#[derive(Debug, Default, Clone, PartialEq, Serialize, Deserialize)]
struct Series {
    /// 0: every point is kept.
    stride: u64,
    points: Vec<(f64, f64)>,
}

fn kept(stride: u64, x: f64) -> bool {
    stride == 0 || (x.fract() == 0.0 && (x.abs() as u64).is_multiple_of(stride))
}

impl Curves {
    pub fn extend<'a>(&mut self, points: impl IntoIterator<Item = &'a CurvePoint>) {
        for p in points {
            self.push(p);
        }
    }

    pub fn push(&mut self, p: &CurvePoint) {
        let s = self.series.entry(p.series.clone()).or_default();
        if !kept(s.stride, p.x) {
            return;
        }
        s.points.push((p.x, p.y));
        while s.points.len() > CAP {
            if s.stride >= MAX_STRIDE {
                s.points.truncate(CAP);
                break;
            }
            s.stride = (s.stride * 2).max(1);
            let stride = s.stride;
            s.points.retain(|&(x, _)| kept(stride, x));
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

    /// Against a brute-force rule written here: the smallest power-of-two stride s whose
    /// multiples number at most CAP, applied to all points at once.
    #[test]
    fn a_long_series_keeps_the_multiples_of_the_smallest_stride_that_fits_whatever_the_order() {
        // 3 runs publishing episodes 0..5000 on one series, and a short series beside it.
        let mut all = Vec::new();
        for run in 0..3u64 {
            for e in 0..5000u64 {
                all.push(point("score", e as f64, (e * 7 + run) as f64));
            }
        }
        all.push(point("other", 2.5, 1.0));
        let mut expected = Curves::default();
        let stride = (0..)
            .map(|k| 1u64 << k)
            .find(|s| {
                all.iter()
                    .filter(|p| p.series == "score" && (p.x as u64).is_multiple_of(*s))
                    .count()
                    <= CAP
            })
            .unwrap();
        let brute: Vec<_> = all
            .iter()
            .filter(|p| p.series != "score" || (p.x as u64).is_multiple_of(stride))
            .cloned()
            .collect();
        expected.series.insert("score".into(), Series::default());
        for p in &brute {
            expected
                .series
                .entry(p.series.clone())
                .or_default()
                .points
                .push((p.x, p.y));
        }
        let mut in_order = Curves::default();
        in_order.extend(&all);
        let mut shuffled = Curves::default();
        let mut order: Vec<usize> = (0..all.len()).collect();
        // A fixed permutation: interleave from both ends.
        order.sort_by_key(|&i| (i % 97, i));
        shuffled.extend(order.iter().map(|&i| &all[i]));
        assert_eq!(sorted(&in_order), sorted(&expected));
        assert_eq!(sorted(&shuffled), sorted(&expected));
        assert!(in_order.points().len() <= CAP + 1);
        assert_eq!(
            stride, 8,
            "15,000 points on 5,000 x values thin to every 8th episode"
        );
    }

    #[test]
    fn one_x_repeated_is_still_bounded() {
        let mut c = Curves::default();
        for i in 0..(3 * CAP) {
            c.push(&point("flat", 0.0, i as f64));
        }
        assert_eq!(c.points().len(), CAP);
    }
}
