//! Fleet sessions: robots that run all shift under one planner session each.
//!
//! `api` (called by `routes/sessions` and gRPC) parses a request
//! (`session::session_request`) and calls the
//! [`SessionHub`]: [`SessionHub::start`] builds the planner's session on a
//! thread of its own (`actor`), which from then on owns it, steps it and
//! writes what happened to the session's `log`; handlers send it
//! [`actor::Command`]s and read the log; `sse` streams the log to clients.
//! The hub keeps live sessions and, for `sessions.retention_seconds`, ended
//! ones (readable, no longer commandable).

pub mod actor;
pub mod api;
pub mod forward;
pub mod journal;
pub mod log;
pub mod once;
pub mod replies;
pub mod session_events;
pub mod session_request;
pub mod session_sse;
pub mod store;

use crate::core::grid::{Cell, Grid};
use crate::core::motion::Heading;
use crate::core::validator::StepChecker;
use crate::planner::lifelong::record::RunRecorder;
use crate::planner::lifelong::{Session, SessionError, SessionOptions};
use crate::policy::observation::{ObservationSpec, NO_OBSERVATION};
use crate::service::config::SessionSettings;
use crate::service::lock;
use crate::service::metrics::{GaugeHeld, Metrics};
use crate::service::session::session_request::{CreateSession, RobotIndex, SessionSpec};
use crate::service::shutdown::Shutdown;
use crate::service::source::SessionPolicy;
use actor::{Actor, Command};
use journal::{Entry, Journal, Kept};
use log::EventLog;
use session_events::{SessionEvent, Snapshot, Status};
use std::collections::HashMap;
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{self, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use store::writer::StoreWriter;
use store::{Creation, Write};
use tokio::sync::{oneshot, OwnedSemaphorePermit, Semaphore};
use uuid::Uuid;

/// What handlers hold of a session: its fixed facts, its log, and the way
/// to send it commands while it runs.
pub struct SessionHandle {
    pub id: Uuid,
    pub grid: Arc<Grid>,
    pub robots: RobotIndex,
    pub spec: SessionSpec,
    pub log: Arc<EventLog>,
    /// The answers of commands sent with an idempotency key.
    pub answers: once::Answers,
    /// The run's record once the session has ended (while it runs, its
    /// thread hands out a copy: [`actor::Command::Run`]).
    pub final_run: Mutex<Option<Arc<RunRecorder>>>,
    /// The session thread's queue, bounded in number (`sessions.command_queue`)
    /// and in bytes (`queued`).
    commands: SyncSender<Command>,
    pub queued: QueuedBytes,
    /// Its thread stopped without ending it: it went to the store (this
    /// server is stopping) or another replica took it over.
    left: std::sync::atomic::AtomicBool,
}

/// Bytes of the commands waiting in a session's queue, against
/// `sessions.command_queue_kb`: 256 posts of a few MiB each would otherwise
/// wait in memory no bound counts. A command is counted by what it holds
/// once parsed ([`Command::bytes`]; its body is dropped before it is queued).
pub struct QueuedBytes {
    now: AtomicUsize,
    max: usize,
}

impl QueuedBytes {
    pub fn new(max: usize) -> QueuedBytes {
        QueuedBytes { now: AtomicUsize::new(0), max }
    }

    /// Counts `bytes` in, if they fit; a command alone in the queue always
    /// fits, so no command the body limit admits waits forever.
    fn take(&self, bytes: usize) -> bool {
        self.now
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |now| {
                (now == 0 || now + bytes <= self.max).then_some(now + bytes)
            })
            .is_ok()
    }

    /// Counts `bytes` out: the command left the queue.
    pub fn give_back(&self, bytes: usize) {
        self.now.fetch_sub(bytes, Ordering::AcqRel);
    }

    pub fn bytes(&self) -> usize {
        self.now.load(Ordering::Acquire)
    }
}

/// Why a command got no answer from the session.
#[derive(Debug, thiserror::Error)]
pub enum AskError {
    #[error("the session has ended")]
    Ended,
    /// The session left this replica (handed over as it stopped, or taken
    /// over by another) before it took the command: nothing of it was
    /// applied where it is now; the client retries.
    #[error("the session has moved to another replica")]
    Moved,
    /// As many commands wait as the queue holds, or as many bytes of
    /// them: the session is busy.
    #[error("the session's command queue is full")]
    QueueFull,
}

