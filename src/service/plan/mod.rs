//! One-shot plans (`POST /plan`), in the order a plan passes through:
//! `plan_request` parses and validates the body (nothing past it sees an
//! unchecked request); `run` admits the plan, drives it through a
//! [`crate::service::source::PlanSource`] (in production `engine_source`,
//! the planner's batched inference engine), checks every step with the core
//! validator and writes what happened (`plan_events`, the wire messages) to
//! the `store`, which keeps each plan's events, followers and retention;
//! `plan_sse` streams them to clients; `plan_view` is what the viewer page
//! needs beside them.

pub mod engine_source;
pub mod plan_events;
pub mod plan_footprint;
pub mod plan_request;
pub mod plan_sse;
pub mod plan_view;
pub mod run;
pub mod store;
