//! Seed 004's canonical-grasp selection in one process, on the scripted teleoperator's
//! demonstrations of the handrail and the hammer: which mixture each selection rule picks, and
//! how well its clusters match the scripted families (docs/canonical.md, "Measured").
//!
//!   cargo run --release -p prehend-sim --example canonical_recovery -- [max_clusters] [restarts] [seed]
//!
//! Defaults: M ≤ 10, Q = 80 (the paper's protocol), teleoperator seed 1.

use std::time::Instant;

use prehend_learn::canonical::{self, EmSettings, SELECTIONS};
use prehend_learn::kinds::canonical as canonical_job;
use prehend_protocol::kinds::canonical::{DemoObject, TeleopSpec};

fn main() {
    let args: Vec<u64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("numbers"))
        .collect();
    let max_clusters = args.first().copied().unwrap_or(10) as usize;
    let restarts = args.get(1).copied().unwrap_or(80) as u32;
    let seed = args.get(2).copied().unwrap_or(1);
    for object in DemoObject::ALL {
        let started = Instant::now();
        let spec = TeleopSpec {
            object,
            samples_per_family: 200,
            transitions: 0.1,
            seed,
        };
        let record = prehend_sim::kinds::canonical::teleop::run(&spec).expect("teleoperation");
        let data = canonical_job::dataset(&record).expect("a data set");
        println!(
            "{}: {} samples ({} transitions), eigengrasps K = {}",
            object.name(),
            data.labels.len(),
            data.labels.iter().filter(|&&l| l < 0).count(),
            data.finger_dim
        );
        for fingers in [true, false] {
            let split = |s| canonical_job::grasp_data(&data, s, fingers);
            let (train, v1, v2) = (split(0), split(1), split(2));
            let outcomes = canonical::run_all(
                &train,
                [&v1, &v2],
                max_clusters,
                restarts,
                seed,
                5.0,
                &EmSettings::default(),
            );
            for rule in SELECTIONS.iter().filter(|r| r.fingers == fingers) {
                let Some(o) = canonical::pick(&outcomes, rule) else {
                    println!("  {:34} no candidate passed", rule.name);
                    continue;
                };
                let ari =
                    canonical_job::ari_against_script(&o.fit.mixture, &data, fingers).unwrap();
                println!(
                    "  {:34} M = {:2}, girdles {:2}, ARI on validation set 2 = {ari:.3}",
                    rule.name, o.candidate.clusters, o.candidate.girdles
                );
            }
            println!(
                "  ({} fits{})",
                outcomes.len(),
                if fingers { "" } else { ", no finger model" }
            );
        }
        println!("  {:.1} s", started.elapsed().as_secs_f64());
    }
}
