//! The curve history a late-joining dashboard reads (`prehend/experiments/<id>/curves`), bounded
//! per series: up to [`BUCKETS`] points a series is kept exactly; past that, neighbouring buckets
//! merge pairwise into their means, so a series of any length costs at most [`BUCKETS`] buckets.
//! The full series is still in the trial log (`results`). Merging depends only on the points in
//! order, so a replay rebuilds the same history.

use std::collections::BTreeMap;

use prehend_protocol::public::CurvePoint;

/// Buckets kept per series.
pub const BUCKETS: usize = 512;

#[derive(Debug, Clone, Copy)]
struct Bucket {
    x_sum: f64,
    y_sum: f64,
    n: u64,
}

#[derive(Debug, Default)]
struct Series {
    buckets: Vec<Bucket>,
    /// Points per full bucket: doubles at every merge.
    width: u64,
}

#[derive(Debug, Default)]
pub struct Curves {
    series: BTreeMap<String, Series>,
}

impl Curves {
    pub fn push(&mut self, p: &CurvePoint) {
        let s = self.series.entry(p.series.clone()).or_insert(Series {
            buckets: Vec::new(),
            width: 1,
        });
        match s.buckets.last_mut() {
            Some(b) if b.n < s.width => {
                b.x_sum += p.x;
                b.y_sum += p.y;
                b.n += 1;
            }
            _ => s.buckets.push(Bucket {
                x_sum: p.x,
                y_sum: p.y,
                n: 1,
            }),
        }
        if s.buckets.len() > BUCKETS {
            s.buckets = s
                .buckets
                .chunks(2)
                .map(|pair| Bucket {
                    x_sum: pair.iter().map(|b| b.x_sum).sum(),
                    y_sum: pair.iter().map(|b| b.y_sum).sum(),
                    n: pair.iter().map(|b| b.n).sum(),
                })
                .collect();
            s.width *= 2;
        }
    }

    pub fn extend<'a>(&mut self, points: impl IntoIterator<Item = &'a CurvePoint>) {
        for p in points {
            self.push(p);
        }
    }

    /// Every series in name order, each bucket as the mean of its points.
    pub fn points(&self) -> Vec<CurvePoint> {
        self.series
            .iter()
            .flat_map(|(name, s)| {
                s.buckets.iter().map(move |b| CurvePoint {
                    series: name.clone(),
                    x: b.x_sum / b.n as f64,
                    y: b.y_sum / b.n as f64,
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

    #[test]
    fn short_series_are_exact_and_long_ones_are_bounded_means() {
        let mut c = Curves::default();
        for i in 0..100 {
            c.push(&point("a", i as f64, (i * i) as f64));
        }
        c.push(&point("b", 7.0, 1.0));
        let pts = c.points();
        assert_eq!(pts.len(), 101);
        assert_eq!(pts[99], point("a", 99.0, 9801.0));
        assert_eq!(pts[100], point("b", 7.0, 1.0));

        // 10,000 points: at most BUCKETS buckets, each the mean of a run of consecutive points
        // (brute force over the same runs).
        let mut c = Curves::default();
        let ys: Vec<f64> = (0..10_000).map(|i| ((i * 7919) % 1000) as f64).collect();
        for (i, y) in ys.iter().enumerate() {
            c.push(&point("s", i as f64, *y));
        }
        let pts = c.points();
        assert!(
            pts.len() <= BUCKETS && pts.len() > BUCKETS / 2,
            "{}",
            pts.len()
        );
        let width = 32; // 10,000 points: 512 × 16 < 10,000 ≤ 512 × 32
        for (k, p) in pts.iter().enumerate() {
            let run = &ys[k * width..((k + 1) * width).min(ys.len())];
            let mean = run.iter().sum::<f64>() / run.len() as f64;
            assert!((p.y - mean).abs() < 1e-9, "bucket {k}: {} vs {mean}", p.y);
            let xs = (k * width) as f64 + (run.len() as f64 - 1.0) / 2.0;
            assert!((p.x - xs).abs() < 1e-9);
        }
    }
}
