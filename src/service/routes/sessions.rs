//! Fleet sessions over HTTP: create, read, follow (SSE), command, end. Each
//! handler parses (`request::session`), asks the session's thread or reads
//! its log, and answers; no planning happens here.
//!
//! | route | answer |
//! |---|---|
//! | `POST /sessions` | 201, the session's state (`Location: /sessions/{id}`) |
//! | `GET /sessions/{id}` | the state: status, step, counts, every robot |
//! | `GET /sessions/{id}/map` | its map: `{width, height, rows}` (for the viewer) |
//! | `GET /sessions/{id}/events` | SSE: `snapshot`, then `step`, `task_assigned`, `task_done`, `goal_reached`, `overrun`, `paused`, `resumed`, `ended` |
//! | `POST /sessions/{id}/goals` | `{released_tasks}` |
//! | `POST /sessions/{id}/tasks` | `{task_ids}` |
//! | `POST /sessions/{id}/positions` | `{accepted, dropped_work}` |
//! | `POST /sessions/{id}/pause`, `/resume` | the state |
//! | `DELETE /sessions/{id}` | the final state |
//!
//! A command to an ended session is 409 `session_ended`.

use super::plan::{read_body, Refusal};
use crate::planner::lifelong::SessionError;
use crate::service::error::ApiError;
use crate::service::request::session::{self as parse, describe};
use crate::service::session::actor::{Command, CommandError};
use crate::service::session::events::Snapshot;
use crate::service::session::{SessionHandle, StartError};
use crate::service::state::AppState;
use axum::body::Body;
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde_json::{json, Value};
use std::sync::Arc;

type Answer = Result<Response, ApiError>;

fn answer(result: Answer) -> Response {
    result.unwrap_or_else(IntoResponse::into_response)
}

pub async fn create(State(state): State<Arc<AppState>>, headers: HeaderMap, body: Body) -> Response {
    match admit(&state, &headers, body).await {
        Ok(response) => response,
        Err((reason, e)) => {
            state.metrics.rejected.with_label_values(&[reason]).inc();
            tracing::info!(code = %e.body.code, field = ?e.body.field, "session refused");
            e.into_response()
        }
    }
}

async fn admit(state: &Arc<AppState>, headers: &HeaderMap, body: Body) -> Result<Response, Refusal> {
    if state.shutdown.is_begun() {
        return Err(("shutting_down", ApiError::shutting_down()));
    }
    let limits = &state.settings.sessions;
    let bytes = read_body(headers, body, limits.body_limit_bytes).await?;
    let seed = rand::random::<u32>() as u64;
    let mut request = parse::parse_create(&bytes, limits, seed).map_err(|e| ("invalid", e))?;
    let internal =
        |e: &dyn std::fmt::Display| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string());
    let policy = if request.spec.mode.uses_model() {
        let model = state
            .source
            .models()
            .select(request.spec.model.as_deref(), &request.grid)
            .map_err(|e| ("invalid", e.into()))?;
        request.spec.model = Some(model.model_id.clone());
        let policy = state.source.session_policy(model).map_err(|e| {
            ("unavailable", ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "planner_unavailable", e.to_string()))
        })?;
        Some(policy)
    } else {
        request.spec.model = None;
        None
    };
    let (handle, first) = state.sessions.start(state.clone(), request, policy).await.map_err(|e| match e {
        StartError::Overloaded => {
            let mut e = ApiError::overloaded(state.settings.limits.retry_after_seconds);
            e.body.message = "the server runs as many sessions as it is configured for; retry later".into();
            ("overloaded", e)
        }
        // Tasks the parser cannot judge (which parts of the map join); the
        // rest it refuses before the session would, so those are bugs.
        StartError::Session(e) => ("invalid", task_error(&e, "tasks").unwrap_or_else(|| internal(&e))),
        other => ("unavailable", internal(&other)),
    })?;
    tracing::info!(session = %handle.id, robots = handle.robots.len(), "session started");
    // The state before the first step (a fast session may be far on by now).
    let mut response = (StatusCode::CREATED, Json(state_document(&handle, &first))).into_response();
    if let Ok(location) = HeaderValue::from_str(&format!("/sessions/{}", handle.id)) {
        response.headers_mut().insert(header::LOCATION, location);
    }
    Ok(response)
}

