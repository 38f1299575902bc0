//! Seed 000's visual context, part (a) of the vision experiment: the grasps of both grasp
//! types on a prism from a full turn of wrist yaws, the prism's image from above, and the
//! orientation learner trained on a fold's images.

use std::f64::consts::TAU;

use nalgebra::Vector3;
use prehend_learn::constellation::PrimitiveField;
use prehend_learn::kinds::vision::{export, params, recommend, texel_field, yaw_grasp};
use prehend_learn::orientation_learning::{Case, OrientationLearner, Step};
use prehend_protocol::grasp::{ObjectFamily, ObjectPose, ObjectSpec};
use prehend_protocol::kinds::vision::{
    GraspType, OrientationLearnOutcome, OrientationLearnSpec, OrientationModel,
    OrientationSettings, PrismView, ViewGraspsOutcome, ViewGraspsSpec, grasp_spec,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::TrialError;
use crate::camera::Image;
use crate::kinds::vision::aspect::{AspectCamera, floating_scene, render_aspect};
use crate::kinds::vision::aspect_trial::gray;
use crate::object::Object;

/// The camera of part (a): straight down on the prism from 20 cm (its top 15–18 cm away), no occluders (the
/// paper's rendered images show the object alone).
fn camera(size: u32) -> AspectCamera {
    AspectCamera {
        size,
        distance: 0.2,
        occluded: 0.0,
        ..AspectCamera::default()
    }
}

/// The prism's image from above, mirrored left to right: the camera looking down maps the
/// world to pixels (x right, y down) with a reflection, so that a prism turned by +φ would
/// turn its features' orientations (atan2 in pixels) by −φ while the best wrist yaw turns by
/// +φ, and no offset between them would stay fixed. Mirrored, both turn by +φ.
pub fn render(view: &PrismView, size: u32) -> Result<Image, TrialError> {
    let scene = floating_scene(view.family, view.params.clone(), view.yaw)?;
    let mut rng = ChaCha8Rng::seed_from_u64(view.seed);
    let mut img = render_aspect(&scene, &camera(size), &Vector3::z(), 0.0, &mut rng)?;
    let w = img.width as usize;
    for row in img.intensity.chunks_mut(w).chain(img.depth.chunks_mut(w)) {
        row.reverse();
    }
    Ok(img)
}

/// The image's texel field, as the learner reads it.
pub fn field(view: &PrismView, size: u32, scales: &[f64]) -> Result<PrimitiveField, TrialError> {
    texel_field(&gray(&render(view, size)?)?, scales)
        .map_err(|e| TrialError::InvalidSpec(e.to_string()))
}

/// The prism a data item of `seed` grasps: its geometry and pose, drawn as a grasp trial
/// with no given object draws them.
pub fn draw(family: ObjectFamily, seed: u64) -> Result<(Vec<f64>, ObjectPose), TrialError> {
    let drawn = Object::from_spec(
        &ObjectSpec {
            family,
            params: None,
            pose: None,
            material: None,
        },
        &mut ChaCha8Rng::seed_from_u64(seed),
    )?;
    Ok((drawn.params, drawn.pose))
}

pub fn run_view_grasps(spec: &ViewGraspsSpec) -> Result<ViewGraspsOutcome, TrialError> {
    spec.validate().map_err(TrialError::InvalidSpec)?;
    let (params, pose) = draw(spec.family, spec.seed)?;
    let object = ObjectSpec {
        family: spec.family,
        params: Some(params.clone()),
        pose: Some(pose),
        material: None,
    };
    let mut grasps = Vec::new();
    for grasp in GraspType::ALL {
        let mut row = Vec::new();
        for k in 0..spec.yaws {
            let yaw = f64::from(k) * TAU / f64::from(spec.yaws);
            let o = crate::grasp::run(&grasp_spec(spec.seed, &object, grasp, yaw))?;
            row.push(yaw_grasp(&o));
        }
        grasps.push(row);
    }
    Ok(ViewGraspsOutcome {
        params,
        pose,
        grasps,
    })
}

fn learn_error(e: prehend_learn::error::LearnError) -> TrialError {
    TrialError::InvalidSpec(e.to_string())
}

/// One learner of `grasp` type trained over `fields` (`spec.learn.passes` times).
fn train(
    spec: &OrientationLearnSpec,
    fields: &[PrimitiveField],
    grasp: GraspType,
) -> Result<(OrientationLearner, [u32; 3]), TrialError> {
    let g = grasp.index();
    let mut learner =
        OrientationLearner::new(params(&spec.learn, spec.seed ^ g as u64)).map_err(learn_error)?;
    let mut steps = [0u32; 3];
    for _ in 0..spec.learn.passes {
        for (t, field) in spec.train.iter().zip(fields) {
            let case = Case {
                hand: t.hand[g],
                symmetry: grasp.symmetry(t.view.family),
                utility: Some(&t.mu0[g]),
            };
            let step = learner.learn_case(field, case).map_err(learn_error)?;
            steps[match step {
                Step::Correct => 0,
                Step::Corrected => 1,
                Step::Added => 2,
            }] += 1;
        }
    }
    Ok((learner, steps))
}

fn fields<'a>(
    views: impl Iterator<Item = &'a PrismView>,
    size: u32,
    s: &OrientationSettings,
) -> Result<Vec<PrimitiveField>, TrialError> {
    views.map(|v| field(v, size, &s.scales)).collect()
}

