//! Experiment kinds, one folder each, behind one registry ([`REGISTRY`]). Each kind plans work
//! items phase by phase and absorbs committed outcomes **in item order** (within each of its
//! absorption streams, [`Experiment::stream`]): the coordinator holds an outcome that commits
//! early until every earlier item of its stream has been absorbed. With planning
//! that depends only on what was absorbed, the same spec and seed give the same results bit for
//! bit, whatever the number of workers and their speed, and a restart rebuilds an experiment
//! exactly by replaying its trial log.
//!
//! Adding a kind: its parameter type in `protocol/src/kinds/<k>/`, and a folder here with an
//! [`Experiment`] and a [`Kind`] impl on that parameter type. [`create`] is generated from the
//! protocol's list, so the only line outside the folder is its `pub mod` (docs/architecture.md,
//! "Adding a kind").

pub mod adaptation;
pub mod bounce;
pub mod canonical;
pub mod fit_demo;
pub mod grasp_demo;
pub mod haptic;
mod nested;
pub mod reactive;
pub mod trials;
pub mod vision;

use std::collections::BTreeMap;

use prehend_protocol::ErrorReply;
use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::kinds::KindParams;
use prehend_protocol::public::CurvePoint;
use prehend_protocol::report::{Block, Document, Table};
use prehend_protocol::trial::{OutcomeVariant, TrialOutcome, TrialSpec, TrialType};

/// What an experiment wants next.
pub enum Plan {
    /// New items to queue.
    Items(Vec<Planned>),
    /// Nothing new until more outstanding items are absorbed.
    Wait,
    /// Every phase is complete.
    Done,
}

#[derive(Debug, Clone)]
pub struct Planned {
    pub phase: u32,
    pub spec: TrialSpec,
}

/// Where planning stands when [`Experiment::plan`] is called.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlanCtx {
    /// The number the first new item gets.
    pub next_item: u64,
    /// Items planned but not absorbed yet.
    pub outstanding: u64,
    /// How many new items fit in the coordinator's planning window now. `u64::MAX` unless the
    /// kind is [`Experiment::windowed`].
    pub budget: u64,
}

impl PlanCtx {
    /// No planning window: what kinds that plan whole phases see.
    pub fn unbounded(next_item: u64, outstanding: u64) -> Self {
        Self {
            next_item,
            outstanding,
            budget: u64::MAX,
        }
    }
}

/// A committed outcome, handed to [`Experiment::absorb`] in item order.
pub struct Committed<'a> {
    pub item: u64,
    pub phase: u32,
    pub spec: &'a TrialSpec,
    pub result: &'a Result<TrialOutcome, String>,
}

impl<'a> Committed<'a> {
    /// This item as trial type `T`: its spec, and its outcome or the reason it failed. `None`
    /// when the item is of another type. How a kind reads its own outcomes without naming the
    /// shared enums' variants; the coordinator has checked the outcome against its spec
    /// ([`TrialType::check`]) before logging it.
    pub fn view<T: TrialType>(&self) -> Option<(&'a T, Result<&'a T::Outcome, &'a str>)> {
        view(self.spec, self.result)
    }
}

/// A spec and its result as trial type `T` ([`Committed::view`] for code that holds the two
/// apart).
pub fn view<'a, T: TrialType>(
    spec: &'a TrialSpec,
    result: &'a Result<TrialOutcome, String>,
) -> Option<(&'a T, Result<&'a T::Outcome, &'a str>)> {
    let spec = spec.view::<T>()?;
    Some((spec, outcome_view::<T::Outcome>(result)))
}

/// A result's outcome as type `O`, or why there is none.
pub fn outcome_view<O: OutcomeVariant>(result: &Result<TrialOutcome, String>) -> Result<&O, &str> {
    match result {
        Ok(o) => o.view::<O>().ok_or("an outcome of another trial type"),
        Err(e) => Err(e.as_str()),
    }
}

