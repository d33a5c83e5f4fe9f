//! The fleet-planning service: HTTP + SSE over the planner.
//!
//! Data flows through these files in this order:
//! `config` (layered settings) → `startup` (listeners, shared state; the
//! models a source holds are a `models::ModelSet`) →
//! `routes/*` (one file per endpoint; `telemetry` gives each request an id and
//! a span) → `request` (validated newtypes; errors through `error`, the one
//! `{code, message, field}` body) → `routes/plan` picks the plan's model
//! (`models::ModelSet::select`) and takes a live-plan permit
//! (the `Semaphore` in `startup`) → `run` drives the plan through a
//! `source::PlanSource`, checking every step with the core validator, into
//! `store` (events by plan id, followers, retention) → `sse` writes events to
//! clients. `metrics` holds every Prometheus series; `shutdown` the two-phase
//! drain. Fleet sessions (`routes/sessions`) parse through `request::session`
//! and run in `session` (a thread per session, its event log, its stream;
//! `session::api` is what both transports call). `grpc` serves the same API
//! over gRPC from the one proto file, converting and calling what the
//! routes call.
pub mod auth;
pub mod config;
pub mod engine;
pub mod error;
pub mod events;
pub mod grpc;
pub mod layers;
pub mod metrics;
pub mod models;
pub mod plan_view;
pub mod request;
pub mod routes;
pub mod run;
pub mod session;
pub mod shutdown;
pub mod source;
pub mod sse;
pub mod startup;
pub mod state;
pub mod store;
pub mod telemetry;
pub mod viewer;

pub use config::Settings;

/// Locks `m`, taking the data of a poisoned lock as it is: every lock in the
/// service guards data that a panicking holder leaves consistent (whole
/// values replaced, counters), and a panic is contained where it happened
/// (`run::spawn`, the session thread), so one failure must not turn every
/// later request into a second one.
pub(crate) fn lock<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
pub use startup::{Application, StartupError};
pub use state::AppState;
