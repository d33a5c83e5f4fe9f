//! What the service needs from a planner, as a small trait: start a plan on a
//! validated request, then pull one time step at a time. The service's runner
//! (`plan/run.rs`) checks every step with the core validator before anything is
//! sent, so a source cannot put an invalid transition on the wire.
//!
//! The production implementation is `plan/engine_source.rs` (the planner's batched
//! inference engine). Tests may plug in their own source through
//! [`crate::service::startup::Application::build_with_source`].

use crate::core::grid::Cell;
use crate::service::plan::plan_request::PlanRequest;
use std::future::Future;
use std::pin::Pin;
use thiserror::Error;

pub use crate::service::models::{ModelInfo, ModelSet};

pub type BoxFuture<'a, T> = Pin<Box<dyn Future<Output = T> + Send + 'a>>;

#[derive(Debug, Error)]
pub enum SourceError {
    #[error("the planner is not available: {0}")]
    Unavailable(String),
    #[error("the planner failed: {0}")]
    Failed(String),
    /// A search ended without a plan (time or memory budget, or unsolvable).
    #[error("no plan was found: {0}")]
    NoPlan(String),
}

/// One search a plan ran (or skipped), for the service's metrics.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchReport {
    /// `whole` (a lacam/eecbs plan) or `fallback` (a stepped plan's stall fallback).
    pub kind: &'static str,
    /// `found`, or why not: `timeout`, `stopped`, `memory`, `unsolvable`, `failed`;
    /// `postponed` for a fallback skipped because the search pool was full.
    pub result: &'static str,
    pub seconds: f64,
}

impl SearchReport {
    /// A search of `kind` that ended with `result` after `took`.
    pub fn of<T>(
        kind: &'static str,
        result: &Result<T, crate::solvers::SolveError>,
        took: std::time::Duration,
    ) -> SearchReport {
        use crate::solvers::SolveError;
        let result = match result {
            Ok(_) => "found",
            Err(SolveError::Timeout { .. }) => "timeout",
            Err(SolveError::Stopped { .. }) => "stopped",
            Err(SolveError::OutOfMemory { .. }) => "memory",
            Err(SolveError::Unsolvable { .. }) => "unsolvable",
            Err(_) => "failed",
        };
        SearchReport { kind, result, seconds: took.as_secs_f64() }
    }

    /// A fallback skipped because the search pool was full.
    pub fn postponed() -> SearchReport {
        SearchReport { kind: "fallback", result: "postponed", seconds: 0.0 }
    }
}

/// Forward-pass sizes so far (agent observations per pass), for the
/// `himap_inference_batch_size` histogram.
#[derive(Clone, Debug, Default)]
pub struct BatchStats {
    /// Upper bounds of the buckets, ascending (+Inf implied after the last).
    pub bounds: Vec<f64>,
    /// Passes per bucket (not cumulative), one more entry than `bounds` (+Inf).
    pub counts: Vec<u64>,
    /// Observations over all passes.
    pub sum: f64,
    /// Passes.
    pub count: u64,
}

/// A planner the service can run plans on.
pub trait PlanSource: Send + Sync + 'static {
    /// The models it plans with, the default first. The service picks one per
    /// plan ([`ModelSet::select`]) before it calls [`PlanSource::start`].
    fn models(&self) -> &ModelSet;

    /// True while the source can take plans (models loaded, workers alive).
    fn ready(&self) -> bool;

    /// Starts one plan on `model` (one of [`PlanSource::models`]); the run
    /// yields the configurations after step 1, 2, ...
    fn start(&self, request: &PlanRequest, model: &ModelInfo) -> Result<Box<dyn PlanRun>, SourceError>;

    /// Forward-pass sizes of one model's inference, for a source that batches it.
    fn batch_stats(&self, _model_id: &str) -> Option<BatchStats> {
        None
    }

    /// Searches running on the blocking pool now (a gauge).
    fn searches_running(&self) -> i64 {
        0
    }

    /// The policy of `model` for a fleet session's thread, which calls it
    /// synchronously each step. A source without one cannot run `shielded`
    /// sessions.
    fn session_policy(&self, model: &ModelInfo) -> Result<SessionPolicy, SourceError> {
        Err(SourceError::Unavailable(format!("this planner runs no policy for sessions (model `{}`)", model.model_id)))
    }
}

/// A policy a session thread owns.
pub type SessionPolicy = Box<dyn crate::policy::BatchPolicy + Send>;

/// How a plan ended by itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Finished {
    /// Every agent on its goal.
    Solved,
    /// The step limit came first.
    StepLimit,
}

impl Finished {
    /// The rule of a plan after `t` steps with agents at `positions`: over
    /// once every agent is home, or at `step_limit` steps.
    pub fn of(positions: &[Cell], goals: &[Cell], t: usize, step_limit: usize) -> Option<Finished> {
        if positions == goals {
            Some(Finished::Solved)
        } else if t >= step_limit {
            Some(Finished::StepLimit)
        } else {
            None
        }
    }
}

/// One running plan. Dropping it abandons the plan.
pub trait PlanRun: Send {
    /// Computes the next time step and returns every agent's cell after it.
    fn step(&mut self) -> BoxFuture<'_, Result<Vec<Cell>, SourceError>>;

    /// Whether the plan is over, and how (asked before every step, the
    /// first included): the run decides, so the service never judges a
    /// plan by a rule of its own.
    fn finished(&self) -> Option<Finished>;

    /// The searches run since the last call (for metrics).
    fn take_search_reports(&mut self) -> Vec<SearchReport> {
        Vec::new()
    }
}
