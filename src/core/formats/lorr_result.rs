//! Lifelong runs in the LoRR 2024 start kit's output layout (kit v2.1.2,
//! `CompetitionSystem.cpp::saveResults`, `TaskManager.cpp::to_json`), the
//! input of PlanViz (the competition's visualiser), read back by
//! `himap validate --lifelong`.
//!
//! The keys, in the kit's order: `actionModel`, `version` (`"2024 LoRR"`,
//! which PlanViz reads to pick its 2024 reader), `teamSize`,
//! `numTaskFinished`, `makespan` (as the kit counts it: the most steps any
//! robot spent holding a task), `numPlannerErrors`, `numScheduleErrors`,
//! `numEntryTimeouts`, `start`, `actualPaths`, `plannerPaths`,
//! `plannerTimes`, `errors`, `actualSchedule`, `plannerSchedule`,
//! `scheduleErrors`, `events`, `tasks`. Every step of ours went through the
//! session's own checks and out as planned, so `plannerPaths` and
//! `plannerSchedule` equal the actual ones and the error lists are empty.
//! The kit's documentation also lists `sumOfCost`; v2.1.2 does not write
//! it, and neither do we.
//!
//! - `start`: `[row, col, heading]` per robot (`"E"` in the grid model).
//! - `actualPaths`: per robot its actions, comma-separated. Grid model
//!   (`actionModel` `MAPF`, PlanViz's letters): `U` to the next row down
//!   (row + 1), `D` to the row above, `L` and `R` a column left and right,
//!   `W` a wait. Rotation model (`MAPF_T`, the kit's): `F` forward, `R` a
//!   clockwise and `C` a counter-clockwise quarter turn, `W` a wait
//!   ([`crate::core::motion`]). The kit writes `T` for a step its planner
//!   timed out on, when every robot waited: read as `W`.
//! - `actualSchedule`: per robot `s:task` for each change of its task,
//!   comma-separated, `task` -1 where it holds none. `s` is the step after
//!   the one the task was given at (the kit stamps a schedule proposed while
//!   planning step t with t + 1, the first step whose errand check reads
//!   it). As in the kit, every robot's list starts at `1:`, -1 there when
//!   it starts without a task (PlanViz cannot read an empty list).
//! - `events`: `[t, robot, task, next]` for each errand reached
//!   ([`ErrandEvent`]).
//! - `tasks`: `[id, t_revealed, [row, col, row, col, ...]]`, its errands in
//!   order.
//!
//! A window of a live session ([`crate::planner::lifelong::record`]) is
//! written the same way with its steps counted from the window's start, and
//! one key more, `himapFirstStep`: the session's step at the window's start
//! (PlanViz reads only the keys it knows).
//!
//! Reading ([`read`], [`from_json`]) takes the kit's files and ours, and
//! files from before this layout (events and tasks in the 2023 kit's
//! layout, as himap wrote them): those read the same, their events and
//! tasks left unread.

mod read;

pub use read::{from_json, read, RunFile};

use crate::core::grid::{Cell, Grid};
use crate::core::lifelong::{ErrandEvent, LifelongRun};
use crate::core::motion::{Pose, Turn};
use serde::Serialize;
use std::collections::HashMap;
use thiserror::Error;

/// The version string the 2024 kit writes.
pub const VERSION_2024: &str = "2024 LoRR";

#[derive(Debug, Error, PartialEq, Eq)]
pub enum ResultError {
    #[error("not JSON: {0}")]
    Json(String),
    #[error("`{field}`: {message}")]
    Field { field: String, message: String },
}

/// What a run file says beside the moves: timing and the counts it claims.
#[derive(Clone, Debug, Default)]
pub struct RunTimes {
    /// Seconds each step's planning took.
    pub planner_times: Vec<f64>,
    /// Steps whose planning overran the step budget.
    pub timeouts: usize,
}

/// A task as the file lists it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ListedTask {
    pub id: usize,
    /// The step from which it was open (in the file's step count).
    pub revealed: usize,
    pub errands: Vec<Cell>,
}

/// A run in the kit's layout, its fields in the kit's order (serialise it
/// with serde_json: a struct keeps its field order, a `Value` would not).
#[derive(Clone, Debug, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct ResultFile {
    pub action_model: &'static str,
    pub version: &'static str,
    pub team_size: usize,
    pub num_task_finished: usize,
    pub makespan: usize,
    pub num_planner_errors: usize,
    pub num_schedule_errors: usize,
    pub num_entry_timeouts: usize,
    pub start: Vec<(u32, u32, char)>,
    pub actual_paths: Vec<String>,
    pub planner_paths: Vec<String>,
    pub planner_times: Vec<f64>,
    /// The kit's `[robot, robot, step, message]` per invalid action: none here.
    pub errors: Vec<(i64, i64, usize, String)>,
    pub actual_schedule: Vec<String>,
    pub planner_schedule: Vec<String>,
    /// The kit's `[task, robot, robot, step, message]` per refused schedule: none here.
    pub schedule_errors: Vec<(i64, i64, i64, usize, String)>,
    pub events: Vec<[usize; 4]>,
    pub tasks: Vec<(usize, usize, Vec<u32>)>,
    /// A window's first step in its session; absent for a whole run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub himap_first_step: Option<usize>,
}

