//! Fleet sessions over HTTP: create, read, follow (SSE), command, end. Each
//! handler parses (`session::session_request`), asks the session's thread or reads
//! its log, and answers; no planning happens here.
//!
//! | route | answer |
//! |---|---|
//! | `POST /sessions` | 201, the session's state (`Location: /sessions/{id}`) |
//! | `GET /sessions/{id}` | the state: status, step, counts, every robot |
//! | `GET /sessions/{id}/map` | its map: `{width, height, rows}` (for the viewer) |
//! | `GET /sessions/{id}/run` | its last `run_window_steps` steps in the LoRR 2024 result layout (PlanViz) |
//! | `GET /sessions/{id}/events` | SSE: `snapshot`, then `step`, `reported`, `task_assigned`, `task_done`, `goal_reached`, `overrun`, `paused`, `resumed`, `ended` |
//! | `POST /sessions/{id}/goals` | `{released_tasks}` |
//! | `POST /sessions/{id}/tasks` | `{task_ids}` |
//! | `POST /sessions/{id}/positions` | `{accepted, dropped_work}` |
//! | `POST /sessions/{id}/pause`, `/resume` | the state |
//! | `DELETE /sessions/{id}` | the final state |
//!
//! A command to an ended session is 409 `session_ended`; one to a session
//! whose queue is full, 503 `overloaded`. Goals, tasks and positions take an
//! `Idempotency-Key` header: a retry with the same key and body gets the
//! first answer and is not applied again (`session::once`). Pause and resume
//! must be declared `Content-Type: application/json` (any body).

use super::plan::read_body;
use crate::service::error::{ApiError, Refusal};
use crate::service::metrics::Transport;
use crate::service::session::api::{self, Control};
use crate::service::session::SessionHandle;
use crate::service::state::AppState;
use axum::body::Body;
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use std::sync::Arc;

type Answer = Result<Response, ApiError>;

fn answer(result: Answer) -> Response {
    result.unwrap_or_else(IntoResponse::into_response)
}

pub async fn create(State(state): State<Arc<AppState>>, headers: HeaderMap, body: Body) -> Response {
    match admit(&state, &headers, body).await {
        Ok(response) => response,
        Err((reason, e)) => {
            state.metrics.reject(reason, Transport::Http);
            tracing::info!(code = %e.body.code, field = ?e.body.field, "session refused");
            e.into_response()
        }
    }
}

async fn admit(state: &Arc<AppState>, headers: &HeaderMap, body: Body) -> Result<Response, Refusal> {
    crate::service::plan::run::refuse_if_draining(state)?;
    let bytes = read_body(headers, body, state.settings.sessions.body_limit_bytes).await?;
    let (handle, document) = api::create(state, bytes).await?;
    let mut response = (StatusCode::CREATED, Json(document)).into_response();
    if let Ok(location) = HeaderValue::from_str(&format!("/sessions/{}", handle.id)) {
        response.headers_mut().insert(header::LOCATION, location);
    }
    Ok(response)
}

fn find(state: &AppState, id: Result<Path<String>, PathRejection>) -> Result<Arc<SessionHandle>, ApiError> {
    api::find(state, &super::path_id(id, "session")?, "id")
}

pub async fn read(State(state): State<Arc<AppState>>, id: Result<Path<String>, PathRejection>) -> Response {
    answer(find(&state, id).map(|h| Json(api::latest_state(&h)).into_response()))
}

/// The run so far in the LoRR layout (`session::api::run_file`).
pub async fn run(State(state): State<Arc<AppState>>, id: Result<Path<String>, PathRejection>) -> Response {
    answer(
        async {
            let handle = find(&state, id)?;
            let bytes = api::run_file(&state, &handle).await?;
            Ok(([(header::CONTENT_TYPE, "application/json")], bytes).into_response())
        }
        .await,
    )
}

pub async fn map(State(state): State<Arc<AppState>>, id: Result<Path<String>, PathRejection>) -> Response {
    answer(find(&state, id).map(|h| Json(crate::service::plan::plan_view::MapRows::of(&h.grid)).into_response()))
}

