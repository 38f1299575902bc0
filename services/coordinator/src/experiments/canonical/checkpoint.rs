//! The canonical kind's checkpoint (issue "Scale"): the counters, the demonstrations' data
//! sets, every candidate's best restarts, and the grasp tallies. The selections and the grasp
//! plan are functions of those (`Canonical::chosen`, `Grasps::build`), so they are rebuilt on
//! resume rather than stored (a selection names its rule by a `&'static str`).

use std::collections::BTreeMap;

use prehend_learn::canonical::{Candidate, RestartScore};
use prehend_protocol::kinds::canonical::{CanonicalFitOutcome, GraspDataset};
use serde::{Deserialize, Serialize};

use super::grasps::{Group, Tally};
use super::{Canonical, Kept};

/// Bumped whenever the saved state changes, or what it means: an older checkpoint is refused
/// and recovery replays the whole log. 3: positions are grasp centres, data sets per
/// (difficulty, replicate, object).
const FORMAT: u32 = 3;

/// A candidate's best restart: its key (object, finger model, BIC?, candidate), score and fit.
type SavedBest = (
    (usize, bool, bool, Candidate),
    RestartScore,
    CanonicalFitOutcome,
);

#[derive(Serialize, Deserialize)]
struct Saved {
    format: u32,
    objects: usize,
    teleops_planned: u64,
    fits_planned: u64,
    grasps_planned: u64,
    failed: u64,
    teleops_absorbed: usize,
    fits_absorbed: u64,
    datasets: Vec<Option<GraspDataset>>,
    best: Vec<SavedBest>,
    tallies: BTreeMap<Group, Tally>,
    /// The grasp plan was made (it may be empty: no selection chose anything).
    grasps_built: bool,
    grasps_absorbed: usize,
    grasps_failed: u64,
}

impl Canonical {
    pub(super) fn checkpoint_bytes(&self) -> Vec<u8> {
        let saved = Saved {
            format: FORMAT,
            objects: self.objects(),
            teleops_planned: self.teleops_planned,
            fits_planned: self.fits_planned,
            grasps_planned: self.grasps_planned,
            failed: self.failed,
            teleops_absorbed: self.teleops_absorbed,
            fits_absorbed: self.fits_absorbed,
            datasets: self.datasets.clone(),
            best: self
                .best
                .iter()
                .map(|(k, v)| (*k, v.score, v.outcome.clone()))
                .collect(),
            tallies: self.grasps.tallies.clone(),
            grasps_built: self.grasps.built,
            grasps_absorbed: self.grasps.absorbed,
            grasps_failed: self.grasps.failed,
        };
        prehend_protocol::codec::to_postcard(&saved)
    }

    /// Takes back a checkpoint on a freshly created experiment of the same spec.
    pub(super) fn resume_from(&mut self, bytes: &[u8]) -> Result<(), String> {
        let s: Saved = prehend_protocol::codec::from_postcard(bytes).map_err(|e| e.to_string())?;
        if s.format != FORMAT || s.objects != self.objects() {
            return Err(format!(
                "a canonical checkpoint of format {} over {} objects; this build writes format {FORMAT}, the spec has {}",
                s.format,
                s.objects,
                self.objects()
            ));
        }
        self.teleops_planned = s.teleops_planned;
        self.fits_planned = s.fits_planned;
        self.grasps_planned = s.grasps_planned;
        self.failed = s.failed;
        self.teleops_absorbed = s.teleops_absorbed;
        self.fits_absorbed = s.fits_absorbed;
        self.datasets = s.datasets;
        self.best = s
            .best
            .into_iter()
            .map(|(k, score, outcome)| (k, Kept { score, outcome }))
            .collect();
        if self.fits_done() {
            self.selections = (0..self.objects()).map(|i| self.chosen(i)).collect();
            if s.grasps_built || self.grasps_planned > 0 {
                self.build_grasp_plan();
            }
        }
        self.grasps.tallies = s.tallies;
        self.grasps.absorbed = s.grasps_absorbed;
        self.grasps.failed = s.grasps_failed;
        Ok(())
    }
}
