//! Seed 000's orientation learner on images whose answer is known by construction: an L-shaped
//! plate (no symmetry) at a random rotation ψ and position, with noise; the hand orientation
//! of the "good grasp" is ψ + 0.5 rad plus 2° of noise. Trained on some images, the learner
//! must recommend orientations for images it has not seen within a few degrees, far better
//! than a guess; a 2-fold symmetric bar checks the folding.

use prehend_learn::constellation::PrimitiveField;
use prehend_learn::orientation_learning::{OrientationLearner, OrientationParams, Step};
use prehend_learn::steerable::{Gray, PrimitiveKind, Responses};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SIZE: usize = 64;
const OFFSET: f64 = 0.5;

/// Inside the shape, in its own frame (pixels).
fn l_plate(u: f64, v: f64) -> bool {
    let bar = (-13.0..=13.0).contains(&u) && (-4.0..=4.0).contains(&v);
    let leg = (-13.0..=-5.0).contains(&u) && (-4.0..=16.0).contains(&v);
    bar || leg
}

fn bar(u: f64, v: f64) -> bool {
    (-16.0..=16.0).contains(&u) && (-5.0..=5.0).contains(&v)
}

/// The shape at rotation `psi` about a jittered centre, 4× supersampled, plus noise.
fn image(shape: fn(f64, f64) -> bool, psi: f64, rng: &mut ChaCha8Rng) -> PrimitiveField {
    let (cx, cy) = (
        32.0 + rng.random_range(-4.0..4.0),
        32.0 + rng.random_range(-4.0..4.0),
    );
    let (c, s) = (psi.cos(), psi.sin());
    let mut px = Vec::with_capacity(SIZE * SIZE);
    for y in 0..SIZE {
        for x in 0..SIZE {
            let mut inside = 0;
            for k in 0..16 {
                let (sx, sy) = (
                    x as f64 + (k % 4) as f64 / 4.0 + 0.125 - cx,
                    y as f64 + (k / 4) as f64 / 4.0 + 0.125 - cy,
                );
                let (u, v) = (c * sx + s * sy, -s * sx + c * sy);
                inside += shape(u, v) as u32;
            }
            let noise: f64 = rng.random_range(-0.05..0.05);
            px.push((0.2 + 0.6 * f64::from(inside) / 16.0 + noise) as f32);
        }
    }
    let gray = Gray::new(SIZE, SIZE, px).unwrap();
    PrimitiveField::new(
        PrimitiveKind::Texel,
        &Responses::new(&gray, &[1.5, 3.0]).unwrap(),
    )
}

fn cases(shape: fn(f64, f64) -> bool, n: usize, seed: u64) -> Vec<(PrimitiveField, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let psi = rng.random_range(0.0..std::f64::consts::TAU);
            let hand = psi + OFFSET + rng.random_range(-2.0f64..2.0).to_radians();
            (image(shape, psi, &mut rng), hand)
        })
        .collect()
}

