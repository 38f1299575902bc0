//! Seed 004's canonical-grasp selection recovers the scripted teleoperator's grasp families:
//! the handrail's five as Watson clusters, the hammer's five as girdle clusters (without the
//! finger model, which is not yet robust on the hammer: docs/canonical.md). Smaller than the
//! paper's protocol (M ≤ 6, Q = 6) to stay quick; the clusters are checked against the script's
//! labels by the adjusted Rand index, on validation set 2. The teleoperator is the clean script
//! (difficulty 0): the pipeline must recover what is plainly there; the messier settings are
//! measured by the sweep (docs/canonical.md).

use prehend_learn::canonical::{self, EmSettings};
use prehend_learn::kinds::canonical as canonical_job;
use prehend_protocol::kinds::canonical::{DemoObject, GraspDataset, TeleopSpec};

fn demonstrations(object: DemoObject) -> GraspDataset {
    let spec = TeleopSpec {
        object,
        samples_per_family: 200,
        transitions: 0.1,
        seed: 1,
        difficulty: 0.0,
    };
    let record = prehend_sim::kinds::canonical::teleop::run(&spec).unwrap();
    canonical_job::dataset(&record, 1).unwrap()
}

/// The selected candidate and its adjusted Rand index against the families.
fn select(data: &GraspDataset, fingers: bool) -> (canonical::Candidate, f64) {
    let split = |s| canonical_job::grasp_data(data, s, fingers);
    let (train, v1, v2) = (split(0), split(1), split(2));
    let outcomes = canonical::run_all(&train, [&v1, &v2], 6, 6, 1, 5.0, &EmSettings::default());
    // The paper's rule: ICL with the weight filter.
    let winner = canonical::pick(&outcomes, &canonical::SELECTIONS[0])
        .expect("a candidate passes the weight filter");
    let ari = canonical_job::ari_against_script(&winner.fit.mixture, data, fingers).unwrap();
    (winner.candidate, ari)
}

#[test]
fn rail_families_are_five_watson_clusters() {
    let (winner, ari) = select(&demonstrations(DemoObject::Rail), true);
    assert_eq!(winner.girdles, 0, "{winner:?}");
    // Five families, and at most one more cluster, which takes the transition samples.
    assert!((5..=6).contains(&winner.clusters), "{winner:?}");
    assert!(ari > 0.95, "ARI {ari}");
}

#[test]
fn hammer_families_are_five_girdle_clusters_without_the_finger_model() {
    let (winner, ari) = select(&demonstrations(DemoObject::Hammer), false);
    // Five girdle families; a sixth cluster, of either type, may take the transitions.
    assert!((5..=6).contains(&winner.clusters), "{winner:?}");
    assert!(winner.girdles >= 5, "{winner:?}");
    assert!(ari > 0.95, "ARI {ari}");
}
