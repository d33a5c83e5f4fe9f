//! A session's tasks: the open pool (LoRR's reveal rule for the tasks a
//! session starts with; tasks posted later are open at once), who holds
//! what, errands done, and the greedy assignment of open tasks to free robots.
//!
//! The assignment's map searches are the board's only work that grows with
//! the map, so they run within a deadline ([`TaskBoard::assign_free`]): a
//! task revealed or posted is measured (its legs, for the rule) there, not
//! when it arrives, and robots a step had no time for are served first on
//! the next. Each call does at least one of each, so all work goes on.
//! The same rules as `core::lifelong::replay`, kept apart on purpose: the
//! replay checks this bookkeeping, it does not share it.

use super::reach::Reach;
use crate::core::grid::{Cell, Grid};
use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;
use std::time::Instant;

/// One task's errands, to be reached in order.
pub type Errands = Vec<Cell>;

/// What happened to a robot's task at one step; `reached` counts the
/// task's errands reached so far, this one included.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Progress {
    /// Reached its next errand; more remain.
    Errand { task: usize, reached: usize },
    /// Reached its last errand: the task is done.
    Finished { task: usize, reached: usize },
}

/// Which connected part of the map each free cell is in: a robot can reach
/// only the errands in its own part.
#[derive(Clone, Debug)]
pub struct Regions(Arc<[u32]>);

impl Regions {
    pub fn of(grid: &Grid) -> Regions {
        let (label, _) = grid.components();
        Regions(label.into_iter().map(|l| l.unwrap_or(u32::MAX)).collect())
    }

    /// The part `cell` is in (`u32::MAX` for an obstacle).
    pub fn of_cell(&self, cell: Cell) -> u32 {
        self.0[cell.index()]
    }

    /// Every cell of `cells` in one part.
    pub fn connected(&self, cells: &[Cell]) -> bool {
        cells.windows(2).all(|w| self.of_cell(w[0]) == self.of_cell(w[1]))
    }
}

/// A task as the board keeps it: its errands, the part of the map they are
/// in, and for the assignment rule the steps from its first errand through
/// the rest.
#[derive(Clone, Debug)]
struct Task {
    id: usize,
    errands: Errands,
    region: u32,
    inner: u32,
}

impl Task {
    fn first(&self) -> Cell {
        self.errands[0]
    }
}

/// The revealed tasks no robot holds, found by id and by the cell of their
/// first errand (where a search from a free robot meets them).
struct OpenTasks {
    by_id: BTreeMap<usize, Task>,
    /// Per cell: ids of the open tasks whose first errand it is.
    starting_at: Vec<Vec<usize>>,
    /// Per part of the map: open tasks in it (a robot in a part with none
    /// is not searched for).
    in_region: Vec<usize>,
}

impl OpenTasks {
    fn new(grid: &Grid, regions: &Regions) -> OpenTasks {
        let parts = grid.passable_cells().map(|c| regions.of_cell(c) as usize + 1).max().unwrap_or(0);
        OpenTasks { by_id: BTreeMap::new(), starting_at: vec![Vec::new(); grid.num_cells()], in_region: vec![0; parts] }
    }

    fn len(&self) -> usize {
        self.by_id.len()
    }

    fn insert(&mut self, task: Task) {
        self.starting_at[task.first().index()].push(task.id);
        self.in_region[task.region as usize] += 1;
        self.by_id.insert(task.id, task);
    }

    fn take(&mut self, id: usize) -> Option<Task> {
        let task = self.by_id.remove(&id)?;
        let here = &mut self.starting_at[task.first().index()];
        here.retain(|&other| other != id);
        self.in_region[task.region as usize] -= 1;
        Some(task)
    }
}

/// A board's state as a journal's snapshot keeps it (see [`TaskBoard::state`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BoardState {
    /// The session's first tasks revealed so far (ids `0..revealed_first`).
    pub revealed_first: usize,
    /// Open tasks, posted or revealed, measured or not: id and errands.
    pub open: Vec<(usize, Errands)>,
    /// Per robot: the task it holds, its errands, and how many it has reached.
    pub holding: Vec<Option<(usize, Errands, usize)>>,
    pub next_robot: usize,
    pub known: usize,
    pub finished: usize,
}

/// Why a board state does not fit the board it is loaded on.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BoardStateError {
    #[error("the state has {got} robots, the session {expected}")]
    Robots { expected: usize, got: usize },
    #[error("the state's task counts do not fit the session's first tasks")]
    Counts,
    #[error("task {task} of the state is not a task of this session's map")]
    Task { task: usize },
}