impl SessionHandle {
    /// Queues a command built around its reply channel and waits for the
    /// reply (the thread takes commands between steps). Never waits for
    /// room in the queue: a full queue answers at once.
    pub async fn ask<T>(&self, command: impl FnOnce(oneshot::Sender<T>) -> Command) -> Result<T, AskError> {
        let (tx, rx) = oneshot::channel();
        let command = command(tx);
        let bytes = command.bytes();
        if !self.queued.take(bytes) {
            return Err(AskError::QueueFull);
        }
        self.commands.try_send(command).map_err(|e| {
            self.queued.give_back(bytes);
            match e {
                TrySendError::Full(_) => AskError::QueueFull,
                TrySendError::Disconnected(_) => self.gone(),
            }
        })?;
        rx.await.map_err(|_| self.gone())
    }

    /// Why the session's thread no longer answers.
    fn gone(&self) -> AskError {
        match self.left.load(Ordering::Acquire) {
            true => AskError::Moved,
            false => AskError::Ended,
        }
    }

    /// Marks the session as gone elsewhere (its thread stops without ending
    /// it): commands it did not take are answered 503, to be retried.
    pub fn leave(&self) {
        self.left.store(true, Ordering::Release);
    }
}

#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error("the server runs as many sessions as it is configured for")]
    Overloaded,
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error("the session thread could not start: {0}")]
    Thread(String),
    #[error("{0}")]
    StoreUnavailable(String),
}

/// A started session and its state before the first step, or why it did not start.
pub type Started = Result<(Arc<SessionHandle>, Arc<Snapshot>), StartError>;

/// What a session's thread needs of the server: the session limits, the
/// metrics it counts in, and whether the server is shutting down (not the
/// whole `AppState`, so sessions depend on the server's parts, not on what
/// holds them).
pub struct SessionServer {
    pub limits: SessionSettings,
    pub metrics: Arc<Metrics>,
    pub shutdown: Shutdown,
    /// The session store's writer; None with the `memory` store.
    pub writer: Option<Arc<StoreWriter>>,
}

pub struct SessionHub {
    server: Arc<SessionServer>,
    sessions: Mutex<HashMap<Uuid, Arc<SessionHandle>>>,
    live: Arc<Semaphore>,
    retention: Duration,
    /// Why the configured store could not be opened: sessions are refused
    /// (503 `store_unavailable`) rather than run with nothing durable.
    store_error: Option<String>,
}

impl SessionHub {
    /// Runs at most `sessions.max_live` sessions, and keeps ended ones
    /// readable for `sessions.retention_seconds`, at most
    /// `sessions.max_retained` of them.
    /// `store_error`: why the configured store could not be opened (then
    /// sessions are refused).
    pub fn new(server: SessionServer, store_error: Option<String>) -> SessionHub {
        let limits = &server.limits;
        SessionHub {
            sessions: Mutex::new(HashMap::new()),
            live: Arc::new(Semaphore::new(limits.max_live)),
            retention: Duration::from_secs_f64(limits.retention_seconds),
            server: Arc::new(server),
            store_error,
        }
    }

    /// Why sessions are refused, when the store could not be opened.
    pub fn store_unavailable(&self) -> Option<&str> {
        self.store_error.as_deref()
    }

    /// The store's writer (None with the `memory` store).
    pub fn writer(&self) -> Option<&Arc<StoreWriter>> {
        self.server.writer.as_ref()
    }

    /// The session, if this replica holds it (a session left to another
    /// replica, or to the next process, is not held here any more).
    pub fn get(&self, id: &Uuid) -> Option<Arc<SessionHandle>> {
        self.purge();
        let handle = lock(&self.sessions).get(id).filter(|h| !h.log.is_suspended()).cloned();
        if let Some(h) = &handle {
            h.log.touch();
        }
        handle
    }

    /// Whether this replica held `id` and has left it to the store (it is
    /// stopping): the next holder answers for it.
    pub fn is_left(&self, id: &Uuid) -> bool {
        lock(&self.sessions).get(id).is_some_and(|h| h.log.is_suspended())
    }

