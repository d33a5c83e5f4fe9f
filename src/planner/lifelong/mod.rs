//! Lifelong sessions in the grid model: robots that take their next task the
//! moment they finish one, planned one timestep at a time within a
//! wall-clock budget per step, by the planner's one step ([`Episode`], on
//! goals the session steers): PIBT alone (`pibt`) or the learned policy
//! under the PIBT shield (`shielded`).
//!
//! A robot's work is a task from the board, a goal its controller gave it
//! ([`Session::set_goals`]), or nothing (it waits where it stands, movable).
//! Between steps the controller may post tasks, set goals and report where
//! robots really are ([`Session::report_positions`]).
//!
//! Each step, in order:
//! 1. robots whose goal changed let go of their old table and get that
//!    goal's cost-to-go table from the shared cache ([`GoalTables`]: one
//!    table per goal cell, under a memory bound), computing missing ones
//!    only while the step's table share of the budget lasts and the bound
//!    has room; a robot still without a table waits this step (it may be
//!    pushed) and is served first on a later one;
//! 2. robots whose goal changed, or who left their flow guide, get a new
//!    guide (a path planned against the others' traffic,
//!    [`crate::solvers::flow`]) while the step's guide share lasts; the
//!    rest go by distance until a later step plans theirs;
//! 3. the episode moves every robot (PIBT: no vertex or swap conflict by
//!    construction), each taking its guide's next cell first where it is
//!    free; robots without a task are parked where they stand,
//!    movable. In `shielded` mode the policy orders the cells of as many
//!    robots as the step's inference share affords ([`RowBudget`]), the
//!    rest by distance;
//! 4. robots on their next errand complete it, robots on their controller's
//!    goal have reached it; either is then free, and free robots take open
//!    tasks ([`TaskBoard::assign_free`]) until the step's assignment share
//!    of its budget ends (tasks revealed or posted since measured first),
//!    leaving the rest of the budget to the step's tail; robots it had no time for
//!    are served first on the next step.
//!
//! Every table alive counts against the session's bound
//! ([`SessionOptions::table_cache_bytes`]), so the tables stay within it
//! whatever the robots do; [`SessionFootprint`] estimates a session's memory
//! before it is built.
//!
//! A step that took longer than its budget is counted as an overrun; its
//! moves still go out.

pub mod bound;
pub mod config;
pub mod footprint;
pub mod fresh_goals;
mod reach;
pub mod record;
pub mod resume;
pub mod rows;
mod run;
pub mod tasks;

pub use config::{SessionConfig, SessionConfigError, SessionOptions, SESSION_MODES};
pub use run::{run, RunRecord};

use crate::core::distance::Targets;
use crate::core::goal_tables::GoalTables;
use crate::core::grid::{Cell, Grid};
use crate::core::motion::{ActionModel, Heading};
use crate::planner::step::aim::Open;
use crate::planner::{Episode, EpisodeError, RunError, StepBuffers};
use crate::policy::BatchPolicy;
pub use footprint::{SessionFootprint, SessionRefusal};
use rows::RowBudget;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tasks::{Errands, Progress, Regions, TaskBoard};
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum SessionError {
    #[error("robot {robot} starts on location {cell}, not a free cell of the map")]
    StartOffMap { robot: usize, cell: u32 },
    #[error("robots {first} and {second} both start on location {cell}")]
    SharedStart { first: usize, second: usize, cell: u32 },
    #[error("task {task} has no errand, or one off the map's free cells")]
    BadTask { task: usize },
    #[error("task {task}'s errands lie in parts of the map that no path joins")]
    SplitTask { task: usize },
    #[error("robot {robot} cannot reach location {cell} from where it stands: no path joins them")]
    Unreachable { robot: usize, cell: u32 },
    #[error("there is no robot {robot}")]
    UnknownRobot { robot: usize },
    #[error("robot {robot}: location {cell} is not a free cell of the map")]
    OffFreeCell { robot: usize, cell: u32 },
    #[error("robot {robot} cannot reach {to} from {from} in one move; say it was moved by hand")]
    Jump { robot: usize, from: u32, to: u32 },
    #[error("robots {first} and {second} would both stand on location {cell}")]
    Collision { first: usize, second: usize, cell: u32 },
    #[error("one goal table of this map takes {table_bytes} bytes, over the session's table bound of {bound_bytes}")]
    TablesDoNotFit { table_bytes: usize, bound_bytes: usize },
    #[error("the learned policy plans in the grid model only; the rotation model plans in `pibt`")]
    PolicyNeedsGrid,
    #[error(transparent)]
    Planner(#[from] EpisodeError),
}

/// Where a controller says a robot is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PositionReport {
    pub robot: usize,
    pub at: Cell,
    /// Moved by hand (or otherwise further than one move): no move check.
    pub by_hand: bool,
}

