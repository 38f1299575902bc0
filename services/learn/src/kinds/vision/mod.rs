//! The orientation learner's features as the protocol stores and serves them
//! ([`OrientationFeature`]), and back: the served model recommends exactly as the learner did.

use nalgebra::Vector3;
use prehend_protocol::grasp::{GraspContact, GraspOutcome};
use prehend_protocol::kinds::vision::{
    OrientationFeature, OrientationModel, OrientationSettings, Recommended, YawGrasp,
};

use crate::circular::{VonMises, VonMisesMixture};
use crate::constellation::{Constellation, Link, PrimitiveField};
use crate::contact::Contact;
use crate::error::LearnError;
use crate::orientation_learning::{Feature, OrientationLearner, OrientationParams};
use crate::steerable::{Gray, PrimitiveKind, Responses};

/// The learner's parameters from the protocol's settings (offsets unfolded: one learner sees
/// objects of different symmetries; each case is checked modulo its own).
pub fn params(s: &OrientationSettings, seed: u64) -> OrientationParams {
    OrientationParams {
        correct_within: s.correct_within_deg.to_radians(),
        symmetry: 1,
        min_support: s.min_support as usize,
        max_k: s.max_k as usize,
        presence: s.presence,
        discard_every: s.discard_every as usize,
        max_features: s.max_features as usize,
        extend_radius: (s.extend_min, s.extend_max),
        strong_fraction: s.strong_fraction,
        margin: 3,
        seed,
    }
}

pub fn export(f: &Feature) -> OrientationFeature {
    OrientationFeature {
        patterns: f.constellation.patterns.clone(),
        links: f.constellation.links.iter().map(Link::to_array).collect(),
        offsets: f.offsets.clone(),
        mixture: f.mixture.as_ref().map_or_else(Vec::new, |m| {
            m.weights
                .iter()
                .zip(&m.components)
                .map(|(w, c)| [*w, c.mu, c.kappa])
                .collect()
        }),
        ksd: f.ksd,
        threshold: f.threshold,
        correct: f.correct.clone(),
        wrong: f.wrong.clone(),
        expected_mu0: f.expected_utility(),
    }
}

/// The served model's learners, one per grasp type (in [`GraspType::ALL`] order), as the
/// `orientation` policy and the report's drawings rebuild them.
///
/// [`GraspType::ALL`]: prehend_protocol::kinds::vision::GraspType::ALL
pub fn learners(model: &OrientationModel) -> Result<Vec<OrientationLearner>, LearnError> {
    model
        .features
        .iter()
        .map(|f| import(params(&model.learn, 0), f))
        .collect()
}

/// An image's texel field at the filter `scales`: what part (a)'s learner reads.
pub fn texel_field(img: &Gray, scales: &[f64]) -> Result<PrimitiveField, LearnError> {
    Ok(PrimitiveField::new(
        PrimitiveKind::Texel,
        &Responses::new(img, scales)?,
    ))
}

/// A learner holding `features` (as [`export`] wrote them), ready to recommend.
pub fn import(
    params: OrientationParams,
    features: &[OrientationFeature],
) -> Result<OrientationLearner, LearnError> {
    let mut learner = OrientationLearner::new(params)?;
    for f in features {
        let mixture = (!f.mixture.is_empty()).then(|| VonMisesMixture {
            weights: f.mixture.iter().map(|c| c[0]).collect(),
            components: f
                .mixture
                .iter()
                .map(|c| VonMises {
                    mu: c[1],
                    kappa: c[2],
                })
                .collect(),
        });
        learner.features.push(Feature {
            constellation: Constellation {
                kind: PrimitiveKind::Texel,
                patterns: f.patterns.clone(),
                links: f.links.iter().copied().map(Link::from_array).collect(),
            },
            offsets: f.offsets.clone(),
            mixture,
            correct: f.correct.clone(),
            wrong: f.wrong.clone(),
            ksd: f.ksd,
            threshold: f.threshold,
            last_chosen: None,
            born: 0,
            utilities: f.expected_mu0.into_iter().collect(),
        });
    }
    Ok(learner)
}

/// The learner's recommendation for an image, as the protocol carries it (yaw in [0, 2π)).
pub fn recommend(learner: &OrientationLearner, field: &PrimitiveField) -> Option<Recommended> {
    learner.recommend(field).map(|r| Recommended {
        yaw: r.orientation.rem_euclid(std::f64::consts::TAU),
        strength: r.strength.clamp(0.0, 1.0),
        ksd: r.ksd,
        kappa: r.kappa,
        expected_mu0: r.expected_utility,
    })
}

/// A grasp's μ₀ under both readings (free forces, as the grasp reports it; every contact
/// loaded alike, from its final contacts: seed-000 prisms have their frame's origin at the
/// centre of mass), `None` where there is no equilibrium, and its probes. The data items and
/// the coordinator's test grasps grade alike.
pub fn yaw_grasp(o: &GraspOutcome) -> YawGrasp {
    graded(&o.contacts, o.mu0, o.probes)
}

/// [`yaw_grasp`] from a grasp's final contacts, its reported (free-force) μ₀ and its probes
/// (a policy episode's as a plain grasp's).
pub fn graded(contacts: &[GraspContact], mu0: Option<f64>, probes: u32) -> YawGrasp {
    let contacts: Vec<Contact> = contacts
        .iter()
        .filter_map(|g| Contact::new(Vector3::from(g.position), Vector3::from(g.normal)).ok())
        .collect();
    let finite = |m: f64| (m.is_finite() && m >= 0.0).then_some(m);
    YawGrasp {
        mu0: mu0.and_then(finite),
        mu0_unit: crate::quality::mu0_loaded(&contacts, &Vector3::zeros())
            .ok()
            .and_then(finite),
        probes,
    }
}
