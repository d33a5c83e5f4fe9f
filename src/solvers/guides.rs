//! What a guide path tells a robot, in the terms PIBT reads: the trait
//! every kind of guide implements (space-utilisation guides for fixed goals
//! in `guidance`, flow guides for goals that change in `flow`) and how
//! strongly a robot prefers the guide's next cell.

use crate::core::Cell;

/// Guide paths PIBT follows (space-utilisation guides for fixed goals,
/// flow guides for goals that change).
pub trait Guides {
    /// `agent`'s guide from `at`, if `at` lies on it: the guide's next cell,
    /// and how strongly to prefer it. `elapsed` is the steps since the agent
    /// last left a goal.
    fn guide(&self, agent: usize, at: Cell, elapsed: f64) -> Option<(Cell, Follow)>;
}

/// How strongly an agent prefers its guide's next cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Follow {
    /// First, even where it is a step longer or another agent stands on it.
    First,
    /// First where nobody stands on it now, else only among equally short
    /// ways: a guide that insists on a taken cell makes its agent push into
    /// the crowd the guide was meant to avoid.
    FirstIfFree,
    /// Only among equally short ways.
    Ties,
}
