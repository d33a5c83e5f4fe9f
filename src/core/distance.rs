//! Cost-to-go tables: BFS distance from every cell to each agent's goal.
//!
//! Computed once per instance (when the instance is validated) and shared by the
//! solvers, the planner and the observation encoder.

use crate::core::grid::{Cell, Grid};
use std::collections::VecDeque;

/// Distance value for cells that cannot reach the goal (or are obstacles).
pub const UNREACHABLE: u32 = u32::MAX;

/// BFS distances from `source` to every cell (4-connected, symmetric).
pub fn bfs(grid: &Grid, source: Cell) -> Vec<u32> {
    let mut dist = vec![UNREACHABLE; grid.num_cells()];
    if !grid.is_passable(source) {
        return dist;
    }
    let mut queue = VecDeque::with_capacity(grid.num_cells());
    dist[source.index()] = 0;
    queue.push_back(source);
    while let Some(c) = queue.pop_front() {
        let d = dist[c.index()] + 1;
        for n in grid.neighbors(c) {
            if dist[n.index()] == UNREACHABLE {
                dist[n.index()] = d;
                queue.push_back(n);
            }
        }
    }
    dist
}

/// What a step planner (PIBT and its corridor walks) needs of a problem: the
/// map, where each agent is headed, and its cost-to-go there. An
/// [`Instance`](crate::core::Instance) is one, its goals fixed for good; a
/// lifelong session's current goals, whose tables are shared per goal cell,
/// are another.
pub trait Targets {
    fn grid(&self) -> &Grid;
    fn goals(&self) -> &[Cell];
    /// Steps from `cell` to `agent`'s goal ([`UNREACHABLE`] where none).
    /// A call, not a slice, so that an implementation may store its tables
    /// compactly (a lifelong session keeps them over free cells only).
    fn cost_to_go(&self, agent: usize, cell: Cell) -> u32;
}

/// One BFS table per agent, to that agent's goal.
#[derive(Clone, Debug)]
pub struct DistanceTable {
    num_cells: usize,
    /// Agent-major: `table[agent * num_cells + cell]`.
    table: Vec<u32>,
}

impl DistanceTable {
    pub fn new(grid: &Grid, goals: &[Cell]) -> DistanceTable {
        let num_cells = grid.num_cells();
        let mut table = Vec::with_capacity(num_cells * goals.len());
        for &g in goals {
            table.extend(bfs(grid, g));
        }
        DistanceTable { num_cells, table }
    }

    /// Steps from `cell` to agent `agent`'s goal, or UNREACHABLE.
    #[inline]
    pub fn get(&self, agent: usize, cell: Cell) -> u32 {
        self.table[agent * self.num_cells + cell.index()]
    }

    /// The whole table of one agent, indexed by cell.
    pub fn of_agent(&self, agent: usize) -> &[u32] {
        &self.table[agent * self.num_cells..(agent + 1) * self.num_cells]
    }
}

/// Goals on a map with their BFS table, on their own (no instance around
/// them): the plain [`Targets`], for the encoder's and the dataset's checks.
pub struct GoalDistances<'a> {
    grid: &'a Grid,
    goals: &'a [Cell],
    table: DistanceTable,
}

impl<'a> GoalDistances<'a> {
    pub fn new(grid: &'a Grid, goals: &'a [Cell]) -> GoalDistances<'a> {
        GoalDistances { grid, goals, table: DistanceTable::new(grid, goals) }
    }
}

impl Targets for GoalDistances<'_> {
    fn grid(&self) -> &Grid {
        self.grid
    }

    fn goals(&self) -> &[Cell] {
        self.goals
    }

    fn cost_to_go(&self, agent: usize, cell: Cell) -> u32 {
        self.table.get(agent, cell)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::grid::Coord;

    #[test]
    fn bfs_goes_around_walls() {
        // . @ .
        // . @ .
        // . . .
        let p = vec![true, false, true, true, false, true, true, true, true];
        let g = Grid::new(3, 3, p).unwrap();
        let d = bfs(&g, g.cell(Coord::new(0, 0)).unwrap());
        assert_eq!(d[g.cell(Coord::new(2, 0)).unwrap().index()], 6);
        assert_eq!(d[1], UNREACHABLE);
    }
}