/// The session's state: its fixed options and `snapshot`.
fn state_document(handle: &SessionHandle, snapshot: &Snapshot) -> Value {
    let mut doc = snapshot.to_json(&handle.grid, &handle.robots);
    let spec = &handle.spec;
    let fixed = json!({
        "id": handle.id.to_string(),
        "mode": spec.mode.as_str(),
        "model": spec.model,
        "clock": spec.clock.as_str(),
        "step_seconds": spec.step_seconds,
        "horizon": spec.horizon,
        "seed": spec.seed,
        "start_paused": spec.start_paused,
        "guides": spec.guides.as_str(),
        "action_model": spec.action_model.as_str(),
        "map": {"width": handle.grid.width(), "height": handle.grid.height()},
    });
    if let (Value::Object(doc), Value::Object(fixed)) = (&mut doc, fixed) {
        doc.extend(fixed);
    }
    doc
}

fn latest_state(handle: &SessionHandle) -> Value {
    state_document(handle, &handle.log.snapshot())
}

fn find(state: &AppState, id: Result<Path<String>, PathRejection>) -> Result<Arc<SessionHandle>, ApiError> {
    let id = super::path_id(id, "session")?;
    state.sessions.get(&id).ok_or_else(|| {
        ApiError::not_found(format!("no session {id} (unknown, or past its retention time)")).with_field("id")
    })
}

fn ended() -> ApiError {
    ApiError::new(StatusCode::CONFLICT, "session_ended", "the session has ended; it takes no more commands")
}

pub async fn read(State(state): State<Arc<AppState>>, id: Result<Path<String>, PathRejection>) -> Response {
    answer(find(&state, id).map(|h| Json(latest_state(&h)).into_response()))
}

pub async fn map(State(state): State<Arc<AppState>>, id: Result<Path<String>, PathRejection>) -> Response {
    answer(find(&state, id).map(|h| Json(crate::service::plan_view::MapRows::of(&h.grid)).into_response()))
}

pub async fn events(
    State(state): State<Arc<AppState>>,
    id: Result<Path<String>, PathRejection>,
    headers: HeaderMap,
) -> Response {
    answer((|| {
        let text = super::last_event_id(&headers)?.unwrap_or_default();
        let after =
            crate::service::sse::event_number(text).map_err(crate::service::sse::BadLastEventId::into_api_error)?;
        let handle = find(&state, id)?;
        let keepalive = state.settings.keepalive();
        Ok(crate::service::session::sse::response(handle, after, keepalive).into_response())
    })())
}

/// The session a command names and the command's body, read against the
/// session limits; 409 once the session has ended.
async fn command_request(
    state: &AppState,
    id: Result<Path<String>, PathRejection>,
    headers: &HeaderMap,
    body: Body,
) -> Result<(Arc<SessionHandle>, axum::body::Bytes), ApiError> {
    let handle = find(state, id)?;
    if handle.log.ended_at().is_some() {
        return Err(ended());
    }
    let bytes = read_body(headers, body, state.settings.sessions.body_limit_bytes).await.map_err(|(_, e)| e)?;
    Ok((handle, bytes))
}

pub async fn goals(
    State(state): State<Arc<AppState>>,
    id: Result<Path<String>, PathRejection>,
    headers: HeaderMap,
    body: Body,
) -> Response {
    answer(
        async {
            let (handle, bytes) = command_request(&state, id, &headers, body).await?;
            let goals = parse::parse_goals(&bytes, &handle.grid, &handle.robots)?;
            let robots: Vec<usize> = goals.iter().map(|&(r, _)| r).collect();
            let released = handle.ask(|r| Command::Goals(goals, r)).await.map_err(|_| ended())?;
            let released = released.map_err(|e| command_error(&handle, e, "goals", &robots))?;
            Ok(Json(json!({"released_tasks": released})).into_response())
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
            let (handle, bytes) = command_request(&state, id, &headers, body).await?;
            let tasks = parse::parse_tasks(&bytes, &handle.grid, &state.settings.sessions)?;
            let ids = handle.ask(|r| Command::Tasks(tasks, r)).await.map_err(|_| ended())?;
            let ids = ids.map_err(|e| command_error(&handle, e, "tasks", &[]))?;
            Ok(Json(json!({"task_ids": ids.collect::<Vec<_>>()})).into_response())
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
            let (handle, bytes) = command_request(&state, id, &headers, body).await?;
            let reports = parse::parse_positions(&bytes, &handle.grid, &handle.robots)?;
            let robots: Vec<usize> = reports.iter().map(|r| r.robot).collect();
            let accepted = reports.len();
            let result = handle.ask(|r| Command::Positions(reports, r)).await.map_err(|_| ended())?;
            let dropped = result.map_err(|e| command_error(&handle, e, "positions", &robots))?;
            let dropped: Vec<&str> = dropped.into_iter().map(|r| handle.robots.id(r)).collect();
            Ok(Json(json!({"accepted": accepted, "dropped_work": dropped})).into_response())
        }
        .await,
    )
}

