//! One integration-test binary: every test starts a real server on an
//! ephemeral loopback port (`helpers::spawn_app`) and talks HTTP/SSE (and,
//! in `grpc`, gRPC) to it.
#[path = "../common/mod.rs"]
#[allow(dead_code)]
mod common;

mod abuse;
mod bad_input;
mod defaults;
mod durable;
mod engine;
mod fuzz;
mod grpc;
mod helpers;
mod layers;
mod limits;
mod models;
mod ops;
mod plan;
mod proto;
mod replicas;
mod search;
mod session_inputs;
mod session_memory;
mod sessions;
mod shutdown;
mod store_faults;
mod view;
