//! The goal rule of POGEMA-style lifelong runs (the session rollouts of
//! aggregation, `examples/teacher_in_loop.rs`): a robot that reaches its
//! goal is given at once a free cell no robot heads for, uniform over those.

use crate::core::grid::Cell;
use rand::seq::IndexedRandom;
use rand_chacha::ChaCha8Rng;

/// Goals drawn over a set of free cells, each headed for by one robot at most.
pub struct FreshGoals {
    free: Vec<Cell>,
    /// By cell index: some robot heads there.
    heading_for: Vec<bool>,
    rng: ChaCha8Rng,
}

impl FreshGoals {
    /// Goals over `free` (cells of a map of `cells` cells), drawn by `rng`.
    pub fn new(cells: usize, free: Vec<Cell>, rng: ChaCha8Rng) -> FreshGoals {
        FreshGoals { free, heading_for: vec![false; cells], rng }
    }

    /// Marks `cell` as some robot's goal.
    pub fn claim(&mut self, cell: Cell) {
        self.heading_for[cell.index()] = true;
    }

    /// A free cell no robot heads for, now claimed; None when there is none.
    /// Rejection draws first (goals are few next to free cells), then a
    /// draw over the open cells.
    pub fn draw(&mut self) -> Option<Cell> {
        let cell = (0..16)
            .map(|_| self.free.choose(&mut self.rng).copied())
            .find(|c| c.is_none_or(|c| !self.heading_for[c.index()]))
            .flatten()
            .or_else(|| {
                let open: Vec<Cell> = self.free.iter().copied().filter(|c| !self.heading_for[c.index()]).collect();
                open.choose(&mut self.rng).copied()
            })?;
        self.claim(cell);
        Some(cell)
    }

    /// `old` was reached: a new goal in its place (`old` again when it was
    /// the one open cell).
    pub fn replace(&mut self, old: Cell) -> Cell {
        self.heading_for[old.index()] = false;
        self.draw().unwrap_or_else(|| {
            self.claim(old);
            old
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn goals_are_distinct_until_none_is_open() {
        let free: Vec<Cell> = (0..5).map(Cell).collect();
        let mut goals = FreshGoals::new(5, free, ChaCha8Rng::seed_from_u64(1));
        let mut drawn: Vec<Cell> = (0..5).map(|_| goals.draw().expect("an open cell")).collect();
        drawn.sort_by_key(|c| c.0);
        assert_eq!(drawn, (0..5).map(Cell).collect::<Vec<_>>());
        assert_eq!(goals.draw(), None);
        assert_eq!(goals.replace(Cell(3)), Cell(3), "the one open cell");
    }
}