/// Holds only what is still to be done (tasks not yet revealed, open, held):
/// a finished task is dropped, so a session's board stays bounded however
/// long it runs.
pub struct TaskBoard {
    grid: Arc<Grid>,
    regions: Regions,
    /// The session's first tasks not yet revealed, in order.
    hidden: VecDeque<Task>,
    /// Tasks revealed or posted whose legs are not measured yet: open, but
    /// not offered until measured.
    unmeasured: VecDeque<Task>,
    open: OpenTasks,
    /// The robot the next assignment starts from: the first one the last
    /// ran out of time for (0 when it served all).
    next_robot: usize,
    /// Per robot: the task it holds and the errands of it done.
    holding: Vec<Option<(Task, usize)>>,
    /// Tasks known so far (the next task's id).
    known: usize,
    /// How many tasks the board started with (ids `0..first_tasks`).
    first_tasks: usize,
    finished: usize,
    /// Errands of the tasks the board holds (hidden, open and held).
    errands: usize,
    reach: Reach,
}

impl TaskBoard {
    /// `pool_size` tasks open at first, in file order (measured by the first
    /// assignment); task ids are indices in `tasks`. Every task must have at least one errand on `grid`, all
    /// in one of `regions`.
    pub fn new(grid: Arc<Grid>, regions: Regions, tasks: Vec<Errands>, pool_size: usize, robots: usize) -> TaskBoard {
        let mut board = TaskBoard {
            open: OpenTasks::new(&grid, &regions),
            reach: Reach::new(&grid),
            grid,
            regions,
            hidden: VecDeque::new(),
            unmeasured: VecDeque::new(),
            next_robot: 0,
            holding: vec![None; robots],
            known: 0,
            first_tasks: tasks.len(),
            finished: 0,
            errands: 0,
        };
        let pool_size = pool_size.min(tasks.len());
        let mut all = tasks.into_iter();
        // Measured by the first assignment, within its deadline; the rest
        // when revealed, rather than all up front.
        for errands in all.by_ref().take(pool_size) {
            let task = board.unmeasured(errands);
            board.unmeasured.push_back(task);
        }
        board.hidden = all.map(|errands| board.unmeasured(errands)).collect();
        board
    }

    /// Adds tasks open at once (a controller's posts); returns their ids.
    /// They are measured by the next assignments, and offered from then on.
    pub fn post(&mut self, tasks: Vec<Errands>) -> std::ops::Range<usize> {
        let from = self.known;
        for errands in tasks {
            let task = self.unmeasured(errands);
            self.unmeasured.push_back(task);
        }
        from..self.known
    }

    /// A task with the next id, its errands' length not yet measured.
    fn unmeasured(&mut self, errands: Errands) -> Task {
        let id = self.known;
        self.known += 1;
        self.errands += errands.len();
        self.task(id, errands)
    }

    /// Task `id` of `errands` (not empty), in its part of the map, not measured yet.
    fn task(&self, id: usize, errands: Errands) -> Task {
        Task { id, region: self.regions.of_cell(errands[0]), inner: 0, errands }
    }

    fn measure(&mut self, task: &mut Task) {
        // Errands are in one part of the map (the caller's promise), so each
        // leg has a length.
        task.inner = task.errands.windows(2).map(|w| self.reach.distance(&self.grid, w[0], w[1]).unwrap_or(0)).sum();
    }

    /// Takes robot `r`'s task back into the open pool, its errands to be
    /// done again from the first; returns the task.
    pub fn release(&mut self, robot: usize) -> Option<usize> {
        let (task, _) = self.holding[robot].take()?;
        let id = task.id;
        self.open.insert(task);
        Some(id)
    }

    /// Tasks known to the board (revealed or not, open, held or done).
    pub fn known(&self) -> usize {
        self.known
    }

    pub fn finished(&self) -> usize {
        self.finished
    }

    /// Errands of the tasks still to be done (not yet revealed, open, held).
    pub fn errands(&self) -> usize {
        self.errands
    }

    /// Open tasks, those not measured yet included.
    pub fn open_count(&self) -> usize {
        self.open.len() + self.unmeasured.len()
    }

    /// Open tasks not measured yet, so not yet offered to robots.
    pub fn unmeasured_count(&self) -> usize {
        self.unmeasured.len()
    }

    /// The task robot `r` holds, if any.
    pub fn task_of(&self, robot: usize) -> Option<usize> {
        self.holding[robot].as_ref().map(|(task, _)| task.id)
    }

