//! The thread that runs one session: it owns the planner's [`Session`],
//! takes commands between steps, steps on the session's clock, checks every
//! step with the core validator, and publishes what happened to the
//! session's [`EventLog`]. One thread per session, so a step never waits for
//! another session, a plan, or the async runtime.

use crate::core::grid::Cell;
use crate::core::motion::Heading;
use crate::core::validator::StepChecker;
use crate::planner::lifelong::record::RunRecorder;
use crate::planner::lifelong::resume::TakenStep;
use crate::planner::lifelong::tasks::Errands;
use crate::planner::lifelong::{PositionReport, Session, SessionError, StepReport};
use crate::policy::BatchPolicy;
use crate::service::session::journal::{Entry, Journal, Kept};
use crate::service::session::log::EventLog;
use crate::service::session::once::Stamp;
use crate::service::session::replies;
use crate::service::session::session_events::{
    EndReason, SessionEvent, Snapshot, Status, STORE_AVAILABLE, STORE_UNAVAILABLE,
};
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

/// Robots that moved (or turned) and where to, with their headings in the
/// rotation model.
type Moves = (Vec<(usize, Cell)>, Option<Vec<Heading>>);

/// What a client asks of a running session.
pub enum Command {
    /// Per robot, its goal or None; the reply lists the tasks given back.
    /// Each command that changes the fleet carries its idempotency key (if
    /// any) for the journal.
    Goals(Vec<(usize, Option<Cell>)>, Option<Stamp>, Reply<Result<Vec<usize>, CommandError>>),
    Tasks(Vec<Errands>, Option<Stamp>, Reply<Result<std::ops::Range<usize>, CommandError>>),
    /// The reply lists the robots whose goal or task was dropped (moved out of its reach).
    Positions(Vec<PositionReport>, Option<Stamp>, Reply<Result<Vec<usize>, CommandError>>),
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
            Command::Goals(goals, ..) => size_of_val(goals.as_slice()),
            Command::Tasks(tasks, ..) => tasks.iter().map(|t| size_of_val(t) + size_of_val(t.as_slice())).sum(),
            Command::Positions(reports, ..) => size_of_val(reports.as_slice()),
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
    pub journal: Journal,
    /// The last event's number once what was committed is published.
    pub seq: u64,
    /// The answers of the last keyed commands applied (at most
    /// `sessions.idempotency_keys`), for the states the journal writes.
    pub keyed: std::collections::VecDeque<(Stamp, serde_json::Value)>,
    /// Paused by the server because the store refused writes (it resumes
    /// the session when the store is back).
    pub paused_for_store: bool,
    /// Steps taken since the store began refusing writes.
    pub unstored_steps: usize,
}

