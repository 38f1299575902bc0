//! Tuning probe for EM speed: the bench's 40 fits, timed, with iteration counts and a checksum.
use prehend_learn::fit_job::{matrix, planted_dataset};
use prehend_learn::gmm::{self, EmConfig};
use std::time::Instant;

fn main() {
    let x = matrix(&planted_dataset(11, 2000, 19, 4)).unwrap();
    let cfg = EmConfig::default();
    let mut inits = Vec::new();
    for k in 1..=8usize {
        for r in 0..5u64 {
            let means = gmm::kmeans_pp(&x, k, 1000 * k as u64 + r).unwrap();
            inits.push(gmm::init_from_means(&x, &means, cfg.reg_covar).unwrap());
        }
    }
    let mut times = Vec::new();
    let mut lls = Vec::new();
    let mut iters = 0;
    for _ in 0..11 {
        let t = Instant::now();
        let fits: Vec<_> = inits
            .iter()
            .map(|g| gmm::em(&x, g, &cfg).unwrap())
            .collect();
        times.push(t.elapsed().as_secs_f64());
        iters = fits
            .iter()
            .map(|f| f.iterations as usize * f.gmm.k())
            .sum::<usize>();
        lls = fits.iter().map(|f| f.log_likelihood).collect::<Vec<_>>();
    }
    times.sort_by(f64::total_cmp);
    println!(
        "min {:.3} s median {:.3} s, component-iterations {iters}, ll sum {:.12e}, ll[39] {:.15e}",
        times[0],
        times[5],
        lls.iter().sum::<f64>(),
        lls[39]
    );
}
