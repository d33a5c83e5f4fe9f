//! A session's run in the LoRR kit's output layout
//! ([`crate::core::formats::lorr_result`]), so PlanViz can open it: a whole
//! run ([`RunRecord::to_file`], what `himap lifelong` writes), or the last
//! steps of a live one ([`RunRecorder`], what `GET /sessions/{id}/run`
//! answers).
//!
//! A recorder keeps one byte per robot per step for the moves, the
//! assignment changes and errands reached in its window, the errands of the
//! tasks the window names, and a few values per robot; [`RunRecorder::bytes`]
//! says how much, so a service can report and bound it.
//!
//! A window's file counts steps from the window's start: its `start` is
//! where robots stood (and faced) then, a task held then is listed as given
//! at step 0, and `himapFirstStep` is the session's step at the window's
//! start, so step `t` of the file is the session's step
//! `himapFirstStep + t`. A task already under way at the window's start is
//! listed with the errands left to do, and its errand events count from
//! there. Headings at a window's start need not face east, so the replay
//! (which checks the LoRR start) takes a window only in the grid model.
//!
//! The recorder sees only where robots stand after each step, so a
//! position a controller reports between steps shows as part of the next
//! step's move. What the layout cannot show starts the window over at the
//! step it happens: a robot further than one action from where the recorder
//! last saw it, or a step the recorder was not given.

use super::tasks::Errands;
use super::{RunRecord, Session, StepReport};
use crate::core::formats::lorr_result::{self, ListedTask, ResultFile, RunTimes};
use crate::core::grid::{Action, Cell, Grid};
use crate::core::lifelong::{ErrandEvent, LifelongRun};
use crate::core::motion::{Heading, Pose, Turn};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::mem::size_of;
use std::sync::Arc;

impl RunRecord {
    /// The whole run in the kit's layout; `tasks` are the session's first
    /// tasks (the problem's), of which it lists those revealed.
    pub fn to_file(&self, grid: &Grid, tasks: &[Errands]) -> ResultFile {
        let listed: Vec<ListedTask> = self
            .revealed
            .iter()
            .enumerate()
            .filter_map(|(id, &revealed)| Some(ListedTask { id, revealed, errands: tasks.get(id)?.clone() }))
            .collect();
        let times = RunTimes { planner_times: self.step_seconds.clone(), timeouts: self.overruns };
        lorr_result::to_file(grid, &self.run, &listed, &times)
    }
}

/// One step of a window.
#[derive(Clone)]
struct Step {
    /// Assignment changes made at this step, before its move, in order.
    changes: Vec<(usize, Option<usize>)>,
    /// Each robot's action: an [`Action`] index (grid model) or a [`Turn`]
    /// index in [`Turn::ALL`] (rotation model).
    moves: Box<[u8]>,
    /// `(robot, task, reached)` after the move.
    errands: Vec<(usize, usize, usize)>,
    seconds: f64,
    overran: bool,
}

/// A task the window names: held at its start, or given in it.
#[derive(Clone)]
struct Named {
    errands: Errands,
    /// The session step it was revealed at (0 where the recorder did not see it).
    revealed: usize,
    /// Holds at the window's start and changes in the window that name it.
    mentions: usize,
}

/// The last `window` steps of a session, fed after each step. A clone is
/// what a reader takes away to write the file off the session's thread.
#[derive(Clone)]
pub struct RunRecorder {
    grid: Arc<Grid>,
    window: usize,
    /// The session's step at the window's start.
    first: usize,
    start: Vec<Cell>,
    start_headings: Option<Vec<Heading>>,
    /// Per robot, the task it held at the window's start and its errands reached by then.
    start_held: Vec<Option<(usize, usize)>>,
    /// Where robots stood at the last step recorded, and faced.
    now: Vec<Cell>,
    now_headings: Option<Vec<Heading>>,
    /// Per robot, the task it holds as recorded, and its errands reached.
    now_held: Vec<Option<(usize, usize)>>,
    steps: VecDeque<Step>,
    /// Changes made at the last step recorded, after its move: they go with the next move.
    pending: Vec<(usize, Option<usize>)>,
    tasks: BTreeMap<usize, Named>,
    /// Reveal steps of tasks seen revealed and not named yet.
    reveals: HashMap<usize, usize>,
    /// Tasks the session knew at the last step recorded: those after were posted since.
    known: usize,
}

impl RunRecorder {
    /// A recorder whose window starts at the session's current step and
    /// keeps at most `window_steps` steps.
    pub fn new(session: &Session, window_steps: usize) -> RunRecorder {
        let n = session.num_robots();
        let mut recorder = RunRecorder {
            grid: session.grid().clone(),
            window: window_steps,
            first: 0,
            start: Vec::new(),
            start_headings: None,
            start_held: vec![None; n],
            now: Vec::new(),
            now_headings: None,
            now_held: vec![None; n],
            steps: VecDeque::new(),
            pending: Vec::new(),
            tasks: BTreeMap::new(),
            reveals: HashMap::new(),
            known: session.tasks_known(),
        };
        recorder.restart(session);
        recorder
    }

