//! One experiment run inside another: vision's part (a) runs the haptic experiment
//! (`[vision.grasp.haptic]`) this way, so that the inner experiment's models are the outer's
//! models and its trials the outer's log (a replay rebuilds both). It uses the inner experiment
//! only through [`Experiment`], so any kind can be nested.
//!
//! The inner experiment numbers its items from 0 in the order it planned them (haptic's test
//! phase finds an item's arm by that number), its phases from 0 and its streams from 0; here
//! they are the outer experiment's item numbers, phases `BASE..BASE + PHASES` and streams from
//! `STREAMS`. Items not absorbed yet keep their inner number in a map; the map is what is in
//! flight, so it stays small.

use std::collections::BTreeMap;

use prehend_protocol::trial::TrialSpec;
use serde::{Deserialize, Serialize};

use super::{Committed, Effects, Experiment, Plan, PlanCtx, Planned};

/// What the wrapper counts, besides the inner experiment's own state.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Counters {
    /// Inner items planned (the next one's inner number).
    pub planned: u64,
    /// Outer item → inner item, for the items not absorbed yet (the inner outstanding).
    pub inner: BTreeMap<u64, u64>,
    pub done: bool,
}

/// Experiment `E` as phases `BASE..BASE + PHASES` and streams from `STREAMS` of another.
pub struct Nested<E, const BASE: u32, const PHASES: u32, const STREAMS: u32> {
    pub inner: E,
    pub counters: Counters,
}

impl<E: Experiment, const BASE: u32, const PHASES: u32, const STREAMS: u32>
    Nested<E, BASE, PHASES, STREAMS>
{
    pub fn new(inner: E) -> Self {
        Self {
            inner,
            counters: Counters::default(),
        }
    }

    /// Whether an outer phase is one of the inner experiment's.
    pub fn is_mine(phase: u32) -> bool {
        (BASE..BASE + PHASES).contains(&phase)
    }

    pub fn phase(&self) -> u32 {
        BASE + self.inner.phase()
    }

    pub fn restore(&mut self, item: u64, planned: &Planned) {
        let inner = self.counters.planned;
        self.counters.planned += 1;
        self.counters.inner.insert(item, inner);
        self.inner.restore(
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
        let items = match self.inner.plan(ctx, out)? {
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
        STREAMS + self.inner.stream(phase - BASE, spec)
    }

    pub fn absorb(&mut self, c: &Committed, out: &mut Effects) {
        let Some(inner) = self.counters.inner.remove(&c.item) else {
            return;
        };
        self.inner.absorb(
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
        let inner = self.inner.checkpoint()?;
        Some(prehend_protocol::codec::to_postcard(&(
            &self.counters,
            inner,
        )))
    }

    pub fn resume(&mut self, bytes: &[u8]) -> Result<(), String> {
        let inner: Vec<u8>;
        (self.counters, inner) =
            prehend_protocol::codec::from_postcard(bytes).map_err(|e| e.to_string())?;
        self.inner.resume(&inner)
    }
}