    /// The errands of the task robot `r` holds, and how many of them it has reached.
    pub fn held(&self, robot: usize) -> Option<(usize, &[Cell], usize)> {
        self.holding[robot].as_ref().map(|(task, done)| (task.id, &task.errands[..], *done))
    }

    /// How many of the session's first tasks (ids from 0, in order) are
    /// revealed so far.
    pub fn revealed_first(&self) -> usize {
        self.first_tasks - self.hidden.len()
    }

    /// Where robot `r` is headed: its task's next errand, or None when it holds none.
    pub fn next_errand(&self, robot: usize) -> Option<Cell> {
        self.holding[robot].as_ref().map(|(task, done)| task.errands[*done])
    }

    /// Measures the tasks waiting for it, oldest first, until `by` (all when
    /// None; at least one a call, so each is measured within as many calls
    /// as there are tasks before it), and offers them.
    fn measure_unmeasured(&mut self, by: Option<Instant>) {
        let mut measured = 0;
        while let Some(mut task) = self.unmeasured.pop_front() {
            if measured > 0 && by.is_some_and(|by| Instant::now() >= by) {
                self.unmeasured.push_front(task);
                break;
            }
            self.measure(&mut task);
            self.open.insert(task);
            measured += 1;
        }
    }

    /// Gives every free robot the open task it can finish soonest: the
    /// fewest steps on the map to its first errand and on through the rest
    /// (the kit's greedy rule), after measuring the tasks revealed or posted
    /// since. A tie goes to the older task; those `busy` says are busy (a
    /// controller's goal) are not free. Robots are served in index order
    /// until `by` (all when None), starting from the first robot the last
    /// call had no time for, so that every robot is served within as many
    /// calls as there are robots (each call serves one at least). Returns
    /// the `(robot, task)` pairs.
    pub fn assign_free(
        &mut self,
        positions: &[Cell],
        busy: impl Fn(usize) -> bool,
        by: Option<Instant>,
    ) -> Vec<(usize, usize)> {
        self.measure_unmeasured(by);
        let mut made = Vec::new();
        let n = positions.len();
        let first = std::mem::take(&mut self.next_robot).min(n);
        let mut searched = 0;
        for robot in (first..n).chain(0..first) {
            let position = positions[robot];
            if self.open.len() == 0 {
                break;
            }
            let region = self.regions.of_cell(position) as usize;
            let none_here = self.open.in_region.get(region).is_none_or(|&n| n == 0);
            if self.holding[robot].is_some() || busy(robot) || none_here {
                continue;
            }
            if searched > 0 && by.is_some_and(|by| Instant::now() >= by) {
                self.next_robot = robot;
                break;
            }
            searched += 1;
            let open = &self.open;
            let offers = |cell: Cell| open.starting_at[cell.index()].iter().map(|id| (open.by_id[id].inner, *id));
            if let Some((_, id)) = self.reach.nearest(&self.grid, position, offers) {
                let task = self.open.take(id).expect("an open task's id");
                made.push((robot, task.id));
                self.holding[robot] = Some((task, 0));
            }
        }
        made
    }

    /// Gives robot `robot` open task `task` as an assignment once did
    /// (replaying a journal): false when the task is not open or the robot
    /// holds one. The task need not be measured yet.
    pub fn give(&mut self, robot: usize, task: usize) -> bool {
        if robot >= self.holding.len() || self.holding[robot].is_some() {
            return false;
        }
        let taken = match self.unmeasured.iter().position(|t| t.id == task) {
            Some(at) => self.unmeasured.remove(at),
            None => self.open.take(task),
        };
        let Some(task) = taken else { return false };
        self.holding[robot] = Some((task, 0));
        true
    }

    /// What the board holds, to be taken up by [`TaskBoard::load`]. The
    /// tasks not yet revealed are not in it: they are the session's first
    /// tasks from `revealed_first` on.
    pub fn state(&self) -> BoardState {
        let open = self.unmeasured.iter().chain(self.open.by_id.values());
        BoardState {
            revealed_first: self.revealed_first(),
            open: open.map(|t| (t.id, t.errands.clone())).collect(),
            holding: self
                .holding
                .iter()
                .map(|h| h.as_ref().map(|(t, done)| (t.id, t.errands.clone(), *done)))
                .collect(),
            next_robot: self.next_robot,
            known: self.known,
            finished: self.finished,
        }
    }

