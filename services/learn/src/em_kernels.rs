//! EM's inner loops, where nearly all of a fit's time goes: one component's log densities
//! (E-step), the log-sum-exp that turns them into responsibilities, and one component's weighted
//! feature sums and scatter matrix (M-step). `prehend bench em` measures them against
//! scikit-learn; `docs/learning.md` says how they were tuned.
//!
//! Each walks the samples in small blocks that stay in L1, independent samples in independent
//! lanes, so that the compiler puts them in SIMD registers. The one generic body is compiled
//! twice: with AVX2 and FMA, chosen at run time when the CPU has both, and for the baseline
//! x86-64 target (2-wide SSE2, multiply then add). On aarch64 the FMA body is the only one (NEON
//! always has fused multiply–add). The two x86-64 bodies round differently (a fused
//! multiply–add rounds once), so a fit is bit-for-bit reproducible on one machine and agrees to
//! about 1e-13 relative between machines with and without FMA; the tests run both bodies
//! against per-sample sums and libm.
//!
//! Data come column-major `n × d` (feature `a` of sample `i` at `a·n + i`, nalgebra's `DMatrix`
//! storage), or in the E-step's [`Blocked`] layout.

/// Samples per E-step block (4 AVX2 registers per row of the block).
const LANES: usize = 16;
/// Samples per M-step chunk: two `d × CHUNK` blocks (centred and weighted) stay in L1.
const CHUNK: usize = 64;
/// Lanes of one M-step accumulator (one AVX2 register).
const ACC: usize = 4;

/// The samples in blocks of `LANES`: block `b` holds feature `a` of samples `b·LANES + t` at
/// `(b·d + a)·LANES + t` (the last block padded with zeros), so an E-step block is contiguous.
pub(crate) struct Blocked {
    values: Vec<f64>,
    n: usize,
    d: usize,
}

impl Blocked {
    /// From column-major `n × d` data.
    pub(crate) fn new(xs: &[f64], d: usize) -> Self {
        let n = xs.len() / d;
        let blocks = n.div_ceil(LANES);
        let mut values = vec![0.0; blocks * d * LANES];
        for a in 0..d {
            for (i, &v) in xs[a * n..(a + 1) * n].iter().enumerate() {
                values[((i / LANES) * d + a) * LANES + i % LANES] = v;
            }
        }
        Blocked { values, n, d }
    }
}

/// Reusable buffers of the kernels (one per EM run).
pub(crate) struct Scratch {
    /// `Pᵀμ` of the E-step, length `d`.
    shift: Vec<f64>,
    /// Per-sample maximum and sum of the log-sum-exp, length `n`.
    top: Vec<f64>,
    sum: Vec<f64>,
    /// Centred samples of one M-step chunk, `rows × CHUNK` (row `a`: feature `a`).
    centred: Vec<f64>,
    /// `r_i (x_i − μ)` of one chunk, same layout.
    weighted: Vec<f64>,
    /// One `ACC`-lane partial sum per scatter entry `(a, b)`, `a, b < rows`.
    acc: Vec<f64>,
    /// Feature rows, `d` rounded up to a multiple of 4 (the padding rows stay zero).
    rows: usize,
}

impl Scratch {
    pub(crate) fn new(d: usize) -> Self {
        let rows = d.next_multiple_of(4);
        Scratch {
            shift: vec![0.0; d],
            top: Vec::new(),
            sum: Vec::new(),
            centred: vec![0.0; rows * CHUNK],
            weighted: vec![0.0; rows * CHUNK],
            acc: vec![0.0; rows * rows * ACC],
            rows,
        }
    }
}