/// What a robot is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Work {
    Idle,
    /// Its controller's goal.
    Goal(Cell),
    /// A task from the board, and the errand it heads for.
    Task {
        task: usize,
        errand: Cell,
    },
}

/// The goal tables of a session, for its state and its memory.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TableUse {
    /// Tables alive now (every one is in the cache, held or not).
    pub cached: usize,
    /// Their bytes: all the session's table memory.
    pub bytes: usize,
    /// Tables computed so far (cache misses).
    pub computed: u64,
    /// Of `cached`, those some robot steers by.
    pub held: usize,
    /// Robots with a goal but no table yet (no room, or the step's table
    /// share was spent).
    pub waiting: usize,
    /// The bound `bytes` stays within.
    pub bound_bytes: usize,
}

/// What one step did.
#[derive(Clone, Debug, Default)]
pub struct StepReport {
    /// The step reached (positions after the move).
    pub t: usize,
    /// `(robot, task)` finished at this step.
    pub finished: Vec<(usize, usize)>,
    /// `(robot, task)` given at this step, after the move.
    pub assigned: Vec<(usize, usize)>,
    /// `(robot, task, reached)` for each errand reached at this step, in
    /// robot order (the finishing ones too); `reached` counts the task's
    /// errands reached so far, this one included (LoRR's next errand index).
    pub errands: Vec<(usize, usize, usize)>,
    /// Tasks of the session's first ones revealed at this step, in the
    /// places of those finished (tasks posted are open from their post).
    pub revealed: Vec<usize>,
    /// Robots on their controller's goal after the move (now idle).
    pub reached: Vec<usize>,
    /// Robots whose cells the policy ordered this step (0 in `pibt`).
    pub policy_rows: usize,
    pub seconds: f64,
    pub overran: bool,
}

pub struct Session {
    grid: Arc<Grid>,
    /// The robots' positions and their step, on the goals steered below.
    episode: Episode<Open>,
    buffers: StepBuffers,
    rows: RowBudget,
    board: TaskBoard,
    regions: Regions,
    /// Per robot: its controller's goal, if any (then it holds no task).
    goal_of: Vec<Option<Cell>>,
    cache: GoalTables,
    /// Per robot: the step since which it has had a goal but no table. Such
    /// robots are served first, longest waiting first, so none starves.
    table_wait: Vec<Option<usize>>,
    /// Whether free robots took their first tasks ([`Session::prepare_by`],
    /// or the end of the first step when it was not called).
    started: bool,
    options: SessionOptions,
}

impl Session {
    /// A session of robots on `starts` with `tasks` (errands in order), the
    /// first `pool_size` open. It searches nothing yet: free robots take
    /// their first tasks in [`Session::prepare_by`] (unprepared, at the end
    /// of the first step).
    pub fn new(
        grid: Arc<Grid>,
        starts: &[Cell],
        tasks: Vec<Errands>,
        pool_size: usize,
        options: SessionOptions,
    ) -> Result<Session, SessionError> {
        check_starts(&grid, starts)?;
        if options.model == ActionModel::Rotation && options.planner.step.uses_policy() {
            return Err(SessionError::PolicyNeedsGrid);
        }
        let regions = Regions::of(&grid);
        check_tasks(&grid, &regions, &tasks)?;
        let n = starts.len();
        let board = TaskBoard::new(grid.clone(), regions.clone(), tasks, pool_size, n);
        let cache = GoalTables::new(grid.clone(), options.table_cache_bytes);
        if cache.capacity() == 0 {
            return Err(SessionError::TablesDoNotFit {
                table_bytes: cache.table_bytes(),
                bound_bytes: options.table_cache_bytes,
            });
        }
        let free = cache.free_cells().clone();
        let mut episode = Episode::open(
            grid.clone(),
            free,
            starts,
            options.model,
            options.planner.clone(),
            options.spec,
            options.seed,
        )?;
        if let Some(weights) = options.flow {
            episode.guide_by_flow(weights);
        }
        Ok(Session {
            buffers: StepBuffers::new(options.spec),
            rows: RowBudget::default(),
            grid,
            episode,
            board,
            regions,
            goal_of: vec![None; n],
            cache,
            table_wait: vec![None; n],
            started: false,
            options,
        })
    }