    /// Starts the window over at the session's current step.
    fn restart(&mut self, session: &Session) {
        self.first = session.t();
        self.start = session.positions().to_vec();
        self.start_headings = session.headings().map(<[Heading]>::to_vec);
        self.now.clone_from(&self.start);
        self.now_headings.clone_from(&self.start_headings);
        self.known = session.tasks_known();
        self.steps.clear();
        self.pending.clear();
        self.tasks.clear();
        for r in 0..session.num_robots() {
            let held = session.held_task(r).map(|(task, errands, reached)| {
                self.name(task, errands);
                (task, reached)
            });
            self.start_held[r] = held;
            self.now_held[r] = held;
        }
    }

    /// Counts one more mention of `task`, keeping its errands.
    fn name(&mut self, task: usize, errands: &[Cell]) {
        let revealed = self.reveals.remove(&task).unwrap_or(0);
        let named =
            self.tasks.entry(task).or_insert_with(|| Named { errands: errands.to_vec(), revealed, mentions: 0 });
        named.mentions += 1;
    }

    fn unname(&mut self, task: usize) {
        if let Some(named) = self.tasks.get_mut(&task) {
            named.mentions -= 1;
            if named.mentions == 0 {
                self.tasks.remove(&task);
            }
        }
    }

    /// Records the step `report` describes, `session` as it left it.
    pub fn record(&mut self, session: &Session, report: &StepReport) {
        let t = report.t;
        let expected = self.first + self.steps.len() + 1;
        if t != expected || session.num_robots() != self.now.len() {
            return self.restart(session);
        }
        for id in self.known..session.tasks_known() {
            // Posted since the last step: open from this step's assignment on.
            self.reveals.insert(id, t);
        }
        self.known = session.tasks_known();
        for &task in &report.revealed {
            self.reveals.insert(task, t);
        }
        // What each robot held during this step's move: a robot given a task
        // after it was free, one that finished held that task.
        let mut during: Vec<Option<usize>> = (0..self.now.len()).map(|r| session.held_task(r).map(|h| h.0)).collect();
        for &(r, _) in &report.assigned {
            during[r] = None;
        }
        for &(r, task) in &report.finished {
            during[r] = Some(task);
        }
        // A change between the steps (a controller took a task back) was made before the move.
        for (r, &task) in during.iter().enumerate() {
            if task != self.now_held[r].map(|h| h.0) {
                if task.is_some() {
                    return self.restart(session);
                }
                self.pending.push((r, None));
                self.now_held[r] = None;
            }
        }
        let Some(moves) = self.moves_to(session.positions(), session.headings()) else {
            return self.restart(session);
        };
        for &(r, task, reached) in &report.errands {
            let finished = self.tasks.get(&task).is_none_or(|named| named.errands.len() == reached);
            self.now_held[r] = (!finished).then_some((task, reached));
        }
        let changes = std::mem::take(&mut self.pending);
        let step =
            Step { changes, moves, errands: report.errands.clone(), seconds: report.seconds, overran: report.overran };
        self.steps.push_back(step);
        for &(r, task) in &report.assigned {
            let Some((held, errands, _)) = session.held_task(r) else { continue };
            if held == task {
                self.name(task, errands);
                self.pending.push((r, Some(task)));
                self.now_held[r] = Some((task, 0));
            }
        }
        self.now.copy_from_slice(session.positions());
        if let (Some(now), Some(h)) = (self.now_headings.as_mut(), session.headings()) {
            now.copy_from_slice(h);
        }
        while self.steps.len() > self.window {
            self.slide();
        }
    }

    /// Each robot's action from where it was to `positions` (and
    /// `headings`); None when one is not a single action.
    fn moves_to(&self, positions: &[Cell], headings: Option<&[Heading]>) -> Option<Box<[u8]>> {
        let g = &self.grid;
        (0..self.now.len())
            .map(|r| match (&self.now_headings, headings) {
                (Some(was), Some(now)) => {
                    let turn = Pose::new(self.now[r], was[r]).turn_to(g, Pose::new(positions[r], now[r]))?;
                    Turn::ALL.iter().position(|&x| x == turn).map(|i| i as u8)
                }
                (None, None) => Action::between(g.coord(self.now[r]), g.coord(positions[r])).map(|a| a.index() as u8),
                _ => None,
            })
            .collect()
    }

    /// Where action `code` takes robot `r` from `at` (facing `heading`).
    fn apply(&self, code: u8, at: Cell, heading: Option<Heading>) -> (Cell, Option<Heading>) {
        match heading {
            Some(h) => {
                let turn = Turn::ALL[code as usize];
                let pose = Pose::new(at, h).after(&self.grid, turn).unwrap_or(Pose::new(at, h));
                (pose.cell, Some(pose.heading))
            }
            None => {
                let action = Action::from_index(code as usize).unwrap_or(Action::Stay);
                (self.grid.step(at, action).unwrap_or(at), None)
            }
        }
    }

