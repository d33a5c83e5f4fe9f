//! The independent replay of a lifelong run (grid or rotation model,
//! [`crate::core::motion`]): every move legal,
//! no vertex or swap conflict, every task assigned only while it is open and
//! free, and counted as finished only where its robot reached its errands in
//! order. What `himap validate --lifelong` runs; it imports no solver or
//! planner, so a planner's bookkeeping cannot vouch for itself.
//!
//! The rules (LoRR 2024's, `../shared/lifelong/README.md`, for one task per
//! robot at a time):
//! - the open pool starts as the first `pool_size` tasks of the file; when
//!   `k` tasks finish at a step, the next `k` in file order open;
//! - a robot holds at most one task; it may be given one at step `t` (before
//!   its move from `t`) when the task is open and held by no one once the
//!   step's changes are made;
//! - a robot's task may be taken back, or changed for another, until the
//!   robot reaches its first errand (the kit's scheduler does both); once
//!   the task is opened, the robot keeps it until it is finished;
//! - after each move, a robot on its task's next errand completes that
//!   errand (one per step); completing the last finishes the task, and the
//!   robot holds none from then on.

use crate::core::grid::{Cell, Grid};
use crate::core::motion::{Heading, Pose};
use thiserror::Error;

/// A run to replay: where every robot was at every step, and when it was
/// given which task.
#[derive(Clone, Debug)]
pub struct LifelongRun {
    /// `positions[t][robot]`, from step 0 (the starts) to the last step.
    pub positions: Vec<Vec<Cell>>,
    /// The rotation model: `headings[t][robot]` beside `positions` (every
    /// robot starts facing east). None in the grid model.
    pub headings: Option<Vec<Vec<Heading>>>,
    /// Per robot, `(step, task)` changes of its task in the order they were
    /// made; `None`: from `step` on it holds none (a task taken back).
    pub assignments: Vec<Vec<(usize, Option<usize>)>>,
    /// The tasks finished that the run claims.
    pub claimed_finished: usize,
    /// The errands reached that the run claims, in order (a LoRR 2024 file's
    /// `events`); None where the run says nothing of them.
    pub claimed_errands: Option<Vec<ErrandEvent>>,
}

/// A robot on its task's next errand after the move into step `t`: LoRR
/// 2024's event `[t, robot, task, next]`, where `next` counts the task's
/// errands reached so far (this one included), so it equals the number of
/// errands when the task is finished.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct ErrandEvent {
    pub t: usize,
    pub robot: usize,
    pub task: usize,
    pub next: usize,
}

/// What the replay found: the tasks finished, in order, as `(step, task,
/// robot)`, and every errand reached, in order (step, then robot).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Replay {
    pub finished: Vec<(usize, usize, usize)>,
    pub errands: Vec<ErrandEvent>,
}

