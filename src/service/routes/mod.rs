//! The HTTP surface: one file per resource, each parsing, calling and answering.
//!
//! | route | file |
//! |---|---|
//! | `POST /plan` | `plan.rs` |
//! | `GET /plans/{id}` | `plans.rs` |
//! | `GET /plans` | `plan_list.rs` |
//! | `GET /plans/{id}/instance` | `instance.rs` |
//! | `POST /sessions`, `GET`/`DELETE /sessions/{id}`, `GET /sessions/{id}/{events,map}`, `POST /sessions/{id}/{goals,tasks,positions,pause,resume}` | `sessions.rs` |
//! | `GET /`, `GET /plans/{id}/view`, `GET /sessions/{id}/view`, `GET /viewer/{file}` | `view.rs` (the viewer page, no token: it holds no plan data) |
//! | `GET /v1/model`, `GET /v1/models` | `model.rs` |
//! | `GET /healthz`, `GET /readyz` | `health.rs` |
//! | `GET /metrics` | `metrics.rs` |
//!
//! Middleware, outermost first (`finish`): request id and span, request
//! metrics, compression, the error contract (every non-2xx is a `{code,
//! message, field}` body), the panic catcher; then, per route group, bearer
//! authentication on the API routes only (every route that answers with plan
//! data; the viewer's page and assets are the same for everyone), the body
//! limit, and the request timeout where one applies.

mod health;
mod instance;
mod metrics;
mod model;
mod plan;
mod plan_list;
mod plans;
mod sessions;
mod view;

