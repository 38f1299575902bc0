//! The haptic kind's checkpoint: everything it has learned and counted, so that a restart
//! resumes it and replays only the log after it (issue "Scale"). The parameters, the seed and
//! the test arms' order come from the spec; everything else is here.

use std::collections::BTreeMap;

use prehend_learn::dynamic_model::ModelLibrary;
use prehend_protocol::grasp::ContactSubset;
use prehend_protocol::kinds::haptic::{PortraitTrace, StopThreshold};
use serde::{Deserialize, Serialize};

use super::{Arm, Haptic, RunState, SegmentKey, TrialResult};

/// Bumped whenever the saved state or the item layout changes: an older checkpoint is then
/// refused and recovery replays the whole log.
const FORMAT: u32 = 1;

#[derive(Serialize, Deserialize)]
struct Saved {
    format: u32,
    /// The phases' item counts this state was planned with.
    phase_totals: [u64; 3],
    phase: u32,
    planned: [u64; 3],
    committed: [u64; 3],
    failed: [u64; 3],
    library: ModelLibrary,
    model_results: BTreeMap<(u8, ContactSubset), Vec<TrialResult>>,
    stop_results: BTreeMap<(u8, ContactSubset, u8), Vec<TrialResult>>,
    portraits: Vec<PortraitTrace>,
    oracle: BTreeMap<u8, ContactSubset>,
    thresholds: BTreeMap<u8, StopThreshold>,
    runs: Vec<RunState>,
    test: BTreeMap<Arm, Vec<TrialResult>>,
    learned_index: BTreeMap<(u32, u32), usize>,
    sequences: BTreeMap<(u32, Vec<SegmentKey>), Vec<u32>>,
    shake_groups: Option<Vec<(u32, Vec<u32>)>>,
    absorbed: u64,
    episodes: u64,
    layout_error: Option<String>,
}

impl Haptic {
    pub(super) fn checkpoint_bytes(&self) -> Vec<u8> {
        let saved = Saved {
            format: FORMAT,
            phase_totals: [0, 1, 2].map(|p| self.phase_total(p)),
            phase: self.phase,
            planned: self.planned,
            committed: self.committed,
            failed: self.failed,
            library: self.library.clone(),
            model_results: self.model_results.clone(),
            stop_results: self.stop_results.clone(),
            portraits: self.portraits.clone(),
            oracle: self.oracle.clone(),
            thresholds: self.thresholds.clone(),
            runs: self.runs.clone(),
            test: self.test.clone(),
            learned_index: self.learned_index.clone(),
            sequences: self.sequences.clone(),
            shake_groups: self.shake_groups.clone(),
            absorbed: self.absorbed,
            episodes: self.episodes,
            layout_error: self.layout_error.clone(),
        };
        prehend_protocol::codec::to_postcard(&saved)
    }

    /// Takes back a checkpoint on a freshly created experiment of the same spec.
    pub(super) fn resume_from(&mut self, bytes: &[u8]) -> Result<(), String> {
        let s: Saved = prehend_protocol::codec::from_postcard(bytes).map_err(|e| e.to_string())?;
        if s.format != FORMAT || s.phase_totals != [0, 1, 2].map(|p| self.phase_total(p)) {
            return Err(format!(
                "a haptic checkpoint of format {} with phases of {:?} items; this build writes format {FORMAT} with {:?}",
                s.format,
                s.phase_totals,
                [0, 1, 2].map(|p| self.phase_total(p))
            ));
        }
        if s.runs.len() != self.runs.len() {
            return Err(format!(
                "the checkpoint has {} learning runs, the spec {}",
                s.runs.len(),
                self.runs.len()
            ));
        }
        self.phase = s.phase;
        self.planned = s.planned;
        self.committed = s.committed;
        self.failed = s.failed;
        self.library = s.library;
        self.model_results = s.model_results;
        self.stop_results = s.stop_results;
        self.portraits = s.portraits;
        self.oracle = s.oracle;
        self.thresholds = s.thresholds;
        self.runs = s.runs;
        self.test = s.test;
        self.learned_index = s.learned_index;
        self.sequences = s.sequences;
        self.shake_groups = s.shake_groups;
        self.absorbed = s.absorbed;
        self.episodes = s.episodes;
        self.layout_error = s.layout_error;
        Ok(())
    }
}
