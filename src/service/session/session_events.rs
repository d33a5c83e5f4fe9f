//! What a session tells its clients: events (one per thing that happened,
//! serialized once when it happens, whatever the number of clients) and the
//! snapshot of the whole fleet that a client gets on connect and whenever it
//! has fallen out of the event window.
//!
//! Steps carry only the robots that moved since the last event that moved
//! robots, as columns, so a 10 000-robot fleet where a few hundred robots
//! move costs a few kilobytes a step. A position report's moves go out on
//! their own (`reported`), so that a follower checking each step's moves
//! with the validator never sees a robot carried by hand as a jump.

use crate::core::grid::{Cell, Grid};
use crate::core::motion::Heading;
use crate::planner::lifelong::{TableUse, Work};
use crate::service::session::session_request::RobotIndex;
use serde_json::{json, Value};
use std::sync::Arc;

/// Why the server paused a session itself: its store stopped taking writes
/// (it steps on for `sessions.store_buffer_steps`, then waits, rather than
/// run on with nothing durable).
pub const STORE_UNAVAILABLE: &str = "store_unavailable";
/// Why it resumed it: the store took the writes that waited.
pub const STORE_AVAILABLE: &str = "store_available";

/// Why a session ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EndReason {
    /// A client ended it (`DELETE /sessions/{id}`).
    Ended,
    /// It reached its horizon.
    Horizon,
    /// No request and no stream client for `sessions.idle_timeout_seconds`.
    Idle,
    ShuttingDown,
    /// A step failed the validator's check (a planner bug; never expected).
    Failed,
}

impl EndReason {
    pub fn as_str(self) -> &'static str {
        match self {
            EndReason::Ended => "ended",
            EndReason::Horizon => "horizon",
            EndReason::Idle => "idle",
            EndReason::ShuttingDown => "shutting_down",
            EndReason::Failed => "failed",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    Running,
    Paused,
    Ended(EndReason),
}

impl Status {
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Running => "running",
            Status::Paused => "paused",
            Status::Ended(_) => "ended",
        }
    }
}

/// One thing that happened, at step `t`.
#[derive(Clone, Debug, PartialEq)]
pub enum SessionEvent {
    /// `headings` (the rotation model) line up with `moved`, which then
    /// holds the robots that turned too.
    Step {
        t: usize,
        seconds: f64,
        moved: Vec<(usize, Cell)>,
        headings: Option<Vec<Heading>>,
    },
    /// Robots a position report put elsewhere than the plan had them,
    /// between steps (`t` is the step they follow), as `Step` carries them.
    Reported {
        t: usize,
        moved: Vec<(usize, Cell)>,
        headings: Option<Vec<Heading>>,
    },
    TaskAssigned {
        t: usize,
        robot: usize,
        task: usize,
    },
    TaskDone {
        t: usize,
        robot: usize,
        task: usize,
    },
    GoalReached {
        t: usize,
        robot: usize,
        at: Cell,
    },
    Overrun {
        t: usize,
        seconds: f64,
        budget: f64,
    },
    /// `reason`: None when a client asked; the server's own reason else
    /// ([`STORE_UNAVAILABLE`], [`STORE_AVAILABLE`]).
    Paused {
        t: usize,
        reason: Option<&'static str>,
    },
    Resumed {
        t: usize,
        reason: Option<&'static str>,
    },
    Ended {
        t: usize,
        reason: EndReason,
        tasks_done: usize,
        message: Option<String>,
    },
}

