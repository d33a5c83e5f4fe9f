//! A session's tasks: the open pool (LoRR's reveal rule), who holds what,
//! errands done, and the greedy assignment of open tasks to free robots.
//! The same rules as `core::lifelong::replay`, kept apart on purpose: the
//! replay checks this bookkeeping, it does not share it.

use crate::core::grid::{Cell, Grid};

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

pub struct TaskBoard {
    tasks: Vec<Errands>,
    /// Per task: its first errand's (x, y) and the Manhattan length through
    /// the rest, so that a candidate costs one subtraction pair.
    first: Vec<(u32, u32)>,
    inner: Vec<u32>,
    /// Tasks `0..revealed` have been revealed.
    revealed: usize,
    /// Revealed tasks that no robot holds and that are not finished.
    open: Vec<usize>,
    /// Per robot: the task it holds and the errands of it done.
    holding: Vec<Option<(usize, usize)>>,
    finished: usize,
}

impl TaskBoard {
    /// `pool_size` tasks open at first, in file order.
    /// Every task must have at least one errand on `grid`.
    pub fn new(grid: &Grid, tasks: Vec<Errands>, pool_size: usize, robots: usize) -> TaskBoard {
        let revealed = pool_size.min(tasks.len());
        let xy = |c: Cell| {
            let at = grid.coord(c);
            (at.x as u32, at.y as u32)
        };
        let first = tasks.iter().map(|t| xy(t[0])).collect();
        let inner = tasks.iter().map(|t| t.windows(2).map(|w| manhattan(xy(w[0]), xy(w[1]))).sum()).collect();
        TaskBoard {
            tasks,
            first,
            inner,
            revealed,
            open: (0..revealed).collect(),
            holding: vec![None; robots],
            finished: 0,
        }
    }

    pub fn finished(&self) -> usize {
        self.finished
    }

    pub fn open_count(&self) -> usize {
        self.open.len()
    }

    /// The task robot `r` holds, if any.
    pub fn task_of(&self, robot: usize) -> Option<usize> {
        self.holding[robot].map(|(task, _)| task)
    }

    /// Where robot `r` is headed: its task's next errand, or None when it holds none.
    pub fn next_errand(&self, robot: usize) -> Option<Cell> {
        self.holding[robot].map(|(task, done)| self.tasks[task][done])
    }

    /// Gives every free robot the open task it can finish soonest, by
    /// Manhattan distance to the first errand and between errands (the kit's
    /// greedy rule, with Manhattan standing in for the map distance so that
    /// 10 000 free robots at the first step cost no table per open task).
    /// Robots are served in index order. Returns the `(robot, task)` pairs.
    pub fn assign_free(&mut self, grid: &Grid, positions: &[Cell]) -> Vec<(usize, usize)> {
        let mut made = Vec::new();
        for (robot, &position) in positions.iter().enumerate() {
            if self.holding[robot].is_some() || self.open.is_empty() {
                continue;
            }
            let at = grid.coord(position);
            let from = (at.x as u32, at.y as u32);
            let cost = |task: usize| manhattan(from, self.first[task]) + self.inner[task];
            let best = (0..self.open.len()).min_by_key(|&i| (cost(self.open[i]), self.open[i]));
            if let Some(i) = best {
                let task = self.open.swap_remove(i);
                self.holding[robot] = Some((task, 0));
                made.push((robot, task));
            }
        }
        made
    }

    /// Robot `r` stands on `at` after a move: its next errand, if there.
    pub fn arrive(&mut self, robot: usize, at: Cell) -> Option<Progress> {
        let (task, done) = self.holding[robot]?;
        if self.tasks[task][done] != at {
            return None;
        }
        if done + 1 < self.tasks[task].len() {
            self.holding[robot] = Some((task, done + 1));
            return Some(Progress::Errand { task });
        }
        self.holding[robot] = None;
        self.finished += 1;
        // A finished task's place in the pool goes to the next in the file.
        if self.revealed < self.tasks.len() {
            self.open.push(self.revealed);
            self.revealed += 1;
        }
        Some(Progress::Finished { task })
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
        let mut board = TaskBoard::new(&g, tasks, 2, 2);
        // Robot 0 on cell 0: task 1 costs 1 + 1, task 0 costs 4.
        let made = board.assign_free(&g, &[Cell(0), Cell(3)]);
        assert_eq!(made, [(0, 1), (1, 0)]);
        assert_eq!(board.open_count(), 0, "task 2 is not revealed yet");
        assert_eq!(board.arrive(0, Cell(0)), None, "not the next errand");
        assert_eq!(board.arrive(0, Cell(1)), Some(Progress::Errand { task: 1 }));
        assert_eq!(board.next_errand(0), Some(Cell(0)));
        assert_eq!(board.arrive(0, Cell(0)), Some(Progress::Finished { task: 1 }));
        assert_eq!((board.finished(), board.open_count(), board.task_of(0)), (1, 1, None));
        assert_eq!(board.assign_free(&g, &[Cell(0), Cell(3)]), [(0, 2)]);
    }
}
