//! Fleet sessions: robots that run all shift under one planner session each.
//!
//! `api` (called by `routes/sessions` and gRPC) parses a request
//! (`request::session`) and calls the
//! [`SessionHub`]: [`SessionHub::start`] builds the planner's session on a
//! thread of its own (`actor`), which from then on owns it, steps it and
//! writes what happened to the session's `log`; handlers send it
//! [`actor::Command`]s and read the log; `sse` streams the log to clients.
//! The hub keeps live sessions and, for `sessions.retention_seconds`, ended
//! ones (readable, no longer commandable).

pub mod actor;
pub mod api;
pub mod events;
pub mod log;
pub mod sse;

use crate::core::grid::Grid;
use crate::core::motion::Heading;
use crate::core::validator::StepChecker;
use crate::planner::lifelong::{Session, SessionError, SessionOptions};
use crate::planner::PlanSettings;
use crate::policy::observation::NO_OBSERVATION;
use crate::service::request::session::{CreateSession, Guides, RobotIndex, SessionSpec};
use crate::service::source::SessionPolicy;
use crate::service::state::AppState;
use crate::solvers::flow::FlowWeights;
use actor::{Actor, Command};
use events::{SessionEvent, Snapshot, Status};
use log::EventLog;
use std::collections::HashMap;
use std::sync::mpsc::{self, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;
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
    commands: Sender<Command>,
}

/// The session has ended: it takes no more commands.
#[derive(Debug, thiserror::Error)]
#[error("the session has ended")]
pub struct Ended;

impl SessionHandle {
    /// Sends a command built around its reply channel and waits for the
    /// reply (the thread takes commands between steps).
    pub async fn ask<T>(&self, command: impl FnOnce(oneshot::Sender<T>) -> Command) -> Result<T, Ended> {
        let (tx, rx) = oneshot::channel();
        self.commands.send(command(tx)).map_err(|_| Ended)?;
        rx.await.map_err(|_| Ended)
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
}

/// A started session and its state before the first step, or why it did not start.
pub type Started = Result<(Arc<SessionHandle>, Arc<Snapshot>), StartError>;

pub struct SessionHub {
    sessions: Mutex<HashMap<Uuid, Arc<SessionHandle>>>,
    live: Arc<Semaphore>,
    retention: Duration,
}

impl SessionHub {
    pub fn new(max_live: usize, retention: Duration) -> SessionHub {
        SessionHub { sessions: Mutex::new(HashMap::new()), live: Arc::new(Semaphore::new(max_live)), retention }
    }

    pub fn get(&self, id: &Uuid) -> Option<Arc<SessionHandle>> {
        self.purge();
        let handle = lock(&self.sessions).get(id).cloned();
        if let Some(h) = &handle {
            h.log.touch();
        }
        handle
    }

    /// Starts a session: its planner session is built (first tables
    /// included) on its own thread, which then runs it. Returns once it is
    /// built, with its state before the first step, or why it could not be.
    pub async fn start(&self, state: Arc<AppState>, request: CreateSession, policy: Option<SessionPolicy>) -> Started {
        self.purge();
        let permit = self.live.clone().try_acquire_owned().map_err(|_| StartError::Overloaded)?;
        let (commands, receiver) = mpsc::channel();
        let (built_tx, built_rx) = oneshot::channel();
        let id = Uuid::new_v4();
        std::thread::Builder::new()
            .name(format!("himap-session-{}", &id.simple().to_string()[..8]))
            .spawn(move || run_thread(state, id, request, policy, (commands, receiver), permit, built_tx))
            .map_err(|e| StartError::Thread(e.to_string()))?;
        let (handle, first) = built_rx.await.map_err(|_| StartError::Thread("it stopped while building".into()))??;
        lock(&self.sessions).insert(id, handle.clone());
        Ok((handle, first))
    }

    /// Drops ended sessions older than the retention.
    fn purge(&self) {
        let retention = self.retention;
        lock(&self.sessions).retain(|_, h| h.log.ended_at().is_none_or(|at| at.elapsed() < retention));
    }
}

/// The session thread: builds, reports back, runs, and holds the live
/// permit (and the live gauge) until the session ends.
fn run_thread(
    state: Arc<AppState>,
    id: Uuid,
    request: CreateSession,
    policy: Option<SessionPolicy>,
    (commands, receiver): (Sender<Command>, mpsc::Receiver<Command>),
    _permit: OwnedSemaphorePermit,
    built: oneshot::Sender<Started>,
) {
    let CreateSession { grid, robots, starts, tasks, spec } = request;
    let observation = policy.as_ref().map_or(NO_OBSERVATION, |p| p.spec());
    let Some(base) = SessionOptions::for_mode(spec.mode, &PlanSettings::default(), observation) else {
        // The request parser offers session modes only.
        let _ = built.send(Err(StartError::Thread(format!("{} does not plan sessions", spec.mode))));
        return;
    };
    let options = SessionOptions {
        step_seconds: spec.step_seconds,
        table_cache_bytes: state.settings.sessions.table_cache_mb << 20,
        seed: spec.seed,
        flow: match spec.guides {
            Guides::Flow => base.flow.or_else(|| Some(FlowWeights::default())),
            Guides::Off => None,
        },
        model: spec.action_model,
        ..base
    };
    let pool = tasks.len();
    let mut session = match Session::new(grid.clone(), &starts, tasks, pool, options) {
        Ok(s) => s,
        Err(e) => {
            let _ = built.send(Err(e.into()));
            return;
        }
    };
    session.prepare();
    let mut checker = StepChecker::new(&grid);
    if let Err(v) = checker.check_initial(&grid, &starts) {
        // The request parser refuses shared and blocked starts: this is a bug.
        let _ = built.send(Err(StartError::Thread(format!("the starts failed the validator: {v}"))));
        return;
    }
    let status = if spec.start_paused { Status::Paused } else { Status::Running };
    let first = actor::snapshot_of(&session, status, 0, 0);
    let log = Arc::new(EventLog::new(first, state.settings.sessions.event_window_steps));
    let handle = Arc::new(SessionHandle { id, grid, robots, spec, log, commands });
    let actor = Actor {
        state: state.clone(),
        handle: handle.clone(),
        published: session.positions().to_vec(),
        published_headings: session.headings().map(<[Heading]>::to_vec).unwrap_or_default(),
        session,
        policy,
        commands: receiver,
        checker,
        status,
        goals_reached: 0,
        overruns: 0,
    };
    let assigned: Vec<SessionEvent> = actor
        .session
        .initial_assignments()
        .into_iter()
        .map(|(robot, task)| SessionEvent::TaskAssigned { t: 0, robot, task })
        .collect();
    actor.publish(assigned);
    if built.send(Ok((handle.clone(), handle.log.snapshot()))).is_err() {
        return; // the client went away before the session was built
    }
    state.metrics.live_sessions.inc();
    actor.run();
    state.metrics.live_sessions.dec();
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