    /// Robot `r`'s task: its id, its errands, and how many of them it has reached.
    pub fn held_task(&self, robot: usize) -> Option<(usize, &[Cell], usize)> {
        self.board.held(robot)
    }

    /// How many of the session's first tasks (ids `0..`, file order) are revealed.
    pub fn revealed_first_tasks(&self) -> usize {
        self.board.revealed_first()
    }

    /// The tasks given at step 0 (before the first move), once prepared.
    pub fn initial_assignments(&self) -> Vec<(usize, usize)> {
        (0..self.num_robots()).filter_map(|r| self.board.task_of(r).map(|k| (r, k))).collect()
    }

    /// Gives free robots their first tasks and computes every robot's first
    /// table and guide now, outside any step's budget (LoRR allows a
    /// preprocessing phase before the first step).
    pub fn prepare(&mut self) {
        self.prepare_by(None);
    }

    /// [`Session::prepare`] until `by` (no limit when None): the tasks'
    /// measures, assignments, tables and guides not done by then are done
    /// by the steps, as for tasks and goals given later (one task measured
    /// and one robot assigned at least). With time for all, the same as
    /// `prepare`.
    pub fn prepare_by(&mut self, by: Option<Instant>) {
        self.start(by);
        self.refresh_tables(by);
        self.episode.plan_guides(by);
    }

    /// Free robots take their first tasks, once.
    fn start(&mut self, by: Option<Instant>) {
        if !std::mem::replace(&mut self.started, true) {
            let goal_of = &self.goal_of;
            self.board.assign_free(self.episode.positions(), |r| goal_of[r].is_some(), by);
        }
    }

    pub fn positions(&self) -> &[Cell] {
        self.episode.positions()
    }

    /// Every robot's heading, in the rotation model (None in the grid model).
    pub fn headings(&self) -> Option<&[Heading]> {
        self.episode.headings()
    }

    /// Whether a step needs the policy (`shielded`).
    pub fn uses_policy(&self) -> bool {
        self.options.planner.step.uses_policy()
    }

    /// Flow guides planned so far (0 without flow guides).
    pub fn guides_planned(&self) -> u64 {
        self.episode.flow_guides().map_or(0, |f| f.planned())
    }

    pub fn tasks_finished(&self) -> usize {
        self.board.finished()
    }

    /// Steps from `cell` to `robot`'s goal by the table the step steers it
    /// with (a robot parked without one: 0 on its cell, 1 elsewhere). A goal
    /// given since the last step has its table from the next one on.
    pub fn cost_to_go(&self, robot: usize, cell: Cell) -> u32 {
        self.episode.aim().cost_to_go(robot, cell)
    }

    /// Steps taken so far.
    pub fn t(&self) -> usize {
        self.episode.step()
    }

    pub fn num_robots(&self) -> usize {
        self.positions().len()
    }

    pub fn grid(&self) -> &Arc<Grid> {
        &self.grid
    }

    /// Tasks open now (posted or revealed, held by no robot).
    pub fn open_tasks(&self) -> usize {
        self.board.open_count()
    }

    /// Of the open tasks, those not yet measured, so not yet offered.
    pub fn tasks_unmeasured(&self) -> usize {
        self.board.unmeasured_count()
    }

    /// Tasks the session knows (the file's and those posted).
    pub fn tasks_known(&self) -> usize {
        self.board.known()
    }

    /// Errands of the tasks still to be done (not yet revealed, open, held).
    pub fn errands_held(&self) -> usize {
        self.board.errands()
    }

    pub fn table_use(&self) -> TableUse {
        let c = &self.cache;
        TableUse {
            cached: c.len(),
            bytes: c.bytes(),
            computed: c.computed(),
            held: c.held(),
            waiting: self.table_wait.iter().filter(|w| w.is_some()).count(),
            bound_bytes: self.options.table_cache_bytes,
        }
    }

    pub fn work(&self, robot: usize) -> Work {
        if let Some(goal) = self.goal_of[robot] {
            return Work::Goal(goal);
        }
        match (self.board.task_of(robot), self.board.next_errand(robot)) {
            (Some(task), Some(errand)) => Work::Task { task, errand },
            _ => Work::Idle,
        }
    }

