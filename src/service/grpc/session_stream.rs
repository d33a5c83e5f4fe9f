//! gRPC's `OpenSession`: one bidirectional stream per client. Its first
//! command creates a session or attaches to one; the call's status is the
//! refusal when that fails. Then two tasks feed the one reply stream:
//!
//! - the session's events, as its SSE stream follows them (`session::sse`),
//!   until the `ended` event, which ends the stream;
//! - the answers to the client's later commands, one by one in the order
//!   they came, each naming the command it answers. A refused command is an
//!   `error` reply and the stream goes on.
//!
//! A client that closes its sending side still receives events; one that
//! cancels (or whose deadline passes) drops the reply stream, and both tasks
//! stop: the session runs on, as when an SSE client disconnects.

use super::call::{parse_id, Call};
use super::convert::{self, from_json};
use super::pb::session_command::Command;
use super::pb::session_reply::Reply;
use super::pb::{self, SessionReply};
use super::status;
use crate::service::error::ApiError;
use crate::service::session::api::{self, Control};
use crate::service::session::SessionHandle;
use crate::service::state::AppState;
use futures_util::stream::{BoxStream, StreamExt};
use prost::Message;
use serde_json::Value;
use std::sync::Arc;
use tokio::sync::{mpsc, watch};
use tonic::{Status, Streaming};

/// Replies buffered for a slow client before the session's events wait.
const REPLY_BUFFER: usize = 64;

type Replies = mpsc::Sender<Result<SessionReply, Status>>;

/// `forwarded`: the call was passed here by another replica (an `attach`
/// to a session held elsewhere is not passed on again).
pub async fn open(
    state: Arc<AppState>,
    call: &Call,
    forwarded: bool,
    mut commands: Streaming<pb::SessionCommand>,
) -> Result<BoxStream<'static, Result<SessionReply, Status>>, Status> {
    let misplaced = || {
        ApiError::bad_request(
            "misplaced_command",
            "an OpenSession stream starts with `create` or `attach`, and only there",
        )
        .with_field("command")
    };
    // A stream that never says what it is for holds a connection and a
    // task: it gets as long as any short request does.
    let timeout = state.settings.request_timeout();
    let first = match tokio::time::timeout(timeout, commands.message()).await {
        Ok(first) => first?.ok_or_else(|| status::to_status(&misplaced()))?,
        Err(_) => {
            return Err(Status::deadline_exceeded(format!(
                "no first command (`create` or `attach`) within {} s",
                state.settings.server.request_timeout_seconds
            )))
        }
    };
    let limit = state.settings.sessions.body_limit_bytes;
    if first.encoded_len() > limit {
        return Err(call.refuse(&state, ("too_large", ApiError::body_too_large(limit))));
    }
    // An attach to a session another replica holds goes on to it.
    if let (Some(Command::Attach(attach)), false) = (&first.command, forwarded) {
        let id = parse_id(&attach.session_id, "session", "attach.session_id").map_err(|e| status::to_status(&e))?;
        if let Some(holder) = super::forward::holder(&state, id).await? {
            return super::forward::open_session(&state, holder, first, commands).await;
        }
    }
    let (handle, document, after) = match first.command {
        Some(Command::Create(request)) => {
            let body = convert::body_bytes(&convert::session_request(&request));
            let (handle, document) = api::create(&state, body.into()).await.map_err(|r| call.refuse(&state, r))?;
            let after = document.get("last_event_id").and_then(Value::as_u64);
            (handle, document, after)
        }
        Some(Command::Attach(attach)) => {
            let field = "attach.session_id";
            let handle = parse_id(&attach.session_id, "session", field)
                .and_then(|id| api::find(&state, &id, field))
                .map_err(|e| status::to_status(&e))?;
            let document = api::latest_state(&handle);
            (handle, document, attach.after)
        }
        _ => return Err(status::to_status(&misplaced())),
    };
    let first_reply = SessionReply {
        reply: Some(Reply::State(from_json("himap.v1.SessionState", document)?)),
        command: Some(0),
        event_id: None,
    };
    let (replies, receiver) = mpsc::channel(REPLY_BUFFER);
    replies.send(Ok(first_reply)).await.map_err(|_| Status::cancelled("the client went away"))?;
    let (ended, ended_seen) = watch::channel(false);
    tokio::spawn(relay_events(handle.clone(), after, replies.clone(), ended));
    tokio::spawn(answer_commands(state, handle, commands, replies, ended_seen));
    Ok(tokio_stream_of(receiver))
}

/// The reply stream: what the two tasks send, until both have stopped.
fn tokio_stream_of(
    mut receiver: mpsc::Receiver<Result<SessionReply, Status>>,
) -> BoxStream<'static, Result<SessionReply, Status>> {
    futures_util::stream::poll_fn(move |cx| receiver.poll_recv(cx)).boxed()
}