pub async fn events(
    State(state): State<Arc<AppState>>,
    id: Result<Path<String>, PathRejection>,
    headers: HeaderMap,
) -> Response {
    answer((|| {
        let text = super::last_event_id(&headers)?.unwrap_or_default();
        let after = crate::service::plan::plan_sse::event_number(text)
            .map_err(crate::service::plan::plan_sse::BadLastEventId::into_api_error)?;
        let handle = find(&state, id)?;
        let keepalive = state.settings.keepalive();
        Ok(crate::service::session::session_sse::response(handle, after, keepalive).into_response())
    })())
}

/// The session a command names, the command's body, read against the
/// session limits, and its idempotency key; 409 once the session has ended,
/// before the body is read, unless a key may find its first answer.
async fn command_request(
    state: &AppState,
    id: Result<Path<String>, PathRejection>,
    headers: &HeaderMap,
    body: Body,
) -> Result<(Arc<SessionHandle>, Option<String>, axum::body::Bytes), ApiError> {
    let handle = find(state, id)?;
    let key = idempotency_key(headers)?;
    if key.is_none() {
        api::refuse_if_ended(&handle)?;
    }
    let bytes = read_body(headers, body, state.settings.sessions.body_limit_bytes).await.map_err(|(_, e)| e)?;
    Ok((handle, key, bytes))
}

/// The one `Idempotency-Key` header, if any (400 for two, or a bad one).
fn idempotency_key(headers: &HeaderMap) -> Result<Option<String>, ApiError> {
    const FIELD: &str = "Idempotency-Key";
    let mut values = headers.get_all(FIELD).iter();
    let (Some(value), second) = (values.next(), values.next()) else { return Ok(None) };
    let text = match (value.to_str(), second) {
        (Ok(text), None) => text,
        _ => return api::idempotency_key("", FIELD).map(Some),
    };
    api::idempotency_key(text, FIELD).map(Some)
}

pub async fn goals(
    State(state): State<Arc<AppState>>,
    id: Result<Path<String>, PathRejection>,
    headers: HeaderMap,
    body: Body,
) -> Response {
    answer(
        async {
            let (handle, key, bytes) = command_request(&state, id, &headers, body).await?;
            Ok(Json(api::goals(&state, &handle, key, bytes).await?).into_response())
        }
        .await,
    )
}

pub async fn tasks(
    State(state): State<Arc<AppState>>,
    id: Result<Path<String>, PathRejection>,
    headers: HeaderMap,
    body: Body,
) -> Response {
    answer(
        async {
            let (handle, key, bytes) = command_request(&state, id, &headers, body).await?;
            Ok(Json(api::tasks(&state, &handle, key, bytes).await?).into_response())
        }
        .await,
    )
}

pub async fn positions(
    State(state): State<Arc<AppState>>,
    id: Result<Path<String>, PathRejection>,
    headers: HeaderMap,
    body: Body,
) -> Response {
    answer(
        async {
            let (handle, key, bytes) = command_request(&state, id, &headers, body).await?;
            Ok(Json(api::positions(&state, &handle, key, bytes).await?).into_response())
        }
        .await,
    )
}

async fn control(state: Arc<AppState>, id: Result<Path<String>, PathRejection>, control: Control) -> Response {
    answer(
        async {
            let handle = find(&state, id)?;
            Ok(Json(api::control(&state, &handle, control).await?).into_response())
        }
        .await,
    )
}

/// Pause and resume are POSTs that change a fleet: declared JSON (any body),
/// so that a cross-site HTML form, which cannot send that type without the
/// browser asking first, cannot pause a fleet with a visitor's token-less
/// credentials.
async fn json_control(
    state: Arc<AppState>,
    id: Result<Path<String>, PathRejection>,
    headers: &HeaderMap,
    control: Control,
) -> Response {
    if let Err(e) = super::plan::check_content_type(headers) {
        return e.into_response();
    }
    self::control(state, id, control).await
}

pub async fn pause(
    State(state): State<Arc<AppState>>,
    id: Result<Path<String>, PathRejection>,
    headers: HeaderMap,
) -> Response {
    json_control(state, id, &headers, Control::Pause).await
}

pub async fn resume(
    State(state): State<Arc<AppState>>,
    id: Result<Path<String>, PathRejection>,
    headers: HeaderMap,
) -> Response {
    json_control(state, id, &headers, Control::Resume).await
}

/// Ends the session; ending an ended one answers its final state again.
pub async fn end(State(state): State<Arc<AppState>>, id: Result<Path<String>, PathRejection>) -> Response {
    control(state, id, Control::End).await
}
