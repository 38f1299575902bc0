//! Seed 004's canonical-grasp selection in one process, on the scripted teleoperator's
//! demonstrations of the handrail and the hammer: which mixture each selection rule picks, and
//! how well its clusters match the scripted families (docs/canonical.md, "Measured").
//!
//!   cargo run --release -p prehend-sim --example canonical_recovery -- [max_clusters] [restarts] [seed] [difficulty]
//!
//! Defaults: M ≤ 10, Q = 80 (the paper's protocol), teleoperator seed 1, the paper-like
//! difficulty 1.

use std::time::Instant;

use prehend_learn::canonical::{self, EmSettings, SELECTIONS};
use prehend_learn::kinds::canonical as canonical_job;
use prehend_protocol::kinds::canonical::{DemoObject, TeleopSpec};

/// The teleoperation record of `spec`, with any messiness parameter overridden from the
/// environment (MESS_ORIENT_DEG, MESS_TILT_DEG, MESS_POS_MM, MESS_NORMAL_MM, MESS_SPREAD, MESS_VISIT, MESS_RHO, MESS_DRIFT,
/// MESS_COVER, MESS_SEP, MESS_CONTACT), to measure one ingredient at a time.
fn demonstrate(spec: &TeleopSpec) -> prehend_protocol::kinds::canonical::TeleopOutcome {
    use prehend_sim::kinds::canonical::teleop;
    let env = |name: &str| {
        std::env::var(name)
            .ok()
            .map(|v| v.parse::<f64>().expect(name))
    };
    let mut script = teleop::Script {
        samples_per_family: spec.samples_per_family as usize,
        transitions: spec.transitions,
        ..teleop::Script::at(spec.difficulty)
    };
    let m = &mut script.mess;
    let overrides: [(&str, &mut f64, f64); 11] = [
        (
            "MESS_ORIENT_DEG",
            &mut m.orientation_noise,
            1f64.to_radians(),
        ),
        ("MESS_TILT_DEG", &mut m.tilt_noise, 1f64.to_radians()),
        ("MESS_POS_MM", &mut m.position_noise, 1e-3),
        ("MESS_NORMAL_MM", &mut m.normal_noise, 1e-3),
        ("MESS_SPREAD", &mut m.size_spread, 1.0),
        ("MESS_VISIT", &mut m.visit_length, 1.0),
        ("MESS_RHO", &mut m.jitter_correlation, 1.0),
        ("MESS_DRIFT", &mut m.drift, 1.0),
        ("MESS_COVER", &mut m.turn_coverage, 1.0),
        ("MESS_SEP", &mut m.separation, 1.0),
        ("MESS_CONTACT", &mut m.contact_regrasps, 1.0),
    ];
    for (name, field, unit) in overrides {
        if let Some(v) = env(name) {
            *field = v * unit;
        }
    }
    eprintln!("{:?}", script.mess);
    let hand = prehend_sim::hand::Hand::builtin(prehend_protocol::grasp::HandKind::Jpl3)
        .expect("the jpl3 hand");
    teleop::record(teleop::demonstrate(&hand, spec.object, &script, spec.seed))
}

fn main() {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("numbers"))
        .collect();
    let max_clusters = args.first().copied().unwrap_or(10.0) as usize;
    let restarts = args.get(1).copied().unwrap_or(80.0) as u32;
    let seed = args.get(2).copied().unwrap_or(1.0) as u64;
    let difficulty = args.get(3).copied().unwrap_or(1.0);
    let only = std::env::var("ONLY").ok();
    for object in DemoObject::ALL {
        if only.as_deref().is_some_and(|o| o != object.name()) {
            continue;
        }
        let started = Instant::now();
        let spec = TeleopSpec {
            object,
            samples_per_family: std::env::var("SPF").map_or(200, |v| v.parse().expect("SPF")),
            transitions: 0.1,
            seed,
            difficulty,
        };
        let record = demonstrate(&spec);
        let data = canonical_job::dataset(&record, seed).expect("a data set");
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
            // The fit started from the script's own labels (transitions as a sixth cluster):
            // if it scores better than the winner, the restarts missed it (a search failure).
            let truth: Vec<usize> = canonical_job::labels(&data, 0)
                .iter()
                .map(|&l| if l < 0 { 5 } else { l as usize })
                .collect();
            let girdles = if object == DemoObject::Hammer { 5 } else { 0 };
            match canonical::fit_from_labels(&train, &truth, 6, girdles, &EmSettings::default()) {
                Ok(fit) => {
                    let icl = fit.mixture.score(&v2).map(|s| s.icl).unwrap_or(f64::NAN);
                    let ari = canonical_job::ari_against_script(&fit.mixture, &data, fingers)
                        .unwrap_or(f64::NAN);
                    let best = canonical::pick(&outcomes, &SELECTIONS[if fingers { 0 } else { 5 }])
                        .and_then(|o| o.fit.mixture.score(&v2).ok())
                        .map_or(f64::NAN, |s| s.icl);
                    println!(
                        "  from the script's labels: M = 6, girdles {girdles}: ICL on validation set 2 = {icl:.0} (the rule's winner: {best:.0}), ARI {ari:.3}, passes the filter: {}",
                        fit.mixture.passes_weight_filter(5.0)
                    );
                }
                Err(e) => println!("  from the script's labels: {e}"),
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