async fn relay_events(handle: Arc<SessionHandle>, after: Option<u64>, replies: Replies, ended: watch::Sender<bool>) {
    let mut events = std::pin::pin!(crate::service::session::session_sse::events(handle, after));
    loop {
        let next = tokio::select! {
            _ = replies.closed() => break,
            next = events.next() => next,
        };
        let Some(event) = next else { break };
        let reply = convert::session_event(event.name, &event.data).map(|message| SessionReply {
            reply: Some(Reply::Event(message)),
            command: None,
            event_id: Some(event.seq),
        });
        if replies.send(reply).await.is_err() {
            break;
        }
    }
    // The session ended (or the client left): no more answers either.
    ended.send_replace(true);
}

async fn answer_commands(
    state: Arc<AppState>,
    handle: Arc<SessionHandle>,
    mut commands: Streaming<pb::SessionCommand>,
    replies: Replies,
    mut ended: watch::Receiver<bool>,
) {
    let mut number = 0;
    loop {
        let message = tokio::select! {
            _ = ended.wait_for(|&e| e) => break,
            _ = replies.closed() => break,
            message = commands.message() => message,
        };
        // A client that closed its side (or broke its stream) sends no more.
        let Ok(Some(command)) = message else { break };
        number += 1;
        let limit = state.settings.sessions.body_limit_bytes;
        let reply = if command.encoded_len() > limit {
            error_reply(&ApiError::body_too_large(limit))
        } else {
            // The same budget as an HTTP command (whose timeout layer answers
            // 504); an idempotency key lets the client retry it safely.
            let timeout = state.settings.request_timeout();
            match tokio::time::timeout(timeout, answer(&state, &handle, command)).await {
                Ok(reply) => reply,
                Err(_) => error_reply(&ApiError::new(
                    axum::http::StatusCode::GATEWAY_TIMEOUT,
                    "deadline_exceeded",
                    format!("no answer within {} s", state.settings.server.request_timeout_seconds),
                )),
            }
        };
        let reply = SessionReply { reply: Some(reply), command: Some(number), event_id: None };
        if replies.send(Ok(reply)).await.is_err() {
            break;
        }
    }
}

/// One command's answer: what the HTTP route would answer, as a reply.
async fn answer(state: &Arc<AppState>, handle: &Arc<SessionHandle>, command: pb::SessionCommand) -> Reply {
    let body = |json: Value| axum::body::Bytes::from(convert::body_bytes(&json));
    let key = match command.idempotency_key.as_deref().map(|k| api::idempotency_key(k, "idempotency_key")) {
        None => None,
        Some(Ok(key)) => Some(key),
        Some(Err(e)) => return error_reply(&e),
    };
    let answered = match command.command {
        Some(Command::Goals(goals)) => api::goals(state, handle, key, body(convert::goals_request(&goals)))
            .await
            .map(|v| from_json("himap.v1.GoalsReply", v).map(Reply::Goals)),
        Some(Command::Tasks(tasks)) => api::tasks(state, handle, key, body(convert::tasks_request(&tasks)))
            .await
            .map(|v| from_json("himap.v1.TasksReply", v).map(Reply::Tasks)),
        Some(Command::Positions(positions)) => {
            api::positions(state, handle, key, body(convert::positions_request(&positions)))
                .await
                .map(|v| from_json("himap.v1.PositionsReply", v).map(Reply::Positions))
        }
        Some(Command::Pause(())) => control(state, handle, Control::Pause).await,
        Some(Command::Resume(())) => control(state, handle, Control::Resume).await,
        Some(Command::End(())) => control(state, handle, Control::End).await,
        Some(Command::Create(_) | Command::Attach(_)) | None => Err(ApiError::bad_request(
            "misplaced_command",
            "`create` and `attach` come first only, and every later command names one of goals, tasks, positions, pause, resume or end",
        )
        .with_field("command")),
    };
    match answered {
        Ok(Ok(reply)) => reply,
        Ok(Err(status)) => {
            Reply::Error(pb::Error { code: "internal".into(), message: status.message().into(), field: None })
        }
        Err(error) => error_reply(&error),
    }
}

async fn control(
    state: &AppState,
    handle: &SessionHandle,
    control: Control,
) -> Result<Result<Reply, Status>, ApiError> {
    let state = api::control(state, handle, control).await?;
    Ok(from_json("himap.v1.SessionState", state).map(Reply::State))
}

fn error_reply(error: &ApiError) -> Reply {
    let body = &error.body;
    Reply::Error(pb::Error { code: body.code.clone(), message: body.message.clone(), field: body.field.clone() })
}
