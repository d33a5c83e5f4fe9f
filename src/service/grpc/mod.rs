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

mod call;
mod convert;
mod deadline;
mod forward;
mod planner;
mod session_stream;
pub mod status;

use crate::service::layers::{self, RequireBearer};
use crate::service::metrics::Transport;
use crate::service::state::AppState;
use pb::planner_server::PlannerServer;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::TcpListener;
use tonic::service::LayerExt;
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

/// How long connections get to close once the listeners have: HTTP/2's
/// graceful close waits for the client to answer a ping, and a client that
/// stopped answering must not hold the process's exit.
const CLOSE_GRACE: Duration = Duration::from_secs(2);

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
    // What a stock client accepts (4 MiB unless it raises its own limit): a
    // larger answer is refused here as RESOURCE_EXHAUSTED, naming the size,
    // rather than sent for the client to fail on.
    let planner = PlannerServer::new(planner::PlannerService { state: state.clone() })
        .max_decoding_message_size(limit)
        .max_encoding_message_size(state.settings.server.grpc_max_reply_bytes);
    // The Planner only: health and reflection take no token, as /readyz takes none.
    let planner = bearer(&state).named_layer(planner);
    let (shutdown, closing) = (state.shutdown.clone(), state.shutdown.clone());
    // The same request-id and span layers as HTTP (`layers`), around every service.
    let stack = tower::ServiceBuilder::new()
        .map_request(layers::keep_only_uuid_ids::<tonic::body::Body>)
        .layer(layers::set_request_id())
        .layer(layers::traced::<_, tonic::body::Body>(tower_http::trace::TraceLayer::new_for_grpc()))
        .layer(layers::propagate_request_id())
        // Innermost, as over HTTP: a call whose handler panics is answered
        // INTERNAL, with its request id, and the connection stays up.
        .layer(tower_http::catch_panic::CatchPanicLayer::custom(panicked));
    let serving = tonic::transport::Server::builder()
        .layer(stack)
        .add_service(health)
        .add_optional_service(reflection_v1)
        .add_optional_service(reflection_v1alpha)
        .add_service(planner)
        .serve_with_incoming_shutdown(tonic::transport::server::TcpIncoming::from(listener), async move {
            shutdown.closed().await
        });
    tokio::select! {
        result = serving => result,
        _ = async { closing.closed().await; tokio::time::sleep(CLOSE_GRACE).await } => {
            tracing::warn!("gRPC connections still open {CLOSE_GRACE:?} after the listeners closed: dropped");
            Ok(())
        }
    }
}

/// A handler's panic as an `INTERNAL` status.
fn panicked(panic: Box<dyn std::any::Any + Send + 'static>) -> axum::http::Response<tonic::body::Body> {
    tracing::error!(panic = %layers::panic_message(panic.as_ref()), "a gRPC handler panicked");
    tonic::Status::internal("the server failed on this call").into_http()
}

/// `authorization: Bearer <token>` when `server.auth_token` is set: the
/// HTTP API's layer, answering `UNAUTHENTICATED`.
fn bearer(state: &Arc<AppState>) -> RequireBearer<tonic::body::Body> {
    let counted = state.clone();
    RequireBearer::new(
        state.settings.server.auth_token.expose(),
        Arc::new(move || {
            counted.metrics.reject("unauthorized", Transport::Grpc);
            status::to_status(&crate::service::error::ApiError::unauthorized()).into_http()
        }),
    )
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
