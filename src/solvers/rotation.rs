//! From cell moves to rotation-model actions ([`crate::core::motion`]).
//!
//! A planner that chose each robot's next cell (PIBT: no two robots move
//! onto one cell, none swap) is turned into one rotation-model step: a robot facing its next
//! cell moves forward; one facing elsewhere turns a quarter towards it and
//! stays. A robot that stays anyway may turn towards the way it will want
//! to go. Then no robot may move onto a cell whose robot stays: such a move
//! is cancelled, and so, in a chain, is every move onto the cell of a robot
//! whose move was cancelled. The result has no vertex conflict (only
//! cancelled robots changed, back onto their own cells, which nobody else
//! enters any more) and no swap (the cell moves had none, and cancelling
//! adds none).

use crate::core::grid::{Cell, Grid};
use crate::core::motion::{Heading, Pose};

const NONE: u32 = u32::MAX;

/// The cells robots set out for and have not reached. A robot that PIBT
/// sends to a neighbour it does not face turns and stays; decided afresh
/// the next step it is sent elsewhere as often as not, and turns again, so
/// that a robot pushed out of a corridor never leaves it. Kept instead (the
/// kit's planner keeps such decisions too), the cell stays reserved for its
/// robot, which is not planned again until it stands there
/// ([`crate::solvers::pibt::Pibt::step_holding`]).
pub struct Commitments {
    cell: Vec<Option<Cell>>,
    held: Vec<(usize, Cell)>,
}

impl Commitments {
    pub fn new(robots: usize) -> Commitments {
        Commitments { cell: vec![None; robots], held: Vec::new() }
    }

    /// After a step: `chosen` is each robot's next cell as planned (before
    /// [`Turner::commit`]), `reached` where it stands now, `from` where it
    /// stood. A robot that moved, or chose to stay, holds nothing.
    pub fn record(&mut self, from: &[Cell], chosen: &[Cell], reached: &[Cell]) {
        for robot in 0..from.len() {
            let set_out = chosen[robot] != from[robot] && reached[robot] == from[robot];
            self.cell[robot] = set_out.then_some(chosen[robot]);
        }
    }

    /// The held cells, robot by robot, of robots still next to them (one
    /// placed elsewhere since holds nothing).
    pub fn held(&mut self, grid: &Grid, at: &[Cell]) -> &[(usize, Cell)] {
        self.held.clear();
        for (robot, cell) in self.cell.iter_mut().enumerate() {
            match *cell {
                Some(c) if grid.neighbors(at[robot]).any(|n| n == c) => self.held.push((robot, c)),
                _ => *cell = None,
            }
        }
        &self.held
    }
}

/// Scratch space for [`Turner::commit`], reused step to step.
pub struct Turner {
    /// Robot standing on each cell now.
    occupant: Vec<u32>,
    /// Robot moving onto each cell this step.
    incoming: Vec<u32>,
    moving: Vec<bool>,
    cancelled: Vec<usize>,
}

impl Turner {
    pub fn new(grid: &Grid) -> Turner {
        Turner {
            occupant: vec![NONE; grid.num_cells()],
            incoming: vec![NONE; grid.num_cells()],
            moving: Vec::new(),
            cancelled: Vec::new(),
        }
    }

    /// Turns the cell moves `next` (from `poses`: no two robots move onto
    /// one cell and none swap, though a robot may stay on a cell another
    /// moves onto, whose move is then cancelled) into one rotation-model step: `next` and `facing` become every
    /// robot's cell and heading after it. `wants(robot)` is the heading a
    /// robot that stays would like to face (None: no preference).
    /// Returns how many robots moved forward.
    pub fn commit(
        &mut self,
        grid: &Grid,
        poses: &[Pose],
        next: &mut [Cell],
        facing: &mut [Heading],
        mut wants: impl FnMut(usize) -> Option<Heading>,
    ) -> usize {
        let n = poses.len();
        self.moving.clear();
        self.moving.resize(n, false);
        for (robot, p) in poses.iter().enumerate() {
            self.occupant[p.cell.index()] = robot as u32;
            facing[robot] = p.heading;
            let toward = if next[robot] == p.cell { wants(robot) } else { Heading::between(grid, p.cell, next[robot]) };
            match toward {
                Some(h) if h == p.heading && next[robot] != p.cell => {
                    self.moving[robot] = true;
                    self.incoming[next[robot].index()] = robot as u32;
                }
                Some(h) if h != p.heading => {
                    facing[robot] = quarter_turn_towards(p.heading, h);
                    next[robot] = p.cell;
                }
                _ => next[robot] = p.cell,
            }
        }
        // A move onto a staying robot's cell is cancelled, and in a chain
        // every move onto the cell of a robot whose move was cancelled.
        self.cancelled.clear();
        for (robot, &to) in next.iter().enumerate() {
            if self.moving[robot] {
                let there = self.occupant[to.index()];
                if there != NONE && !self.moving[there as usize] {
                    self.cancelled.push(robot);
                }
            }
        }
        while let Some(robot) = self.cancelled.pop() {
            if !self.moving[robot] {
                continue;
            }
            self.moving[robot] = false;
            self.incoming[next[robot].index()] = NONE;
            next[robot] = poses[robot].cell;
            let behind = self.incoming[poses[robot].cell.index()];
            if behind != NONE && self.moving[behind as usize] {
                self.cancelled.push(behind as usize);
            }
        }
        let moved = self.moving.iter().filter(|&&m| m).count();
        for (robot, p) in poses.iter().enumerate() {
            self.occupant[p.cell.index()] = NONE;
            if self.moving[robot] {
                self.incoming[next[robot].index()] = NONE;
            }
        }
        moved
    }
}

