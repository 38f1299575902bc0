//! Prehend's simulated robots: rapier scenes, hands, objects, sensors, controllers and the trial
//! runners that turn a [`TrialSpec`] into a [`TrialOutcome`]. Pure: no network, no disk.

pub mod adaptation;
pub mod aspect;
pub mod aspect_trial;
pub mod bench;
pub mod bench_render;
pub mod camera;
pub mod convert;
pub mod ecvd;
pub mod episode;
pub mod grasp;
pub mod hand;
pub mod object;
pub mod orientation_draw;
pub mod physical;
pub mod reach_grasp;
pub mod reach_kinematics;
pub mod reach_timeline;
pub mod reactive;
pub mod scene;
pub mod smoke;
pub mod teleop;
#[cfg(test)]
mod tests;
pub mod view_grasps;

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

use prehend_protocol::trial::{TrialOutcome, TrialSpec};
use prehend_protocol::work::ModelRef;

#[derive(Debug, thiserror::Error)]
pub enum TrialError {
    #[error("invalid trial spec: {0}")]
    InvalidSpec(String),
    #[error("simulation diverged: {0}")]
    Diverged(String),
}

/// The versioned model snapshots a trial refers to ([`TrialSpec::model_refs`]), as the worker
/// fetched them.
pub trait Models {
    fn get(&self, r: &ModelRef) -> Option<&[u8]>;
}

/// For trials that refer to no model.
pub struct NoModels;

impl Models for NoModels {
    fn get(&self, _: &ModelRef) -> Option<&[u8]> {
        None
    }
}

impl Models for BTreeMap<ModelRef, Vec<u8>> {
    fn get(&self, r: &ModelRef) -> Option<&[u8]> {
        BTreeMap::get(self, r).map(Vec::as_slice)
    }
}

impl Models for HashMap<ModelRef, Arc<Vec<u8>>> {
    fn get(&self, r: &ModelRef) -> Option<&[u8]> {
        HashMap::get(self, r).map(|b| b.as_slice())
    }
}

/// Runs one simulated trial to completion on the calling thread. Deterministic: the same spec
/// and models give a bit-identical outcome on one build. Fit items are not simulations: the
/// worker runs them with `prehend_learn::fit_job`.
pub fn run_trial(spec: &TrialSpec, models: &dyn Models) -> Result<TrialOutcome, TrialError> {
    match spec {
        TrialSpec::Null => Ok(TrialOutcome::Null),
        TrialSpec::Smoke(s) => smoke::run(s).map(TrialOutcome::Smoke),
        TrialSpec::Grasp(g) => grasp::run(g).map(TrialOutcome::Grasp),
        TrialSpec::GraspUntil(g) => grasp::run_until(g).map(TrialOutcome::Grasp),
        TrialSpec::Haptic(h) => {
            let policy = episode::resolve(h, models)?;
            episode::run(h, &policy).map(TrialOutcome::Haptic)
        }
        TrialSpec::Adapt(a) => adaptation::run(a, models).map(TrialOutcome::Adapt),
        TrialSpec::Teleop(t) => teleop::run(t).map(TrialOutcome::Teleop),
        TrialSpec::ReachGrasp(r) => reach_grasp::run(r).map(TrialOutcome::ReachGrasp),
        TrialSpec::ReachDemo(d) => reactive::demonstrate(d).map(TrialOutcome::ReachDemo),
        TrialSpec::Reactive(r) => {
            let stored = reactive::resolve(&r.model, models)?;
            reactive::run(r, &stored).map(TrialOutcome::Reactive)
        }
        TrialSpec::Aspect(a) => aspect_trial::run(a).map(TrialOutcome::Aspect),
        TrialSpec::ViewGrasps(v) => view_grasps::run_view_grasps(v).map(TrialOutcome::ViewGrasps),
        TrialSpec::OrientationLearn(l) => {
            view_grasps::run_orientation_learn(l).map(TrialOutcome::OrientationLearn)
        }
        TrialSpec::OrientationDraw(d) => {
            orientation_draw::run(d, models).map(TrialOutcome::OrientationDraw)
        }
        TrialSpec::PolicyGrasp(p) => {
            episode::run_policy_grasp(p, models).map(|o| TrialOutcome::PolicyGrasp(Box::new(o)))
        }
        TrialSpec::Fit(_) => Err(TrialError::InvalidSpec(
            "a fit item is not a simulation; workers run it with prehend_learn::fit_job".into(),
        )),
    }
}