/// Trains `passes` times over `train`; returns the learner and the test errors in degrees
/// (180 for an image it cannot recommend for).
fn run(
    shape: fn(f64, f64) -> bool,
    symmetry: u32,
    passes: usize,
) -> (OrientationLearner, Vec<Step>, Vec<f64>) {
    let params = OrientationParams {
        symmetry,
        seed: 7,
        ..OrientationParams::default()
    };
    let mut learner = OrientationLearner::new(params).unwrap();
    let train = cases(shape, 60, 1);
    let mut steps = Vec::new();
    for _ in 0..passes {
        for (field, hand) in &train {
            steps.push(learner.learn(field, *hand).unwrap());
        }
    }
    let errors = cases(shape, 40, 2)
        .iter()
        .map(|(field, hand)| match learner.recommend(field) {
            Some(r) => learner.error(r.orientation, *hand).to_degrees(),
            None => 180.0 / f64::from(symmetry),
        })
        .collect();
    (learner, steps, errors)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn learned_features_recommend_the_hand_orientation_of_unseen_images() {
    let (learner, steps, errors) = run(l_plate, 1, 2);
    let added = steps.iter().filter(|s| **s == Step::Added).count();
    // On its second pass over the training images (memory more than learning, but the loop
    // must settle).
    let late_correct = steps[60..].iter().filter(|s| **s == Step::Correct).count();
    let m = median(errors.clone());
    let within = errors.iter().filter(|e| **e <= 15.0).count();
    eprintln!(
        "features {}, added {added}, second pass correct {late_correct}/60, test median {m:.1}°, within 15°: {within}/40",
        learner.features.len()
    );
    // A guess is off by 90° on average (uniform on the circle); half within 15° is 8%.
    assert!(m < 10.0, "median test error {m:.1}°");
    assert!(within >= 28, "{within}/40 within 15°");
    assert!(
        late_correct > 40,
        "{late_correct}/60 correct on the second pass"
    );
}

/// The bar looks the same turned by 180°: its hand orientations are learned modulo 180°,
/// recommended in [0, 180°), and their errors (computed here, not by the learner) are small.
#[test]
fn a_two_fold_symmetric_object_is_learned_modulo_its_symmetry() {
    let (learner, _, _) = run(bar, 2, 2);
    let mut errors = Vec::new();
    for (field, hand) in cases(bar, 40, 2) {
        let Some(r) = learner.recommend(&field) else {
            errors.push(90.0);
            continue;
        };
        assert!(
            (0.0..std::f64::consts::PI).contains(&r.orientation),
            "{r:?}"
        );
        let d = (r.orientation - hand).rem_euclid(std::f64::consts::PI);
        errors.push(d.min(std::f64::consts::PI - d).to_degrees());
    }
    let m = median(errors);
    eprintln!("bar: test median {m:.1}° (errors modulo 180°)");
    assert!(m < 10.0, "median test error {m:.1}° modulo 180°");
}

#[test]
fn bad_settings_and_inputs_are_refused() {
    for p in [
        OrientationParams {
            symmetry: 0,
            ..OrientationParams::default()
        },
        OrientationParams {
            presence: 1.5,
            ..OrientationParams::default()
        },
        OrientationParams {
            correct_within: f64::NAN,
            ..OrientationParams::default()
        },
    ] {
        assert!(OrientationLearner::new(p).is_err());
    }
    let mut l = OrientationLearner::new(OrientationParams::default()).unwrap();
    let (field, _) = cases(l_plate, 1, 3).remove(0);
    assert!(l.learn(&field, f64::NAN).is_err());
    let tiny = Gray::new(6, 6, vec![0.5; 36]).unwrap();
    let tiny = PrimitiveField::new(
        PrimitiveKind::Texel,
        &Responses::new(&tiny, &[1.5]).unwrap(),
    );
    assert!(l.learn(&tiny, 0.0).is_err(), "an image within the margins");
    assert!(l.features.is_empty(), "refused cases leave nothing behind");
}

/// The bar again, on a learner that does not fold (symmetry 1) but checks each case modulo
/// the case's own symmetry (2): the way one learner serves objects of different symmetries.
/// Its recommendations are right modulo 180°, and each feature's μ₀ statistics are the
/// utilities at the orientations it recommended: with a utility row that is the error to the
/// true hand orientation (modulo 180°, on a 5° grid), a feature's median is its own median
/// error, small for the features the learner relies on.
#[test]
fn per_case_symmetry_and_the_utility_of_recommendations() {
    use prehend_learn::orientation_learning::{Case, error_modulo, utility_at};
    let params = OrientationParams {
        symmetry: 1,
        seed: 7,
        ..OrientationParams::default()
    };
    let mut learner = OrientationLearner::new(params).unwrap();
    let train = cases(bar, 60, 1);
    let grid = 72;
    let rows: Vec<Vec<f64>> = train
        .iter()
        .map(|(_, hand)| {
            (0..grid)
                .map(|k| {
                    let yaw = k as f64 * std::f64::consts::TAU / grid as f64;
                    error_modulo(yaw, *hand, 2)
                })
                .collect()
        })
        .collect();
    for _ in 0..2 {
        for ((field, hand), row) in train.iter().zip(&rows) {
            let case = Case {
                hand: *hand,
                symmetry: 2,
                utility: Some(row),
            };
            learner.learn_case(field, case).unwrap();
        }
    }
    let mut errors = Vec::new();
    let mut expected = Vec::new();
    for (field, hand) in cases(bar, 40, 2) {
        match learner.recommend(&field) {
            Some(r) => {
                errors.push(error_modulo(r.orientation, hand, 2).to_degrees());
                expected.push(r.expected_utility.unwrap().to_degrees());
            }
            None => errors.push(90.0),
        }
    }
    let m = median(errors);
    eprintln!("bar, unfolded: test median {m:.1}° modulo 180°; expected utilities {expected:?}");
    assert!(m < 10.0, "median test error {m:.1}° modulo 180°");
    // The recommending features' expected utility (their median error on past cases) is
    // small, as their test errors are.
    assert!(median(expected) < 10.0);
    // utility_at reads the grid entry nearest the orientation, wrapping at 2π.
    let row = [0.0, 1.0, 2.0, 3.0];
    assert_eq!(utility_at(&row, 0.0), 0.0);
    assert_eq!(utility_at(&row, 1.6), 1.0);
    assert_eq!(utility_at(&row, std::f64::consts::TAU - 0.1), 0.0);
    assert_eq!(utility_at(&row, -1.5), 3.0);
    // A case with a non-finite utility or a symmetry of 0 is refused.
    let (field, hand) = &train[0];
    for case in [
        Case {
            hand: *hand,
            symmetry: 0,
            utility: None,
        },
        Case {
            hand: *hand,
            symmetry: 2,
            utility: Some(&[f64::NAN]),
        },
        Case {
            hand: *hand,
            symmetry: 2,
            utility: Some(&[]),
        },
    ] {
        assert!(learner.clone().learn_case(field, case).is_err());
    }
}

/// The stored form of a learner (protocol's `OrientationFeature`) recommends exactly what
/// the learner does, on images neither has seen.
#[test]
fn the_stored_model_recommends_as_the_learner_does() {
    use prehend_learn::kinds::vision::{export, import};
    let (learner, _, _) = run(l_plate, 1, 1);
    let stored: Vec<_> = learner.features.iter().map(export).collect();
    let served = import(learner.params.clone(), &stored).unwrap();
    let mut compared = 0;
    for (field, _) in cases(l_plate, 20, 5) {
        let (a, b) = (learner.recommend(&field), served.recommend(&field));
        assert_eq!(a.map(|r| r.orientation), b.map(|r| r.orientation));
        assert_eq!(a.map(|r| r.feature), b.map(|r| r.feature));
        compared += usize::from(a.is_some());
    }
    assert!(compared >= 10, "{compared} of 20 recommended");
}
