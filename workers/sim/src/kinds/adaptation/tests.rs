use std::collections::BTreeMap;

use prehend_learn::gmm::EmConfig;
use prehend_learn::kinds::adaptation::{S_MIN, mixture_from_gmm, select_by_bic, valid_rows};
use prehend_protocol::codec::to_postcard;
use prehend_protocol::fit::Dataset;
use prehend_protocol::kinds::adaptation::*;
use prehend_protocol::work::ModelRef;
use rand::SeedableRng;

use super::*;

fn spec(object: AdaptObject, mode: AdaptMode, seconds: f64) -> AdaptEpisodeSpec {
    AdaptEpisodeSpec {
        lane: 0,
        seed: 5,
        object,
        object_seed: 9,
        mode,
        seconds,
        amplitude: 0.2,
    }
}

fn mref(name: &str) -> ModelRef {
    ModelRef {
        name: name.into(),
        version: 0,
    }
}

/// The cans and the box are held. The 4 mm ruler is not: index and middle meet its face 9 mm
/// either side of the grip axis, their 9 mm fingertips touch each other, and the grasp falls
/// apart at once (docs/adaptation.md, "Departures"); its lanes give up after their redos.
#[test]
fn the_cans_and_the_box_are_held_through_a_demonstration() {
    for o in [AdaptObject::SmallCan, AdaptObject::BigCan, AdaptObject::Box] {
        let out = run(&spec(o, AdaptMode::Demonstration, 2.0), &crate::NoModels).unwrap();
        assert!(!out.dropped, "{o:?}");
        assert_eq!(out.samples.len(), 100 * DIM, "{o:?}");
        let valid = valid_rows(&out.samples).len() / DIM;
        assert!(valid >= 80, "{o:?}: only {valid} of 100 rows show a grasp");
    }
}

#[test]
fn correction_replay_and_evaluation_run_on_a_fitted_mixture_deterministically() {
    let demo = run(
        &spec(AdaptObject::SmallCan, AdaptMode::Demonstration, 3.0),
        &crate::NoModels,
    )
    .unwrap();
    let cfg = EmConfig {
        reg_covar: 1e-4,
        ..EmConfig::default()
    };
    let fit = select_by_bic(&demo.samples, 2, 1, &cfg).unwrap();
    let stored = StoredMixture {
        mixture: mixture_from_gmm(&fit.gmm),
        lineage: Lineage::local(
            AdaptObject::SmallCan,
            fit.samples as u32,
            fit.k as u32,
            fit.bic,
            fit.log_likelihood,
        ),
    };
    let mut models: BTreeMap<ModelRef, Vec<u8>> = BTreeMap::new();
    models.insert(mref("m"), to_postcard(&stored));
    let correction = spec(
        AdaptObject::SmallCan,
        AdaptMode::Correction { model: mref("m") },
        2.0,
    );
    let c = run(&correction, &models).unwrap();
    assert_eq!(c, run(&correction, &models).unwrap(), "not deterministic");
    assert_eq!(c.samples.len(), 100 * DIM);
    c.validate(&correction).unwrap();
    models.insert(
        mref("t"),
        to_postcard(&Dataset {
            dim: DIM as u32,
            values: c.samples.clone(),
        }),
    );
    let replay = spec(
        AdaptObject::SmallCan,
        AdaptMode::Replay {
            targets: mref("t"),
            perturbation_seed: correction.seed,
        },
        2.0,
    );
    let r = run(&replay, &models).unwrap();
    assert_eq!(r.samples.len(), 100 * DIM);
    // The teacher's touch bends ζ during the correction; the replay records clean normals.
    assert_ne!(c.samples, r.samples);
    for (corrupt, augmented) in [(None, true), (Some(0), false), (Some(0), true)] {
        let eval = spec(
            AdaptObject::SmallCan,
            AdaptMode::Evaluation {
                model: mref("m"),
                corrupt,
                augmented,
            },
            2.0,
        );
        let e = run(&eval, &models).unwrap();
        e.validate(&eval).unwrap();
        let m = e.metrics.unwrap();
        assert!(e.samples.is_empty() && m.ticks == 100, "{m:?}");
    }
    // A missing model is an invalid spec, not a panic.
    let missing = spec(
        AdaptObject::SmallCan,
        AdaptMode::Correction {
            model: mref("gone"),
        },
        2.0,
    );
    assert!(matches!(
        run(&missing, &models),
        Err(TrialError::InvalidSpec(_))
    ));
}

#[test]
fn a_dead_fingertip_reads_rest_noise_only() {
    let mut hold = hold::take(AdaptObject::BigCan, 3).unwrap();
    for _ in 0..100 {
        let q = hold.oracle(&hold.rest.clone(), 0.0);
        let dq = control::force_offsets(&hold, &[NOMINAL_FORCE; 3]);
        let t: Vec<f64> = q.iter().zip(&dq).map(|(a, b)| a + b).collect();
        hold.scene.set_motor_targets(&t).unwrap();
        hold.scene.world.step();
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let live = control::read(&hold, &mut rng, None, None);
    assert!(live.s.iter().all(|s| *s > S_MIN), "{live:?}");
    let dead = control::read(&hold, &mut rng, Some(0), None);
    assert!(dead.s[0] < S_MIN && dead.s[1] > S_MIN, "{dead:?}");
    // Its normal is the direction of the noise: still a unit vector, nothing like the contact's.
    let n: f64 = dead.zeta[..3].iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!((n - 1.0).abs() < 1e-9);
}
