//! The grasp-demo table: median μ₀ and lift/shake success per controller × object, 20 seeds per
//! cell, with the physical test. docs/simulation.md quotes its output.
//!
//! cargo run --release -p prehend-sim --example demo_table

use prehend_protocol::grasp::{ContactSubset, GraspSpec, ObjectFamily};
use prehend_sim::grasp::run;

fn main() {
    for family in ObjectFamily::SEED000 {
        for c in ContactSubset::ALL {
            let (mut mus, mut ok, mut n, mut probes, mut conv) = (Vec::new(), 0, 0, 0, 0);
            for seed in 0..20 {
                let mut s = GraspSpec::seed000(seed, family, c);
                s.physical_test = true;
                let o = run(&s).expect("seed-000 trial");
                n += 1;
                probes += o.probes;
                conv += o.converged as u32;
                mus.push(o.mu0.unwrap_or(f64::INFINITY));
                ok += o.shake.is_some_and(|s| s.success) as u32;
            }
            mus.sort_by(f64::total_cmp);
            let score: f64 = mus.iter().map(|m| 1.0 - m.clamp(0.0, 2.0)).sum::<f64>() / n as f64;
            println!(
                "{:10} {:3}: median μ₀ {:.3}  mean 1−μ₀ {:.3}  shake {ok}/{n}  probes {:.1}  converged {conv}/{n}",
                family.as_str(),
                c.as_str(),
                mus[n / 2],
                score,
                probes as f64 / n as f64
            );
        }
    }
}