    /// Gives each robot its controller's goal (None: idle), all or none:
    /// every goal a free cell the robot can reach. A task a robot held goes
    /// back to the open pool, to be started over by whoever takes it; those
    /// tasks are returned. A robot named twice takes its last goal.
    pub fn set_goals(&mut self, goals: &[(usize, Option<Cell>)]) -> Result<Vec<usize>, SessionError> {
        for &(robot, goal) in goals {
            if robot >= self.num_robots() {
                return Err(SessionError::UnknownRobot { robot });
            }
            let Some(cell) = goal else { continue };
            if !self.is_free_cell(cell) {
                return Err(SessionError::OffFreeCell { robot, cell: cell.0 });
            }
            if !self.regions.connected(&[self.positions()[robot], cell]) {
                return Err(SessionError::Unreachable { robot, cell: cell.0 });
            }
        }
        let mut released = Vec::new();
        for &(robot, goal) in goals {
            released.extend(self.board.release(robot));
            self.goal_of[robot] = goal;
        }
        Ok(released)
    }

    /// Adds tasks, open at once. Their legs are measured (for the assignment
    /// rule, a search each) by the next steps within their budgets, one a
    /// step at least; with time for all, free robots take them at the end
    /// of the next step. Returns their ids. All or none: a bad task adds
    /// nothing. The command itself searches nothing.
    pub fn post_tasks(&mut self, tasks: Vec<Errands>) -> Result<std::ops::Range<usize>, SessionError> {
        check_tasks(&self.grid, &self.regions, &tasks)?;
        Ok(self.board.post(tasks))
    }

    /// Puts robots where their controller says they are, all or none: each
    /// on a free cell, at most one move from where it was unless moved by
    /// hand, and no two robots on one cell afterwards. A robot reported
    /// twice takes its last report. A robot moved by hand into a part of the
    /// map its goal or task is not in drops that work (its task goes back to
    /// the open pool); those robots are returned.
    pub fn report_positions(&mut self, reports: &[PositionReport]) -> Result<Vec<usize>, SessionError> {
        let mut next = self.positions().to_vec();
        for report in reports {
            let PositionReport { robot, at, by_hand } = *report;
            if robot >= next.len() {
                return Err(SessionError::UnknownRobot { robot });
            }
            if !self.is_free_cell(at) {
                return Err(SessionError::OffFreeCell { robot, cell: at.0 });
            }
            let from = self.positions()[robot];
            if !by_hand && !self.grid.coord(from).is_move_or_wait(self.grid.coord(at)) {
                return Err(SessionError::Jump { robot, from: from.0, to: at.0 });
            }
            next[robot] = at;
        }
        check_starts(&self.grid, &next).map_err(|e| match e {
            SessionError::SharedStart { first, second, cell } => SessionError::Collision { first, second, cell },
            other => other,
        })?;
        self.episode.place(&next);
        let mut dropped = Vec::new();
        for report in reports {
            let robot = report.robot;
            let target = match self.work(robot) {
                Work::Idle => continue,
                Work::Goal(cell) | Work::Task { errand: cell, .. } => cell,
            };
            if !self.regions.connected(&[next[robot], target]) && !dropped.contains(&robot) {
                self.goal_of[robot] = None;
                self.board.release(robot);
                dropped.push(robot);
            }
        }
        Ok(dropped)
    }

    fn is_free_cell(&self, cell: Cell) -> bool {
        is_free(&self.grid, cell)
    }

