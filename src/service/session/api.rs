//! What a session's clients may ask, the same under every transport (the
//! HTTP routes in `routes/sessions`, gRPC's `OpenSession` and `GetSession`):
//! each call parses a JSON body with `session_request`, asks the session's
//! thread or reads its log, and answers with the JSON document HTTP sends
//! (gRPC turns it into the proto message of the same schema). No planning
//! happens here.

use crate::planner::lifelong::record::RunRecorder;
use crate::planner::lifelong::{SessionError, SessionFootprint};
use crate::policy::observation::{ObservationSpec, NO_OBSERVATION};
use crate::service::error::{ApiError, Refusal};
use crate::service::session::actor::{Command, CommandError};
use crate::service::session::journal::{self, Entry, Kept};
use crate::service::session::once::{self, Answer, Claim, Stamp};
use crate::service::session::replies;
use crate::service::session::session_events::Snapshot;
use crate::service::session::session_request::{self as parse, describe};
use crate::service::session::store::{Creation, SessionStore, Stored};
use crate::service::session::TakenUp;
use crate::service::session::{AskError, SessionHandle, StartError};
use crate::service::state::AppState;
use axum::body::Bytes;
use axum::http::StatusCode;
use serde_json::{json, Value};
use std::sync::Arc;
use uuid::Uuid;

