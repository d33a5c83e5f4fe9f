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
//! Middleware, outermost first: request id and span, request metrics, the
//! error contract (every non-2xx is a `{code, message, field}` body), then
//! bearer authentication on the API routes only (every route that answers
//! with plan data; the viewer's page and assets are the same for everyone).

mod health;
mod instance;
mod metrics;
mod model;
mod plan;
mod plan_list;
mod plans;
mod sessions;
mod view;

use crate::service::auth;
use crate::service::error::ApiError;
use crate::service::metrics::Transport;
use crate::service::state::AppState;
use crate::service::telemetry;
use axum::extract::rejection::PathRejection;
use axum::extract::{MatchedPath, Path, Request, State};
use axum::http::{header, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::Router;
use std::sync::Arc;
use std::time::Instant;
use uuid::Uuid;

/// The API routes, plus the ops routes when they have no listener of their own.
pub fn api_router(state: Arc<AppState>, with_ops: bool) -> Router {
    let api = Router::new()
        .route("/plan", post(plan::post_plan))
        .route("/plans", get(plan_list::list_plans))
        .route("/plans/{id}", get(plans::get_plan))
        .route("/plans/{id}/instance", get(instance::get_instance))
        .route("/sessions", post(sessions::create))
        .route("/sessions/{id}", get(sessions::read).delete(sessions::end))
        .route("/sessions/{id}/events", get(sessions::events))
        .route("/sessions/{id}/map", get(sessions::map))
        .route("/sessions/{id}/goals", post(sessions::goals))
        .route("/sessions/{id}/tasks", post(sessions::tasks))
        .route("/sessions/{id}/positions", post(sessions::positions))
        .route("/sessions/{id}/pause", post(sessions::pause))
        .route("/sessions/{id}/resume", post(sessions::resume))
        .route("/v1/model", get(model::get_model))
        .route("/v1/models", get(model::list_models))
        .route_layer(middleware::from_fn_with_state(state.clone(), authenticate))
        .merge(view_routes());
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

fn finish(router: Router<Arc<AppState>>, state: Arc<AppState>) -> Router {
    router
        .fallback(|| async { ApiError::not_found("no such route") })
        .layer(middleware::from_fn_with_state(state.clone(), error_contract))
        .layer(middleware::from_fn_with_state(state.clone(), track))
        .layer(middleware::from_fn(telemetry::request_id))
        .with_state(state)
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
    let message = if status == StatusCode::METHOD_NOT_ALLOWED {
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

/// `Authorization: Bearer <token>` when `server.auth_token` is set.
async fn authenticate(State(state): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    let given = req.headers().get(header::AUTHORIZATION).and_then(|v| v.to_str().ok());
    if auth::bearer_accepted(state.settings.server.auth_token.expose(), given) {
        return next.run(req).await;
    }
    state.metrics.reject("unauthorized", Transport::Http);
    ApiError::unauthorized().into_response()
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