    /// One timestep for every robot. `policy` orders cells in `shielded`
    /// mode (a step without it fails there); `pibt` needs none.
    pub fn step(&mut self, policy: Option<&mut (dyn BatchPolicy + '_)>) -> Result<StepReport, RunError> {
        let started = Instant::now();
        let budget = Duration::from_secs_f64(self.options.step_seconds.max(0.0));
        let tables_by = started + budget.mul_f64(self.options.table_share.clamp(0.0, 1.0));
        // Unprepared, free robots take their first tasks at this step's end.
        self.started = true;
        self.refresh_tables(Some(tables_by));
        self.episode.plan_guides(Some(started + budget.mul_f64(self.options.guide_share.clamp(0.0, 1.0))));
        if self.uses_policy() {
            let left = (started + budget).saturating_duration_since(Instant::now());
            self.episode.set_row_limit(Some(self.rows.affordable(left)));
        }
        let stepped = Instant::now();
        self.episode.step_with(policy, &mut self.buffers)?;
        let policy_rows = self.buffers.rows();
        self.rows.record(policy_rows, stepped.elapsed());
        let mut report = self.settle();
        report.policy_rows = policy_rows;
        let goal_of = &self.goal_of;
        let busy = |r: usize| goal_of[r].is_some();
        let assign_by = started + budget.mul_f64(self.options.assign_share.clamp(0.0, 1.0));
        report.assigned = self.board.assign_free(self.episode.positions(), busy, Some(assign_by));
        report.seconds = started.elapsed().as_secs_f64();
        report.overran = started.elapsed() > budget;
        Ok(report)
    }

    /// After a move: robots on their controller's goal have reached it,
    /// robots on their next errand complete it, and finished tasks reveal
    /// the next of the first ones. The step's report so far (no assignment).
    fn settle(&mut self) -> StepReport {
        let t = self.episode.step();
        let mut report = StepReport { t, ..StepReport::default() };
        let hidden_from = self.board.revealed_first();
        for r in 0..self.num_robots() {
            let at = self.positions()[r];
            if self.goal_of[r] == Some(at) {
                self.goal_of[r] = None;
                report.reached.push(r);
                continue;
            }
            match self.board.arrive(r, at) {
                Some(Progress::Errand { task, reached }) => report.errands.push((r, task, reached)),
                Some(Progress::Finished { task, reached }) => {
                    report.errands.push((r, task, reached));
                    report.finished.push((r, task));
                }
                None => {}
            }
        }
        report.revealed = (hidden_from..self.board.revealed_first()).collect();
        report
    }

    /// Where `robot` is headed: its controller's goal or its task's next
    /// errand (None: idle).
    fn target(&self, robot: usize) -> Option<Cell> {
        self.goal_of[robot].or_else(|| self.board.next_errand(robot))
    }

    /// Steers each robot to its goal or next errand by that cell's table
    /// (idle robots: parked on their own cell, no table). Missing tables are
    /// computed until `by` (no limit when None) while the table bound has
    /// room; a robot still without one is parked where it stands and served
    /// first on later calls.
    fn refresh_tables(&mut self, by: Option<Instant>) {
        let n = self.num_robots();
        // Tables no robot will steer by after this call are let go first, so
        // their room serves the robots below rather than waiting a step.
        for r in 0..n {
            if !self.target(r).is_some_and(|goal| self.episode.aim().leads_to(r, goal)) {
                self.episode.release_table(r);
            }
        }
        // Longest waiting first, then the rest in index order: with room and
        // time for all, index order alone, as before anyone waits.
        let mut waiting: Vec<(usize, usize)> =
            self.table_wait.iter().enumerate().filter_map(|(r, w)| w.map(|since| (since, r))).collect();
        waiting.sort_unstable();
        let rest = (0..n).filter(|&r| self.table_wait[r].is_none());
        let order: Vec<usize> = waiting.iter().map(|&(_, r)| r).chain(rest).collect();
        let t = self.t();
        // Once the bound refuses a table, it refuses the rest of this call:
        // nothing is let go below.
        let mut room = true;
        for r in order {
            let at = self.positions()[r];
            let Some(goal) = self.target(r) else {
                self.episode.steer(r, at, None);
                self.table_wait[r] = None;
                continue;
            };
            if self.episode.aim().leads_to(r, goal) {
                continue;
            }
            let may_compute = room && by.is_none_or(|by| Instant::now() < by);
            let table = match self.cache.cached(goal) {
                Some(table) => Some(table),
                None if may_compute => {
                    let table = self.cache.get(goal);
                    room = table.is_some();
                    table
                }
                None => None,
            };
            match table {
                Some(table) => {
                    self.episode.steer(r, goal, Some(table));
                    self.table_wait[r] = None;
                }
                None => {
                    self.episode.steer(r, at, None);
                    self.table_wait[r].get_or_insert(t);
                }
            }
        }
    }
}

/// A cell of `grid` (checked before it is looked up) that is not an obstacle.
fn is_free(grid: &Grid, cell: Cell) -> bool {
    cell.index() < grid.num_cells() && grid.is_passable(cell)
}

/// Every task has errands, all on free cells of one part of the map.
fn check_tasks(grid: &Grid, regions: &Regions, tasks: &[Errands]) -> Result<(), SessionError> {
    for (task, errands) in tasks.iter().enumerate() {
        if errands.is_empty() || !errands.iter().all(|&c| is_free(grid, c)) {
            return Err(SessionError::BadTask { task });
        }
        if !regions.connected(errands) {
            return Err(SessionError::SplitTask { task });
        }
    }
    Ok(())
}

fn check_starts(grid: &Grid, starts: &[Cell]) -> Result<(), SessionError> {
    let mut seen = vec![u32::MAX; grid.num_cells()];
    for (robot, &c) in starts.iter().enumerate() {
        if !is_free(grid, c) {
            return Err(SessionError::StartOffMap { robot, cell: c.0 });
        }
        if seen[c.index()] != u32::MAX {
            return Err(SessionError::SharedStart { first: seen[c.index()] as usize, second: robot, cell: c.0 });
        }
        seen[c.index()] = robot as u32;
    }
    Ok(())
}
