//! The API over gRPC, beside HTTP, from the one proto file
//! (`proto/himap/v1/api.proto`, generated at build time): `himap.v1.Planner`
//! (`planner`: plans, models, and fleet sessions on one bidirectional stream
//! in `session_stream`), `grpc.health.v1.Health` (serving while `/readyz`
//! is ready) and server reflection (v1 and v1alpha, for grpcurl).
//!
//! The same rules as HTTP: the bearer token in `authorization` metadata on
//! the Planner (health and reflection take none, as `/readyz` takes none),
//! the same limits and drain; errors are statuses carrying the contract's
//! `code` and `field` (`status`); a client's deadline or cancellation ends
//! what it follows as an SSE disconnect does (`deadline`). Requests and
//! answers are converted through the HTTP API's JSON (`convert`).

mod convert;
mod deadline;
mod planner;
mod session_stream;
pub mod status;

use crate::service::auth;
use crate::service::metrics::Transport;
use crate::service::state::AppState;
use pb::planner_server::PlannerServer;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::TcpListener;
use tonic::{Request, Status};
use tonic_health::ServingStatus;

/// The generated messages, server and client.
pub mod pb {
    tonic::include_proto!("himap.v1");

    /// The proto file and its imports, encoded (for reflection and `convert`).
    pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/himap_v1_descriptor.bin"));
}

/// The Planner's name, as health checks ask for it.
pub const PLANNER: &str = "himap.v1.Planner";

/// How often health is brought in line with readiness, besides at once when
/// the drain begins.
const HEALTH_INTERVAL: Duration = Duration::from_secs(1);

/// Serves gRPC on `listener` until the listeners close (the drain's last phase).
pub async fn serve(listener: TcpListener, state: Arc<AppState>) -> Result<(), tonic::transport::Error> {
    let (reporter, health) = tonic_health::server::health_reporter();
    tokio::spawn(track_readiness(reporter, state.clone()));
    let descriptors = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection_v1 = descriptors().build_v1().map_err(|e| tracing::warn!(error = %e, "no reflection v1")).ok();
    let reflection_v1alpha =
        descriptors().build_v1alpha().map_err(|e| tracing::warn!(error = %e, "no reflection v1alpha")).ok();

    // The larger of the two body limits: each call checks its own.
    let limit = state.settings.server.body_limit_bytes.max(state.settings.sessions.body_limit_bytes);
    let planner = PlannerServer::new(planner::PlannerService { state: state.clone() })
        .max_decoding_message_size(limit)
        .max_encoding_message_size(usize::MAX);
    let token_state = state.clone();
    let planner = tonic::service::interceptor::InterceptedService::new(planner, move |request: Request<()>| {
        authenticate(&token_state, request)
    });
    let shutdown = state.shutdown.clone();
    tonic::transport::Server::builder()
        .add_service(health)
        .add_optional_service(reflection_v1)
        .add_optional_service(reflection_v1alpha)
        .add_service(planner)
        .serve_with_incoming_shutdown(tonic::transport::server::TcpIncoming::from(listener), async move {
            shutdown.closed().await
        })
        .await
}

/// `authorization: Bearer <token>` when `server.auth_token` is set.
fn authenticate(state: &AppState, request: Request<()>) -> Result<Request<()>, Status> {
    let given = request.metadata().get("authorization").and_then(|v| v.to_str().ok());
    if auth::bearer_accepted(state.settings.server.auth_token.expose(), given) {
        return Ok(request);
    }
    state.metrics.reject("unauthorized", Transport::Grpc);
    Err(status::to_status(&crate::service::error::ApiError::unauthorized()))
}

/// Health follows `/readyz`: serving while the model is loaded and the
/// drain has not begun, for the whole server ("") and for the Planner.
async fn track_readiness(reporter: tonic_health::server::HealthReporter, state: Arc<AppState>) {
    loop {
        let ready = state.source.ready() && !state.shutdown.is_begun();
        let status = if ready { ServingStatus::Serving } else { ServingStatus::NotServing };
        reporter.set_service_status("", status).await;
        reporter.set_service_status(PLANNER, status).await;
        tokio::select! {
            _ = state.shutdown.closed() => return,
            _ = state.shutdown.begun(), if ready => {}
            _ = tokio::time::sleep(HEALTH_INTERVAL) => {}
        }
    }
}