#[derive(Clone, Debug, Error, PartialEq, Eq)]
pub enum LifelongViolation {
    #[error("step {step} has {found} positions for {expected} robots")]
    Shape { step: usize, expected: usize, found: usize },
    #[error("the run starts with robot {robot} at {found}, the problem at {expected}")]
    Start { robot: usize, expected: u32, found: u32 },
    #[error("step {step}: robot {robot} is on location {cell}, not a free cell of the map")]
    OffMap { step: usize, robot: usize, cell: u32 },
    #[error("step {step}: robot {robot} jumps from {from} to {to}")]
    Jump { step: usize, robot: usize, from: u32, to: u32 },
    #[error("step {step}: robot {robot} cannot go from location {from} facing {from_heading:?} to {to} facing {to_heading:?} in one action")]
    Turn { step: usize, robot: usize, from: u32, from_heading: Heading, to: u32, to_heading: Heading },
    #[error("the run's headings cover {found} steps and robots in some step, its positions {expected}")]
    Headings { expected: usize, found: usize },
    #[error("robot {robot} starts facing {found:?}; every robot starts facing east")]
    StartHeading { robot: usize, found: Heading },
    #[error("step {step}: robots {a} and {b} share location {cell}")]
    Vertex { step: usize, a: usize, b: usize, cell: u32 },
    #[error("step {step}: robots {a} and {b} swap places")]
    Swap { step: usize, a: usize, b: usize },
    #[error("step {step}: robot {robot} is given task {}, which {why}", task.map_or("none".to_string(), |t| t.to_string()))]
    Assignment { step: usize, robot: usize, task: Option<usize>, why: &'static str },
    #[error("the run claims {claimed} tasks finished; the replay counts {counted}")]
    Count { claimed: usize, counted: usize },
    #[error("the run's errand event {index} is {}; the replay has {}", show_event(.claimed), show_event(.replayed))]
    Errand { index: usize, claimed: Option<ErrandEvent>, replayed: Option<ErrandEvent> },
}

fn show_event(event: &Option<ErrandEvent>) -> String {
    match event {
        Some(e) => format!("[{}, {}, {}, {}] (step, robot, task, errands reached)", e.t, e.robot, e.task, e.next),
        None => "none".to_string(),
    }
}

/// Replays `run` on `grid` with `tasks` (errands per task, in file order),
/// the problem's `starts` and its open-pool size.
pub fn replay(
    grid: &Grid,
    starts: &[Cell],
    tasks: &[Vec<Cell>],
    pool_size: usize,
    run: &LifelongRun,
) -> Result<Replay, LifelongViolation> {
    let n = starts.len();
    let first = run.positions.first().map_or(&[][..], |p| p.as_slice());
    check_shape(0, n, first.len())?;
    if let Some(robot) = (0..n).find(|&r| first[r] != starts[r]) {
        return Err(LifelongViolation::Start { robot, expected: starts[robot].0, found: first[robot].0 });
    }
    if run.assignments.len() != n {
        return Err(LifelongViolation::Shape { step: 0, expected: n, found: run.assignments.len() });
    }
    check_headings(run)?;
    let mut ledger = Ledger::new(tasks.len(), pool_size, n);
    let mut next_assignment = vec![0usize; n];
    let mut occupant = vec![u32::MAX; grid.num_cells()];
    let mut finished = Vec::new();
    let mut errands = Vec::new();
    for (t, now) in run.positions.iter().enumerate() {
        check_shape(t, n, now.len())?;
        check_cells(grid, t, now, &mut occupant)?;
        if t > 0 {
            let before = &run.positions[t - 1];
            check_moves(grid, t, before, now, &occupant)?;
            if let Some(headings) = &run.headings {
                check_turns(grid, t, (before, &headings[t - 1]), (now, &headings[t]))?;
            }
            // Errands after the move into step t.
            for (robot, &at) in now.iter().enumerate() {
                let Some(reached) = ledger.arrive(robot, at, tasks) else { continue };
                errands.push(ErrandEvent { t, robot, task: reached.task, next: reached.next });
                if reached.finished {
                    finished.push((t, reached.task, robot));
                }
            }
            ledger.reveal_for_finished();
        }
        for &c in now {
            occupant[c.index()] = u32::MAX;
        }
        // Changes made at step t, before the move from t: first every robot
        // whose task changes gives up the one it holds (a task may pass
        // from one robot to another in one step), then each takes its new one.
        let at_t = |robot: usize, k: usize| run.assignments[robot].get(k).filter(|(s, _)| *s == t).copied();
        for (robot, &k) in next_assignment.iter().enumerate() {
            if let Some((step, task)) = at_t(robot, k) {
                ledger.give_up(robot).map_err(|why| LifelongViolation::Assignment { step, robot, task, why })?;
            }
        }
        for (robot, k) in next_assignment.iter_mut().enumerate() {
            while let Some((step, task)) = at_t(robot, *k) {
                let violation = |why| LifelongViolation::Assignment { step, robot, task, why };
                ledger.give_up(robot).map_err(violation)?;
                if let Some(task) = task {
                    ledger.assign(robot, task).map_err(violation)?;
                }
                *k += 1;
            }
        }
    }
    // An assignment after the last step, or out of order, was never made.
    for (robot, list) in run.assignments.iter().enumerate() {
        if let Some(&(step, task)) = list.get(next_assignment[robot]) {
            let why = "comes out of step order or after the last step";
            return Err(LifelongViolation::Assignment { step, robot, task, why });
        }
    }
    if finished.len() != run.claimed_finished {
        return Err(LifelongViolation::Count { claimed: run.claimed_finished, counted: finished.len() });
    }
    if let Some(claimed) = &run.claimed_errands {
        let differ = (0..claimed.len().max(errands.len())).find(|&i| claimed.get(i) != errands.get(i));
        if let Some(index) = differ {
            let (claimed, replayed) = (claimed.get(index).copied(), errands.get(index).copied());
            return Err(LifelongViolation::Errand { index, claimed, replayed });
        }
    }
    Ok(Replay { finished, errands })
}

fn check_shape(step: usize, expected: usize, found: usize) -> Result<(), LifelongViolation> {
    match found == expected {
        true => Ok(()),
        false => Err(LifelongViolation::Shape { step, expected, found }),
    }
}

/// Every robot on a free cell, no two on one; fills `occupant` for the move check.
fn check_cells(grid: &Grid, step: usize, now: &[Cell], occupant: &mut [u32]) -> Result<(), LifelongViolation> {
    for (robot, &c) in now.iter().enumerate() {
        if c.index() >= grid.num_cells() || !grid.is_passable(c) {
            return Err(LifelongViolation::OffMap { step, robot, cell: c.0 });
        }
        let other = occupant[c.index()];
        if other != u32::MAX {
            return Err(LifelongViolation::Vertex { step, a: other as usize, b: robot, cell: c.0 });
        }
        occupant[c.index()] = robot as u32;
    }
    Ok(())
}

/// In the rotation model: a heading for every robot at every step, east at
/// step 0.
fn check_headings(run: &LifelongRun) -> Result<(), LifelongViolation> {
    let Some(headings) = &run.headings else { return Ok(()) };
    if headings.len() != run.positions.len() {
        return Err(LifelongViolation::Headings { expected: run.positions.len(), found: headings.len() });
    }
    for (h, p) in headings.iter().zip(&run.positions) {
        if h.len() != p.len() {
            return Err(LifelongViolation::Headings { expected: p.len(), found: h.len() });
        }
    }
    match headings.first().and_then(|h| h.iter().position(|&x| x != Heading::East)) {
        Some(robot) => Err(LifelongViolation::StartHeading { robot, found: headings[0][robot] }),
        None => Ok(()),
    }
}

/// In the rotation model, each robot's step is one action: forward the way
/// it faces, a quarter turn on the spot, or a wait.
fn check_turns(
    grid: &Grid,
    step: usize,
    (before, was_facing): (&[Cell], &[Heading]),
    (now, facing): (&[Cell], &[Heading]),
) -> Result<(), LifelongViolation> {
    for robot in 0..now.len() {
        let (from, to) = (Pose::new(before[robot], was_facing[robot]), Pose::new(now[robot], facing[robot]));
        if from.turn_to(grid, to).is_none() {
            return Err(LifelongViolation::Turn {
                step,
                robot,
                from: from.cell.0,
                from_heading: from.heading,
                to: to.cell.0,
                to_heading: to.heading,
            });
        }
    }
    Ok(())
}

/// Each move a wait or a step to a neighbour; no two robots trade cells.
/// `occupant` holds step `step`'s robots by cell.
fn check_moves(
    grid: &Grid,
    step: usize,
    before: &[Cell],
    now: &[Cell],
    occupant: &[u32],
) -> Result<(), LifelongViolation> {
    for (robot, (&from, &to)) in before.iter().zip(now).enumerate() {
        if from != to && !grid.neighbors(from).any(|c| c == to) {
            return Err(LifelongViolation::Jump { step, robot, from: from.0, to: to.0 });
        }
        // A swap: the robot now on our old cell came from our new one.
        let other = occupant[from.index()];
        if from != to && other != u32::MAX && other as usize != robot && before[other as usize] == to {
            let (a, b) = (robot.min(other as usize), robot.max(other as usize));
            return Err(LifelongViolation::Swap { step, a, b });
        }
    }
    Ok(())
}

/// An errand reached: of which task, its errands reached so far, and
/// whether that was the last.
struct Reached {
    task: usize,
    next: usize,
    finished: bool,
}

/// The replay's own bookkeeping of tasks: open, held, errands done.
struct Ledger {
    /// Tasks `0..revealed` have been revealed (open unless finished).
    revealed: usize,
    num_tasks: usize,
    done: Vec<bool>,
    holder: Vec<Option<usize>>,
    /// Per robot: its task and the errands of it completed.
    holding: Vec<Option<(usize, usize)>>,
    finished_this_step: usize,
}

impl Ledger {
    fn new(num_tasks: usize, pool_size: usize, robots: usize) -> Ledger {
        Ledger {
            revealed: pool_size.min(num_tasks),
            num_tasks,
            done: vec![false; num_tasks],
            holder: vec![None; num_tasks],
            holding: vec![None; robots],
            finished_this_step: 0,
        }
    }

