//! How good is a native controller's grasp after k probes? For each seed-000 object family and
//! controller, N random objects (geometry and pose from the seed): the share of grasps with
//! 1 − μ₀ > 0.7 if the trial stopped after k = 1..14 probes, and the median probes to
//! convergence. (A trial stopped at k probes is the same trial with `max_probes = k`: the
//! simulation is deterministic.) docs/haptic.md quotes its output.
//!
//! cargo run --release -p prehend-sim --example probe_profile -- [N=30] [δ=1e-3]

use prehend_learn::quality;
use prehend_protocol::grasp::{ContactSubset, GraspSpec, ObjectFamily};

const K_MAX: u32 = 14;

fn good(g: &GraspSpec) -> bool {
    let o = prehend_sim::grasp::run(g).expect("seed-000 trial");
    quality::score(o.mu0.unwrap_or(f64::INFINITY)) > 0.7
}

fn main() {
    let n: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(30);
    let delta: f64 = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1e-3);
    let header: Vec<String> = (1..=K_MAX).map(|k| format!("{k:>4}")).collect();
    println!(
        "% of grasps > 0.7 after k probes\n{:<11} {:>4} {:>9} {:>6} |{}",
        "family",
        "ctrl",
        "conv-med",
        "final",
        header.join("")
    );
    for family in ObjectFamily::SEED000 {
        for c in ContactSubset::ALL {
            let mut at_k = vec![0u64; K_MAX as usize + 1];
            let mut probes = Vec::new();
            let mut finals = 0;
            for s in 0..n {
                let mut spec = GraspSpec::seed000(1_000_000 + s * 7919, family, c);
                spec.convergence_delta = delta;
                let full = prehend_sim::grasp::run(&spec).expect("seed-000 trial");
                probes.push(full.probes);
                finals += u64::from(quality::score(full.mu0.unwrap_or(f64::INFINITY)) > 0.7);
                for k in 1..=K_MAX {
                    let mut g = spec.clone();
                    g.max_probes = k;
                    at_k[k as usize] += u64::from(good(&g));
                }
            }
            probes.sort_unstable();
            let row: Vec<String> = (1..=K_MAX)
                .map(|k| format!("{:>4}", at_k[k as usize] * 100 / n))
                .collect();
            println!(
                "{:<11} {:>4} {:>9} {:>5}% |{}",
                family.as_str(),
                c.as_str(),
                probes[probes.len() / 2],
                finals * 100 / n,
                row.join("")
            );
        }
    }
}
