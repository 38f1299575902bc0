//! Seed 004's canonical-grasp selection in one process, on the scripted teleoperator's
//! demonstrations of the handrail and the hammer: which mixture wins, under ICL and the
//! baselines, and how well its clusters match the scripted families.
//!
//!   cargo run --release -p prehend-sim --example canonical_recovery -- [max_clusters] [restarts] [seed]
//!
//! Defaults: M ≤ 10, Q = 80 (the paper's protocol), seed 1.

use std::time::Instant;

use prehend_learn::canonical::{self, Candidate, EmSettings, GraspData, RestartOutcome};
use prehend_learn::eigengrasp::Eigengrasps;
use prehend_protocol::grasp::HandKind;
use prehend_sim::hand::Hand;
use prehend_sim::teleop::{self, DemoObject, Script};

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("numbers"))
        .collect();
    let max_clusters = args.first().copied().unwrap_or(10);
    let restarts = args.get(1).copied().unwrap_or(80) as u32;
    let seed = args.get(2).copied().unwrap_or(1) as u64;
    let hand = Hand::builtin(HandKind::Jpl3).unwrap();
    for object in [DemoObject::Rail, DemoObject::Hammer] {
        let started = Instant::now();
        let demos = teleop::demonstrate(&hand, object, &Script::default(), seed);
        let n = demos.positions.len();
        let split = |i: usize| match i * 5 / n {
            0..=2 => 0,
            3 => 1,
            _ => 2,
        };
        let eigen = Eigengrasps::fit(&rows(&demos.joints, |i| split(i) == 0), 0.98).unwrap();
        let sets: Vec<(GraspData, Vec<Option<usize>>)> = (0..3)
            .map(|s| {
                let idx: Vec<usize> = (0..n).filter(|&i| split(i) == s).collect();
                let fingers = nalgebra::DMatrix::from_fn(idx.len(), eigen.k(), |r, c| {
                    eigen.project(&demos.joints.row(idx[r]).transpose())[c]
                });
                (
                    GraspData {
                        positions: idx.iter().map(|&i| demos.positions[i]).collect(),
                        orientations: idx.iter().map(|&i| demos.orientations[i]).collect(),
                        fingers: Some(fingers),
                    },
                    idx.iter().map(|&i| demos.labels[i]).collect(),
                )
            })
            .collect();
        let no_fingers = |d: &GraspData| GraspData {
            fingers: None,
            ..d.clone()
        };
        println!(
            "{}: {n} samples ({} transitions), eigengrasps K = {} ({:.1}% of the joint variance)",
            object.name(),
            demos.labels.iter().filter(|l| l.is_none()).count(),
            eigen.k(),
            100.0 * eigen.explained()
        );
        for (variant, fingers) in [("with fingers", true), ("no finger model", false)] {
            let data: Vec<GraspData> = sets
                .iter()
                .map(|(d, _)| if fingers { d.clone() } else { no_fingers(d) })
                .collect();
            let outcomes: Vec<RestartOutcome> = canonical::candidates(max_clusters)
                .into_iter()
                .flat_map(|c| (0..restarts).map(move |r| (c, r)))
                .filter_map(|(c, r)| {
                    canonical::run_restart(
                        &data[0],
                        [&data[1], &data[2]],
                        c,
                        r,
                        seed,
                        5.0,
                        &EmSettings::default(),
                    )
                    .ok()
                })
                .collect();
            let pick = |bic: bool, filter: bool, keep: &dyn Fn(&Candidate) -> bool| {
                let scores: Vec<_> = outcomes
                    .iter()
                    .filter(|o| keep(&o.candidate))
                    .map(|o| o.score(bic))
                    .collect();
                canonical::select(&scores, filter)
            };
            let any = |_: &Candidate| true;
            let rows: Vec<(&str, Option<canonical::RestartScore>)> = if fingers {
                vec![
                    ("ICL + weight filter (the paper)", pick(false, true, &any)),
                    ("BIC instead of ICL", pick(true, true, &any)),
                    ("no weight filter", pick(false, false, &any)),
                    (
                        "Watson only",
                        pick(false, true, &|c: &Candidate| c.girdles == 0),
                    ),
                    (
                        "girdle only",
                        pick(false, true, &|c: &Candidate| c.girdles == c.clusters),
                    ),
                ]
            } else {
                vec![("ICL + weight filter, no fingers", pick(false, true, &any))]
            };
            for (name, winner) in rows {
                let Some(w) = winner else {
                    println!("  {variant:16} {name:34} no candidate passed");
                    continue;
                };
                let o = outcomes
                    .iter()
                    .find(|o| o.candidate == w.candidate && o.restart == w.restart)
                    .unwrap();
                let (test, truth) = (&data[2], &sets[2].1);
                let labels = o.fit.mixture.labels(test).unwrap();
                let keep: Vec<usize> = (0..labels.len()).filter(|&i| truth[i].is_some()).collect();
                let ari = canonical::adjusted_rand_index(
                    &keep.iter().map(|&i| labels[i]).collect::<Vec<_>>(),
                    &keep.iter().map(|&i| truth[i].unwrap()).collect::<Vec<_>>(),
                );
                println!(
                    "  {variant:16} {name:34} M = {:2}, girdles {:2}, ARI on validation set 2 = {ari:.3}",
                    w.candidate.clusters, w.candidate.girdles
                );
            }
            println!("  ({} fits)", outcomes.len());
        }
        println!("  {:.1} s", started.elapsed().as_secs_f64());
    }
}

fn rows(m: &nalgebra::DMatrix<f64>, keep: impl Fn(usize) -> bool) -> nalgebra::DMatrix<f64> {
    let idx: Vec<usize> = (0..m.nrows()).filter(|&i| keep(i)).collect();
    nalgebra::DMatrix::from_fn(idx.len(), m.ncols(), |r, c| m[(idx[r], c)])
}