/// How a session's thread stops.
enum Stop {
    Ended(EndReason),
    /// The server is shutting down and the store keeps the session: it is
    /// taken up again by the next process (or another replica), not ended.
    Suspended,
    /// Another replica has taken the session over (this one's lease ran
    /// out): it steps the session from what was durable; this one stops.
    Lost,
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
        // A session taken up at its horizon (it reached it just before the
        // process stopped) ends at once.
        if self.spec().horizon.is_some_and(|h| self.session.t() as u64 >= h) {
            return self.end(EndReason::Horizon, None);
        }
        let reason = 'run: loop {
            if self.journal.lost() {
                break Stop::Lost;
            }
            if self.server.shutdown.is_begun() {
                break match self.journal.is_durable() {
                    true => Stop::Suspended,
                    false => Stop::Ended(EndReason::ShuttingDown),
                };
            }
            if idle_limit > 0.0 && self.log().idle_seconds() > idle_limit {
                break Stop::Ended(EndReason::Idle);
            }
            self.watch_store();
            // The commands waiting now, a bounded number, so that a flood of
            // them cannot hold the next step back.
            for _ in 0..COMMANDS_PER_STEP {
                let Ok(command) = self.commands.try_recv() else { break };
                if let Some(reason) = self.apply(command) {
                    break 'run Stop::Ended(reason);
                }
            }
            let now = Instant::now();
            let clock = self.spec().clock;
            if self.status == Status::Running && (clock == Clock::Fast || now >= due) {
                // The next step is one period after this one starts: a late
                // step does not bring a burst of steps to catch up.
                due = due.max(now) + period;
                if let Some(reason) = self.step() {
                    break Stop::Ended(reason);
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
                        break Stop::Ended(reason);
                    }
                }
                // The handle this actor holds keeps a sender alive, so this
                // cannot happen while it runs; were it to, nobody could reach it.
                Err(RecvTimeoutError::Disconnected) => break Stop::Ended(EndReason::Ended),
                Err(RecvTimeoutError::Timeout) => {}
            }
        };
        match reason {
            Stop::Ended(reason) => self.end(reason, None),
            Stop::Suspended => {
                self.handle.leave();
                self.suspend();
            }
            Stop::Lost => {
                self.handle.leave();
                tracing::warn!(session = %self.handle.id, t = self.session.t(), "session taken over by another replica; stopped here");
                self.handle.log.suspend();
            }
        }
    }

    /// Leaves the session to the next process or replica: its state written
    /// (so that taking it up replays nothing) and its lease let go, then its
    /// streams closed without an `ended` event, so that their clients
    /// reconnect with `Last-Event-ID` (to whichever replica holds it next).
    fn suspend(&mut self) {
        let kept = self.kept();
        let bytes = self.journal.record(None, Some(&kept), || {});
        self.count_state(bytes);
        let log = self.handle.log.clone();
        self.journal.release(move || log.suspend());
        tracing::info!(session = %self.handle.id, t = self.session.t(), "session left to the store for the next holder");
    }

    /// Applies a command between steps; Some when it ends the session.
    fn apply(&mut self, command: Command) -> Option<EndReason> {
        self.handle.queued.give_back(command.bytes());
        self.log().touch();
        match command {
            // Each reply goes after the publish (and after the journal has
            // the command), so that a client reading the state once answered
            // sees what its command did, and a crash cannot take back a
            // command that was answered.
            Command::Goals(goals, key, reply) => {
                let result = self.apply_goals(&goals, key.clone());
                let entry = result.is_ok().then(|| Entry::goals(&goals, key));
                self.commit(entry, Vec::new(), move || {
                    let _ = reply.send(result);
                });
            }
            Command::Tasks(tasks, key, reply) => {
                let entry = Entry::tasks(&tasks, key.clone());
                let result = self.apply_tasks(tasks, key);
                self.commit(result.is_ok().then_some(entry), Vec::new(), move || {
                    let _ = reply.send(result);
                });
            }
            Command::Positions(reports, key, reply) => {
                let (result, reported) = self.apply_positions(&reports, key.clone());
                let entry = result.is_ok().then(|| Entry::positions(&reports, key));
                self.commit(entry, reported, move || {
                    let _ = reply.send(result);
                });
            }
            Command::Pause(reply) => {
                let paused = self.pause();
                self.commit(paused.as_ref().map(|_| Entry::Paused), paused.into_iter().collect(), move || {
                    let _ = reply.send(());
                });
            }
            Command::Resume(reply) => {
                let resumed = self.resume();
                self.commit(resumed.as_ref().map(|_| Entry::Resumed), resumed.into_iter().collect(), move || {
                    let _ = reply.send(());
                });
            }
            Command::End(reply) => {
                self.end(EndReason::Ended, None);
                self.journal.record(None, None, move || {
                    let _ = reply.send(());
                });
                return Some(EndReason::Ended);
            }
            Command::Run(reply) => {
                let _ = reply.send(Box::new(self.recorder.clone()));
            }
        }
        None
    }

    // The commands that change the fleet, the same live and replayed: each
    // keeps its answer for its idempotency key (`remember`).

    fn apply_goals(&mut self, goals: &[(usize, Option<Cell>)], key: Option<Stamp>) -> Result<Vec<usize>, CommandError> {
        let released = self.session.set_goals(goals)?;
        self.remember(key, || replies::goals(&released));
        Ok(released)
    }

    fn apply_tasks(&mut self, tasks: Vec<Errands>, key: Option<Stamp>) -> Result<std::ops::Range<usize>, CommandError> {
        let ids = self.post_tasks(tasks)?;
        self.remember(key, || replies::tasks(ids.clone()));
        Ok(ids)
    }

    fn apply_positions(
        &mut self,
        reports: &[PositionReport],
        key: Option<Stamp>,
    ) -> (Result<Vec<usize>, CommandError>, Vec<SessionEvent>) {
        let (result, reported) = self.report_positions(reports);
        if let Ok(dropped) = &result {
            let handle = self.handle.clone();
            self.remember(key, || replies::positions(reports.len(), dropped, &handle.robots));
        }
        (result, reported)
    }

    /// Posts tasks within the session's limits on open tasks and errands.
    fn post_tasks(&mut self, tasks: Vec<Errands>) -> Result<std::ops::Range<usize>, CommandError> {
        let limits = &self.server.limits;
        let (max, max_errands) = (limits.max_open_tasks, limits.max_errands);
        let total = self.session.open_tasks() + tasks.len();
        let posted_errands: usize = tasks.iter().map(Vec::len).sum();
        let total_errands = self.session.errands_held() + posted_errands;
        if total > max {
            Err(CommandError::TooManyOpenTasks { posted: tasks.len(), total, max })
        } else if total_errands > max_errands {
            Err(CommandError::TooManyErrands { posted: posted_errands, total: total_errands, max: max_errands })
        } else {
            self.session.post_tasks(tasks).map_err(CommandError::from)
        }
    }

    /// Puts robots where reported; the `reported` event of their moves.
    fn report_positions(
        &mut self,
        reports: &[PositionReport],
    ) -> (Result<Vec<usize>, CommandError>, Vec<SessionEvent>) {
        let t = self.session.t();
        let result = self.session.report_positions(reports).map_err(CommandError::from);
        let (moved, headings) = self.moves_since_published();
        let reported = (!moved.is_empty()).then_some(SessionEvent::Reported { t, moved, headings });
        (result, reported.into_iter().collect())
    }

    /// A client's pause: the `paused` event, if the session was running
    /// (or paused by the server for its store: then it stays paused when
    /// the store is back).
    fn pause(&mut self) -> Option<SessionEvent> {
        (self.status == Status::Running || self.paused_for_store).then(|| {
            self.status = Status::Paused;
            self.paused_for_store = false;
            SessionEvent::Paused { t: self.session.t(), reason: None }
        })
    }

    /// A client's resume: the `resumed` event, if the session was paused.
    fn resume(&mut self) -> Option<SessionEvent> {
        (self.status == Status::Paused).then(|| {
            self.status = Status::Running;
            self.paused_for_store = false;
            self.unstored_steps = 0;
            SessionEvent::Resumed { t: self.session.t(), reason: None }
        })
    }

    /// The server's own pause, once the store has refused writes for
    /// `sessions.store_buffer_steps` steps: the session waits rather than
    /// run on with nothing durable (its `paused` event goes out with what
    /// waits, once the store takes it).
    fn pause_for_store(&mut self) -> Option<SessionEvent> {
        (self.status == Status::Running).then(|| {
            self.status = Status::Paused;
            self.paused_for_store = true;
            SessionEvent::Paused { t: self.session.t(), reason: Some(STORE_UNAVAILABLE) }
        })
    }

    /// The server's own resume, of a session it paused, once the store is back.
    fn resume_for_store(&mut self) -> Option<SessionEvent> {
        (self.paused_for_store && self.status == Status::Paused).then(|| {
            self.status = Status::Running;
            self.paused_for_store = false;
            self.unstored_steps = 0;
            SessionEvent::Resumed { t: self.session.t(), reason: Some(STORE_AVAILABLE) }
        })
    }

    /// Pauses or resumes the session as its store refuses or takes writes.
    fn watch_store(&mut self) {
        if self.journal.store_down() {
            if self.unstored_steps >= self.server.limits.store_buffer_steps {
                if let Some(paused) = self.pause_for_store() {
                    tracing::warn!(session = %self.handle.id, t = self.session.t(), "the session store refuses writes: session paused");
                    self.commit(Some(Entry::StorePaused), vec![paused], || {});
                }
            }
        } else {
            self.unstored_steps = 0;
            if let Some(resumed) = self.resume_for_store() {
                tracing::info!(session = %self.handle.id, t = self.session.t(), "the session store takes writes again: session resumed");
                self.commit(Some(Entry::StoreResumed), vec![resumed], || {});
            }
        }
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
        let metrics = &self.server.metrics;
        metrics.session_step_duration.observe(report.seconds);
        metrics.session_tasks_done.inc_by(report.finished.len() as u64);
        metrics.session_goals_reached.inc_by(report.reached.len() as u64);
        if report.overran {
            metrics.session_overruns.inc();
        }
        self.settle_step(&report);
        if self.journal.store_down() {
            self.unstored_steps += 1;
        }
        let horizon = self.spec().horizon;
        (horizon.is_some_and(|h| t as u64 >= h)).then_some(EndReason::Horizon)
    }

    /// What follows a checked step, live or replayed: its record, its
    /// counts, its journal entry and its events.
    fn settle_step(&mut self, report: &StepReport) {
        self.recorder.record(&self.session, report);
        self.goals_reached += report.reached.len() as u64;
        self.overruns += report.overran as u64;
        let events = self.events_of(report);
        // The entry is made from the `step` event's moves, and only when
        // the journal writes it (not with the `memory` store, nor replaying).
        let entry = match (&events[0], self.journal.records()) {
            (SessionEvent::Step { moved, headings, .. }, true) => {
                let (t, seconds, overran) = (report.t, report.seconds, report.overran);
                Some(Entry::step(t, seconds, overran, moved, headings.as_deref(), &report.assigned))
            }
            _ => None,
        };
        self.commit(entry, events, || {});
    }

    /// Takes the session up from its journal's entries after its state:
    /// each put down as it was, its events published again under the
    /// numbers they had (so a follower's `Last-Event-ID` goes on), nothing
    /// written and nothing planned. Stops at the first entry that does not
    /// fit, naming it.
    pub fn replay(&mut self, entries: Vec<(u64, Entry)>) -> Result<(), String> {
        self.journal.set_replaying(true);
        let result = entries
            .into_iter()
            .try_for_each(|(index, entry)| self.replay_entry(entry).map_err(|e| format!("journal entry {index}: {e}")));
        self.journal.set_replaying(false);
        result
    }

    fn replay_entry(&mut self, entry: Entry) -> Result<(), String> {
        let cell = |c: u32| Cell(c);
        match entry {
            Entry::Prepared { assigned } => {
                self.session.give(&assigned).map_err(|e| e.to_string())?;
                let events = assigned.iter().map(|&(robot, task)| SessionEvent::TaskAssigned { t: 0, robot, task });
                self.commit(None, events.collect(), || {});
            }
            Entry::Step { t, seconds, overran, moved, headings, assigned } => {
                let moved: Vec<(usize, Cell)> = moved.into_iter().map(|(r, c)| (r, cell(c))).collect();
                let headings = headings
                    .map(|h| h.iter().map(|&i| Heading::ALL.get(i as usize).copied()).collect::<Option<Vec<_>>>())
                    .map(|h| h.ok_or("a heading that is not 0 to 3"))
                    .transpose()?;
                let before = self.session.positions().to_vec();
                let taken = TakenStep { t, moved: &moved, headings: headings.as_deref(), assigned: &assigned };
                let mut report = self.session.replay_step(taken).map_err(|e| e.to_string())?;
                self.checker
                    .check(self.session.grid(), t, &before, self.session.positions())
                    .map_err(|v| format!("step {t} fails the validator: {v}"))?;
                (report.seconds, report.overran) = (seconds, overran);
                self.settle_step(&report);
            }
            // A keyed command's answer is kept for its key again: a retry
            // sent to this process gets it and is not applied twice.
            Entry::Goals { goals, key } => {
                let goals: Vec<(usize, Option<Cell>)> = goals.into_iter().map(|(r, g)| (r, g.map(cell))).collect();
                self.apply_goals(&goals, key).map_err(|e| e.to_string())?;
                self.commit(None, Vec::new(), || {});
            }
            Entry::Tasks { tasks, key } => {
                let tasks = tasks.into_iter().map(|t| t.into_iter().map(cell).collect()).collect();
                self.apply_tasks(tasks, key).map_err(|e| e.to_string())?;
                self.commit(None, Vec::new(), || {});
            }
            Entry::Positions { reports, key } => {
                let reports: Vec<PositionReport> = reports
                    .into_iter()
                    .map(|(robot, at, by_hand)| PositionReport { robot, at: cell(at), by_hand })
                    .collect();
                let (result, reported) = self.apply_positions(&reports, key);
                result.map_err(|e| e.to_string())?;
                self.commit(None, reported, || {});
            }
            Entry::Paused | Entry::Resumed | Entry::StorePaused | Entry::StoreResumed => {
                let changed = match entry {
                    Entry::Paused => self.pause(),
                    Entry::Resumed => self.resume(),
                    Entry::StorePaused => self.pause_for_store(),
                    _ => self.resume_for_store(),
                };
                self.commit(None, changed.into_iter().collect(), || {});
            }
        }
        Ok(())
    }

    /// Keeps a keyed command's answer for its key: in the handle's answers
    /// (taking a session up; a live command's own try has claimed it) and
    /// in the actor's list that goes into each state, so that a key whose
    /// entry a state has dropped is still answered after a restart.
    fn remember(&mut self, key: Option<Stamp>, answer: impl FnOnce() -> serde_json::Value) {
        let Some(key) = key else { return };
        let answer = answer();
        self.handle.answers.remember(&key, answer.clone());
        self.keyed.push_back((key, answer));
        let limits = &self.server.limits;
        while self.keyed.len() > limits.idempotency_keys.max(1) {
            self.keyed.pop_front();
        }
    }

    /// What the store keeps of the session now (after what was committed).
    pub fn kept(&self) -> Kept {
        Kept {
            session: self.session.state(),
            seq: self.seq,
            paused: self.status == Status::Paused,
            paused_for_store: self.paused_for_store,
            goals_reached: self.goals_reached,
            overruns: self.overruns,
            answers: self.keyed.iter().cloned().collect(),
        }
    }

    /// Records `entry` (None: nothing to journal) with the session's state
    /// when one is due, and publishes `events`, then runs `then`, once the
    /// journal has it.
    pub(super) fn commit(
        &mut self,
        entry: Option<Entry>,
        events: Vec<SessionEvent>,
        then: impl FnOnce() + Send + 'static,
    ) {
        let publish = self.publication(events);
        let due = matches!(entry, Some(Entry::Step { .. })) && self.journal.state_due();
        let kept = due.then(|| self.kept());
        let bytes = self.journal.record(entry.as_ref(), kept.as_ref(), move || {
            publish();
            then();
        });
        self.count_state(bytes);
    }

    fn count_state(&self, bytes: Option<usize>) {
        if let Some(bytes) = bytes {
            self.server.metrics.store_state_bytes.observe(bytes as f64);
        }
    }

    /// The robots that moved (or turned) since the last event that moved
    /// robots, with their headings in the rotation model; from now on the
    /// published positions.
    fn moves_since_published(&mut self) -> Moves {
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

    /// The step's events, and its moves (with their headings) for the journal.
    /// The step's events, its `step` (the robots that moved) first.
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
        self.commit(None, vec![SessionEvent::Ended { t, reason, tasks_done, message }], || {});
        self.journal.end(|| {});
        tracing::info!(session = %self.handle.id, reason = reason.as_str(), t, tasks_done, "session ended");
    }

    /// Serializes `events` once, with a snapshot of the fleet now: their
    /// publication, to run once the journal has what they report.
    fn publication(&mut self, events: Vec<SessionEvent>) -> impl FnOnce() + Send + 'static {
        let (grid, robots) = (self.session.grid(), &self.handle.robots);
        let logged: Vec<_> =
            events.iter().map(|e| (e.t(), e.name(), Arc::<str>::from(e.to_json(grid, robots).to_string()))).collect();
        self.seq += logged.len() as u64;
        let (log, snapshot) = (self.handle.log.clone(), self.snapshot());
        move || log.publish(logged, snapshot)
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