    /// Starts a session: its planner session is built (first tables
    /// included) on its own thread, which then runs it. Returns once it is
    /// built, with its state before the first step, or why it could not be.
    /// A live-session permit, taken before a creation's body is parsed, so
    /// that a server at `max_live` refuses at once instead of parsing first.
    pub fn reserve(&self) -> Result<OwnedSemaphorePermit, StartError> {
        self.purge();
        self.live.clone().try_acquire_owned().map_err(|_| StartError::Overloaded)
    }

    /// `creation` is what the store keeps to build it again.
    pub async fn start(
        &self,
        request: CreateSession,
        creation: Creation,
        policy: Option<SessionPolicy>,
        permit: OwnedSemaphorePermit,
    ) -> Started {
        let id = Uuid::new_v4();
        self.spawn(id, request, Origin::New(creation), policy, permit).await
    }

    /// Takes up a session the store kept (built from its creation request,
    /// `request`), on a thread of its own as [`SessionHub::start`] does.
    pub async fn resume(
        &self,
        id: Uuid,
        request: CreateSession,
        taken_up: TakenUp,
        policy: Option<SessionPolicy>,
        permit: OwnedSemaphorePermit,
    ) -> Started {
        self.spawn(id, request, Origin::Stored(taken_up), policy, permit).await
    }

    async fn spawn(
        &self,
        id: Uuid,
        request: CreateSession,
        origin: Origin,
        policy: Option<SessionPolicy>,
        permit: OwnedSemaphorePermit,
    ) -> Started {
        let server = self.server.clone();
        let (commands, receiver) = mpsc::sync_channel(server.limits.command_queue);
        let (built_tx, built_rx) = oneshot::channel();
        std::thread::Builder::new()
            // Linux keeps 15 bytes of a thread's name: `session-` and the
            // id's first seven digits, so `top -H` tells sessions apart.
            .name(format!("session-{}", &id.simple().to_string()[..7]))
            .spawn(move || run_thread(server, id, (request, origin), policy, (commands, receiver), permit, built_tx))
            .map_err(|e| StartError::Thread(e.to_string()))?;
        let (handle, first) = built_rx.await.map_err(|_| StartError::Thread("it stopped while building".into()))??;
        lock(&self.sessions).insert(id, handle.clone());
        Ok((handle, first))
    }

    /// Waits until everything the sessions wrote is committed (at the end
    /// of a shutdown, after their threads have stopped).
    pub fn flush(&self, within: Duration) -> bool {
        self.server.writer.as_ref().is_none_or(|writer| writer.flush(within))
    }

    /// Why sessions cannot be created now: the store could not be opened,
    /// or it refuses writes.
    pub fn store_refusal(&self) -> Option<String> {
        if let Some(why) = self.store_unavailable() {
            return Some(why.to_owned());
        }
        self.writer().filter(|w| w.is_down()).map(|_| "it refuses writes".to_owned())
    }

    /// How many more sessions this server may run now.
    pub fn room(&self) -> usize {
        self.live.available_permits()
    }

    /// Sessions whose threads still run.
    pub fn live(&self) -> usize {
        self.server.limits.max_live - self.live.available_permits()
    }

    /// Drops ended sessions older than the retention, and past the
    /// `max_retained` most recently ended.
    fn purge(&self) {
        let (retention, max_retained) = (self.retention, self.server.limits.max_retained);
        let mut sessions = lock(&self.sessions);
        sessions.retain(|_, h| h.log.ended_at().is_none_or(|at| at.elapsed() < retention));
        // A session taken over by another replica is that replica's to answer.
        if !self.server.shutdown.is_begun() {
            sessions.retain(|_, h| !h.log.is_suspended());
        }
        let mut ended: Vec<(Instant, Uuid)> =
            sessions.iter().filter_map(|(&id, h)| Some((h.log.ended_at()?, id))).collect();
        if ended.len() > max_retained {
            ended.sort_unstable();
            for (_, id) in &ended[..ended.len() - max_retained] {
                sessions.remove(id);
            }
        }
    }
}

/// The planner's options for a session of `spec` whose policy observes
/// `observation` (none in `pibt`); None for settings the parser refuses.
pub fn session_options(
    limits: &SessionSettings,
    spec: &SessionSpec,
    observation: ObservationSpec,
) -> Option<SessionOptions> {
    spec.plan.options(observation, limits.table_cache_mb << 20).ok()
}

