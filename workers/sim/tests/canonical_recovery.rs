//! Seed 004's canonical-grasp selection recovers the scripted teleoperator's grasp families:
//! the handrail's five as Watson clusters, the hammer's five as girdle clusters (without the
//! finger model, which is not yet robust on the hammer: docs/canonical.md). Smaller than the
//! paper's protocol (M ≤ 6, Q = 6) to stay quick; the clusters are checked against the script's
//! labels by the adjusted Rand index, on validation set 2.

use prehend_learn::canonical::{self, EmSettings, GraspData};
use prehend_learn::eigengrasp::Eigengrasps;
use prehend_protocol::grasp::HandKind;
use prehend_sim::hand::Hand;
use prehend_sim::teleop::{self, DemoObject, Script};

/// Train / validation 1 / validation 2 (60/20/20 of the shuffled samples), with eigengrasp
/// coordinates from the training postures, and the script's labels of validation set 2.
fn split(object: DemoObject, fingers: bool) -> ([GraspData; 3], Vec<Option<usize>>) {
    let hand = Hand::builtin(HandKind::Jpl3).unwrap();
    let d = teleop::demonstrate(&hand, object, &Script::default(), 1);
    let n = d.positions.len();
    let part = |i: usize| match i * 5 / n {
        0..=2 => 0,
        3 => 1,
        _ => 2,
    };
    let train: Vec<usize> = (0..n).filter(|&i| part(i) == 0).collect();
    let joints = nalgebra::DMatrix::from_fn(train.len(), d.joints.ncols(), |r, c| {
        d.joints[(train[r], c)]
    });
    let eigen = Eigengrasps::fit(&joints, 0.98).unwrap();
    let set = |s: usize| {
        let idx: Vec<usize> = (0..n).filter(|&i| part(i) == s).collect();
        GraspData {
            positions: idx.iter().map(|&i| d.positions[i]).collect(),
            orientations: idx.iter().map(|&i| d.orientations[i]).collect(),
            fingers: fingers.then(|| {
                nalgebra::DMatrix::from_fn(idx.len(), eigen.k(), |r, c| {
                    eigen.project(&d.joints.row(idx[r]).transpose())[c]
                })
            }),
        }
    };
    let labels = (0..n)
        .filter(|&i| part(i) == 2)
        .map(|i| d.labels[i])
        .collect();
    ([set(0), set(1), set(2)], labels)
}

/// The selected candidate and its adjusted Rand index against the families (transition
/// samples left out).
fn select(data: &[GraspData; 3], truth: &[Option<usize>]) -> (canonical::Candidate, f64) {
    let outcomes: Vec<_> = canonical::candidates(6)
        .into_iter()
        .flat_map(|c| (0..6).map(move |r| (c, r)))
        .filter_map(|(c, r)| {
            canonical::run_restart(
                &data[0],
                [&data[1], &data[2]],
                c,
                r,
                1,
                5.0,
                &EmSettings::default(),
            )
            .ok()
        })
        .collect();
    let scores: Vec<_> = outcomes.iter().map(|o| o.score(false)).collect();
    let winner = canonical::select(&scores, true).expect("a candidate passes the weight filter");
    let fit = &outcomes
        .iter()
        .find(|o| o.candidate == winner.candidate && o.restart == winner.restart)
        .unwrap()
        .fit;
    let labels = fit.mixture.labels(&data[2]).unwrap();
    let keep: Vec<usize> = (0..labels.len()).filter(|&i| truth[i].is_some()).collect();
    let ari = canonical::adjusted_rand_index(
        &keep.iter().map(|&i| labels[i]).collect::<Vec<_>>(),
        &keep.iter().map(|&i| truth[i].unwrap()).collect::<Vec<_>>(),
    );
    (winner.candidate, ari)
}

#[test]
fn rail_families_are_five_watson_clusters() {
    let (data, truth) = split(DemoObject::Rail, true);
    let (winner, ari) = select(&data, &truth);
    assert_eq!(winner.girdles, 0, "{winner:?}");
    // Five families, and at most one more cluster, which takes the transition samples.
    assert!((5..=6).contains(&winner.clusters), "{winner:?}");
    assert!(ari > 0.95, "ARI {ari}");
}

#[test]
fn hammer_families_are_five_girdle_clusters_without_the_finger_model() {
    let (data, truth) = split(DemoObject::Hammer, false);
    let (winner, ari) = select(&data, &truth);
    // Five girdle families; a sixth cluster, of either type, may take the transitions.
    assert!((5..=6).contains(&winner.clusters), "{winner:?}");
    assert!(winner.girdles >= 5, "{winner:?}");
    assert!(ari > 0.95, "ARI {ari}");
}
