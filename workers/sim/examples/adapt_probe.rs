//! Exploration of one DRR lane in one process (for tuning; the experiment kind runs the same
//! episodes as work items): `cargo run --release -p prehend-sim --example adapt_probe -- small-can`.

use std::collections::BTreeMap;
use std::time::Instant;

use prehend_learn::gmm::EmConfig;
use prehend_learn::kinds::adaptation::{mixture_from_gmm, select_by_bic};
use prehend_protocol::fit::Dataset;
use prehend_protocol::kinds::adaptation::*;
use prehend_protocol::trial::{TrialOutcome, TrialSpec};
use prehend_protocol::work::ModelRef;

fn fit(values: &[f64], max_k: usize) -> StoredMixture {
    let cfg = EmConfig {
        reg_covar: 1e-4,
        ..EmConfig::default()
    };
    let s = select_by_bic(values, max_k, 2, &cfg).unwrap();
    println!(
        "  fit: {} valid rows of {}, K = {}, BIC {:.0}",
        s.samples,
        values.len() / DIM,
        s.k,
        s.bic
    );
    StoredMixture {
        mixture: mixture_from_gmm(&s.gmm),
        lineage: Lineage::local(
            AdaptObject::SmallCan,
            s.samples as u32,
            s.k as u32,
            s.bic,
            s.log_likelihood,
        ),
    }
}

fn run(spec: AdaptEpisodeSpec, models: &BTreeMap<ModelRef, Vec<u8>>) -> AdaptEpisodeOutcome {
    let t = Instant::now();
    let o = match prehend_sim::run_trial(&TrialSpec::Adapt(spec.clone()), models).unwrap() {
        TrialOutcome::Adapt(o) => o,
        _ => unreachable!(),
    };
    println!(
        "  {:?} {:.1}s: dropped {} rows {} metrics {:?} ({:.2} s)",
        std::mem::discriminant(&spec.mode),
        spec.seconds,
        o.dropped,
        o.samples.len() / DIM,
        o.metrics,
        t.elapsed().as_secs_f64()
    );
    o
}

fn main() {
    let obj = AdaptObject::parse(&std::env::args().nth(1).unwrap_or("small-can".into())).unwrap();
    let secs: f64 = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(10.0);
    let mut models: BTreeMap<ModelRef, Vec<u8>> = BTreeMap::new();
    let mref = |n: &str| ModelRef {
        name: n.into(),
        version: 0,
    };
    let spec = |seed, mode, seconds, amplitude| AdaptEpisodeSpec {
        lane: 0,
        seed,
        object: obj,
        object_seed: 7,
        mode,
        seconds,
        amplitude,
    };
    let eval = |models: &BTreeMap<ModelRef, Vec<u8>>, name: &str| {
        println!(" eval {name}");
        for s in 0..2 {
            run(
                spec(
                    900 + s,
                    AdaptMode::Evaluation {
                        model: mref(name),
                        corrupt: None,
                        augmented: true,
                    },
                    6.0,
                    0.35,
                ),
                models,
            );
        }
        for c in 0..3 {
            for aug in [false, true] {
                print!("  corrupt {c} aug {aug}:");
                run(
                    spec(
                        950,
                        AdaptMode::Evaluation {
                            model: mref(name),
                            corrupt: Some(c),
                            augmented: aug,
                        },
                        6.0,
                        0.35,
                    ),
                    models,
                );
            }
        }
    };
    let demo_amp: f64 = std::env::var("DEMO_AMP")
        .ok()
        .map(|s| s.parse().unwrap())
        .unwrap_or(0.1);
    let demo = run(spec(1, AdaptMode::Demonstration, secs, demo_amp), &models);
    let m0 = fit(&demo.samples, 4);
    models.insert(mref("omega0"), prehend_protocol::codec::to_postcard(&m0));
    eval(&models, "omega0");
    let mut prev = "omega0".to_string();
    for round in 1..=2u64 {
        let amp = 0.1 + 0.12 * round as f64;
        let cor = run(
            spec(
                10 + round,
                AdaptMode::Correction { model: mref(&prev) },
                secs,
                amp,
            ),
            &models,
        );
        let tilde = fit(&cor.samples, 4);
        let tname = format!("omega{round}-corrected");
        models.insert(mref(&tname), prehend_protocol::codec::to_postcard(&tilde));
        let dname = format!("data{round}");
        models.insert(
            mref(&dname),
            prehend_protocol::codec::to_postcard(&Dataset {
                dim: DIM as u32,
                values: cor.samples.clone(),
            }),
        );
        let rep = run(
            spec(
                20 + round,
                AdaptMode::Replay {
                    targets: mref(&dname),
                    perturbation_seed: 10 + round,
                },
                secs,
                amp,
            ),
            &models,
        );
        let m = fit(&rep.samples, 4);
        let name = format!("omega{round}");
        models.insert(mref(&name), prehend_protocol::codec::to_postcard(&m));
        eval(&models, &tname);
        eval(&models, &name);
        prev = name;
    }
}
