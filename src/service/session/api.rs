//! What a session's clients may ask, the same under every transport (the
//! HTTP routes in `routes/sessions`, gRPC's `OpenSession` and `GetSession`):
//! each call parses a JSON body with `request::session`, asks the session's
//! thread or reads its log, and answers with the JSON document HTTP sends
//! (gRPC turns it into the proto message of the same schema). No planning
//! happens here.

use crate::planner::lifelong::SessionError;
use crate::service::error::{ApiError, Refusal};
use crate::service::request::session::{self as parse, describe};
use crate::service::session::actor::{Command, CommandError};
use crate::service::session::events::Snapshot;
use crate::service::session::{SessionHandle, StartError};
use crate::service::state::AppState;
use axum::http::StatusCode;
use serde_json::{json, Value};
use std::sync::Arc;
use uuid::Uuid;

/// Starts a session from a `POST /sessions` body: its handle and its state
/// before the first step.
pub async fn create(state: &Arc<AppState>, body: &[u8]) -> Result<(Arc<SessionHandle>, Value), Refusal> {
    crate::service::run::refuse_if_draining(state)?;
    let limits = &state.settings.sessions;
    let seed = rand::random::<u32>() as u64;
    let mut request = parse::parse_create(body, limits, seed).map_err(|e| ("invalid", e))?;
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
    let document = state_document(&handle, &first);
    Ok((handle, document))
}

/// The session `id` names (404 naming `field` when there is none).
pub fn find(state: &AppState, id: &Uuid, field: &str) -> Result<Arc<SessionHandle>, ApiError> {
    state.sessions.get(id).ok_or_else(|| {
        ApiError::not_found(format!("no session {id} (unknown, or past its retention time)")).with_field(field)
    })
}

/// The session's state: its fixed options and `snapshot`.
pub fn state_document(handle: &SessionHandle, snapshot: &Snapshot) -> Value {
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

/// The state as of the latest event.
pub fn latest_state(handle: &SessionHandle) -> Value {
    state_document(handle, &handle.log.snapshot())
}

/// 409 `session_ended`.
pub fn ended() -> ApiError {
    ApiError::new(StatusCode::CONFLICT, "session_ended", "the session has ended; it takes no more commands")
}

/// 409 once the session has ended: checked before a command's body is read.
pub fn refuse_if_ended(handle: &SessionHandle) -> Result<(), ApiError> {
    match handle.log.ended_at() {
        Some(_) => Err(ended()),
        None => Ok(()),
    }
}

/// `POST /sessions/{id}/goals`: `{released_tasks}`.
pub async fn goals(handle: &SessionHandle, body: &[u8]) -> Result<Value, ApiError> {
    refuse_if_ended(handle)?;
    let goals = parse::parse_goals(body, &handle.grid, &handle.robots)?;
    let robots: Vec<usize> = goals.iter().map(|&(r, _)| r).collect();
    let released = handle.ask(|r| Command::Goals(goals, r)).await.map_err(|_| ended())?;
    let released = released.map_err(|e| command_error(handle, e, "goals", &robots))?;
    Ok(json!({"released_tasks": released}))
}

/// `POST /sessions/{id}/tasks`: `{task_ids}`.
pub async fn tasks(state: &AppState, handle: &SessionHandle, body: &[u8]) -> Result<Value, ApiError> {
    refuse_if_ended(handle)?;
    let tasks = parse::parse_tasks(body, &handle.grid, &state.settings.sessions)?;
    let ids = handle.ask(|r| Command::Tasks(tasks, r)).await.map_err(|_| ended())?;
    let ids = ids.map_err(|e| command_error(handle, e, "tasks", &[]))?;
    Ok(json!({"task_ids": ids.collect::<Vec<_>>()}))
}

/// `POST /sessions/{id}/positions`: `{accepted, dropped_work}`.
pub async fn positions(handle: &SessionHandle, body: &[u8]) -> Result<Value, ApiError> {
    refuse_if_ended(handle)?;
    let reports = parse::parse_positions(body, &handle.grid, &handle.robots)?;
    let robots: Vec<usize> = reports.iter().map(|r| r.robot).collect();
    let accepted = reports.len();
    let result = handle.ask(|r| Command::Positions(reports, r)).await.map_err(|_| ended())?;
    let dropped = result.map_err(|e| command_error(handle, e, "positions", &robots))?;
    let dropped: Vec<&str> = dropped.into_iter().map(|r| handle.robots.id(r)).collect();
    Ok(json!({"accepted": accepted, "dropped_work": dropped}))
}

/// The commands without a body.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    Pause,
    Resume,
    /// Ending an ended session answers its final state again.
    End,
}

/// Pause, resume or end: the state after it.
pub async fn control(handle: &SessionHandle, control: Control) -> Result<Value, ApiError> {
    let command: fn(tokio::sync::oneshot::Sender<()>) -> Command = match control {
        Control::Pause => Command::Pause,
        Control::Resume => Command::Resume,
        Control::End => Command::End,
    };
    if handle.ask(command).await.is_err() && control != Control::End {
        return Err(ended());
    }
    Ok(latest_state(handle))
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
    let cell = |c: u32| describe(&handle.grid, crate::core::grid::Cell(c));
    // The last entry about `robot` is the one that put it where it is.
    let entry = |robot: usize| robots.iter().rposition(|&r| r == robot);
    let message = e.to_string();
    match e {
        CommandError::TooManyOpenTasks { .. } => ApiError::unprocessable("too_many_tasks", list, message),
        CommandError::Session(SessionError::Jump { robot, from, to }) => {
            let field = entry(robot).map_or(list.to_owned(), |i| format!("{list}[{i}].at"));
            ApiError::unprocessable(
                "jump",
                field,
                format!(
                    "robot `{}` cannot reach {} from {} in one move; set `moved_by_hand` if it was moved",
                    id(robot),
                    cell(to),
                    cell(from)
                ),
            )
        }
        CommandError::Session(SessionError::Unreachable { robot, cell: at }) => {
            let field = entry(robot).map_or(list.to_owned(), |i| format!("{list}[{i}].goal"));
            ApiError::unprocessable(
                "unreachable_goal",
                field,
                format!("robot `{}` cannot reach {}: no path joins it to where the robot stands", id(robot), cell(at)),
            )
        }
        CommandError::Session(SessionError::Collision { first, second, cell: at }) => {
            let field = entry(second).or_else(|| entry(first)).map_or(list.to_owned(), |i| format!("{list}[{i}].at"));
            ApiError::unprocessable(
                "collision",
                field,
                format!("robots `{}` and `{}` would both stand on {}", id(first), id(second), cell(at)),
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