pub fn run_orientation_learn(
    spec: &OrientationLearnSpec,
) -> Result<OrientationLearnOutcome, TrialError> {
    spec.validate().map_err(TrialError::InvalidSpec)?;
    let train_fields = fields(spec.train.iter().map(|t| &t.view), spec.size, &spec.learn)?;
    let test_fields = fields(spec.test.iter(), spec.size, &spec.learn)?;
    let mut learners = Vec::new();
    let mut steps = Vec::new();
    for grasp in GraspType::ALL {
        let (l, s) = train(spec, &train_fields, grasp)?;
        learners.push(l);
        steps.push(s);
    }
    let recommended = test_fields
        .iter()
        .map(|f| learners.iter().map(|l| recommend(l, f)).collect())
        .collect();
    Ok(OrientationLearnOutcome {
        recommended,
        features: learners.iter().map(|l| l.features.len() as u32).collect(),
        steps,
        model: spec.fold.is_none().then(|| OrientationModel {
            size: spec.size,
            learn: spec.learn.clone(),
            features: learners
                .iter()
                .map(|l| l.features.iter().map(export).collect())
                .collect(),
        }),
    })
}

impl crate::Simulate for prehend_protocol::kinds::vision::ViewGraspsSpec {
    fn simulate(&self, _: &dyn crate::Models) -> Result<Self::Outcome, crate::TrialError> {
        run_view_grasps(self)
    }
}

impl crate::Simulate for prehend_protocol::kinds::vision::OrientationLearnSpec {
    fn simulate(&self, _: &dyn crate::Models) -> Result<Self::Outcome, crate::TrialError> {
        run_orientation_learn(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prehend_learn::orientation_learning::error_modulo;
    use prehend_protocol::kinds::vision::{TrainView, image_seed};

    fn view(seed: u64) -> PrismView {
        let (params, pose) = draw(ObjectFamily::RectPrism, seed).unwrap();
        PrismView {
            family: ObjectFamily::RectPrism,
            params,
            yaw: pose.yaw,
            seed: image_seed(seed),
        }
    }

    /// End to end through the renderer: rectangular prisms at random yaws, each labelled with
    /// a hand yaw tied to its own (yaw + 0.5 rad). Learned on 24 images, unseen ones get
    /// recommendations within a few degrees modulo 90° (a guess: 22.5° on average). Modulo
    /// 90°, not the prism's 180°: after so few cases the features are single texels, and a
    /// rectangle's four corners look alike (about half the recommendations are off by 90°).
    /// With the image's frame mirrored relative to the world's, the offsets would be spread
    /// uniformly and this would fail.
    #[test]
    fn the_learner_finds_a_hand_yaw_tied_to_the_prisms_yaw_in_rendered_images() {
        let learn = OrientationSettings::default();
        let row = vec![0.3; 8];
        let train: Vec<TrainView> = (0..24)
            .map(|s| {
                let v = view(100 + s);
                let hand = v.yaw + 0.5;
                TrainView {
                    view: v,
                    hand: [hand, hand],
                    mu0: [row.clone(), row.clone()],
                }
            })
            .collect();
        let test: Vec<PrismView> = (0..12).map(|s| view(500 + s)).collect();
        let spec = OrientationLearnSpec {
            fold: Some(0),
            size: 64,
            train,
            test: test.clone(),
            learn,
            seed: 3,
        };
        let o = run_orientation_learn(&spec).unwrap();
        assert_eq!(o.validate(&spec), Ok(()));
        let mut errors: Vec<f64> = test
            .iter()
            .zip(&o.recommended)
            .map(|(v, r)| r[0].map_or(45.0, |r| error_modulo(r.yaw, v.yaw + 0.5, 4).to_degrees()))
            .collect();
        errors.sort_by(f64::total_cmp);
        let median = errors[errors.len() / 2];
        eprintln!("errors modulo 90°: {errors:.1?}");
        assert!(median < 8.0, "median {median:.1}° (a guess: 22.5°)");
    }

    /// A prism turned by +φ turns in the (mirrored) image by +φ: its silhouette's principal
    /// axis, from image moments, moves by φ modulo π.
    #[test]
    fn the_image_turns_with_the_prism() {
        let axis = |yaw: f64| {
            let v = PrismView {
                family: ObjectFamily::RectPrism,
                params: vec![0.07, 0.03, 0.05],
                yaw,
                seed: 1,
            };
            let img = render(&v, 64).unwrap();
            let (mut n, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
            for y in 0..64u32 {
                for x in 0..64u32 {
                    if img.intensity_at(x, y) > 0.5 {
                        let (fx, fy) = (f64::from(x), f64::from(y));
                        n += 1.0;
                        sx += fx;
                        sy += fy;
                        sxx += fx * fx;
                        syy += fy * fy;
                        sxy += fx * fy;
                    }
                }
            }
            let (mx, my) = (sx / n, sy / n);
            let (cxx, cyy, cxy) = (sxx / n - mx * mx, syy / n - my * my, sxy / n - mx * my);
            0.5 * (2.0 * cxy).atan2(cxx - cyy)
        };
        for phi in [0.3, 0.9, -0.6] {
            let turned = axis(0.2 + phi) - axis(0.2);
            let e = error_modulo(turned, phi, 2).to_degrees();
            assert!(e < 4.0, "turned by {phi} rad: the image by {turned} rad");
        }
    }
}