/// `out[i] = offset − ½ ‖Pᵀ(x_i − μ)‖²` for every sample `i`, `P = L⁻ᵀ` upper triangular
/// (`d × d`, column-major; only its upper triangle is read).
pub(crate) fn log_densities(
    x: &Blocked,
    mu: &[f64],
    p: &[f64],
    offset: f64,
    out: &mut [f64],
    s: &mut Scratch,
) {
    assert_eq!(x.n, out.len(), "log_densities: data shape");
    assert!(
        mu.len() == x.d && p.len() == x.d * x.d && s.shift.len() == x.d,
        "log_densities: model shape"
    );
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
        // SAFETY: the CPU has AVX2 and FMA (checked at run time just above).
        return unsafe { with_fma(|| log_densities_body::<true>(x, mu, p, offset, out, s)) };
    }
    log_densities_body::<NATIVE_FMA>(x, mu, p, offset, out, s);
}

/// `out = Σ_i r_i (x_i − μ)(x_i − μ)ᵀ` (`d × d`, column-major, symmetric).
pub(crate) fn scatter(
    xs: &[f64],
    d: usize,
    mu: &[f64],
    r: &[f64],
    out: &mut [f64],
    s: &mut Scratch,
) {
    assert_eq!(xs.len(), r.len() * d, "scatter: data shape");
    assert!(mu.len() == d && out.len() == d * d, "scatter: output shape");
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
        // SAFETY: the CPU has AVX2 and FMA (checked at run time just above).
        let tile = |t: Tile<'_>| unsafe { tile_avx(t) };
        return unsafe { with_fma(|| scatter_body(xs, d, mu, r, out, s, tile)) };
    }
    scatter_body(xs, d, mu, r, out, s, tile_portable::<NATIVE_FMA>);
}

/// `out[a] = Σ_i r_i x_ia` (the M-step's weighted feature sums).
pub(crate) fn weighted_sums(xs: &[f64], r: &[f64], out: &mut [f64]) {
    assert_eq!(xs.len(), r.len() * out.len(), "weighted_sums: data shape");
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
        // SAFETY: the CPU has AVX2 and FMA (checked at run time just above).
        return unsafe { with_fma(|| weighted_sums_body::<true>(xs, r, out)) };
    }
    weighted_sums_body::<NATIVE_FMA>(xs, r, out);
}

/// Turns the weighted log densities in `resp` (`n × k`, column-major) into responsibilities by
/// log-sum-exp over components, and returns the total log-likelihood `Σ_i ln Σ_c e^{resp_ic}`.
/// A sample with −∞ under every component gets responsibilities 0 (and makes the total −∞).
pub(crate) fn responsibilities(resp: &mut [f64], n: usize, s: &mut Scratch) -> f64 {
    assert!(
        n > 0 && resp.len().is_multiple_of(n),
        "responsibilities: shape"
    );
    s.top.resize(n, 0.0);
    s.sum.resize(n, 0.0);
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
        // SAFETY: the CPU has AVX2 and FMA (checked at run time just above).
        return unsafe { with_fma(|| responsibilities_body::<true>(resp, n, s)) };
    }
    responsibilities_body::<NATIVE_FMA>(resp, n, s)
}

/// Whether the baseline target has a hardware fused multiply–add.
const NATIVE_FMA: bool = cfg!(target_arch = "aarch64");

/// Runs `f` compiled for AVX2 and FMA: the bodies are `#[inline(always)]`, so they are inlined
/// here and vectorised with these features. Unsafe: the CPU must have both ([`has_fma`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn with_fma<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
fn has_fma() -> bool {
    !force_baseline() && is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")
}

