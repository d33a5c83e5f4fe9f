//! A session's tasks: the open pool (LoRR's reveal rule for the tasks a
//! session starts with; tasks posted later are open at once), who holds
//! what, errands done, and the greedy assignment of open tasks to free robots.
//! The same rules as `core::lifelong::replay`, kept apart on purpose: the
//! replay checks this bookkeeping, it does not share it.

use crate::core::grid::{Cell, Grid};
use std::collections::VecDeque;
use std::sync::Arc;

/// One task's errands, to be reached in order.
pub type Errands = Vec<Cell>;

/// What happened to a robot's task at one step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Progress {
    /// Reached its next errand; more remain.
    Errand { task: usize },
    /// Reached its last errand: the task is done.
    Finished { task: usize },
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
/// in, and for the assignment rule its first errand's (x, y) and the
/// Manhattan length through the rest, so that a candidate costs one
/// subtraction pair.
#[derive(Clone, Debug)]
struct Task {
    id: usize,
    errands: Errands,
    region: u32,
    first: (u32, u32),
    inner: u32,
}

/// Holds only what is still to be done (tasks not yet revealed, open, held):
/// a finished task is dropped, so a session's board stays bounded however
/// long it runs.
pub struct TaskBoard {
    regions: Regions,
    /// The session's first tasks not yet revealed, in order.
    hidden: VecDeque<Task>,
    /// Revealed tasks that no robot holds and that are not finished.
    open: Vec<Task>,
    /// Per robot: the task it holds and the errands of it done.
    holding: Vec<Option<(Task, usize)>>,
    /// Tasks known so far (the next task's id).
    known: usize,
    finished: usize,
}

impl TaskBoard {
    /// `pool_size` tasks open at first, in file order; task ids are indices
    /// in `tasks`. Every task must have at least one errand on `grid`, all
    /// in one of `regions`.
    pub fn new(grid: &Grid, regions: Regions, tasks: Vec<Errands>, pool_size: usize, robots: usize) -> TaskBoard {
        let mut board = TaskBoard {
            regions,
            hidden: VecDeque::new(),
            open: Vec::new(),
            holding: vec![None; robots],
            known: 0,
            finished: 0,
        };
        let mut all = board.make(grid, tasks);
        board.open = all.drain(..pool_size.min(all.len())).collect();
        board.hidden = all.into();
        board
    }

    /// Adds tasks open at once (a controller's posts); returns their ids.
    pub fn post(&mut self, grid: &Grid, tasks: Vec<Errands>) -> std::ops::Range<usize> {
        let from = self.known;
        let made = self.make(grid, tasks);
        self.open.extend(made);
        from..self.known
    }

    fn make(&mut self, grid: &Grid, tasks: Vec<Errands>) -> Vec<Task> {
        let xy = |c: Cell| {
            let at = grid.coord(c);
            (at.x as u32, at.y as u32)
        };
        let from = self.known;
        self.known += tasks.len();
        tasks
            .into_iter()
            .enumerate()
            .map(|(i, errands)| {
                let inner = errands.windows(2).map(|w| manhattan(xy(w[0]), xy(w[1]))).sum();
                let region = self.regions.of_cell(errands[0]);
                Task { id: from + i, first: xy(errands[0]), region, inner, errands }
            })
            .collect()
    }

    /// Takes robot `r`'s task back into the open pool, its errands to be
    /// done again from the first; returns the task.
    pub fn release(&mut self, robot: usize) -> Option<usize> {
        let (task, _) = self.holding[robot].take()?;
        let id = task.id;
        self.open.push(task);
        Some(id)
    }

    /// Tasks known to the board (revealed or not, open, held or done).
    pub fn known(&self) -> usize {
        self.known
    }

    pub fn finished(&self) -> usize {
        self.finished
    }

    pub fn open_count(&self) -> usize {
        self.open.len()
    }

    /// The task robot `r` holds, if any.
    pub fn task_of(&self, robot: usize) -> Option<usize> {
        self.holding[robot].as_ref().map(|(task, _)| task.id)
    }

    /// Where robot `r` is headed: its task's next errand, or None when it holds none.
    pub fn next_errand(&self, robot: usize) -> Option<Cell> {
        self.holding[robot].as_ref().map(|(task, done)| task.errands[*done])
    }