    /// Takes up `state` on a board built as the session's was (the same
    /// first tasks): refused whole if it does not fit this board.
    pub fn load(&mut self, state: BoardState) -> Result<(), BoardStateError> {
        let robots = self.holding.len();
        if state.holding.len() != robots {
            return Err(BoardStateError::Robots { expected: robots, got: state.holding.len() });
        }
        if state.revealed_first > self.first_tasks || state.known < self.first_tasks {
            return Err(BoardStateError::Counts);
        }
        let held = state.holding.iter().flatten().map(|(id, errands, done)| (*id, errands, Some(*done)));
        for (id, errands, done) in state.open.iter().map(|(id, e)| (*id, e, None)).chain(held) {
            // The session's own rule for a task's errands (`check_tasks`).
            let off = errands.is_empty()
                || !errands.iter().all(|&c| super::is_free(&self.grid, c))
                || !self.regions.connected(errands);
            if id >= state.known || off || done.is_some_and(|d| d >= errands.len()) {
                return Err(BoardStateError::Task { task: id });
            }
        }
        let hidden: VecDeque<Task> = self.hidden.drain(..).filter(|t| t.id >= state.revealed_first).collect();
        self.open = OpenTasks::new(&self.grid, &self.regions);
        self.unmeasured.clear();
        self.errands = hidden.iter().map(|t| t.errands.len()).sum();
        self.hidden = hidden;
        // Open tasks are measured again by the next assignments.
        for (id, errands) in state.open {
            self.errands += errands.len();
            let task = self.task(id, errands);
            self.unmeasured.push_back(task);
        }
        for (robot, held) in state.holding.into_iter().enumerate() {
            self.holding[robot] = held.map(|(id, errands, done)| {
                self.errands += errands.len();
                (self.task(id, errands), done)
            });
        }
        self.next_robot = state.next_robot.min(robots);
        self.known = state.known;
        self.finished = state.finished;
        Ok(())
    }