/// What a session may hold beside its planner, at its bounds: its event
/// window, its kept answers, its queued commands (their bound, and one
/// command of a whole body beyond it: one alone always fits), its run
/// record (one byte a robot a step) and its snapshots (the log's and the
/// actor's).
pub fn service_bytes(limits: &SessionSettings, robots: usize) -> u64 {
    use crate::planner::lifelong::Work;
    let snapshot = size_of::<Cell>() + size_of::<Heading>() + size_of::<Work>();
    let recorder = robots as u64 * limits.run_window_steps as u64;
    let kept = (limits.event_window_kb + limits.idempotency_kb + limits.command_queue_kb) as u64 * 1024;
    kept + limits.body_limit_bytes as u64 + recorder + (2 * robots * snapshot) as u64
}

/// The session thread: builds, reports back, runs, and holds the live
/// permit (and the live gauge) until the session ends. A panic while it
/// builds answers the creation 500; a panic while it runs ends the session
/// `failed` with an `ended` event, so followers and shutdown are not left
/// waiting on a thread that is gone.
fn run_thread(
    server: Arc<SessionServer>,
    id: Uuid,
    origin: (CreateSession, Origin),
    policy: Option<SessionPolicy>,
    channel: (SyncSender<Command>, mpsc::Receiver<Command>),
    permit: OwnedSemaphorePermit,
    built: oneshot::Sender<Started>,
) {
    let (built_tx, built_rx) = std::sync::mpsc::channel::<Arc<SessionHandle>>();
    let run_server = server.clone();
    let ran = std::panic::catch_unwind(AssertUnwindSafe(move || {
        let Some(actor) = build(&run_server, id, origin, policy, channel, built) else { return };
        let _ = built_tx.send(actor.handle.clone());
        let _live = GaugeHeld::new(&run_server.metrics.live_sessions);
        actor.run();
    }));
    drop(permit);
    let Err(panic) = ran else { return };
    let message = crate::service::layers::panic_message(panic.as_ref());
    tracing::error!(session = %id, panic = %message, "a session's thread panicked; the session ended failed");
    server.metrics.panics.with_label_values(&["session"]).inc();
    // Before it was built, the creation's reply channel was dropped in the
    // unwinding: the client gets a 500 from `start`.
    if let Ok(handle) = built_rx.try_recv() {
        actor::fail_after_panic(&server, &handle);
    }
    // Not taken up again by the next process (it would fail the same way).
    if let Some(writer) = &server.writer {
        writer.submit(vec![Write::End { id }], Box::new(|| {}));
    }
}

/// Where a session comes from (beside its creation request): a new one, with
/// what the store is to keep of its creation, or the store.
enum Origin {
    New(Creation),
    Stored(TakenUp),
}

/// What the store kept of a session after its creation request.
pub struct TakenUp {
    /// Its latest state and the journal entry it follows.
    pub state: Option<(u64, Kept)>,
    /// The entries after it, in order.
    pub entries: Vec<(u64, Entry)>,
}

