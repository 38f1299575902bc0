//! Part (a)'s blind learned policy: the haptic experiment (`[vision.grasp.haptic]`) run inside
//! the vision experiment, so that its learned policies are this experiment's models and its
//! trials this experiment's log (a replay rebuilds both).
//!
//! The inner experiment numbers its items from 0 in the order it planned them (its test phase
//! finds an item's arm by that number), its phases 0–2 and its streams from 0; here they are
//! the vision experiment's item numbers, phases [`BASE`]`..BASE + 3` and streams from
//! [`STREAMS`]. Items not absorbed yet keep their inner number in a map; the map is what is in
//! flight, so it stays small.

use std::collections::BTreeMap;

use prehend_protocol::kinds::haptic::HapticParams;
use prehend_protocol::trial::TrialSpec;
use serde::{Deserialize, Serialize};

use super::super::haptic::Haptic;
use super::super::{Committed, Effects, Experiment, Plan, PlanCtx, Planned};

/// The vision phase of the inner experiment's phase 0.
pub const BASE: u32 = 4;
/// The vision stream of the inner experiment's stream 0.
const STREAMS: u32 = 2000;

pub const PHASES: [&str; 3] = ["haptic models", "haptic learning", "haptic test"];

/// What the wrapper counts, besides the inner experiment's own state.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Counters {
    /// Inner items planned (the next one's inner number).
    pub planned: u64,
    /// Vision item → inner item, for the items not absorbed yet (the inner outstanding).
    pub inner: BTreeMap<u64, u64>,
    pub done: bool,
}

pub struct HapticPart {
    pub haptic: Haptic,
    pub counters: Counters,
}

impl HapticPart {
    pub fn new(params: HapticParams, seed: u64) -> Result<Self, String> {
        Ok(Self {
            haptic: Haptic::from_params(params, seed)?,
            counters: Counters::default(),
        })
    }

    pub fn is_mine(phase: u32) -> bool {
        (BASE..BASE + 3).contains(&phase)
    }

    pub fn phase(&self) -> u32 {
        BASE + self.haptic.phase()
    }

    pub fn restore(&mut self, item: u64, planned: &Planned) {
        let inner = self.counters.planned;
        self.counters.planned += 1;
        self.counters.inner.insert(item, inner);
        self.haptic.restore(
            inner,
            &Planned {
                phase: planned.phase - BASE,
                spec: planned.spec.clone(),
            },
        );
    }

    /// Plans the inner experiment's next items; `first_item` is the vision number the first
    /// of them gets.
    pub fn plan(&mut self, first_item: u64, out: &mut Effects) -> Result<Vec<Planned>, String> {
        if self.counters.done {
            return Ok(Vec::new());
        }
        let c = &self.counters;
        let ctx = PlanCtx::unbounded(c.planned, c.inner.len() as u64);
        let items = match self.haptic.plan(ctx, out)? {
            Plan::Items(items) => items,
            Plan::Wait => Vec::new(),
            Plan::Done => {
                self.counters.done = true;
                Vec::new()
            }
        };
        for (k, _) in items.iter().enumerate() {
            let inner = self.counters.planned + k as u64;
            self.counters.inner.insert(first_item + k as u64, inner);
        }
        self.counters.planned += items.len() as u64;
        Ok(items
            .into_iter()
            .map(|p| Planned {
                phase: p.phase + BASE,
                spec: p.spec,
            })
            .collect())
    }

    pub fn stream(&self, phase: u32, spec: &TrialSpec) -> u32 {
        STREAMS + self.haptic.stream(phase - BASE, spec)
    }

    pub fn absorb(&mut self, c: &Committed, out: &mut Effects) {
        let Some(inner) = self.counters.inner.remove(&c.item) else {
            return;
        };
        self.haptic.absorb(
            &Committed {
                item: inner,
                phase: c.phase - BASE,
                spec: c.spec,
                result: c.result,
            },
            out,
        );
    }

    pub fn checkpoint(&self) -> Option<Vec<u8>> {
        let inner = self.haptic.checkpoint()?;
        Some(prehend_protocol::codec::to_postcard(&(
            &self.counters,
            inner,
        )))
    }

    pub fn resume(&mut self, bytes: &[u8]) -> Result<(), String> {
        let inner: Vec<u8>;
        (self.counters, inner) =
            prehend_protocol::codec::from_postcard(bytes).map_err(|e| e.to_string())?;
        self.haptic.resume(&inner)
    }
}