/// One quarter turn from `from` towards `to` (clockwise for a half turn).
fn quarter_turn_towards(from: Heading, to: Heading) -> Heading {
    if from.counter_clockwise() == to {
        to
    } else {
        from.clockwise()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::motion::Heading::{East as E, North as N, South as S, West as W};
    use crate::core::validator::StepChecker;

    fn corridor(n: u32) -> Grid {
        Grid::new(n, 1, vec![true; n as usize]).unwrap()
    }

    fn step(grid: &Grid, poses: &[Pose], wanted: &[u32]) -> (Vec<Cell>, Vec<Heading>) {
        let mut next: Vec<Cell> = wanted.iter().map(|&c| Cell(c)).collect();
        let mut facing = vec![E; poses.len()];
        Turner::new(grid).commit(grid, poses, &mut next, &mut facing, |_| None);
        let cells: Vec<Cell> = poses.iter().map(|p| p.cell).collect();
        assert!(StepChecker::new(grid).check(grid, 1, &cells, &next).is_ok());
        for (r, p) in poses.iter().enumerate() {
            assert!(p.turn_to(grid, Pose::new(next[r], facing[r])).is_some(), "robot {r}: one action");
        }
        (next, facing)
    }

    #[test]
    fn facing_robots_move_and_others_turn_first() {
        let g = corridor(4);
        // Robot 0 faces east and wants cell 1, to the east: forward. Robot 1
        // on cell 3 faces north and wants cell 2, to the west: it turns
        // counter-clockwise and stays.
        let poses = [Pose::new(Cell(0), E), Pose::new(Cell(3), N)];
        let (next, facing) = step(&g, &poses, &[1, 2]);
        assert_eq!((next, facing), (vec![Cell(1), Cell(3)], vec![E, W]));
        // Facing away: a half turn starts clockwise.
        let (next, facing) = step(&g, &[Pose::new(Cell(1), E)], &[0]);
        assert_eq!((next, facing), (vec![Cell(1)], vec![S]));
    }

    #[test]
    fn a_move_onto_a_robot_that_turns_is_cancelled_down_the_chain() {
        let g = corridor(4);
        // A train 0 → 1 → 2 → 3, its head (on 2) facing north: the head turns,
        // so the two behind it cannot move up either.
        let poses = [Pose::new(Cell(0), E), Pose::new(Cell(1), E), Pose::new(Cell(2), N)];
        let (next, facing) = step(&g, &poses, &[1, 2, 3]);
        assert_eq!(next, vec![Cell(0), Cell(1), Cell(2)]);
        assert_eq!(facing, vec![E, E, E]);
        // With its head facing east the whole train moves.
        let poses = [Pose::new(Cell(0), E), Pose::new(Cell(1), E), Pose::new(Cell(2), E)];
        let (next, _) = step(&g, &poses, &[1, 2, 3]);
        assert_eq!(next, vec![Cell(1), Cell(2), Cell(3)]);
    }

    #[test]
    fn a_move_onto_a_held_cell_whose_robot_stays_is_cancelled() {
        let g = corridor(3);
        // Robot 0 holds cell 1 and faces it; robot 1, on cell 1, could go
        // nowhere and stays: robot 0 waits behind it.
        let poses = [Pose::new(Cell(0), E), Pose::new(Cell(1), W)];
        let (next, facing) = step(&g, &poses, &[1, 1]);
        assert_eq!((next, facing), (vec![Cell(0), Cell(1)], vec![E, W]));
    }

    #[test]
    fn a_robot_that_stays_turns_the_way_it_wants() {
        let g = corridor(3);
        let poses = [Pose::new(Cell(1), N)];
        let mut next = vec![Cell(1)];
        let mut facing = vec![N];
        Turner::new(&g).commit(&g, &poses, &mut next, &mut facing, |_| Some(W));
        assert_eq!((next[0], facing[0]), (Cell(1), W));
    }

    #[test]
    fn a_robot_holds_the_cell_it_set_out_for_until_it_stands_there() {
        let g = corridor(4);
        let mut held = Commitments::new(2);
        // Robot 0 set out for cell 1 and turned; robot 1 chose to stay.
        held.record(&[Cell(0), Cell(3)], &[Cell(1), Cell(3)], &[Cell(0), Cell(3)]);
        assert_eq!(held.held(&g, &[Cell(0), Cell(3)]), &[(0, Cell(1))]);
        // Still turning: it keeps the cell.
        held.record(&[Cell(0), Cell(3)], &[Cell(1), Cell(3)], &[Cell(0), Cell(3)]);
        assert_eq!(held.held(&g, &[Cell(0), Cell(3)]), &[(0, Cell(1))]);
        // Placed elsewhere, it no longer borders the cell, and holds nothing.
        assert!(held.held(&g, &[Cell(3), Cell(2)]).is_empty());
        // Moved: nothing held.
        held.record(&[Cell(0), Cell(3)], &[Cell(1), Cell(3)], &[Cell(1), Cell(3)]);
        assert!(held.held(&g, &[Cell(1), Cell(3)]).is_empty());
    }
}
