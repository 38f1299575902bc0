//! Each kind's learner glue, in a folder named after the kind as on every other side
//! (`protocol/src/kinds/<k>/`, `workers/sim/src/kinds/<k>/`, `experiments/<k>/`): the models
//! it stores and serves, built from the algorithms in the crate root, which kinds share.

pub mod adaptation;
pub mod canonical;
pub mod haptic;
pub mod reactive;
pub mod vision;
