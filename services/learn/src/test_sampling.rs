//! Seeded sampling for tests: a 64-bit LCG's uniforms, and draws from a density tabulated on a
//! grid by inverse CDF.

pub struct Lcg(pub u64);

impl Lcg {
    /// A uniform in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
}

/// A density on `n` evenly spaced points of [lo, hi], for inverse-CDF draws.
pub struct GridSampler {
    grid: Vec<f64>,
    cdf: Vec<f64>,
}

impl GridSampler {
    pub fn new(lo: f64, hi: f64, n: usize, density: impl Fn(f64) -> f64) -> Self {
        let grid: Vec<f64> = (0..n)
            .map(|k| lo + (hi - lo) * (k as f64 + 0.5) / n as f64)
            .collect();
        let cdf = grid
            .iter()
            .scan(0.0, |acc, t| {
                *acc += density(*t);
                Some(*acc)
            })
            .collect();
        Self { grid, cdf }
    }

    /// The grid point where the CDF first reaches `u` ∈ (0, 1) of its total.
    pub fn draw(&self, u: f64) -> f64 {
        let x = u * self.cdf[self.cdf.len() - 1];
        self.grid[self
            .cdf
            .partition_point(|w| *w < x)
            .min(self.grid.len() - 1)]
    }
}
