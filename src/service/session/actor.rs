//! The thread that runs one session: it owns the planner's [`Session`],
//! takes commands between steps, steps on the session's clock, checks every
//! step with the core validator, and publishes what happened to the
//! session's [`EventLog`]. One thread per session, so a step never waits for
//! another session, a plan, or the async runtime.

use crate::core::grid::Cell;
use crate::core::motion::Heading;
use crate::core::validator::StepChecker;
use crate::planner::lifelong::record::RunRecorder;
use crate::planner::lifelong::tasks::Errands;
use crate::planner::lifelong::{PositionReport, Session, SessionError, StepReport};
use crate::policy::BatchPolicy;
use crate::service::session::log::EventLog;
use crate::service::session::session_events::{EndReason, SessionEvent, Snapshot, Status};
use crate::service::session::session_request::{Clock, SessionSpec};
use crate::service::session::SessionHandle;
use crate::service::session::SessionServer;
use crate::service::source::SessionPolicy;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::oneshot;

/// The longest the thread waits before it looks at shutdown and idleness again.
const POLL: Duration = Duration::from_millis(100);

/// Commands applied at most between two steps (the rest wait for the next gap).
const COMMANDS_PER_STEP: usize = 64;

type Reply<T> = oneshot::Sender<T>;

/// What a client asks of a running session.
pub enum Command {
    /// Per robot, its goal or None; the reply lists the tasks given back.
    Goals(Vec<(usize, Option<Cell>)>, Reply<Result<Vec<usize>, CommandError>>),
    Tasks(Vec<Errands>, Reply<Result<std::ops::Range<usize>, CommandError>>),
    /// The reply lists the robots whose goal or task was dropped (moved out of its reach).
    Positions(Vec<PositionReport>, Reply<Result<Vec<usize>, CommandError>>),
    Pause(Reply<()>),
    Resume(Reply<()>),
    End(Reply<()>),
    /// The run's last steps as recorded (a copy, to write off this thread).
    Run(Reply<Box<RunRecorder>>),
}

impl Command {
    /// Bytes the command holds beside itself while it waits in the queue.
    pub fn bytes(&self) -> usize {
        use std::mem::size_of_val;
        match self {
            Command::Goals(goals, _) => size_of_val(goals.as_slice()),
            Command::Tasks(tasks, _) => tasks.iter().map(|t| size_of_val(t) + size_of_val(t.as_slice())).sum(),
            Command::Positions(reports, _) => size_of_val(reports.as_slice()),
            Command::Pause(_) | Command::Resume(_) | Command::End(_) | Command::Run(_) => 0,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CommandError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error("{posted} tasks would make {total} open; a session holds at most {max}")]
    TooManyOpenTasks { posted: usize, total: usize, max: usize },
    #[error("{posted} errands would make {total} to do; a session holds at most {max}")]
    TooManyErrands { posted: usize, total: usize, max: usize },
}

pub struct Actor {
    pub server: Arc<SessionServer>,
    pub handle: Arc<SessionHandle>,
    pub session: Session,
    /// The model's policy (`shielded`); None in `pibt`.
    pub policy: Option<SessionPolicy>,
    pub commands: Receiver<Command>,
    /// Positions as the last event that moved robots left them, to send only moves.
    pub published: Vec<Cell>,
    /// The headings as last published (the rotation model; else empty).
    pub published_headings: Vec<Heading>,
    pub checker: StepChecker,
    pub status: Status,
    pub goals_reached: u64,
    pub overruns: u64,
    /// The last `sessions.run_window_steps` steps, for `GET /sessions/{id}/run`.
    pub recorder: RunRecorder,
}

impl Actor {
    fn spec(&self) -> &SessionSpec {
        &self.handle.spec
    }

    fn log(&self) -> &EventLog {
        &self.handle.log
    }

    /// Runs until the session ends; every path out publishes `ended`.
    pub fn run(mut self) {
        if self.spec().clock == Clock::Fast {
            yield_to_the_rest();
        }
        let period = Duration::from_secs_f64(self.spec().plan.step_seconds);
        let idle_limit = self.server.limits.idle_timeout_seconds;
        let mut due = Instant::now() + period;
        let reason = 'run: loop {
            if self.server.shutdown.is_begun() {
                break EndReason::ShuttingDown;
            }
            if idle_limit > 0.0 && self.log().idle_seconds() > idle_limit {
                break EndReason::Idle;
            }
            // The commands waiting now, a bounded number, so that a flood of
            // them cannot hold the next step back.
            for _ in 0..COMMANDS_PER_STEP {
                let Ok(command) = self.commands.try_recv() else { break };
                if let Some(reason) = self.apply(command) {
                    break 'run reason;
                }
            }
            let now = Instant::now();
            let clock = self.spec().clock;
            if self.status == Status::Running && (clock == Clock::Fast || now >= due) {
                // The next step is one period after this one starts: a late
                // step does not bring a burst of steps to catch up.
                due = due.max(now) + period;
                if let Some(reason) = self.step() {
                    break reason;
                }
                continue;
            }
            let wait = match (self.status, clock) {
                (Status::Running, _) => due.saturating_duration_since(now).min(POLL),
                _ => POLL,
            };
            match self.commands.recv_timeout(wait) {
                Ok(command) => {
                    if let Some(reason) = self.apply(command) {
                        break reason;
                    }
                }
                // The handle this actor holds keeps a sender alive, so this
                // cannot happen while it runs; were it to, nobody could reach it.
                Err(RecvTimeoutError::Disconnected) => break EndReason::Ended,
                Err(RecvTimeoutError::Timeout) => {}
            }
        };
        self.end(reason, None);
    }