/// A versioned model snapshot for the store's `models` tree. A version, once written, never
/// changes: work items refer to it by (name, version) and workers cache it.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    pub name: String,
    pub version: u64,
    pub bytes: Vec<u8>,
}

/// What planning and absorbing produce besides items: curve points for live progress and
/// snapshots to store.
#[derive(Debug, Default)]
pub struct Effects {
    pub points: Vec<CurvePoint>,
    pub snapshots: Vec<Snapshot>,
}

/// A policy's answer, computed after the state lock is released.
pub type PolicyTask = Box<dyn FnOnce() -> Result<Vec<u8>, ErrorReply> + Send>;

/// What an experiment serves on `prehend/models/<id>/<name>` or `prehend/policies/<id>/<name>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endpoint {
    Model,
    Policy,
}

/// One served name. Listing and serving both read [`Experiment::served`], so a list never
/// misses a name the experiment answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Served {
    pub name: &'static str,
    pub endpoint: Endpoint,
}

pub trait Experiment: Send {
    /// Receives the coordinator's secret once, right after creation, for seeds no worker may
    /// derive from the public spec (canonical's demonstrations). Most kinds need none.
    fn keyed(&mut self, _secret: u64) {}
    /// Names of the phases, in order.
    fn phases(&self) -> Vec<String>;
    /// Index of the phase now running.
    fn phase(&self) -> u32;
    /// Trials the whole experiment will run (for progress bars); at most the spec's total.
    fn total(&self) -> u64;
    /// Called at recovery for every item already planned, in item order, before the replay.
    fn restore(&mut self, item: u64, planned: &Planned);
    /// Called whenever the experiment has no queued items (and, for a windowed kind, whenever
    /// its queue runs low). What it plans must depend only on what it has absorbed, not on
    /// when it is asked.
    fn plan(&mut self, ctx: PlanCtx, out: &mut Effects) -> Result<Plan, String>;
    /// A windowed kind plans at most `ctx.budget` items per call and is asked again as its
    /// queue drains, so that a submit of millions of trials stores only the first window and
    /// the coordinator holds only what is in flight. Kinds that plan phase by phase from
    /// bounded tables plan whole phases (the default).
    fn windowed(&self) -> bool {
        false
    }
    /// The kind's learned state (everything `restore` and `absorb` built) as bytes, for a
    /// checkpoint that lets a restart replay only the log's tail. `None`, the default, means
    /// a restart replays the whole log.
    fn checkpoint(&self) -> Option<Vec<u8>> {
        None
    }
    /// Takes back what [`Experiment::checkpoint`] wrote, on a freshly created experiment.
    fn resume(&mut self, _bytes: &[u8]) -> Result<(), String> {
        Err("this kind does not resume from checkpoints".into())
    }
    /// Absorbs one committed outcome, in item order within its stream.
    fn absorb(&mut self, c: &Committed, out: &mut Effects);
    /// The absorption stream of a planned item. Outcomes of one stream are absorbed in item
    /// order; different streams do not wait for each other, so a kind puts items whose
    /// absorption commutes (independent learning runs) in different streams. Default: one
    /// stream, every outcome in item order.
    fn stream(&self, _phase: u32, _spec: &TrialSpec) -> u32 {
        0
    }
    /// Headline numbers for status and progress.
    fn scores(&self) -> BTreeMap<String, f64>;
    /// Every model and policy this experiment serves.
    fn served(&self) -> Vec<Served> {
        Vec::new()
    }
    /// A declared model's current snapshot as JSON text, with its version.
    fn model(&self, _name: &str) -> Option<(u64, String)> {
        None
    }
    /// Answers a declared policy: JSON query in, JSON answer out.
    fn policy(&self, name: &str, _query: &[u8]) -> Result<Vec<u8>, ErrorReply> {
        Err(ErrorReply::not_found(format!(
            "this experiment serves no policy named '{name}'"
        )))
    }
    /// A policy answer to compute once the coordinator's state is unlocked. The default answers
    /// at once (under the lock); a kind whose policy does real work (planning) returns a task
    /// that owns what it needs.
    fn policy_task(&self, name: &str, query: Vec<u8>) -> Result<PolicyTask, ErrorReply> {
        let answer = self.policy(name, &query);
        Ok(Box::new(move || answer))
    }
    /// The experiment's report: tables and figures that `prehend report` renders. The default
    /// is the table of scores.
    fn document(&self) -> Document {
        scores_document(&self.scores())
    }
}