/// A command the session refused, in the contract: `list` names the body's
/// array, `robots` its entries' robots (to name the entry at fault).
fn command_error(handle: &SessionHandle, e: CommandError, list: &str, robots: &[usize]) -> ApiError {
    if let CommandError::Session(e) = &e {
        if let Some(answer) = task_error(e, list) {
            return answer;
        }
    }
    let id = |r: usize| handle.robots.id(r).to_owned();
    // The last entry about `robot` is the one that put it where it is.
    let entry = |robot: usize| robots.iter().rposition(|&r| r == robot);
    let message = e.to_string();
    match e {
        CommandError::TooManyOpenTasks { .. } => ApiError::unprocessable("too_many_tasks", list, message),
        CommandError::Session(SessionError::Jump { robot, from, to }) => {
            let (from, to) = (
                describe(&handle.grid, crate::core::grid::Cell(from)),
                describe(&handle.grid, crate::core::grid::Cell(to)),
            );
            let field = entry(robot).map_or(list.to_owned(), |i| format!("{list}[{i}].at"));
            ApiError::unprocessable(
                "jump",
                field,
                format!(
                    "robot `{}` cannot reach {to} from {from} in one move; set `moved_by_hand` if it was moved",
                    id(robot)
                ),
            )
        }
        CommandError::Session(SessionError::Unreachable { robot, cell }) => {
            let field = entry(robot).map_or(list.to_owned(), |i| format!("{list}[{i}].goal"));
            let at = describe(&handle.grid, crate::core::grid::Cell(cell));
            ApiError::unprocessable(
                "unreachable_goal",
                field,
                format!("robot `{}` cannot reach {at}: no path joins it to where the robot stands", id(robot)),
            )
        }
        CommandError::Session(SessionError::Collision { first, second, cell }) => {
            let field = entry(second).or_else(|| entry(first)).map_or(list.to_owned(), |i| format!("{list}[{i}].at"));
            ApiError::unprocessable(
                "collision",
                field,
                format!(
                    "robots `{}` and `{}` would both stand on {}",
                    id(first),
                    id(second),
                    describe(&handle.grid, crate::core::grid::Cell(cell))
                ),
            )
        }
        // The parser checks robots and cells first: these are bugs if reached.
        CommandError::Session(other) => ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", other.to_string()),
    }
}

/// A task the session refused (create or post), naming it in `list`.
fn task_error(e: &SessionError, list: &str) -> Option<ApiError> {
    match *e {
        SessionError::SplitTask { task } => Some(ApiError::unprocessable(
            "unreachable_errand",
            format!("{list}[{task}].errands"),
            format!("task {task}'s errands lie in parts of the map that no path joins"),
        )),
        _ => None,
    }
}

async fn control(
    state: Arc<AppState>,
    id: Result<Path<String>, PathRejection>,
    command: fn(tokio::sync::oneshot::Sender<()>) -> Command,
    ended_is_fine: bool,
) -> Response {
    answer(
        async {
            let handle = find(&state, id)?;
            if handle.ask(command).await.is_err() && !ended_is_fine {
                return Err(ended());
            }
            Ok(Json(latest_state(&handle)).into_response())
        }
        .await,
    )
}

pub async fn pause(State(state): State<Arc<AppState>>, id: Result<Path<String>, PathRejection>) -> Response {
    control(state, id, Command::Pause, false).await
}

pub async fn resume(State(state): State<Arc<AppState>>, id: Result<Path<String>, PathRejection>) -> Response {
    control(state, id, Command::Resume, false).await
}

/// Ends the session; ending an ended one answers its final state again.
pub async fn end(State(state): State<Arc<AppState>>, id: Result<Path<String>, PathRejection>) -> Response {
    control(state, id, Command::End, true).await
}