/// Starts a session from a `POST /sessions` body: its handle and its state
/// before the first step. The live-session permit comes first, then the
/// body is parsed on the blocking pool (a fleet's worth of JSON), its
/// memory estimated against the server's bound, and only then is anything
/// built.
pub async fn create(state: &Arc<AppState>, body: Bytes) -> Result<(Arc<SessionHandle>, Value), Refusal> {
    crate::service::plan::run::refuse_if_draining(state)?;
    let overloaded = || {
        let mut e = ApiError::overloaded(state.settings.limits.retry_after_seconds);
        e.body.message = "the server runs as many sessions as it is configured for; retry later".into();
        ("overloaded", e)
    };
    if let Some(why) = state.sessions.store_refusal() {
        let message = format!("sessions are not taken while the session store is unavailable: {why}");
        return Err(("unavailable", ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "store_unavailable", message)));
    }
    let permit = state.sessions.reserve().map_err(|_| overloaded())?;
    let internal =
        |e: &dyn std::fmt::Display| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string());
    // Parsing a fleet's worth of JSON, choosing its model and estimating its
    // memory (which may search the map) run on the blocking pool.
    let checking = state.clone();
    let seed = rand::random::<u32>() as u64;
    let kept_body = body.clone();
    let request = tokio::task::spawn_blocking(move || admissible(&checking, &body, seed))
        .await
        .map_err(|e| ("unavailable", internal(&e)))??;
    let creation = Creation { body: kept_body.to_vec(), seed, model: request.spec.model.clone() };
    let policy = match request.spec.model.as_deref() {
        Some(id) => {
            // The id was chosen above: this finds that model again.
            let model = state.source.models().select(Some(id), &request.grid).map_err(|e| ("invalid", e.into()))?;
            Some(state.source.session_policy(model).map_err(|e| {
                ("unavailable", ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "planner_unavailable", e.to_string()))
            })?)
        }
        None => None,
    };
    let (handle, first) = state.sessions.start(request, creation, policy, permit).await.map_err(|e| match e {
        StartError::Overloaded => overloaded(),
        StartError::StoreUnavailable(why) => {
            ("unavailable", ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "store_unavailable", why))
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

/// Takes up the sessions the store kept that no live replica holds (at
/// start-up, before serving: every one, with a store one process holds), as
/// many as this server has room for: each built again from its creation
/// request, its latest state and its journal. A session that cannot be
/// taken up (its model is gone, its state or journal does not fit it) is
/// left in the store, named in the log, and the rest go on. Returns how many
/// were taken up.
pub async fn resume_all(state: &Arc<AppState>) -> usize {
    take_up(state, false).await
}

/// With a store replicas share: looks for sessions no live replica holds
/// (their holder died, or let them go as it stopped) every second (or third
/// of a lease, if less), and takes up those this server has room for, until
/// it shuts down. A session let go is taken within a sweep; one whose
/// holder died, within its lease and a sweep.
pub fn sweep_for_takeovers(state: &Arc<AppState>) {
    let Some(every) = state.sessions.writer().and_then(|w| sweep_every(&**w.store())) else { return };
    let state = state.clone();
    tokio::spawn(async move {
        let mut ticks = tokio::time::interval(every);
        ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            ticks.tick().await;
            if state.shutdown.is_begun() {
                return;
            }
            take_up(&state, true).await;
            if let Some(writer) = state.sessions.writer() {
                state.metrics.session_leases.set(writer.store().leases() as i64);
            }
        }
    });
}

/// The takeover sweep's longest period: one indexed query a second per replica.
const SWEEP_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

/// How often the takeover sweep runs on `store` (None: a store one process
/// holds has no leases and nothing to take over).
pub fn sweep_every(store: &dyn SessionStore) -> Option<std::time::Duration> {
    Some(store.renew_every()?.min(SWEEP_EVERY))
}

async fn take_up(state: &Arc<AppState>, takeover: bool) -> usize {
    let Some(writer) = state.sessions.writer() else { return 0 };
    let store = writer.store().clone();
    let most = state.sessions.room();
    if most == 0 {
        return 0;
    }
    let taking = store.clone();
    let stored = match tokio::task::spawn_blocking(move || taking.take_up(most)).await {
        Ok(Ok(stored)) => stored,
        Ok(Err(e)) => {
            tracing::error!(error = %e, "could not read the sessions the store kept; none taken up");
            return 0;
        }
        Err(e) => {
            tracing::error!(error = %e, "reading the session store panicked; no session taken up");
            return 0;
        }
    };
    let mut resumed = 0;
    for kept in stored {
        let id = kept.id;
        let started = std::time::Instant::now();
        match resume(state, kept).await {
            Ok(t) => {
                resumed += 1;
                let seconds = started.elapsed().as_secs_f64();
                match takeover {
                    true => state.metrics.session_takeovers.inc(),
                    false => state.metrics.sessions_resumed.inc(),
                }
                state.metrics.session_resume_seconds.observe(seconds);
                tracing::info!(session = %id, t, seconds, takeover, "session taken up from the store");
            }
            Err(message) => {
                // Its lease runs out unrenewed: it is tried again then (here
                // or by another replica), and named each time.
                store.forget(id);
                tracing::error!(session = %id, error = %message, "a stored session could not be taken up; left in the store")
            }
        }
    }
    resumed
}

/// One stored session taken up; its step, or why not.
async fn resume(state: &Arc<AppState>, stored: Stored) -> Result<usize, String> {
    let permit = state.sessions.reserve().map_err(|e| e.to_string())?;
    let Stored { id, creation, state: kept, entries } = stored;
    let limits = state.settings.sessions.clone();
    let decoded = tokio::task::spawn_blocking(move || {
        let mut request = parse::parse_create(&creation.body, &limits, creation.seed)
            .map_err(|e| format!("its creation request no longer parses: {}", e.body.message))?;
        request.spec.model = creation.model;
        let kept = kept
            .map(|(after, bytes)| journal::decode::<Kept>(&bytes).map(|k| (after, k)))
            .transpose()
            .map_err(|e| format!("its state: {e}"))?;
        let entries = entries
            .into_iter()
            .map(|(index, bytes)| {
                journal::decode::<Entry>(&bytes).map(|e| (index, e)).map_err(|e| format!("journal entry {index}: {e}"))
            })
            .collect::<Result<Vec<_>, String>>()?;
        Ok::<_, String>((request, TakenUp { state: kept, entries }))
    })
    .await
    .map_err(|e| e.to_string())??;
    let (request, taken_up) = decoded;
    let policy = match request.spec.model.as_deref() {
        Some(model_id) => {
            let model = state
                .source
                .models()
                .select(Some(model_id), &request.grid)
                .map_err(|e| format!("its model {model_id}: {e}"))?;
            Some(state.source.session_policy(model).map_err(|e| e.to_string())?)
        }
        None => None,
    };
    let (_, first) = state.sessions.resume(id, request, taken_up, policy, permit).await.map_err(|e| e.to_string())?;
    Ok(first.t)
}

/// The creation request parsed, its model chosen (its id in the spec; none
/// in a mode that runs no model) and its memory within the server's bounds.
fn admissible(state: &AppState, body: &[u8], seed: u64) -> Result<parse::CreateSession, Refusal> {
    let mut request = parse::parse_create(body, &state.settings.sessions, seed).map_err(|e| ("invalid", e))?;
    let model = match request.spec.plan.mode.uses_model() {
        true => Some(
            state
                .source
                .models()
                .select(request.spec.model.as_deref(), &request.grid)
                .map_err(|e| ("invalid", e.into()))?,
        ),
        false => None,
    };
    let observation =
        model.map_or(NO_OBSERVATION, |m| ObservationSpec::new(m.observation, m.view).unwrap_or(NO_OBSERVATION));
    check_footprint(state, &request, observation)?;
    request.spec.model = model.map(|m| m.model_id.clone());
    Ok(request)
}

/// 422 `session_too_large` for a session that could outgrow what the server
/// allows one (`sessions.max_session_memory_mb`), or whose robots could not
/// each hold a goal table within `sessions.table_cache_mb`: estimated from
/// its request before anything is built, as `POST /plan` estimates a plan.
fn check_footprint(
    state: &AppState,
    request: &parse::CreateSession,
    observation: ObservationSpec,
) -> Result<(), Refusal> {
    let limits = &state.settings.sessions;
    let refuse =
        |field: &str, message: String| ("invalid", ApiError::unprocessable("session_too_large", field, message));
    let Some(options) = crate::service::session::session_options(limits, &request.spec, observation) else {
        return Ok(());
    };
    let errands = request.tasks.iter().map(Vec::len).sum();
    let planner = SessionFootprint::estimate(&request.grid, request.starts.len(), errands, &options);
    planner.admit().map_err(|e| refuse(e.field(), e.to_string()))?;
    let service = crate::service::session::service_bytes(limits, request.starts.len());
    let total = planner.ceiling_bytes() + service;
    let max = (limits.max_session_memory_mb as u64) << 20;
    if total > max {
        let mib = |b: u64| b as f64 / (1 << 20) as f64;
        // The robots' share (their tables, buffers, records) or the map's.
        let field = if planner.map_bytes > total / 2 { "map" } else { "robots" };
        return Err(refuse(
            field,
            format!(
                "this session could hold {:.0} MiB ({:.0} MiB of goal tables at their bound, {:.0} MiB for {} robots, {:.0} MiB of map, {:.0} MiB of events and run record); a session may hold at most {} MiB",
                mib(total),
                mib(planner.table_bound_bytes),
                mib(planner.robots_bytes),
                request.starts.len(),
                mib(planner.map_bytes),
                mib(service),
                limits.max_session_memory_mb
            ),
        ));
    }
    Ok(())
}

/// The session `id` names (404 naming `field` when there is none; 503 to
/// retry when this replica has just left it to the store, stopping).
pub fn find(state: &AppState, id: &Uuid, field: &str) -> Result<Arc<SessionHandle>, ApiError> {
    state.sessions.get(id).ok_or_else(|| {
        if state.sessions.is_left(id) {
            return ApiError::shutting_down();
        }
        ApiError::not_found(format!("no session {id} (unknown, or past its retention time)")).with_field(field)
    })
}

/// The session's state: its fixed options and `snapshot`.
pub fn state_document(handle: &SessionHandle, snapshot: &Snapshot) -> Value {
    let mut doc = snapshot.to_json(&handle.grid, &handle.robots);
    let spec = &handle.spec;
    let fixed = json!({
        "id": handle.id.to_string(),
        "mode": spec.plan.mode.as_str(),
        "model": spec.model,
        "clock": spec.clock.as_str(),
        "step_seconds": spec.plan.step_seconds,
        "horizon": spec.horizon,
        "seed": spec.plan.seed,
        "start_paused": spec.start_paused,
        "guides": if spec.plan.guides.is_some() { "flow" } else { "off" },
        "action_model": spec.plan.action_model.as_str(),
        "blend": spec.plan.order.to_string(),
        "reach": spec.plan.reach.to_string(),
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

/// What a session's thread not answering means for the client.
fn not_asked(state: &AppState, e: AskError) -> ApiError {
    match e {
        AskError::Ended => ended(),
        AskError::Moved => {
            let message =
                "the session moved to another replica before it took the command (nothing of it was applied); retry";
            let mut e = ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "session_moving", message);
            e.retry_after = Some(1);
            e
        }
        AskError::QueueFull => {
            let mut e = ApiError::overloaded(state.settings.limits.retry_after_seconds);
            let limits = &state.settings.sessions;
            e.body.message = format!(
                "the session's queue is full (it holds {} commands, {} KiB of them); retry later",
                limits.command_queue, limits.command_queue_kb
            );
            e
        }
    }
}

/// A client's idempotency key for a command (`Idempotency-Key`, or gRPC's
/// `idempotency_key`): visible ASCII, at most [`once::MAX_KEY_LEN`] bytes.
pub fn idempotency_key(text: &str, field: &str) -> Result<String, ApiError> {
    let visible = |b: u8| (0x21..=0x7e).contains(&b);
    if text.is_empty() || text.len() > once::MAX_KEY_LEN || !text.bytes().all(visible) {
        return Err(ApiError::bad_request(
            "invalid_idempotency_key",
            format!("an idempotency key is 1 to {} visible ASCII characters", once::MAX_KEY_LEN),
        )
        .with_field(field));
    }
    Ok(text.to_owned())
}

/// Runs a command from its body: `apply` (parse, ask the session, answer)
/// at most once per `key` (none: every time), refused once the session has
/// ended unless the key was answered before (a retry of a command applied
/// just before the end gets its answer, not 409). `what` names the command,
/// so one key cannot answer two kinds. The first try's answer is recorded
/// by a task of its own, so that it is kept even when this request is
/// dropped before the session answers.
async fn command<F, Fut>(
    state: &Arc<AppState>,
    handle: &Arc<SessionHandle>,
    key: Option<String>,
    what: &'static str,
    body: Bytes,
    apply: F,
) -> Answer
where
    F: FnOnce(Arc<AppState>, Arc<SessionHandle>, Bytes, Option<Stamp>) -> Fut,
    Fut: std::future::Future<Output = Answer> + Send + 'static,
{
    let Some(key) = key else {
        refuse_if_ended(handle)?;
        return apply(state.clone(), handle.clone(), body, None).await;
    };
    match handle.answers.claim(&key, what, &body) {
        Claim::Reused => Err(ApiError::unprocessable(
            "idempotency_key_reused",
            "Idempotency-Key",
            "this key was sent with another command; a retry sends the same command with the same key",
        )),
        Claim::Replay(answer) => once::answer_of(answer).await,
        Claim::First(sender) => {
            if let Err(e) = refuse_if_ended(handle) {
                handle.answers.settle(&key, &sender, Err(e.clone()));
                return Err(e);
            }
            let answer = sender.subscribe();
            let stamp = Stamp { digest: once::digest(what, &body), key: key.clone() };
            let applying = apply(state.clone(), handle.clone(), body, Some(stamp));
            let handle = handle.clone();
            tokio::spawn(async move {
                let answered = applying.await;
                handle.answers.settle(&key, &sender, answered);
            });
            once::answer_of(answer).await
        }
    }
}

/// `POST /sessions/{id}/goals`: `{released_tasks}`.
pub async fn goals(state: &Arc<AppState>, handle: &Arc<SessionHandle>, key: Option<String>, body: Bytes) -> Answer {
    command(state, handle, key, "goals", body, |state, handle, bytes, stamp| async move {
        let goals = parse::parse_goals(&bytes, &handle.grid, &handle.robots)?;
        drop(bytes); // The parsed command waits in the queue, not its body.
        let robots: Vec<usize> = goals.iter().map(|&(r, _)| r).collect();
        let released = handle.ask(|r| Command::Goals(goals, stamp, r)).await.map_err(|e| not_asked(&state, e))?;
        let released = released.map_err(|e| command_error(&handle, e, "goals", &robots))?;
        Ok(replies::goals(&released))
    })
    .await
}

/// `POST /sessions/{id}/tasks`: `{task_ids}`.
pub async fn tasks(state: &Arc<AppState>, handle: &Arc<SessionHandle>, key: Option<String>, body: Bytes) -> Answer {
    command(state, handle, key, "tasks", body, |state, handle, bytes, stamp| async move {
        let tasks = parse::parse_tasks(&bytes, &handle.grid, &state.settings.sessions)?;
        drop(bytes);
        let ids = handle.ask(|r| Command::Tasks(tasks, stamp, r)).await.map_err(|e| not_asked(&state, e))?;
        let ids = ids.map_err(|e| command_error(&handle, e, "tasks", &[]))?;
        Ok(replies::tasks(ids))
    })
    .await
}

/// `POST /sessions/{id}/positions`: `{accepted, dropped_work}`.
pub async fn positions(state: &Arc<AppState>, handle: &Arc<SessionHandle>, key: Option<String>, body: Bytes) -> Answer {
    command(state, handle, key, "positions", body, |state, handle, bytes, stamp| async move {
        let reports = parse::parse_positions(&bytes, &handle.grid, &handle.robots)?;
        drop(bytes);
        let robots: Vec<usize> = reports.iter().map(|r| r.robot).collect();
        let accepted = reports.len();
        let result = handle.ask(|r| Command::Positions(reports, stamp, r)).await.map_err(|e| not_asked(&state, e))?;
        let dropped = result.map_err(|e| command_error(&handle, e, "positions", &robots))?;
        Ok(replies::positions(accepted, &dropped, &handle.robots))
    })
    .await
}

/// The commands without a body.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    Pause,
    Resume,
    /// Ending an ended session answers its final state again.
    End,
}

/// Pause, resume or end: the state after it. Each is idempotent by itself
/// (pausing a paused session changes nothing), so none needs a key.
pub async fn control(state: &AppState, handle: &SessionHandle, control: Control) -> Answer {
    let command: fn(tokio::sync::oneshot::Sender<()>) -> Command = match control {
        Control::Pause => Command::Pause,
        Control::Resume => Command::Resume,
        Control::End => Command::End,
    };
    match handle.ask(command).await {
        Ok(()) => {}
        Err(AskError::Ended) if control == Control::End => {}
        Err(e) => return Err(not_asked(state, e)),
    }
    Ok(latest_state(handle))
}

/// `GET /sessions/{id}/run`: the session's last `sessions.run_window_steps`
/// steps in the LoRR 2024 layout (PlanViz opens it), written on the
/// blocking pool from a copy of the record, so the session steps on.
pub async fn run_file(state: &AppState, handle: &SessionHandle) -> Result<Vec<u8>, ApiError> {
    let kept = crate::service::lock(&handle.final_run).clone();
    let recorder: Arc<RunRecorder> = match kept {
        Some(recorder) => recorder,
        None => match handle.ask(Command::Run).await {
            Ok(copy) => Arc::from(copy),
            // It ended between the two looks: its record is kept now.
            Err(AskError::Ended) => crate::service::lock(&handle.final_run).clone().ok_or_else(ended)?,
            Err(e) => return Err(not_asked(state, e)),
        },
    };
    let internal =
        |e: &dyn std::fmt::Display| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string());
    tokio::task::spawn_blocking(move || serde_json::to_vec(&recorder.to_file()))
        .await
        .map_err(|e| internal(&e))?
        .map_err(|e| internal(&e))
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
        CommandError::TooManyErrands { .. } => ApiError::unprocessable("too_many_errands", list, message),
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
