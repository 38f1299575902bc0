//! Part (a)'s policy grasp: a learned haptic policy's greedy episode on a prism, blind or
//! primed by the grasp type vision recommends, run through the haptic kind's public
//! [`run_primed`](crate::kinds::haptic::run_primed).

use prehend_protocol::kinds::vision::{PolicyGraspOutcome, PolicyGraspSpec};

use crate::{Models, TrialError};

/// The episode and its final contacts.
pub fn run(spec: &PolicyGraspSpec, models: &dyn Models) -> Result<PolicyGraspOutcome, TrialError> {
    let (episode, contacts) = crate::kinds::haptic::run_primed(&spec.episode, models, spec.first)?;
    Ok(PolicyGraspOutcome { episode, contacts })
}

impl crate::Simulate for PolicyGraspSpec {
    fn simulate(&self, models: &dyn Models) -> Result<Self::Outcome, TrialError> {
        run(self, models).map(Box::new)
    }
}
