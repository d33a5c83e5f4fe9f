//! What an episode steers its agents to: an instance's goals, fixed for the
//! whole plan ([`Fixed`]), or goals its driver changes between steps, as a
//! lifelong session hands robots their next errands ([`Open`]).
//!
//! Everything the step reads about goals (the encoder's goal channels and
//! cost-to-go, the shield's progress and priorities, PIBT's preferences)
//! goes through [`Targets`], so one step serves both.

use crate::core::distance::Targets;
use crate::core::goal_tables::{FreeCells, GoalTable};
use crate::core::{Cell, Grid, Instance};
use std::sync::Arc;

/// The goals of an episode.
pub trait Aim: Targets + Send {
    /// The instance whose goals never change, if these are such goals. Only
    /// then does the plan end once everyone is home, is it kept whole, and
    /// do the whole-plan techniques apply (guide paths from the starts, the
    /// stall fallback to search): each needs goals that stay put.
    fn instance(&self) -> Option<&Arc<Instance>>;
}

/// An instance's goals: a one-shot plan.
pub struct Fixed(pub Arc<Instance>);

/// The instance's own [`Targets`], passed through.
impl Targets for Fixed {
    fn grid(&self) -> &Grid {
        Targets::grid(self.0.as_ref())
    }

    fn goals(&self) -> &[Cell] {
        Targets::goals(self.0.as_ref())
    }

    fn cost_to_go(&self, agent: usize, cell: Cell) -> u32 {
        self.0.cost_to_go(agent, cell)
    }
}

impl Aim for Fixed {
    fn instance(&self) -> Option<&Arc<Instance>> {
        Some(&self.0)
    }
}

/// Goals that change: each agent's goal of the moment and its table (shared
/// per goal cell with every agent heading there). An agent without a table
/// has its own cell as goal, at cost 0, and every other cell at 1: parked,
/// it stays unless pushed, and then does not come back.
pub struct Open {
    grid: Arc<Grid>,
    free: FreeCells,
    goals: Vec<Cell>,
    tables: Vec<Option<GoalTable>>,
    /// Per agent: its table was let go ([`Open::release`]) and the next
    /// [`Open::set`] is a change whatever it sets.
    released: Vec<bool>,
}

impl Open {
    /// Every agent parked where it starts.
    pub fn parked(grid: Arc<Grid>, free: FreeCells, starts: &[Cell]) -> Open {
        let n = starts.len();
        Open { grid, free, goals: starts.to_vec(), tables: vec![None; n], released: vec![false; n] }
    }

    /// Whether `agent` already heads for `goal` by its table.
    pub fn leads_to(&self, agent: usize, goal: Cell) -> bool {
        self.goals[agent] == goal && self.tables[agent].is_some()
    }

    /// Points `agent` at `goal` (with its table, or parked there without
    /// one). Returns whether anything changed.
    pub(crate) fn set(&mut self, agent: usize, goal: Cell, table: Option<GoalTable>) -> bool {
        if std::mem::take(&mut self.released[agent]) {
            self.goals[agent] = goal;
            self.tables[agent] = table;
            return true;
        }
        let same_table = match (&self.tables[agent], &table) {
            (Some(a), Some(b)) => a.same(b),
            (None, None) => true,
            _ => false,
        };
        if self.goals[agent] == goal && same_table {
            return false;
        }
        self.goals[agent] = goal;
        self.tables[agent] = table;
        true
    }

    /// Lets go of `agent`'s table (its memory may go back to the cache) ahead
    /// of the [`Open::set`] that must follow before the next step: until then
    /// the agent reads as parked on its old goal. The set counts as a change
    /// even if it sets what the agent had, since the table did change.
    pub(crate) fn release(&mut self, agent: usize) {
        if self.tables[agent].take().is_some() {
            self.released[agent] = true;
        }
    }
}

impl Targets for Open {
    fn grid(&self) -> &Grid {
        &self.grid
    }

    fn goals(&self) -> &[Cell] {
        &self.goals
    }

    fn cost_to_go(&self, agent: usize, cell: Cell) -> u32 {
        match &self.tables[agent] {
            Some(table) => self.free.distance(table, cell),
            None => u32::from(cell != self.goals[agent]),
        }
    }
}

impl Aim for Open {
    fn instance(&self) -> Option<&Arc<Instance>> {
        None
    }
}