    /// Robot `r` stands on `at` after a move: its next errand, if there.
    pub fn arrive(&mut self, robot: usize, at: Cell) -> Option<Progress> {
        let (task, done) = self.holding[robot].as_mut()?;
        if task.errands[*done] != at {
            return None;
        }
        let id = task.id;
        let reached = *done + 1;
        if reached < task.errands.len() {
            *done = reached;
            return Some(Progress::Errand { task: id, reached });
        }
        self.errands -= task.errands.len();
        self.holding[robot] = None;
        self.finished += 1;
        // A finished task's place in the pool goes to the next in the file,
        // offered once measured.
        if let Some(next) = self.hidden.pop_front() {
            self.unmeasured.push_back(next);
        }
        Some(Progress::Finished { task: id, reached })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_robots_take_the_nearest_open_task_and_finished_ones_make_room() {
        let g = Arc::new(Grid::new(5, 1, vec![true; 5]).unwrap());
        let tasks = vec![vec![Cell(4)], vec![Cell(1), Cell(0)], vec![Cell(2)]];
        let mut board = TaskBoard::new(g.clone(), Regions::of(&g), tasks, 2, 2);
        // Robot 0 on cell 0: task 1 costs 1 + 1, task 0 costs 4.
        let made = board.assign_free(&[Cell(0), Cell(3)], |_| false, None);
        assert_eq!(made, [(0, 1), (1, 0)]);
        assert_eq!(board.open_count(), 0, "task 2 is not revealed yet");
        assert_eq!(board.arrive(0, Cell(0)), None, "not the next errand");
        assert_eq!(board.arrive(0, Cell(1)), Some(Progress::Errand { task: 1, reached: 1 }));
        assert_eq!(board.next_errand(0), Some(Cell(0)));
        assert_eq!(board.arrive(0, Cell(0)), Some(Progress::Finished { task: 1, reached: 2 }));
        assert_eq!((board.finished(), board.open_count(), board.task_of(0)), (1, 1, None));
        assert_eq!(board.assign_free(&[Cell(0), Cell(3)], |_| false, None), [(0, 2)]);
    }

    #[test]
    fn posted_tasks_open_at_once_and_a_released_task_starts_over() {
        let g = Arc::new(Grid::new(5, 1, vec![true; 5]).unwrap());
        let mut board = TaskBoard::new(g.clone(), Regions::of(&g), vec![vec![Cell(4)]], 0, 2);
        assert_eq!(board.open_count(), 0, "the file's task waits for a finished one");
        assert_eq!(board.post(vec![vec![Cell(1), Cell(2)]]), 1..2);
        assert_eq!(board.assign_free(&[Cell(0), Cell(3)], |r| r == 0, None), [(1, 1)], "robot 0 is busy");
        assert_eq!(board.arrive(1, Cell(1)), Some(Progress::Errand { task: 1, reached: 1 }));
        assert_eq!(board.release(1), Some(1));
        assert_eq!(board.assign_free(&[Cell(0), Cell(3)], |_| false, None), [(0, 1)]);
        assert_eq!(board.next_errand(0), Some(Cell(1)), "from its first errand again");
    }

    #[test]
    fn out_of_time_one_robot_is_served_and_the_next_call_goes_on_from_the_next() {
        let g = Arc::new(Grid::new(6, 1, vec![true; 6]).unwrap());
        let tasks = vec![vec![Cell(5)], vec![Cell(4)], vec![Cell(3)]];
        let mut board = TaskBoard::new(g.clone(), Regions::of(&g), tasks, 3, 3);
        let at = [Cell(0), Cell(1), Cell(2)];
        assert!(board.assign_free(&at, |_| true, None).is_empty(), "all busy: the tasks measured, none given");
        let past = Some(Instant::now());
        assert_eq!(board.assign_free(&at, |_| false, past), [(0, 2)]);
        // Robot 0 is free again; by index it would come first, but robot 1
        // had no time last call and goes first now.
        board.release(0);
        assert_eq!(board.assign_free(&at, |_| false, past), [(1, 2)]);
        assert_eq!(board.assign_free(&at, |_| false, past), [(2, 1)]);
        assert_eq!(board.assign_free(&at, |_| false, past), [(0, 0)]);
        assert_eq!(board.open_count(), 0);
    }

    #[test]
    fn revealed_and_posted_tasks_are_measured_by_the_assignment_one_at_least_a_call() {
        let g = Arc::new(Grid::new(5, 1, vec![true; 5]).unwrap());
        let mut board = TaskBoard::new(g.clone(), Regions::of(&g), vec![vec![Cell(4)], vec![Cell(3)]], 1, 2);
        assert_eq!(board.assign_free(&[Cell(0), Cell(1)], |_| false, None), [(0, 0)]);
        assert_eq!(board.arrive(0, Cell(4)), Some(Progress::Finished { task: 0, reached: 1 }));
        assert_eq!(board.post(vec![vec![Cell(0), Cell(2)]]), 2..3);
        assert_eq!((board.open_count(), board.unmeasured_count()), (2, 2), "task 1 revealed, task 2 posted");
        // Both robots free, no time: one task measured (the revealed one),
        // one robot served.
        let past = Some(Instant::now());
        assert_eq!(board.assign_free(&[Cell(4), Cell(1)], |_| false, past), [(0, 1)]);
        assert_eq!(board.unmeasured_count(), 1);
        assert_eq!(board.assign_free(&[Cell(4), Cell(1)], |_| false, past), [(1, 2)]);
        assert_eq!(board.open_count(), 0);
    }

    #[test]
    fn a_robot_takes_only_tasks_in_its_part_of_the_map() {
        // Two corridors split by a wall: cells 0-2 and 4-6.
        let g = Arc::new(Grid::new(7, 1, vec![true, true, true, false, true, true, true]).unwrap());
        let mut board = TaskBoard::new(g.clone(), Regions::of(&g), vec![vec![Cell(4)], vec![Cell(0)]], 2, 2);
        // Robot 0 on cell 2: both tasks are 2 away, and task 0 would win the
        // tie, but it is behind the wall.
        assert_eq!(board.assign_free(&[Cell(2), Cell(6)], |_| false, None), [(0, 1), (1, 0)]);
    }

    #[test]
    fn distance_is_counted_on_the_map_not_as_the_crow_flies() {
        // A 5 × 3 map, its middle row walled but for the last cell. From
        // (0, 0), task 0 at (0, 2) is 2 away as the crow flies but 10 round
        // the wall; task 1 at (3, 0) is 3 away.
        let mut passable = vec![true; 15];
        passable[5..9].fill(false);
        let g = Arc::new(Grid::new(5, 3, passable).unwrap());
        let tasks = vec![vec![Cell(10)], vec![Cell(3)]];
        let mut board = TaskBoard::new(g.clone(), Regions::of(&g), tasks, 2, 1);
        assert_eq!(board.assign_free(&[Cell(0)], |_| false, None), [(0, 1)]);
        // The legs between errands count the same way: (4, 0) then (0, 2)
        // is 4 + 6 more, against (0, 2) alone from (4, 2).
        let tasks = vec![vec![Cell(4), Cell(10)], vec![Cell(10)]];
        let mut board = TaskBoard::new(g.clone(), Regions::of(&g), tasks, 2, 1);
        assert_eq!(board.assign_free(&[Cell(14)], |_| false, None), [(0, 1)]);
    }
}
