//! What a move does, in each action model: the one definition the
//! validator, the replay, the solvers and the result files read.
//!
//! - `grid`: a robot is a cell; each step it moves to one of the four
//!   neighbours or waits ([`crate::core::Action`]).
//! - `rotation` (LoRR's `MAPF_T`): a robot is a cell and a heading; each
//!   step it moves one cell forward (F), turns 90° clockwise (R) or
//!   counter-clockwise (C), or waits (W). Headings are numbered as LoRR's:
//!   0 east, 1 south (the next row down), 2 west, 3 north.
//!
//! Conflicts are the same in both: no two robots on one cell, no two
//! exchanging cells in one step. A turn keeps the robot on its cell, so in
//! conflict terms it is a wait.

use crate::core::grid::{Action, Cell, Grid};
use serde::{Deserialize, Serialize};

/// How robots move.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ActionModel {
    /// Four moves and a wait.
    #[default]
    Grid,
    /// Forward, turn clockwise, turn counter-clockwise, wait.
    Rotation,
}

impl ActionModel {
    pub const ALL: [ActionModel; 2] = [ActionModel::Grid, ActionModel::Rotation];

    pub fn as_str(self) -> &'static str {
        match self {
            ActionModel::Grid => "grid",
            ActionModel::Rotation => "rotation",
        }
    }

    pub fn parse(text: &str) -> Option<ActionModel> {
        ActionModel::ALL.into_iter().find(|m| m.as_str() == text)
    }
}

impl std::fmt::Display for ActionModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Which way a robot faces, in LoRR's numbering.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Heading {
    East = 0,
    South = 1,
    West = 2,
    North = 3,
}

impl Heading {
    /// In LoRR's order: clockwise from east.
    pub const ALL: [Heading; 4] = [Heading::East, Heading::South, Heading::West, Heading::North];
    pub fn index(self) -> usize {
        self as usize
    }

    pub fn clockwise(self) -> Heading {
        Heading::ALL[(self.index() + 1) % 4]
    }

    pub fn counter_clockwise(self) -> Heading {
        Heading::ALL[(self.index() + 3) % 4]
    }

    /// The grid move that goes one cell this way.
    pub fn as_move(self) -> Action {
        match self {
            Heading::East => Action::Right,
            Heading::South => Action::Down,
            Heading::West => Action::Left,
            Heading::North => Action::Up,
        }
    }

    /// The heading of a grid move (None for a wait).
    pub fn of_move(action: Action) -> Option<Heading> {
        Heading::ALL.into_iter().find(|h| h.as_move() == action)
    }

    /// The way from `from` to `to` on `grid`, if they are neighbours.
    pub fn between(grid: &Grid, from: Cell, to: Cell) -> Option<Heading> {
        Action::between(grid.coord(from), grid.coord(to)).and_then(Heading::of_move)
    }

    /// The letter LoRR's result files use: `E`, `S`, `W`, `N`.
    pub fn letter(self) -> char {
        match self {
            Heading::East => 'E',
            Heading::South => 'S',
            Heading::West => 'W',
            Heading::North => 'N',
        }
    }

    pub fn from_letter(letter: &str) -> Option<Heading> {
        Heading::ALL.into_iter().find(|h| letter.len() == 1 && letter.starts_with(h.letter()))
    }

    /// Quarter turns from `self` to `to`, the shorter way (0, 1 or 2).
    pub fn turns_to(self, to: Heading) -> u32 {
        let d = (to.index() + 4 - self.index()) % 4;
        d.min(4 - d) as u32
    }
}

/// A rotation-model action.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Turn {
    Forward,
    Clockwise,
    CounterClockwise,
    Wait,
}

impl Turn {
    pub const ALL: [Turn; 4] = [Turn::Forward, Turn::Clockwise, Turn::CounterClockwise, Turn::Wait];

    /// The letter LoRR's result files use: `F`, `R`, `C`, `W`.
    pub fn letter(self) -> char {
        match self {
            Turn::Forward => 'F',
            Turn::Clockwise => 'R',
            Turn::CounterClockwise => 'C',
            Turn::Wait => 'W',
        }
    }