    fn assign(&mut self, robot: usize, task: usize) -> Result<(), &'static str> {
        if task >= self.num_tasks {
            return Err("is not in the task file");
        }
        if task >= self.revealed {
            return Err("is not revealed yet");
        }
        if self.done[task] {
            return Err("is finished already");
        }
        if self.holder[task].is_some() {
            return Err("another robot holds");
        }
        self.holder[task] = Some(robot);
        self.holding[robot] = Some((task, 0));
        Ok(())
    }

    /// The robot gives up the task it holds, which goes back to the open
    /// pool; refused once it has reached an errand of it.
    fn give_up(&mut self, robot: usize) -> Result<(), &'static str> {
        match self.holding[robot] {
            Some((_, done)) if done > 0 => Err("comes while the robot's task is opened (an errand of it reached)"),
            Some((task, _)) => {
                self.holder[task] = None;
                self.holding[robot] = None;
                Ok(())
            }
            None => Ok(()),
        }
    }

    /// The robot stands on `at` after a move: its next errand, if there.
    fn arrive(&mut self, robot: usize, at: Cell, tasks: &[Vec<Cell>]) -> Option<Reached> {
        let (task, done) = self.holding[robot]?;
        let errands = &tasks[task];
        if errands.get(done) != Some(&at) {
            return None;
        }
        let next = done + 1;
        if next < errands.len() {
            self.holding[robot] = Some((task, next));
            return Some(Reached { task, next, finished: false });
        }
        self.holding[robot] = None;
        self.holder[task] = None;
        self.done[task] = true;
        self.finished_this_step += 1;
        Some(Reached { task, next, finished: true })
    }

    fn reveal_for_finished(&mut self) {
        self.revealed = (self.revealed + self.finished_this_step).min(self.num_tasks);
        self.finished_this_step = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4x1 corridor: cells 0 1 2 3.
    fn corridor() -> Grid {
        Grid::new(4, 1, vec![true; 4]).unwrap()
    }

    fn cells(v: &[u32]) -> Vec<Cell> {
        v.iter().map(|&c| Cell(c)).collect()
    }

    #[test]
    fn a_task_is_finished_where_its_errands_were_reached_in_order() {
        let g = corridor();
        // Task 0: go to 3 then back to 1. Task 1 opens when 0 finishes.
        let tasks = vec![cells(&[3, 1]), cells(&[0])];
        let positions = [0, 1, 2, 3, 2, 1, 0].iter().map(|&c| cells(&[c])).collect();
        let run = LifelongRun {
            positions,
            headings: None,
            assignments: vec![vec![(0, Some(0)), (5, Some(1))]],
            claimed_finished: 2,
            claimed_errands: None,
        };
        let r = replay(&g, &cells(&[0]), &tasks, 1, &run).unwrap();
        assert_eq!(r.finished, [(5, 0, 0), (6, 1, 0)]);
        let event = |t, task, next| ErrandEvent { t, robot: 0, task, next };
        assert_eq!(r.errands, [event(3, 0, 1), event(5, 0, 2), event(6, 1, 1)]);
        // The events a file claims must be the replay's, in order.
        let claims = |claimed: Vec<ErrandEvent>| {
            replay(&g, &cells(&[0]), &tasks, 1, &LifelongRun { claimed_errands: Some(claimed), ..run.clone() })
        };
        assert!(claims(r.errands.clone()).is_ok());
        let e = claims(vec![event(3, 0, 1), event(5, 0, 1), event(6, 1, 1)]).unwrap_err();
        assert_eq!(
            e,
            LifelongViolation::Errand { index: 1, claimed: Some(event(5, 0, 1)), replayed: Some(event(5, 0, 2)) }
        );
        let e = claims(vec![event(3, 0, 1), event(5, 0, 2)]).unwrap_err();
        assert_eq!(e, LifelongViolation::Errand { index: 2, claimed: None, replayed: Some(event(6, 1, 1)) });
    }

    #[test]
    fn errands_out_of_order_do_not_count() {
        let g = corridor();
        let tasks = vec![cells(&[3, 1])];
        // Passes 1 first (not the first errand), then 3, and never 1 again.
        let positions = [0, 1, 2, 3].iter().map(|&c| cells(&[c])).collect();
        let run = LifelongRun {
            positions,
            headings: None,
            assignments: vec![vec![(0, Some(0))]],
            claimed_finished: 1,
            claimed_errands: None,
        };
        let e = replay(&g, &cells(&[0]), &tasks, 1, &run).unwrap_err();
        assert_eq!(e, LifelongViolation::Count { claimed: 1, counted: 0 });
    }

    #[test]
    fn moves_and_conflicts_are_checked() {
        let g = corridor();
        let tasks = vec![cells(&[3])];
        let run = |steps: &[[u32; 2]]| LifelongRun {
            positions: steps.iter().map(|s| cells(s)).collect(),
            headings: None,
            assignments: vec![vec![], vec![]],
            claimed_finished: 0,
            claimed_errands: None,
        };
        let starts = cells(&[0, 2]);
        assert_eq!(
            replay(&g, &starts, &tasks, 1, &run(&[[0, 2], [2, 3]])),
            Err(LifelongViolation::Jump { step: 1, robot: 0, from: 0, to: 2 })
        );
        assert_eq!(
            replay(&g, &starts, &tasks, 1, &run(&[[0, 2], [1, 1]])),
            Err(LifelongViolation::Vertex { step: 1, a: 0, b: 1, cell: 1 })
        );
        assert_eq!(
            replay(&g, &starts, &tasks, 1, &run(&[[0, 2], [1, 2], [2, 1]])),
            Err(LifelongViolation::Swap { step: 2, a: 0, b: 1 })
        );
        assert!(matches!(replay(&g, &starts, &tasks, 1, &run(&[[1, 2]])), Err(LifelongViolation::Start { .. })));
        assert!(replay(&g, &starts, &tasks, 1, &run(&[[0, 2], [1, 3], [2, 3]])).is_ok());
    }

    #[test]
    fn a_task_is_given_only_while_open_and_free() {
        let g = corridor();
        let tasks = vec![cells(&[3]), cells(&[3]), cells(&[1])];
        let stay = |steps: usize| (0..steps).map(|_| cells(&[0, 2])).collect::<Vec<_>>();
        let case = |assignments: Vec<Vec<(usize, Option<usize>)>>| {
            replay(
                &g,
                &cells(&[0, 2]),
                &tasks,
                2,
                &LifelongRun {
                    positions: stay(3),
                    headings: None,
                    assignments,
                    claimed_finished: 0,
                    claimed_errands: None,
                },
            )
        };
        assert!(case(vec![vec![(0, Some(0))], vec![(1, Some(1))]]).is_ok());
        // Taken back before its first errand, a task may go to another
        // robot, in the same step or later; the robot may get another.
        assert!(case(vec![vec![(0, Some(0)), (1, Some(1))], vec![(1, Some(0))]]).is_ok());
        assert!(case(vec![vec![(0, Some(0)), (1, None)], vec![(2, Some(0))]]).is_ok());
        let why = |r: Result<Replay, LifelongViolation>| match r {
            Err(LifelongViolation::Assignment { why, .. }) => why,
            other => panic!("{other:?}"),
        };
        assert_eq!(why(case(vec![vec![(0, Some(2))], vec![]])), "is not revealed yet");
        assert_eq!(why(case(vec![vec![(0, Some(0))], vec![(1, Some(0))]])), "another robot holds");
        assert_eq!(why(case(vec![vec![(0, Some(7))], vec![]])), "is not in the task file");
        assert_eq!(why(case(vec![vec![(5, Some(0))], vec![]])), "comes out of step order or after the last step");
        // Robot 1 stands on task 0's first errand (cell 2): given task 0 at
        // step 0, it opens it on its move into step 1 and may not change it.
        let opened = vec![cells(&[2, 0]), cells(&[0]), cells(&[1])];
        let e = replay(
            &g,
            &cells(&[0, 2]),
            &opened,
            2,
            &LifelongRun {
                positions: stay(3),
                headings: None,
                assignments: vec![vec![], vec![(0, Some(0)), (2, Some(1))]],
                claimed_finished: 0,
                claimed_errands: None,
            },
        );
        assert_eq!(why(e), "comes while the robot's task is opened (an errand of it reached)");
    }

    /// The rotation model on a 4x1 corridor: robot 0 at cell 0, robot 1 at
    /// cell 3, both facing east at the start.
    fn rotation_run(steps: &[([u32; 2], [Heading; 2])]) -> LifelongRun {
        LifelongRun {
            positions: steps.iter().map(|(c, _)| cells(c)).collect(),
            headings: Some(steps.iter().map(|(_, h)| h.to_vec()).collect()),
            assignments: vec![vec![], vec![]],
            claimed_finished: 0,
            claimed_errands: None,
        }
    }

    #[test]
    fn rotation_moves_go_forward_or_turn_and_conflicts_still_count() {
        use Heading::{East as E, North as N, South as S, West as W};
        let g = corridor();
        let starts = cells(&[0, 3]);
        let tasks = vec![cells(&[3])];
        let check = |steps: &[([u32; 2], [Heading; 2])]| replay(&g, &starts, &tasks, 0, &rotation_run(steps));
        // Forward, then two turns on the spot (a half turn), then forward west;
        // robot 1 turns counter-clockwise twice.
        let legal = [([0, 3], [E, E]), ([1, 3], [E, N]), ([1, 3], [S, W]), ([1, 2], [W, W]), ([0, 2], [W, W])];
        assert!(check(&legal).is_ok(), "{:?}", check(&legal));
        // A step backwards is not an action: robot 0 faces east.
        let back = [([1, 3], [E, E]), ([0, 3], [E, E])];
        let starts_at_1 = cells(&[1, 3]);
        assert!(matches!(
            replay(&g, &starts_at_1, &tasks, 0, &rotation_run(&back)),
            Err(LifelongViolation::Turn { step: 1, robot: 0, .. })
        ));
        // A half turn in one step is not an action either.
        assert!(matches!(check(&[([0, 3], [E, E]), ([0, 3], [W, E])]), Err(LifelongViolation::Turn { .. })));
        // Robots start facing east.
        assert_eq!(check(&[([0, 3], [E, N])]), Err(LifelongViolation::StartHeading { robot: 1, found: N }));
        // Facing each other on neighbouring cells, both forward: a swap.
        let face_to_face = [([0, 3], [E, E]), ([1, 3], [E, N]), ([1, 3], [E, W]), ([1, 2], [E, W]), ([2, 1], [E, W])];
        assert_eq!(check(&face_to_face), Err(LifelongViolation::Swap { step: 4, a: 0, b: 1 }));
        // One turns on the spot while the other moves onto its cell: a vertex conflict.
        let onto = [([0, 3], [E, E]), ([1, 3], [E, N]), ([1, 3], [E, W]), ([1, 2], [E, W]), ([2, 2], [E, N])];
        assert!(matches!(check(&onto), Err(LifelongViolation::Vertex { step: 4, .. })));
        // Headings that do not cover every step are refused.
        let mut short = rotation_run(&legal);
        short.headings.as_mut().unwrap().pop();
        assert!(matches!(replay(&g, &starts, &tasks, 0, &short), Err(LifelongViolation::Headings { .. })));
    }
}
