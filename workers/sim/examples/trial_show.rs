//! Renders one grasp trial with the cli's `trial show` code (compiled in from
//! services/cli/src/trial_show.rs):
//! `cargo run -p prehend-sim --example trial_show -- OUT_DIR [FAMILY]`.

#[path = "../../../services/cli/src/trial_show.rs"]
mod trial_show;

use prehend_protocol::grasp::{ContactSubset, GraspSpec, ObjectFamily};
use prehend_protocol::trial::{TrialOutcome, TrialSpec};

fn main() -> anyhow::Result<()> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "trial-show".into());
    let family = std::env::args()
        .nth(2)
        .and_then(|f| ObjectFamily::ALL.into_iter().find(|x| x.as_str() == f))
        .unwrap_or(ObjectFamily::TriPrism);
    let mut g = GraspSpec::seed000(7, family, ContactSubset::T12);
    g.physical_test = true;
    let spec = TrialSpec::Grasp(g.clone());
    let outcome = TrialOutcome::Grasp(prehend_sim::grasp::run(&g)?);
    for p in trial_show::write_trial_pngs(&spec, &outcome, std::path::Path::new(&out))? {
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}