#[cfg(all(target_arch = "x86_64", test))]
thread_local! {
    static BASELINE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Tests run the baseline body on an FMA machine by setting this (per thread).
#[cfg(target_arch = "x86_64")]
fn force_baseline() -> bool {
    #[cfg(test)]
    return BASELINE.with(|b| b.get());
    #[cfg(not(test))]
    false
}

/// One chunk's contribution to a 2 × 4 tile of scatter entries `(a0 + i, b0 + j)`: 8
/// independent `ACC`-lane sums of `weighted[i][t] · centred[j][t]` over the chunk's samples.
struct Tile<'a> {
    acc: [&'a mut [f64; 4 * ACC]; 2],
    weighted: [&'a [f64; CHUNK]; 2],
    centred: [&'a [f64; CHUNK]; 4],
}

#[inline(always)]
fn tile_portable<const FMA: bool>(mut t: Tile) {
    for q in 0..CHUNK / ACC {
        for (i, acc) in t.acc.iter_mut().enumerate() {
            for (j, c) in t.centred.iter().enumerate() {
                for l in 0..ACC {
                    let at = q * ACC + l;
                    acc[j * ACC + l] = madd::<FMA>(t.weighted[i][at], c[at], acc[j * ACC + l]);
                }
            }
        }
    }
}

/// [`tile_portable`] in AVX2 registers (the compiler keeps that one's tile in memory).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn tile_avx(t: Tile) {
    use std::arch::x86_64::{_mm256_fmadd_pd, _mm256_loadu_pd, _mm256_storeu_pd};
    // SAFETY: every pointer is into an array whose length the types fix: `acc` rows hold
    // 4 · ACC = 16 values (offsets 0, 4, 8, 12), weighted and centred rows CHUNK (offsets
    // q · 4 < CHUNK); unaligned loads and stores.
    unsafe {
        let mut sums = [[_mm256_loadu_pd(t.acc[0].as_ptr()); 4]; 2];
        for (i, row) in sums.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = _mm256_loadu_pd(t.acc[i].as_ptr().add(j * ACC));
            }
        }
        for q in 0..CHUNK / ACC {
            let w0 = _mm256_loadu_pd(t.weighted[0].as_ptr().add(q * ACC));
            let w1 = _mm256_loadu_pd(t.weighted[1].as_ptr().add(q * ACC));
            for (j, centred) in t.centred.iter().enumerate() {
                let c = _mm256_loadu_pd(centred.as_ptr().add(q * ACC));
                sums[0][j] = _mm256_fmadd_pd(w0, c, sums[0][j]);
                sums[1][j] = _mm256_fmadd_pd(w1, c, sums[1][j]);
            }
        }
        for (i, row) in sums.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                _mm256_storeu_pd(t.acc[i].as_mut_ptr().add(j * ACC), *v);
            }
        }
    }
}

#[inline(always)]
fn weighted_sums_body<const FMA: bool>(xs: &[f64], r: &[f64], out: &mut [f64]) {
    const W: usize = 16;
    let (r_blocks, r_tail) = r.as_chunks::<W>();
    for (o, col) in out.iter_mut().zip(xs.chunks_exact(r.len())) {
        let (x_blocks, x_tail) = col.as_chunks::<W>();
        let mut acc = [0.0; W];
        for (x, w) in x_blocks.iter().zip(r_blocks) {
            for l in 0..W {
                acc[l] = madd::<FMA>(x[l], w[l], acc[l]);
            }
        }
        let tail: f64 = x_tail.iter().zip(r_tail).map(|(x, w)| x * w).sum();
        *o = acc.iter().sum::<f64>() + tail;
    }
}

/// Column by column (contiguous), so that the maxima, the exponentials and the sums vectorise.
#[inline(always)]
fn responsibilities_body<const FMA: bool>(resp: &mut [f64], n: usize, s: &mut Scratch) -> f64 {
    let (top, sum) = (&mut s.top[..n], &mut s.sum[..n]);
    top.fill(f64::NEG_INFINITY);
    for col in resp.chunks_exact(n) {
        for (t, &v) in top.iter_mut().zip(col) {
            *t = t.max(v);
        }
    }
    sum.fill(0.0);
    for col in resp.chunks_exact_mut(n) {
        for ((v, &t), s) in col.iter_mut().zip(top.iter()).zip(sum.iter_mut()) {
            // t = −∞ only when v = −∞ too: the difference would be NaN, the weight is 0.
            let e = if t == f64::NEG_INFINITY {
                0.0
            } else {
                exp_nonpositive::<FMA>(*v - t)
            };
            *v = e;
            *s += e;
        }
    }
    for col in resp.chunks_exact_mut(n) {
        for (v, &s) in col.iter_mut().zip(sum.iter()) {
            *v = if s > 0.0 { *v / s } else { 0.0 };
        }
    }
    top.iter().zip(sum.iter()).map(|(&t, &s)| t + s.ln()).sum()
}

