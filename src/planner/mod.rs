//! The learned planner: episodes (agents planned step by step with the
//! inference techniques and conflict resolution), a batched inference engine
//! that many episodes share, the evaluation driver and lifelong sessions.
//!
//! The step lives in [`step`]: [`Episode`] is the one step every entry
//! drives: `himap plan`, eval's batched driver, the aggregation rollouts and
//! the service's plans on an instance's fixed goals ([`step::aim::Fixed`]);
//! lifelong sessions, in the CLI and the service, on goals they change
//! between steps ([`step::aim::Open`], [`Episode::steer`]). Drivers differ
//! only in how logits reach it: in this thread ([`Episode::step_with`]),
//! batched across episodes ([`eval::drive`]), or awaited on the engine (the
//! service); all of them step through [`pending::StepBuffer`]. `options` and
//! `method` are the configuration: every mode and how it plans.
//!
//! The planner never touches tch: it sees the policy only as logits for a batch
//! of observations ([`crate::policy::BatchPolicy`], run by the [`engine`]).
//!
//! ## Episode API (what a caller drives)
//!
//! ```text
//! let mut ep = Episode::new(instance, options, view, seed)?;
//! while !ep.is_done() {
//!     batch.clear(view);
//!     ep.observe(&mut batch);                 // rows for ep.acting_agents()
//!     let logits = engine.infer_blocking(batch)?;  // or `.infer(batch).await`
//!     let outcome = ep.apply(&logits.logits)?;     // techniques, sampling, conflicts, step check
//!     // stream `outcome` (positions, who is on goal, done); cancel by dropping `ep`.
//! }
//! let solution = ep.solution();
//! ```
//!
//! Each step: encode → infer → temperature τ → mask moves into obstacles / off
//! the map → re-visit ban → sample (seeded ChaCha8, or greedy) → resolve
//! conflicts until none remain → the validator's `StepChecker` (every build) →
//! emit. Same instance, options, seed and logits → same plan.
//!
//! Reproducibility end to end: one episode alone (`himap plan`, or the engine
//! with one episode in flight, or cross-episode batching off) gives the same
//! batches and so bit-identical logits and plans. With cross-episode batching
//! an episode's rows may share a forward pass with different neighbours from
//! run to run; oneDNN may then round differently in the last bits, which can
//! flip a sample that falls exactly on a probability boundary.
pub mod engine;
pub mod eval;
pub mod lifelong;
pub mod method;
pub mod options;
pub mod pending;
pub mod step;

pub use engine::{Engine, EngineConfig, EngineError, EnginePolicy, EngineStats, Inferred};
pub use method::{Method, WholeSearch};
pub use options::{
    default_step_limit, step_limit, Mode, PlanSettings, PlannerOptions, PolicyOrder, PolicyReach, ShieldOptions,
    StepRule, DEFAULT_MODE,
};
pub use pending::StepBuffers;
pub use step::episode::{Episode, EpisodeError, RunError, SearchControl, StepOutcome};
pub use step::shield::ShieldStats;