impl ResultFile {
    /// As a JSON value (its keys then sorted: for tests and inspection).
    pub fn to_value(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a result file is plain data")
    }
}

/// The letter of the grid-model move `from` → `to` (a wait, or one step to a neighbour).
fn letter(grid: &Grid, from: Cell, to: Cell) -> char {
    let (fr, fc) = grid.row_col(from);
    let (tr, tc) = grid.row_col(to);
    match (tr as i64 - fr as i64, tc as i64 - fc as i64) {
        (1, 0) => 'U',
        (-1, 0) => 'D',
        (0, -1) => 'L',
        (0, 1) => 'R',
        _ => 'W',
    }
}

/// The run in the kit's layout: its moves, its assignments, the errands it
/// claims reached (`run.claimed_errands`, none when absent) and `tasks`,
/// the tasks to list (every task the schedule or the events name must be
/// among them: PlanViz looks each up).
pub fn to_file(grid: &Grid, run: &LifelongRun, tasks: &[ListedTask], times: &RunTimes) -> ResultFile {
    let n = run.positions.first().map_or(0, Vec::len);
    let steps = run.positions.len().saturating_sub(1);
    let start = (0..n)
        .map(|r| {
            let (row, col) = grid.row_col(run.positions[0][r]);
            (row, col, run.headings.as_ref().map_or('E', |h| h[0][r].letter()))
        })
        .collect();
    let paths: Vec<String> = (0..n).map(|r| path(grid, run, r)).collect();
    let schedule: Vec<String> = run.assignments.iter().map(|list| schedule_text(list)).collect();
    let events = run.claimed_errands.as_deref().unwrap_or(&[]);
    let errand_counts: HashMap<usize, usize> = tasks.iter().map(|t| (t.id, t.errands.len())).collect();
    let makespan = (0..n).map(|r| busy_steps(r, run, events, &errand_counts, steps)).max().unwrap_or(0);
    let task_list = tasks
        .iter()
        .map(|t| {
            let cells = t.errands.iter().flat_map(|&c| <[u32; 2]>::from(grid.row_col(c))).collect();
            (t.id, t.revealed, cells)
        })
        .collect();
    ResultFile {
        action_model: if run.headings.is_some() { "MAPF_T" } else { "MAPF" },
        version: VERSION_2024,
        team_size: n,
        num_task_finished: run.claimed_finished,
        makespan,
        num_planner_errors: 0,
        num_schedule_errors: 0,
        num_entry_timeouts: times.timeouts,
        start,
        planner_paths: paths.clone(),
        actual_paths: paths,
        planner_times: times.planner_times.clone(),
        errors: Vec::new(),
        planner_schedule: schedule.clone(),
        actual_schedule: schedule,
        schedule_errors: Vec::new(),
        events: events.iter().map(|e| [e.t, e.robot, e.task, e.next]).collect(),
        tasks: task_list,
        himap_first_step: None,
    }
}

/// Robot `r`'s actions, comma-separated.
fn path(grid: &Grid, run: &LifelongRun, r: usize) -> String {
    let letters: Vec<String> = (1..run.positions.len())
        .map(|t| {
            let (from, to) = (run.positions[t - 1][r], run.positions[t][r]);
            match &run.headings {
                None => letter(grid, from, to),
                Some(h) => Pose::new(from, h[t - 1][r]).turn_to(grid, Pose::new(to, h[t][r])).map_or('?', Turn::letter),
            }
            .to_string()
        })
        .collect();
    letters.join(",")
}

/// One robot's `step:task` list. The kit records every robot's schedule at
/// its first step, so a robot given nothing at step 0 starts with `1:-1`.
fn schedule_text(list: &[(usize, Option<usize>)]) -> String {
    let task_text = |task: Option<usize>| task.map_or("-1".to_string(), |k| k.to_string());
    let given_at_start = list.first().is_some_and(|&(t, _)| t == 0);
    let lead = (!given_at_start).then_some((0, None));
    lead.iter().chain(list).map(|&(t, task)| format!("{}:{}", t + 1, task_text(task))).collect::<Vec<_>>().join(",")
}

/// The steps robot `r` moved holding a task, as the kit counts a robot's
/// cost: from the step it is given one (before that step's move) to the
/// step it finishes it or gives it up.
fn busy_steps(
    r: usize,
    run: &LifelongRun,
    events: &[ErrandEvent],
    errand_counts: &HashMap<usize, usize>,
    steps: usize,
) -> usize {
    // Finishing comes after the move into a step, changes before the move from it.
    let finishes = events.iter().filter(|e| e.robot == r && errand_counts.get(&e.task) == Some(&e.next));
    let mut marks: Vec<(usize, u8, bool)> = finishes.map(|e| (e.t, 0, false)).collect();
    marks.extend(run.assignments[r].iter().map(|&(t, task)| (t, 1, task.is_some())));
    marks.sort_by_key(|&(t, order, _)| (t, order));
    let (mut busy, mut since) = (0, None);
    for (t, _, holds) in marks {
        let t = t.min(steps);
        match (since, holds) {
            (None, true) => since = Some(t),
            (Some(s), false) => {
                busy += t - s;
                since = None;
            }
            _ => {}
        }
    }
    busy + since.map_or(0, |s| steps - s)
}

#[cfg(test)]
mod tests;