/// `e^x` for `x ≤ 0` (−∞ included) to within 2 ulp, in a form the compiler vectorises (libm's
/// `exp` is a call per value); 0 below `−708`, where `e^x` leaves the normal range.
/// `x = k ln 2 + r` with `|r| ≤ ½ ln 2`, `e^r` by its Taylor series to degree 13 (truncation
/// below 1e-17), `2^k` by the exponent bits.
#[inline(always)]
fn exp_nonpositive<const FMA: bool>(x: f64) -> f64 {
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    // 1.5 · 2⁵²: adding it rounds to an integer, which lands in the low mantissa bits.
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    let y = x.max(-708.0);
    let shifted = madd::<FMA>(y, std::f64::consts::LOG2_E, SHIFTER);
    let k = shifted - SHIFTER;
    let r = madd::<FMA>(k, -LN2_LO, madd::<FMA>(k, -LN2_HI, y));
    let mut p = 1.0 / 6_227_020_800.0; // 1/13!
    for c in [
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = madd::<FMA>(p, r, c);
    }
    let bits = shifted
        .to_bits()
        .wrapping_sub(SHIFTER.to_bits())
        .wrapping_add(1023)
        << 52;
    let e = p * f64::from_bits(bits);
    if x < -708.0 { 0.0 } else { e }
}

/// `a·b + c`, fused (rounded once) when `FMA`.
#[inline(always)]
fn madd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

#[inline(always)]
fn lanes<const W: usize>(block: &[f64], row: usize) -> &[f64; W] {
    block[row * W..(row + 1) * W]
        .try_into()
        .expect("a whole row")
}

#[inline(always)]
fn log_densities_body<const FMA: bool>(
    x: &Blocked,
    mu: &[f64],
    p: &[f64],
    offset: f64,
    out: &mut [f64],
    s: &mut Scratch,
) {
    let d = x.d;
    // y = Pᵀx − Pᵀμ (scikit-learn's form): the blocks are read in place, not centred first.
    let shift = &mut s.shift;
    for j in 0..d {
        shift[j] = (0..=j).map(|a| p[a + j * d] * mu[a]).sum();
    }
    for (start, block) in (0..x.n)
        .step_by(LANES)
        .zip(x.values.chunks_exact(d * LANES))
    {
        let (rows, _) = block.as_chunks::<LANES>();
        let mut maha = [0.0; LANES];
        // Two columns of P at a time: y_j and y_{j+1} share every load of the block.
        let mut j = 0;
        while j < d {
            let last = j + 1 == d;
            let c0 = &p[j * d..(j + 1) * d];
            let c1 = if last {
                c0
            } else {
                &p[(j + 1) * d..(j + 2) * d]
            };
            let (mut y0, mut y1) = ([-shift[j]; LANES], [-shift[(j + 1).min(d - 1)]; LANES]);
            for ((row, &p0), &p1) in rows.iter().zip(&c0[..=j]).zip(&c1[..=j]) {
                for t in 0..LANES {
                    y0[t] = madd::<FMA>(row[t], p0, y0[t]);
                    y1[t] = madd::<FMA>(row[t], p1, y1[t]);
                }
            }
            for t in 0..LANES {
                maha[t] = madd::<FMA>(y0[t], y0[t], maha[t]);
            }
            if !last {
                let p1 = c1[j + 1];
                for t in 0..LANES {
                    y1[t] = madd::<FMA>(rows[j + 1][t], p1, y1[t]);
                    maha[t] = madd::<FMA>(y1[t], y1[t], maha[t]);
                }
            }
            j += 2;
        }
        let len = LANES.min(x.n - start);
        for (o, m) in out[start..start + len].iter_mut().zip(&maha) {
            *o = offset - 0.5 * m;
        }
    }
}