    /// Drops the window's first step: its changes, move and errands become
    /// the window's start.
    fn slide(&mut self) {
        let Some(step) = self.steps.pop_front() else { return };
        for &(r, change) in &step.changes {
            // The change's mention of its task passes to the start.
            if let Some((old, _)) = self.start_held[r] {
                self.unname(old);
            }
            self.start_held[r] = change.map(|task| (task, 0));
        }
        for r in 0..self.start.len() {
            let heading = self.start_headings.as_ref().map(|h| h[r]);
            let (cell, heading) = self.apply(step.moves[r], self.start[r], heading);
            self.start[r] = cell;
            if let (Some(h), Some(now)) = (self.start_headings.as_mut(), heading) {
                h[r] = now;
            }
        }
        for &(r, task, reached) in &step.errands {
            let finished = self.tasks.get(&task).is_none_or(|named| named.errands.len() == reached);
            if finished {
                self.start_held[r] = None;
                self.unname(task);
            } else {
                self.start_held[r] = Some((task, reached));
            }
        }
        self.first += 1;
    }

    /// The session's step at the window's start.
    pub fn first_step(&self) -> usize {
        self.first
    }

    /// Steps in the window.
    pub fn steps(&self) -> usize {
        self.steps.len()
    }

    /// The window in the kit's layout, steps counted from its start
    /// (`himapFirstStep` set to it).
    pub fn to_file(&self) -> ResultFile {
        let n = self.start.len();
        let mut positions = Vec::with_capacity(self.steps.len() + 1);
        positions.push(self.start.clone());
        let mut headings = self.start_headings.clone().map(|h| vec![h]);
        for step in &self.steps {
            let before = positions.last().expect("the start");
            let (mut cells, mut facing) = (Vec::with_capacity(n), Vec::with_capacity(n));
            for (r, (&code, &at)) in step.moves.iter().zip(before).enumerate() {
                let heading = headings.as_ref().map(|h| h.last().expect("the start")[r]);
                let (cell, heading) = self.apply(code, at, heading);
                cells.push(cell);
                facing.extend(heading);
            }
            positions.push(cells);
            if let Some(h) = headings.as_mut() {
                h.push(facing);
            }
        }
        // Errands reached before the window, per task under way at its start.
        let done_before: HashMap<usize, usize> = self.start_held.iter().flatten().copied().collect();
        let mut assignments: Vec<Vec<(usize, Option<usize>)>> =
            self.start_held.iter().map(|held| held.iter().map(|&(task, _)| (0, Some(task))).collect()).collect();
        let mut errands = Vec::new();
        let mut finished = 0;
        for (i, step) in self.steps.iter().enumerate() {
            for &(r, change) in &step.changes {
                assignments[r].push((i, change));
            }
            for &(robot, task, reached) in &step.errands {
                let before = done_before.get(&task).copied().unwrap_or(0);
                let next = reached.saturating_sub(before);
                finished += self.tasks.get(&task).is_some_and(|named| named.errands.len() == reached) as usize;
                errands.push(ErrandEvent { t: i + 1, robot, task, next });
            }
        }
        for &(r, change) in &self.pending {
            assignments[r].push((self.steps.len(), change));
        }
        let tasks: Vec<ListedTask> = self
            .tasks
            .iter()
            .map(|(&id, named)| {
                let before = done_before.get(&id).copied().unwrap_or(0).min(named.errands.len());
                let revealed = named.revealed.saturating_sub(self.first);
                ListedTask { id, revealed, errands: named.errands[before..].to_vec() }
            })
            .collect();
        let run = LifelongRun {
            positions,
            headings,
            assignments,
            claimed_finished: finished,
            claimed_errands: Some(errands),
        };
        let times = RunTimes {
            planner_times: self.steps.iter().map(|s| s.seconds).collect(),
            timeouts: self.steps.iter().filter(|s| s.overran).count(),
        };
        let mut file = lorr_result::to_file(&self.grid, &run, &tasks, &times);
        file.himap_first_step = Some(self.first);
        file
    }

    /// Bytes the recorder holds (its buffers' capacities; the map's nodes
    /// counted at their entries' size).
    pub fn bytes(&self) -> usize {
        let per_robot = 2 * size_of::<Cell>()
            + 2 * size_of::<Option<(usize, usize)>>()
            + if self.start_headings.is_some() { 2 * size_of::<Heading>() } else { 0 };
        let change = size_of::<(usize, Option<usize>)>();
        let errand = size_of::<(usize, usize, usize)>();
        let steps: usize = self
            .steps
            .iter()
            .map(|s| s.moves.len() + s.changes.capacity() * change + s.errands.capacity() * errand)
            .sum();
        let tasks: usize =
            self.tasks.values().map(|t| size_of::<(usize, Named)>() + t.errands.capacity() * size_of::<Cell>()).sum();
        size_of::<RunRecorder>()
            + self.start.len() * per_robot
            + self.steps.capacity() * size_of::<Step>()
            + steps
            + self.pending.capacity() * change
            + tasks
            + self.reveals.capacity() * size_of::<(usize, usize)>()
    }
}

#[cfg(test)]
mod tests;
