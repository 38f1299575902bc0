//! Kind-specific renders of the command line, in folders named after the kinds as on every
//! other side: `prehend aspect-image` and `prehend prism-image` (vision), and the reach plots
//! and Rerun recording of `prehend trial show` (reactive).

pub mod reactive;
pub mod vision;