    /// Applies a command between steps; Some when it ends the session.
    fn apply(&mut self, command: Command) -> Option<EndReason> {
        self.handle.queued.give_back(command.bytes());
        self.log().touch();
        let t = self.session.t();
        match command {
            // Each reply goes after the publish, so that a client reading the
            // state once answered sees what its command did.
            Command::Goals(goals, reply) => {
                let result = self.session.set_goals(&goals).map_err(CommandError::from);
                self.publish(Vec::new());
                let _ = reply.send(result);
            }
            Command::Tasks(tasks, reply) => {
                let limits = &self.server.limits;
                let (max, max_errands) = (limits.max_open_tasks, limits.max_errands);
                let total = self.session.open_tasks() + tasks.len();
                let posted_errands: usize = tasks.iter().map(Vec::len).sum();
                let total_errands = self.session.errands_held() + posted_errands;
                let result = if total > max {
                    Err(CommandError::TooManyOpenTasks { posted: tasks.len(), total, max })
                } else if total_errands > max_errands {
                    Err(CommandError::TooManyErrands { posted: posted_errands, total: total_errands, max: max_errands })
                } else {
                    self.session.post_tasks(tasks).map_err(CommandError::from)
                };
                self.publish(Vec::new());
                let _ = reply.send(result);
            }
            Command::Positions(reports, reply) => {
                let result = self.session.report_positions(&reports).map_err(CommandError::from);
                let (moved, headings) = self.moves_since_published();
                let reported = (!moved.is_empty()).then_some(SessionEvent::Reported { t, moved, headings });
                self.publish(reported.into_iter().collect());
                let _ = reply.send(result);
            }
            Command::Pause(reply) => {
                if self.status == Status::Running {
                    self.status = Status::Paused;
                    self.publish(vec![SessionEvent::Paused { t }]);
                }
                let _ = reply.send(());
            }
            Command::Resume(reply) => {
                if self.status == Status::Paused {
                    self.status = Status::Running;
                    self.publish(vec![SessionEvent::Resumed { t }]);
                }
                let _ = reply.send(());
            }
            Command::End(reply) => {
                self.end(EndReason::Ended, None);
                let _ = reply.send(());
                return Some(EndReason::Ended);
            }
            Command::Run(reply) => {
                let _ = reply.send(Box::new(self.recorder.clone()));
            }
        }
        None
    }

    /// One step; Some when the session ends with it.
    fn step(&mut self) -> Option<EndReason> {
        let before = self.session.positions().to_vec();
        let policy = self.policy.as_mut().map(|p| p.as_mut() as &mut dyn BatchPolicy);
        let report = match self.session.step(policy) {
            Ok(report) => report,
            Err(e) => {
                tracing::error!(session = %self.handle.id, error = %e, "a session step failed");
                self.end(EndReason::Failed, Some(format!("step {} failed: {e}", self.session.t() + 1)));
                return Some(EndReason::Failed);
            }
        };
        let t = report.t;
        if let Err(v) = self.checker.check(self.session.grid(), t, &before, self.session.positions()) {
            tracing::error!(session = %self.handle.id, violation = %v, "a session step failed the validator");
            self.end(EndReason::Failed, Some(format!("step {t} failed the validator: {v}")));
            return Some(EndReason::Failed);
        }
        self.recorder.record(&self.session, &report);
        let events = self.events_of(&report);
        let metrics = &self.server.metrics;
        metrics.session_step_duration.observe(report.seconds);
        metrics.session_tasks_done.inc_by(report.finished.len() as u64);
        metrics.session_goals_reached.inc_by(report.reached.len() as u64);
        self.goals_reached += report.reached.len() as u64;
        if report.overran {
            self.overruns += 1;
            metrics.session_overruns.inc();
        }
        self.publish(events);
        let horizon = self.spec().horizon;
        (horizon.is_some_and(|h| t as u64 >= h)).then_some(EndReason::Horizon)
    }

    /// The robots that moved (or turned) since the last event that moved
    /// robots, with their headings in the rotation model; from now on the
    /// published positions.
    fn moves_since_published(&mut self) -> (Vec<(usize, Cell)>, Option<Vec<Heading>>) {
        let positions = self.session.positions();
        let headings = self.session.headings();
        // A robot that turned has moved too, in the rotation model.
        let turned = |r: usize| headings.is_some_and(|h| h[r] != self.published_headings[r]);
        let moved: Vec<(usize, Cell)> = (0..positions.len())
            .filter(|&r| positions[r] != self.published[r] || turned(r))
            .map(|r| (r, positions[r]))
            .collect();
        let moved_headings = headings.map(|h| moved.iter().map(|&(r, _)| h[r]).collect());
        self.published.copy_from_slice(positions);
        if let Some(h) = headings {
            self.published_headings.copy_from_slice(h);
        }
        (moved, moved_headings)
    }