/// A policy's JSON query, decoded. An undecodable one is a `bad_request` that names the policy
/// and shows the form it takes, the same way for every kind.
pub fn policy_query<Q: serde::de::DeserializeOwned>(
    policy: &str,
    query: &[u8],
    form: &str,
) -> Result<Q, ErrorReply> {
    serde_json::from_slice(query)
        .map_err(|e| ErrorReply::bad_request(format!("{policy} query: {e}; expected JSON {form}")))
}

/// A policy's answer as JSON.
pub fn policy_answer<T: serde::Serialize>(answer: &T) -> Result<Vec<u8>, ErrorReply> {
    serde_json::to_vec(answer)
        .map_err(|e| ErrorReply::new("internal", format!("cannot encode the answer: {e}")))
}

/// A report with one table: the experiment's scores.
pub fn scores_document(scores: &BTreeMap<String, f64>) -> Document {
    let table = Table {
        caption: None,
        header: vec!["score".into(), "value".into()],
        rows: scores
            .iter()
            .map(|(k, v)| vec![k.clone(), format!("{v:.4}")])
            .collect(),
    };
    Document {
        title: "Scores".into(),
        summary: Some(table.clone()),
        blocks: vec![Block::Table(table)],
    }
}

/// How the coordinator runs a kind, implemented by the kind's folder on its parameter type.
/// [`create`] is generated from the protocol's list of kinds, so a kind without this impl is
/// a compile error that names its parameter type.
pub trait Kind {
    fn create(&self, spec: &ExperimentSpec) -> Result<Box<dyn Experiment>, String>;
}

macro_rules! create_over {
    ($( $variant:ident, )*) => {
        /// A fresh experiment for the spec, of the spec's kind, keyed with the coordinator's
        /// secret (`Store::secret`).
        pub fn create(spec: &ExperimentSpec, secret: u64) -> Result<Box<dyn Experiment>, String> {
            let mut exp = match &spec.params {
                $( KindParams::$variant(p) => Kind::create(p, spec)?, )*
            };
            exp.keyed(secret);
            Ok(exp)
        }
    };
}

prehend_protocol::for_each_kind!(create_over);

/// Planning for single-phase kinds: up to `ctx.budget` items at a time until every item is
/// planned, then wait for them, then done. Item `i`'s spec depends only on `i`, never on how
/// planning was chunked.
pub fn plan_single_phase(
    planned: &mut u64,
    total: u64,
    ctx: PlanCtx,
    spec_for: impl Fn(u64) -> TrialSpec,
) -> Plan {
    if *planned < total {
        let n = (total - *planned).min(ctx.budget);
        if n == 0 {
            return Plan::Wait;
        }
        let items = (ctx.next_item..ctx.next_item + n)
            .map(|i| Planned {
                phase: 0,
                spec: spec_for(i),
            })
            .collect();
        *planned += n;
        return Plan::Items(items);
    }
    if ctx.outstanding > 0 {
        Plan::Wait
    } else {
        Plan::Done
    }
}

/// Per-item seeds: SplitMix64 of (seed, index), the one seed mixer (`prehend_learn::seed`).
pub use prehend_learn::seed::mix;

#[cfg(test)]
mod tests {
    use super::*;

    /// Every built-in experiment can be created, and plans at most its spec's total.
    #[test]
    fn every_builtin_is_created() {
        for name in prehend_protocol::experiment::builtin_names() {
            let spec = prehend_protocol::experiment::builtin(name).unwrap();
            let exp = create(&spec, 0).unwrap();
            assert!(exp.total() <= spec.total(), "{name}");
        }
    }
}
