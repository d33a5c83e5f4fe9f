//! The fleet-planning service: HTTP + SSE over the planner.
//!
//! The root holds the server's own infrastructure: `config` (layered
//! settings), `startup` (listeners, shared `state`), `auth`, `layers` (the
//! tower stack), `telemetry`, `metrics` (every Prometheus series), `shutdown`
//! (the two-phase drain), `error` (the one `{code, message, field}` body),
//! `body` (decoding request bodies against their schema), `models` (the
//! models the server holds) and `source` (what the service needs of a
//! planner). `routes/*` (one file per endpoint) and `grpc` (the same API
//! from the one proto file) are thin shells over the two jobs:
//! - `plan`: one-shot plans, from the request through the run and the store
//!   to the stream;
//! - `session`: fleet sessions, a thread each, their event log and stream;
//!   `session::api` is what both transports call.
pub mod auth;
pub mod body;
pub mod config;
pub mod error;
pub mod grpc;
pub mod layers;
pub mod metrics;
pub mod models;
pub mod plan;
pub mod routes;
pub mod session;
pub mod shutdown;
pub mod source;
pub mod startup;
pub mod state;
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