use crate::service::error::ApiError;
use crate::service::layers::{self, RequireBearer};
use crate::service::metrics::Transport;
use crate::service::state::AppState;
use axum::body::Body;
use axum::extract::rejection::PathRejection;
use axum::extract::{MatchedPath, Path, Request, State};
use axum::http::{header, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::Router;
use std::sync::Arc;
use std::time::Instant;
use tower::ServiceBuilder;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::compression::CompressionLayer;
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::TraceLayer;
use uuid::Uuid;

/// The API routes, plus the ops routes when they have no listener of their own.
pub fn api_router(state: Arc<AppState>, with_ops: bool) -> Router {
    let server = &state.settings.server;
    let timeout = || TimeoutLayer::with_status_code(StatusCode::GATEWAY_TIMEOUT, state.settings.request_timeout());
    // Plans: the plan body limit; no timeout (a JSON-mode plan answers when
    // it ends, within `limits.plan_deadline_seconds`).
    let plans = Router::new()
        .route("/plan", post(plan::post_plan))
        .route_layer(RequestBodyLimitLayer::new(server.body_limit_bytes));
    // Session commands carry up to a fleet's worth of tasks: their own limit.
    // Creation (distance tables for a large map) and the event stream are
    // not cut by the request timeout.
    // A session another replica holds is passed to it (a store replicas
    // share; `session::forward`), inside the body limit and the timeout.
    let session_limit = RequestBodyLimitLayer::new(state.settings.sessions.body_limit_bytes);
    let to_holder = || axum::middleware::from_fn_with_state(state.clone(), crate::service::session::forward::to_holder);
    let session_streams = Router::new()
        .route("/sessions", post(sessions::create))
        .route("/sessions/{id}/events", get(sessions::events))
        .route_layer(to_holder())
        .route_layer(session_limit);
    let session_commands = Router::new()
        .route("/sessions/{id}", get(sessions::read).delete(sessions::end))
        .route("/sessions/{id}/map", get(sessions::map))
        .route("/sessions/{id}/run", get(sessions::run))
        .route("/sessions/{id}/goals", post(sessions::goals))
        .route("/sessions/{id}/tasks", post(sessions::tasks))
        .route("/sessions/{id}/positions", post(sessions::positions))
        .route("/sessions/{id}/pause", post(sessions::pause))
        .route("/sessions/{id}/resume", post(sessions::resume))
        .route_layer(to_holder())
        .route_layer(session_limit)
        .route_layer(timeout());
    let documents = Router::new()
        .route("/plans", get(plan_list::list_plans))
        .route("/plans/{id}", get(plans::get_plan))
        .route("/plans/{id}/instance", get(instance::get_instance))
        .route("/v1/model", get(model::get_model))
        .route("/v1/models", get(model::list_models))
        .route_layer(timeout());
    let api = plans
        .merge(session_streams)
        .merge(session_commands)
        .merge(documents)
        .route_layer(http_bearer(&state))
        .merge(view_routes().route_layer(timeout()));
    let router = if with_ops { api.merge(ops_routes()) } else { api.merge(health_routes()) };
    finish(router, state)
}

/// The ops listener: metrics and health.
pub fn ops_router(state: Arc<AppState>) -> Router {
    finish(ops_routes(), state)
}

/// The viewer: one page for both its views, and its compiled-in assets.
fn view_routes() -> Router<Arc<AppState>> {
    Router::new()
        .route("/", get(view::start_page))
        .route("/plans/{id}/view", get(view::view_page))
        .route("/sessions/{id}/view", get(view::session_page))
        .route("/viewer/{file}", get(view::asset))
}

fn health_routes() -> Router<Arc<AppState>> {
    Router::new().route("/healthz", get(health::healthz)).route("/readyz", get(health::readyz))
}

fn ops_routes() -> Router<Arc<AppState>> {
    health_routes().route("/metrics", get(metrics::get_metrics))
}

/// The bearer check on the API routes, answering the contract's 401.
fn http_bearer(state: &Arc<AppState>) -> RequireBearer<Body> {
    let counted = state.clone();
    RequireBearer::new(
        state.settings.server.auth_token.expose(),
        Arc::new(move || {
            counted.metrics.reject("unauthorized", Transport::Http);
            ApiError::unauthorized().into_response()
        }),
    )
}

/// The stack every route runs in, outermost first: the client's request id
/// kept only when it is a uuid, then set (tower-http) and the `request` span
/// (TraceLayer); the id copied onto the answer; request metrics; gzip for
/// answers the client accepts it for (tower-http's default predicate: not
/// SSE, not tiny bodies); the error contract; and innermost the panic
/// catcher, so a handler's panic is a 500 `internal` that the layers above
/// count, stamp and log like any answer.
fn finish(router: Router<Arc<AppState>>, state: Arc<AppState>) -> Router {
    let stack = ServiceBuilder::new()
        .map_request(layers::keep_only_uuid_ids::<Body>)
        .layer(layers::set_request_id())
        .layer(layers::traced::<_, Body>(TraceLayer::new_for_http()))
        .layer(layers::propagate_request_id())
        .layer(middleware::from_fn_with_state(state.clone(), track))
        .layer(CompressionLayer::new())
        .layer(middleware::from_fn_with_state(state.clone(), error_contract))
        .layer(CatchPanicLayer::custom(panicked));
    router.fallback(|| async { ApiError::not_found("no such route") }).layer(stack).with_state(state)
}

/// A handler's panic, answered in the contract (the connection stays up).
fn panicked(panic: Box<dyn std::any::Any + Send + 'static>) -> Response {
    tracing::error!(panic = %layers::panic_message(panic.as_ref()), "a handler panicked");
    ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", "the server failed on this request").into_response()
}

/// Largest framework error body kept as the message (axum's rejections are one line).
const FRAMEWORK_BODY_LIMIT: usize = 4 * 1024;

/// Gives every non-2xx answer the contract body. Handlers answer through
/// [`ApiError`] already; what reaches here without a JSON body is axum's own
/// answer (405 for a known route and another method, an extractor's
/// rejection), so one layer covers every route instead of a fallback per
/// case. Status and headers stay; axum adds `Allow` to a 405 after this layer.
/// A 503 without `Retry-After` (a planner that would not start) gets one.
async fn error_contract(State(state): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    let method = req.method().clone();
    let path = req.uri().path().to_owned();
    let mut response = next.run(req).await;
    let status = response.status();
    // Every 503 says when to come back, whichever handler answered it.
    if status == StatusCode::SERVICE_UNAVAILABLE && !response.headers().contains_key(header::RETRY_AFTER) {
        let secs = state.settings.limits.retry_after_seconds;
        response.headers_mut().insert(header::RETRY_AFTER, secs.into());
    }
    if !(status.is_client_error() || status.is_server_error()) || is_json(response.headers()) {
        return response;
    }
    let (mut parts, body) = response.into_parts();
    let message = if status == StatusCode::PAYLOAD_TOO_LARGE {
        // The body-limit layer's answer (it refuses by Content-Length before
        // any handler runs): counted as a handler's refusal would be.
        state.metrics.reject("too_large", Transport::Http);
        "the request body is over this server's limit for the route (`server.body_limit_bytes` for plans, \
         `sessions.body_limit_bytes` for sessions)"
            .to_owned()
    } else if status == StatusCode::METHOD_NOT_ALLOWED {
        format!("`{method}` is not allowed on `{path}`; the `Allow` header lists the methods it takes")
    } else {
        framework_message(body, status).await
    };
    let mut answer = ApiError::from_status(status, message).into_response();
    parts.headers.remove(header::CONTENT_TYPE);
    parts.headers.remove(header::CONTENT_LENGTH);
    answer.headers_mut().extend(parts.headers);
    answer
}

/// The framework's text, if it gave one, else the status's reason phrase.
async fn framework_message(body: axum::body::Body, status: StatusCode) -> String {
    let text = axum::body::to_bytes(body, FRAMEWORK_BODY_LIMIT)
        .await
        .ok()
        .and_then(|b| String::from_utf8(b.to_vec()).ok())
        .map(|t| t.trim().to_owned())
        .filter(|t| !t.is_empty());
    text.unwrap_or_else(|| status.canonical_reason().unwrap_or("the request failed").to_owned())
}

fn is_json(headers: &axum::http::HeaderMap) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.trim_start().to_ascii_lowercase().starts_with("application/json"))
}