impl SessionEvent {
    /// The SSE event name.
    pub fn name(&self) -> &'static str {
        match self {
            SessionEvent::Step { .. } => "step",
            SessionEvent::Reported { .. } => "reported",
            SessionEvent::TaskAssigned { .. } => "task_assigned",
            SessionEvent::TaskDone { .. } => "task_done",
            SessionEvent::GoalReached { .. } => "goal_reached",
            SessionEvent::Overrun { .. } => "overrun",
            SessionEvent::Paused { .. } => "paused",
            SessionEvent::Resumed { .. } => "resumed",
            SessionEvent::Ended { .. } => "ended",
        }
    }

    pub fn t(&self) -> usize {
        match *self {
            SessionEvent::Step { t, .. }
            | SessionEvent::Reported { t, .. }
            | SessionEvent::TaskAssigned { t, .. }
            | SessionEvent::TaskDone { t, .. }
            | SessionEvent::GoalReached { t, .. }
            | SessionEvent::Overrun { t, .. }
            | SessionEvent::Paused { t, .. }
            | SessionEvent::Resumed { t, .. }
            | SessionEvent::Ended { t, .. } => t,
        }
    }

    /// The event's JSON data, robots by id and cells as `{x, y}`.
    pub fn to_json(&self, grid: &Grid, robots: &RobotIndex) -> Value {
        let id = |r: usize| robots.id(r);
        match self {
            SessionEvent::Step { t, seconds, moved, headings } => {
                json!({"t": t, "seconds": seconds, "moved": columns(grid, robots, moved, headings.as_deref())})
            }
            SessionEvent::Reported { t, moved, headings } => {
                json!({"t": t, "moved": columns(grid, robots, moved, headings.as_deref())})
            }
            SessionEvent::TaskAssigned { t, robot, task } | SessionEvent::TaskDone { t, robot, task } => {
                json!({"t": t, "robot": id(*robot), "task": task})
            }
            SessionEvent::GoalReached { t, robot, at } => json!({"t": t, "robot": id(*robot), "at": xy(grid, *at)}),
            SessionEvent::Overrun { t, seconds, budget } => json!({"t": t, "seconds": seconds, "budget": budget}),
            SessionEvent::Paused { t, reason } | SessionEvent::Resumed { t, reason } => match reason {
                Some(reason) => json!({"t": t, "reason": reason}),
                None => json!({"t": t}),
            },
            SessionEvent::Ended { t, reason, tasks_done, message } => {
                json!({"t": t, "reason": reason.as_str(), "tasks_done": tasks_done, "message": message})
            }
        }
    }
}

/// Moved robots as columns: ids, x, y and (the rotation model) headings.
fn columns(grid: &Grid, robots: &RobotIndex, moved: &[(usize, Cell)], headings: Option<&[Heading]>) -> Value {
    let (mut ids, mut xs, mut ys) = (Vec::new(), Vec::new(), Vec::new());
    for &(r, cell) in moved {
        let c = grid.coord(cell);
        ids.push(robots.id(r));
        xs.push(c.x);
        ys.push(c.y);
    }
    let mut columns = json!({"robots": ids, "x": xs, "y": ys});
    if let Some(h) = headings {
        columns["heading"] = h.iter().map(|h| h.letter().to_string()).collect();
    }
    columns
}

/// An event as it is kept and sent: its sequence number (the SSE id), name
/// and serialized data.
#[derive(Debug)]
pub struct Logged {
    pub seq: u64,
    pub t: usize,
    pub name: &'static str,
    pub data: Arc<str>,
}

/// The whole fleet after event `seq`.
#[derive(Clone, Debug)]
pub struct Snapshot {
    /// The last event this snapshot includes (0: none yet).
    pub seq: u64,
    pub t: usize,
    pub status: Status,
    pub positions: Vec<Cell>,
    /// In the rotation model.
    pub headings: Option<Vec<Heading>>,
    pub work: Vec<Work>,
    pub tasks_known: usize,
    pub tasks_open: usize,
    pub tasks_done: usize,
    pub goals_reached: u64,
    pub overruns: u64,
    pub tables: TableUse,
}

impl Snapshot {
    pub fn to_json(&self, grid: &Grid, robots: &RobotIndex) -> Value {
        let robots: Vec<Value> = self
            .positions
            .iter()
            .zip(&self.work)
            .enumerate()
            .map(|(r, (&cell, work))| {
                let c = grid.coord(cell);
                let mut robot = json!({"id": robots.id(r), "x": c.x, "y": c.y, "work": work_json(grid, *work)});
                if let Some(h) = &self.headings {
                    robot["heading"] = h[r].letter().to_string().into();
                }
                robot
            })
            .collect();
        let ended_reason = match self.status {
            Status::Ended(reason) => Some(reason.as_str()),
            _ => None,
        };
        json!({
            "t": self.t,
            "last_event_id": self.seq,
            "status": self.status.as_str(),
            "ended_reason": ended_reason,
            "tasks": {"known": self.tasks_known, "open": self.tasks_open, "done": self.tasks_done},
            "goals_reached": self.goals_reached,
            "overruns": self.overruns,
            "goal_tables": {"cached": self.tables.cached, "bytes": self.tables.bytes, "computed": self.tables.computed},
            "robots": robots,
        })
    }
}

fn work_json(grid: &Grid, work: Work) -> Value {
    match work {
        Work::Idle => json!({"kind": "idle"}),
        Work::Goal(goal) => json!({"kind": "goal", "goal": xy(grid, goal)}),
        Work::Task { task, errand } => json!({"kind": "task", "task": task, "errand": xy(grid, errand)}),
    }
}

fn xy(grid: &Grid, cell: Cell) -> Value {
    let c = grid.coord(cell);
    json!({"x": c.x, "y": c.y})
}