    pub fn from_letter(letter: &str) -> Option<Turn> {
        Turn::ALL.into_iter().find(|t| letter.len() == 1 && letter.starts_with(t.letter()))
    }
}

/// A robot in the rotation model: its cell and the way it faces.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Pose {
    pub cell: Cell,
    pub heading: Heading,
}

impl Pose {
    pub fn new(cell: Cell, heading: Heading) -> Pose {
        Pose { cell, heading }
    }

    /// The cell in front, if it is on the map and free.
    pub fn ahead(self, grid: &Grid) -> Option<Cell> {
        grid.step(self.cell, self.heading.as_move())
    }

    /// Where `turn` takes this pose; None when moving forward would leave
    /// the map or enter an obstacle.
    pub fn after(self, grid: &Grid, turn: Turn) -> Option<Pose> {
        match turn {
            Turn::Forward => self.ahead(grid).map(|cell| Pose { cell, ..self }),
            Turn::Clockwise => Some(Pose { heading: self.heading.clockwise(), ..self }),
            Turn::CounterClockwise => Some(Pose { heading: self.heading.counter_clockwise(), ..self }),
            Turn::Wait => Some(self),
        }
    }

    /// The action that takes this pose to `to` in one step, if any.
    pub fn turn_to(self, grid: &Grid, to: Pose) -> Option<Turn> {
        Turn::ALL.into_iter().find(|&t| self.after(grid, t) == Some(to))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::formats::map::parse_map;
    use crate::core::Coord;

    fn open(w: u32, h: u32) -> Grid {
        let rows: String = (0..h).map(|_| ".".repeat(w as usize) + "\n").collect();
        parse_map(&format!("type octile\nheight {h}\nwidth {w}\nmap\n{rows}")).unwrap()
    }

    #[test]
    fn headings_turn_as_lorr_numbers_them() {
        assert_eq!(Heading::East.clockwise(), Heading::South);
        assert_eq!(Heading::East.counter_clockwise(), Heading::North);
        assert_eq!(Heading::North.clockwise(), Heading::East);
        assert_eq!(Heading::from_letter("S"), Some(Heading::South));
        assert_eq!(Heading::from_letter("SS"), None);
        assert_eq!((Heading::East.turns_to(Heading::West), Heading::East.turns_to(Heading::North)), (2, 1));
        for h in Heading::ALL {
            assert_eq!(Heading::of_move(h.as_move()), Some(h));
        }
        let g = open(3, 3);
        let at = |x, y| g.cell(Coord::new(x, y)).unwrap();
        assert_eq!(Heading::between(&g, at(1, 1), at(1, 2)), Some(Heading::South), "south is row + 1");
        assert_eq!(Heading::between(&g, at(1, 1), at(1, 1)), None);
        assert_eq!(Heading::between(&g, at(0, 0), at(1, 1)), None, "diagonal");
    }

    #[test]
    fn forward_moves_the_way_the_robot_faces_and_turns_stay_put() {
        let g = open(3, 3);
        let at = |x, y| g.cell(Coord::new(x, y)).unwrap();
        let east = Pose::new(at(1, 1), Heading::East);
        assert_eq!(east.after(&g, Turn::Forward), Some(Pose::new(at(2, 1), Heading::East)));
        let south = Pose::new(at(1, 1), Heading::South);
        assert_eq!(south.after(&g, Turn::Forward), Some(Pose::new(at(1, 2), Heading::South)), "south is row + 1");
        assert_eq!(east.after(&g, Turn::Clockwise), Some(south));
        assert_eq!(east.after(&g, Turn::CounterClockwise), Some(Pose::new(at(1, 1), Heading::North)));
        assert_eq!(east.after(&g, Turn::Wait), Some(east));
        // Off the map ahead: no forward move.
        assert_eq!(Pose::new(at(2, 1), Heading::East).after(&g, Turn::Forward), None);
        // One action between two poses, or none: a sideways step is not a move.
        assert_eq!(east.turn_to(&g, south), Some(Turn::Clockwise));
        assert_eq!(east.turn_to(&g, Pose::new(at(1, 2), Heading::East)), None);
        assert_eq!(east.turn_to(&g, Pose::new(at(1, 1), Heading::West)), None, "a half turn takes two steps");
    }
}