/// Observes `himap_http_request_duration_seconds` by route and status.
async fn track(State(state): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    let route = req.extensions().get::<MatchedPath>().map(|p| p.as_str().to_owned()).unwrap_or_else(|| "other".into());
    let started = Instant::now();
    let response = next.run(req).await;
    state
        .metrics
        .http_requests
        .with_label_values(&[route.as_str(), response.status().as_str()])
        .observe(started.elapsed().as_secs_f64());
    response
}

/// A plan id from the path: a 404 naming `id` when it is not a uuid (a
/// segment that is not UTF-8 once decoded cannot be one either).
fn plan_id(id: Result<Path<String>, PathRejection>) -> Result<Uuid, ApiError> {
    path_id(id, "plan")
}

/// A `what` id (plan, session) from the path, as [`plan_id`].
fn path_id(id: Result<Path<String>, PathRejection>, what: &str) -> Result<Uuid, ApiError> {
    let Ok(Path(id)) = id else {
        return Err(ApiError::not_found(format!("the {what} id is not a uuid")).with_field("id"));
    };
    Uuid::parse_str(&id).map_err(|_| ApiError::not_found(format!("`{id}` is not a {what} id")).with_field("id"))
}

/// The one `Last-Event-ID` value as text, if the request has one (400 for
/// two, or one that is not text); each stream parses its own ids.
fn last_event_id(headers: &axum::http::HeaderMap) -> Result<Option<&str>, ApiError> {
    let mut values = headers.get_all("last-event-id").iter();
    let (first, second) = (values.next(), values.next());
    let Some(value) = first else {
        return Ok(None);
    };
    if second.is_some() {
        return Err(ApiError::invalid_last_event_id("more than one value"));
    }
    value.to_str().map(Some).map_err(|_| ApiError::invalid_last_event_id("a value that is not text"))
}

/// True when the client asked for an event stream.
fn wants_sse(headers: &axum::http::HeaderMap) -> bool {
    headers
        .get_all(header::ACCEPT)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .any(|v| v.split(',').any(|part| part.trim().starts_with("text/event-stream")))
}