    /// Gives every free robot the open task it can finish soonest, by
    /// Manhattan distance to the first errand and between errands (the kit's
    /// greedy rule, with Manhattan standing in for the map distance so that
    /// 10 000 free robots at the first step cost no table per open task).
    /// Robots are served in index order; those `busy` says are busy (a
    /// controller's goal) are not free, and a robot takes only tasks in its
    /// own part of the map. Returns the `(robot, task)` pairs.
    pub fn assign_free(
        &mut self,
        grid: &Grid,
        positions: &[Cell],
        busy: impl Fn(usize) -> bool,
    ) -> Vec<(usize, usize)> {
        let mut made = Vec::new();
        for (robot, &position) in positions.iter().enumerate() {
            if self.open.is_empty() {
                break;
            }
            if self.holding[robot].is_some() || busy(robot) {
                continue;
            }
            let at = grid.coord(position);
            let from = (at.x as u32, at.y as u32);
            let region = self.regions.of_cell(position);
            let cost = |t: &Task| (manhattan(from, t.first) + t.inner, t.id);
            let best =
                (0..self.open.len()).filter(|&i| self.open[i].region == region).min_by_key(|&i| cost(&self.open[i]));
            if let Some(i) = best {
                let task = self.open.swap_remove(i);
                made.push((robot, task.id));
                self.holding[robot] = Some((task, 0));
            }
        }
        made
    }

    /// Robot `r` stands on `at` after a move: its next errand, if there.
    pub fn arrive(&mut self, robot: usize, at: Cell) -> Option<Progress> {
        let (task, done) = self.holding[robot].as_mut()?;
        if task.errands[*done] != at {
            return None;
        }
        let id = task.id;
        if *done + 1 < task.errands.len() {
            *done += 1;
            return Some(Progress::Errand { task: id });
        }
        self.holding[robot] = None;
        self.finished += 1;
        // A finished task's place in the pool goes to the next in the file.
        if let Some(next) = self.hidden.pop_front() {
            self.open.push(next);
        }
        Some(Progress::Finished { task: id })
    }
}

fn manhattan(a: (u32, u32), b: (u32, u32)) -> u32 {
    a.0.abs_diff(b.0) + a.1.abs_diff(b.1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_robots_take_the_nearest_open_task_and_finished_ones_make_room() {
        let g = Grid::new(5, 1, vec![true; 5]).unwrap();
        let tasks = vec![vec![Cell(4)], vec![Cell(1), Cell(0)], vec![Cell(2)]];
        let mut board = TaskBoard::new(&g, Regions::of(&g), tasks, 2, 2);
        // Robot 0 on cell 0: task 1 costs 1 + 1, task 0 costs 4.
        let made = board.assign_free(&g, &[Cell(0), Cell(3)], |_| false);
        assert_eq!(made, [(0, 1), (1, 0)]);
        assert_eq!(board.open_count(), 0, "task 2 is not revealed yet");
        assert_eq!(board.arrive(0, Cell(0)), None, "not the next errand");
        assert_eq!(board.arrive(0, Cell(1)), Some(Progress::Errand { task: 1 }));
        assert_eq!(board.next_errand(0), Some(Cell(0)));
        assert_eq!(board.arrive(0, Cell(0)), Some(Progress::Finished { task: 1 }));
        assert_eq!((board.finished(), board.open_count(), board.task_of(0)), (1, 1, None));
        assert_eq!(board.assign_free(&g, &[Cell(0), Cell(3)], |_| false), [(0, 2)]);
    }

    #[test]
    fn posted_tasks_open_at_once_and_a_released_task_starts_over() {
        let g = Grid::new(5, 1, vec![true; 5]).unwrap();
        let mut board = TaskBoard::new(&g, Regions::of(&g), vec![vec![Cell(4)]], 0, 2);
        assert_eq!(board.open_count(), 0, "the file's task waits for a finished one");
        assert_eq!(board.post(&g, vec![vec![Cell(1), Cell(2)]]), 1..2);
        assert_eq!(board.assign_free(&g, &[Cell(0), Cell(3)], |r| r == 0), [(1, 1)], "robot 0 is busy");
        assert_eq!(board.arrive(1, Cell(1)), Some(Progress::Errand { task: 1 }));
        assert_eq!(board.release(1), Some(1));
        assert_eq!(board.assign_free(&g, &[Cell(0), Cell(3)], |_| false), [(0, 1)]);
        assert_eq!(board.next_errand(0), Some(Cell(1)), "from its first errand again");
    }

    #[test]
    fn a_robot_takes_only_tasks_in_its_part_of_the_map() {
        // Two corridors split by a wall: cells 0-2 and 4-6.
        let g = Grid::new(7, 1, vec![true, true, true, false, true, true, true]).unwrap();
        let mut board = TaskBoard::new(&g, Regions::of(&g), vec![vec![Cell(4)], vec![Cell(0)]], 2, 2);
        // Robot 0 on cell 2: both tasks are 2 away, and task 0 would win the
        // tie, but it is behind the wall.
        assert_eq!(board.assign_free(&g, &[Cell(2), Cell(6)], |_| false), [(0, 1), (1, 0)]);
    }
}
