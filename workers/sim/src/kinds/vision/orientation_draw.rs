//! Part (a)'s report figure, as a worker draws it: the served orientation model (fetched as
//! the experiment's `orientation` snapshot) recommends on sample prism images, and each
//! recommendation is drawn with the constellation that made it, where it was found.

use prehend_learn::edgel::{EdgeParams, EdgelMap};
use prehend_learn::kinds::vision::{learners, texel_field};
use prehend_protocol::kinds::vision::MAX_DRAWN_EDGELS;
use prehend_protocol::kinds::vision::{
    GraspType, OrientationDrawOutcome, OrientationDrawSpec, OrientationDrawing, OrientationModel,
};

use crate::kinds::vision::aspect_trial::gray;
use crate::kinds::vision::view_grasps::render;
use crate::{Models, TrialError};

/// Edgels shown under the drawing (the aspect part's detector settings).
const EDGES: EdgeParams = EdgeParams {
    sigma: 1.0,
    threshold: 0.1,
};

pub fn run(
    spec: &OrientationDrawSpec,
    models: &dyn Models,
) -> Result<OrientationDrawOutcome, TrialError> {
    spec.validate().map_err(TrialError::InvalidSpec)?;
    let bytes = models.get(&spec.model).ok_or_else(|| {
        TrialError::InvalidSpec(format!(
            "orientation-draw: model '{}' version {} is not available",
            spec.model.name, spec.model.version
        ))
    })?;
    let model: OrientationModel = prehend_protocol::codec::from_postcard(bytes)
        .map_err(|e| TrialError::InvalidSpec(format!("orientation-draw: the model: {e}")))?;
    let invalid = |e: prehend_learn::error::LearnError| TrialError::InvalidSpec(e.to_string());
    let learners = learners(&model).map_err(invalid)?;
    let mut drawings = Vec::new();
    for (v, view) in spec.views.iter().enumerate() {
        let img = gray(&render(view, model.size)?)?;
        let field = texel_field(&img, &model.learn.scales).map_err(invalid)?;
        let edgels: Vec<[u16; 2]> = EdgelMap::new(&img, &EDGES)
            .map_err(invalid)?
            .edges()
            .iter()
            .take(MAX_DRAWN_EDGELS)
            .map(|&(x, y)| [x, y])
            .collect();
        for (g, learner) in GraspType::ALL.iter().zip(&learners) {
            let Some(r) = learner.recommend(&field) else {
                continue;
            };
            let constellation = &learner.features[r.feature].constellation;
            let found = constellation.respond(&field, learner.params.margin);
            let (_, at) = constellation.score_at(&field, found.pixel.0, found.pixel.1);
            drawings.push(OrientationDrawing {
                grasp: *g,
                view: v as u32,
                size: model.size,
                feature: r.feature as u32,
                strength: r.strength.clamp(0.0, 1.0),
                theta_f: found.orientation,
                hand: r.orientation,
                edgels: edgels.clone(),
                elements: at.iter().map(|&(x, y)| [x as u16, y as u16]).collect(),
            });
        }
    }
    Ok(OrientationDrawOutcome { drawings })
}

impl crate::Simulate for prehend_protocol::kinds::vision::OrientationDrawSpec {
    fn simulate(&self, models: &dyn crate::Models) -> Result<Self::Outcome, crate::TrialError> {
        run(self, models)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prehend_learn::kinds::vision::recommend;
    use prehend_protocol::grasp::ObjectFamily;
    use prehend_protocol::kinds::vision::{
        OrientationLearnSpec, OrientationSettings, PrismView, TrainView, image_seed,
    };
    use prehend_protocol::work::ModelRef;

    use crate::kinds::vision::view_grasps::{draw, run_orientation_learn};

    fn view(family: ObjectFamily, seed: u64) -> PrismView {
        let (params, pose) = draw(family, seed).unwrap();
        PrismView {
            family,
            params,
            yaw: pose.yaw,
            seed: image_seed(seed),
        }
    }

    /// On a model learned from rendered prisms, every drawing is what the served policy says
    /// for that image: the same yaw and response as `kinds::vision::recommend` on the
    /// image rendered afresh, by the feature found where the drawing puts its first element;
    /// the outcome passes the coordinator's range checks; a missing model is an error that
    /// names it.
    #[test]
    fn drawings_show_the_served_recommendation_and_its_feature() {
        let row = vec![0.3; 8];
        let train: Vec<TrainView> = (0..10)
            .map(|s| {
                let family = [ObjectFamily::RectPrism, ObjectFamily::TriPrism][s % 2];
                let v = view(family, 100 + s as u64);
                let hand = v.yaw + 0.5;
                TrainView {
                    view: v,
                    hand: [hand, hand + 0.2],
                    mu0: [row.clone(), row.clone()],
                }
            })
            .collect();
        let learn = OrientationSettings::default();
        let o = run_orientation_learn(&OrientationLearnSpec {
            fold: None,
            size: 64,
            train,
            test: vec![],
            learn: learn.clone(),
            seed: 3,
        })
        .unwrap();
        let model = o.model.unwrap();
        let model_ref = ModelRef {
            name: "orientation".into(),
            version: 1,
        };
        let mut models = std::collections::BTreeMap::new();
        models.insert(
            model_ref.clone(),
            prehend_protocol::codec::to_postcard(&model),
        );
        let views = vec![
            view(ObjectFamily::RectPrism, 900),
            view(ObjectFamily::TriPrism, 901),
        ];
        let spec = OrientationDrawSpec {
            model: model_ref.clone(),
            views: views.clone(),
        };
        let out = run(&spec, &models).unwrap();
        assert_eq!(out.validate(&spec), Ok(()));
        assert!(out.drawings.len() >= 2, "{} drawings", out.drawings.len());
        let served_learners = learners(&model).unwrap();
        for d in &out.drawings {
            let field = crate::kinds::vision::view_grasps::field(
                &views[d.view as usize],
                64,
                &learn.scales,
            )
            .unwrap();
            let learner = &served_learners[d.grasp.index()];
            let served = recommend(learner, &field).unwrap();
            assert!((served.yaw - d.hand).abs() < 1e-12, "{d:?}");
            assert!((served.strength - d.strength).abs() < 1e-12);
            let c = &learner.features[d.feature as usize].constellation;
            let [x, y] = d.elements[0].map(usize::from);
            let (s, _) = c.score_at(&field, x, y);
            assert!(
                (s - d.strength).abs() < 1e-9,
                "{s} at the first element, {d:?}"
            );
            assert_eq!(d.elements.len(), c.patterns.len());
        }
        let missing = OrientationDrawSpec {
            model: ModelRef {
                name: "orientation".into(),
                version: 2,
            },
            views,
        };
        let e = run(&missing, &models).unwrap_err().to_string();
        assert!(e.contains("'orientation' version 2"), "{e}");
    }
}