    fn events_of(&mut self, report: &StepReport) -> Vec<SessionEvent> {
        let t = report.t;
        let (moved, headings) = self.moves_since_published();
        let positions = self.session.positions();
        let mut events = vec![SessionEvent::Step { t, seconds: report.seconds, moved, headings }];
        events.extend(report.reached.iter().map(|&robot| SessionEvent::GoalReached { t, robot, at: positions[robot] }));
        events.extend(report.finished.iter().map(|&(robot, task)| SessionEvent::TaskDone { t, robot, task }));
        events.extend(report.assigned.iter().map(|&(robot, task)| SessionEvent::TaskAssigned { t, robot, task }));
        if report.overran {
            events.push(SessionEvent::Overrun { t, seconds: report.seconds, budget: self.spec().plan.step_seconds });
        }
        events
    }

    fn end(&mut self, reason: EndReason, message: Option<String>) {
        if matches!(self.status, Status::Ended(_)) {
            return;
        }
        self.status = Status::Ended(reason);
        // The run stays readable while the ended session is retained.
        *crate::service::lock(&self.handle.final_run) = Some(Arc::new(self.recorder.clone()));
        let t = self.session.t();
        let tasks_done = self.session.tasks_finished();
        self.server.metrics.sessions_ended.with_label_values(&[reason.as_str()]).inc();
        self.publish(vec![SessionEvent::Ended { t, reason, tasks_done, message }]);
        tracing::info!(session = %self.handle.id, reason = reason.as_str(), t, tasks_done, "session ended");
    }

    /// Serializes `events` once and publishes them with a fresh snapshot.
    pub(super) fn publish(&self, events: Vec<SessionEvent>) {
        let (grid, robots) = (self.session.grid(), &self.handle.robots);
        let logged =
            events.iter().map(|e| (e.t(), e.name(), Arc::<str>::from(e.to_json(grid, robots).to_string()))).collect();
        self.log().publish(logged, self.snapshot());
    }

    pub fn snapshot(&self) -> Snapshot {
        snapshot_of(&self.session, self.status, self.goals_reached, self.overruns)
    }
}

/// The fleet as `session` has it now (the log sets `seq`).
pub fn snapshot_of(session: &Session, status: Status, goals_reached: u64, overruns: u64) -> Snapshot {
    Snapshot {
        seq: 0,
        t: session.t(),
        status,
        positions: session.positions().to_vec(),
        headings: session.headings().map(<[Heading]>::to_vec),
        work: (0..session.num_robots()).map(|r| session.work(r)).collect(),
        tasks_known: session.tasks_known(),
        tasks_open: session.open_tasks(),
        tasks_done: session.tasks_finished(),
        goals_reached,
        overruns,
        tables: session.table_use(),
    }
}

/// Ends a session whose thread panicked: its last snapshot, marked ended
/// `failed`, and the `ended` event its followers wait for.
pub fn fail_after_panic(server: &SessionServer, handle: &SessionHandle) {
    let mut last = (*handle.log.snapshot()).clone();
    if matches!(last.status, Status::Ended(_)) {
        return;
    }
    last.status = Status::Ended(EndReason::Failed);
    // The panic's text is logged, not sent: it may name internals.
    let message = Some(format!("the session's planner failed at step {} (an internal error, logged)", last.t + 1));
    let ended = SessionEvent::Ended { t: last.t, reason: EndReason::Failed, tasks_done: last.tasks_done, message };
    let data = Arc::<str>::from(ended.to_json(&handle.grid, &handle.robots).to_string());
    server.metrics.sessions_ended.with_label_values(&[EndReason::Failed.as_str()]).inc();
    handle.log.publish(vec![(last.t, ended.name(), data)], last);
}

/// How much a `fast` session's thread yields: a simulation steps as fast as
/// it can, one core's worth, so on a small machine a few of them would leave
/// the async runtime (every client's requests) and the `realtime` sessions
/// (robots that move on a clock) only what the scheduler shares out evenly.
/// Its thread runs this much nicer than the server instead (at most 19),
/// so that those come first and a simulation takes what is left.
pub const FAST_NICE: i32 = 10;

/// Makes this thread [`FAST_NICE`] nicer than it is (Linux: per thread).
fn yield_to_the_rest() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: plain syscalls on this thread's own id.
        let tid = unsafe { libc::gettid() } as libc::id_t;
        // A failed read (-1, a valid nice too) leaves the thread 9: still nicer.
        let now = unsafe { libc::getpriority(libc::PRIO_PROCESS, tid) };
        let nicer = (now + FAST_NICE).min(19);
        if unsafe { libc::setpriority(libc::PRIO_PROCESS, tid, nicer) } != 0 {
            tracing::warn!(error = %std::io::Error::last_os_error(), "could not lower a fast session's priority");
        }
    }
}