#[inline(always)]
fn scatter_body(
    xs: &[f64],
    d: usize,
    mu: &[f64],
    r: &[f64],
    out: &mut [f64],
    s: &mut Scratch,
    step: impl Fn(Tile),
) {
    let n = r.len();
    let rows = s.rows;
    s.acc.fill(0.0);
    let mut start = 0;
    while start < n {
        let len = CHUNK.min(n - start);
        let rs = &r[start..start + len];
        for a in 0..d {
            let x = &xs[a * n + start..a * n + start + len];
            let c = &mut s.centred[a * CHUNK..(a + 1) * CHUNK];
            let w = &mut s.weighted[a * CHUNK..(a + 1) * CHUNK];
            for t in 0..len {
                c[t] = x[t] - mu[a];
                w[t] = rs[t] * c[t];
            }
            c[len..].fill(0.0);
            w[len..].fill(0.0);
        }
        // Tiles of 2 × 4 entries (a, b), b ≥ a rounded down to a multiple of 4.
        for a0 in (0..rows).step_by(2) {
            for b0 in (a0 / 4 * 4..rows).step_by(4) {
                let at = |i: usize| (a0 + i) * rows + b0;
                let (top, bottom) = s.acc.split_at_mut(at(1) * ACC);
                let tile = Tile {
                    acc: [
                        (&mut top[at(0) * ACC..][..4 * ACC])
                            .try_into()
                            .expect("tile row"),
                        (&mut bottom[..4 * ACC]).try_into().expect("tile row"),
                    ],
                    weighted: [a0, a0 + 1].map(|a| lanes::<CHUNK>(&s.weighted, a)),
                    centred: [0, 1, 2, 3].map(|j| lanes::<CHUNK>(&s.centred, b0 + j)),
                };
                step(tile);
            }
        }
        start += len;
    }
    for a in 0..d {
        for b in a..d {
            let l = &s.acc[(a * rows + b) * ACC..(a * rows + b + 1) * ACC];
            let v = (l[0] + l[1]) + (l[2] + l[3]);
            out[a + b * d] = v;
            out[b + a * d] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Column-major `n × d` data, an upper-triangular `P` with a positive diagonal, a mean and
    /// responsibilities.
    fn case(n: usize, d: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(n as u64 * 31 + d as u64);
        let xs = (0..n * d).map(|_| rng.random_range(-3.0..3.0)).collect();
        let mu = (0..d).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut p = vec![0.0; d * d];
        for j in 0..d {
            for a in 0..=j {
                p[a + j * d] = if a == j {
                    rng.random_range(0.5..2.0)
                } else {
                    rng.random_range(-0.5..0.5)
                };
            }
        }
        let r = (0..n).map(|_| rng.random_range(0.0..1.0)).collect();
        (xs, mu, p, r)
    }

    /// The textbook sums, one sample at a time.
    fn reference(
        n: usize,
        d: usize,
        xs: &[f64],
        mu: &[f64],
        p: &[f64],
        r: &[f64],
    ) -> (Vec<f64>, Vec<f64>) {
        let mut dens = vec![0.0; n];
        let mut scat = vec![0.0; d * d];
        for i in 0..n {
            let x: Vec<f64> = (0..d).map(|a| xs[a * n + i] - mu[a]).collect();
            let mut m = 0.0;
            for j in 0..d {
                let y: f64 = (0..=j).map(|a| x[a] * p[a + j * d]).sum();
                m += y * y;
            }
            dens[i] = 0.25 - 0.5 * m;
            for a in 0..d {
                for b in 0..d {
                    scat[a + b * d] += r[i] * x[a] * x[b];
                }
            }
        }
        (dens, scat)
    }

    fn run(n: usize, d: usize, baseline: bool) -> (Vec<f64>, Vec<f64>) {
        #[cfg(target_arch = "x86_64")]
        BASELINE.with(|b| b.set(baseline));
        let _ = baseline;
        let (xs, mu, p, r) = case(n, d);
        let mut s = Scratch::new(d);
        let mut dens = vec![0.0; n];
        let mut scat = vec![0.0; d * d];
        log_densities(&Blocked::new(&xs, d), &mu, &p, 0.25, &mut dens, &mut s);
        scatter(&xs, d, &mu, &r, &mut scat, &mut s);
        (dens, scat)
    }

    fn close(a: &[f64], b: &[f64], rel: f64) -> bool {
        a.iter()
            .zip(b)
            .all(|(x, y)| (x - y).abs() <= rel * (1.0 + x.abs().max(y.abs())))
    }

    #[test]
    fn the_exponential_is_within_two_ulp_of_libm() {
        let mut worst = 0.0f64;
        let mut x: f64 = -708.0;
        while x <= 0.0 {
            for v in [x, x + 1e-9, -x * 1e-12] {
                let v = -v.abs();
                for fused in [exp_nonpositive::<false>(v), exp_nonpositive::<true>(v)] {
                    let want = v.exp();
                    worst = worst.max((fused - want).abs() / (want * f64::EPSILON));
                }
            }
            x += 0.0137;
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
        assert_eq!(exp_nonpositive::<true>(0.0), 1.0);
        assert_eq!(exp_nonpositive::<false>(-709.0), 0.0);
        assert_eq!(exp_nonpositive::<true>(f64::NEG_INFINITY), 0.0);
    }

    #[test]
    fn responsibilities_are_a_log_sum_exp() {
        // 3 samples × 2 components; the last sample has −∞ under both.
        let ninf = f64::NEG_INFINITY;
        let mut resp = vec![-1.0, -800.0, ninf, -2.0, -1.0, ninf];
        let mut s = Scratch::new(1);
        let total = responsibilities(&mut resp, 3, &mut s);
        let lse0 = ((-1.0f64).exp() + (-2.0f64).exp()).ln();
        assert_eq!(total, ninf);
        assert!((resp[0] - (-1.0 - lse0).exp()).abs() < 1e-15);
        assert!((resp[3] - (-2.0 - lse0).exp()).abs() < 1e-15);
        assert_eq!((resp[1], resp[4]), (0.0, 1.0));
        assert_eq!((resp[2], resp[5]), (0.0, 0.0));
        let mut finite = vec![-1.0, -1.0, -2.0, -2.0];
        let total = responsibilities(&mut finite, 2, &mut s);
        assert!((total - 2.0 * lse0).abs() < 1e-14);
    }

    #[test]
    fn both_bodies_match_the_per_sample_sums_on_every_shape() {
        // Odd and even d, blocks and chunks that do not divide n, a single sample.
        for (n, d) in [(1, 1), (7, 2), (16, 3), (65, 19), (200, 20), (131, 5)] {
            let (xs, mu, p, r) = case(n, d);
            let (dens, scat) = reference(n, d, &xs, &mu, &p, &r);
            for baseline in [false, true] {
                let (gd, gs) = run(n, d, baseline);
                assert!(
                    close(&gd, &dens, 1e-12),
                    "densities n={n} d={d} baseline={baseline}"
                );
                assert!(
                    close(&gs, &scat, 1e-12),
                    "scatter n={n} d={d} baseline={baseline}"
                );
                for a in 0..d {
                    for b in 0..d {
                        assert_eq!(gs[a + b * d], gs[b + a * d], "symmetric");
                    }
                }
            }
        }
    }
}