/// Builds the planner's session and its actor, and answers `built`; None
/// when it could not be built (the answer says why) or the client went away.
/// A new session is in the store (its creation and its first tasks) before
/// it is answered; a stored one is taken up to where its journal ends.
fn build(
    server: &Arc<SessionServer>,
    id: Uuid,
    (request, origin): (CreateSession, Origin),
    policy: Option<SessionPolicy>,
    (commands, receiver): (SyncSender<Command>, mpsc::Receiver<Command>),
    built: oneshot::Sender<Started>,
) -> Option<Actor> {
    let CreateSession { grid, robots, starts, tasks, spec } = request;
    let observation = policy.as_ref().map_or(NO_OBSERVATION, |p| p.spec());
    let limits = &server.limits;
    let Some(options) = session_options(limits, &spec, observation) else {
        // The request parser offers session modes only.
        let _ = built.send(Err(StartError::Thread(format!("{} does not plan sessions", spec.plan.mode))));
        return None;
    };
    let pool = tasks.len();
    let kept = match &origin {
        Origin::Stored(taken_up) => taken_up.state.as_ref(),
        Origin::New(_) => None,
    };
    let made = match kept {
        Some((_, kept)) => Session::restore(grid.clone(), tasks, pool, options, kept.session.clone())
            .map_err(|e| StartError::Thread(format!("its stored state does not fit it: {e}"))),
        None => Session::new(grid.clone(), &starts, tasks, pool, options).map_err(StartError::from),
    };
    let mut session = match made {
        Ok(s) => s,
        Err(e) => {
            let _ = built.send(Err(e));
            return None;
        }
    };
    if matches!(origin, Origin::New(_)) {
        // The first tables within `prepare_seconds` (a pod's grace outlasts
        // it); robots still without theirs get them on the first steps, as
        // any robot given a new goal does.
        session.prepare_by(Some(Instant::now() + Duration::from_secs_f64(limits.prepare_seconds)));
    }
    let mut checker = StepChecker::new(&grid);
    if let Err(v) = checker.check_initial(&grid, session.positions()) {
        // The parser refuses shared and blocked starts, and a state's
        // positions were checked as it was restored: this is a bug.
        let _ = built.send(Err(StartError::Thread(format!("the positions failed the validator: {v}"))));
        return None;
    }
    let status = match kept {
        Some((_, k)) if k.paused => Status::Paused,
        Some(_) => Status::Running,
        None if spec.start_paused => Status::Paused,
        None => Status::Running,
    };
    let (seq, goals_reached, overruns) = kept.map_or((0, 0, 0), |(_, k)| (k.seq, k.goals_reached, k.overruns));
    let first = actor::snapshot_of(&session, status, goals_reached, overruns);
    let log = Arc::new(EventLog::after(seq, first, limits.event_window_steps, limits.event_window_kb << 10));
    let answers = once::Answers::new(limits.idempotency_keys, limits.idempotency_kb << 10);
    let keyed: std::collections::VecDeque<_> =
        kept.map(|(_, k)| k.answers.iter().cloned().collect()).unwrap_or_default();
    for (stamp, answer) in &keyed {
        answers.remember(stamp, answer.clone());
    }
    let final_run = Mutex::new(None);
    let queued = QueuedBytes::new(limits.command_queue_kb << 10);
    let left = Default::default();
    let handle = Arc::new(SessionHandle { id, grid, robots, spec, log, answers, final_run, commands, queued, left });
    let recorder = RunRecorder::new(&session, limits.run_window_steps);
    let next_index = match &origin {
        Origin::Stored(s) => {
            s.entries.last().map(|(i, _)| i + 1).or(s.state.as_ref().map(|(after, _)| after + 1)).unwrap_or(1)
        }
        Origin::New(_) => 1,
    };
    let journal = Journal::new(id, server.writer.clone(), limits.snapshot_steps, next_index);
    let mut actor = Actor {
        server: server.clone(),
        handle: handle.clone(),
        published: session.positions().to_vec(),
        published_headings: session.headings().map(<[Heading]>::to_vec).unwrap_or_default(),
        session,
        policy,
        commands: receiver,
        checker,
        status,
        goals_reached,
        overruns,
        recorder,
        journal,
        seq,
        keyed,
        paused_for_store: kept.is_some_and(|(_, k)| k.paused_for_store),
        unstored_steps: 0,
    };
    match origin {
        Origin::New(creation) => {
            actor.journal.create(vec![Write::Create { id, creation }]);
            let assigned = actor.session.initial_assignments();
            let events =
                assigned.iter().map(|&(robot, task)| SessionEvent::TaskAssigned { t: 0, robot, task }).collect();
            actor.commit(Some(Entry::Prepared { assigned }), events, || {});
            if !actor.journal.wait(Duration::from_secs_f64(limits.prepare_seconds)) {
                let message = "the session store did not take the new session in time".to_owned();
                let _ = built.send(Err(StartError::StoreUnavailable(message)));
                return None;
            }
        }
        Origin::Stored(taken_up) => {
            if let Err(e) = actor.replay(taken_up.entries) {
                let _ = built.send(Err(StartError::Thread(format!("its journal does not fit it: {e}"))));
                return None;
            }
        }
    }
    // Err: the client went away before the session was built.
    built.send(Ok((handle.clone(), handle.log.snapshot()))).ok()?;
    Some(actor)
}
