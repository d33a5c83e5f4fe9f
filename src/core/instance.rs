//! A validated MAPF instance: a grid and agents with distinct, reachable starts
//! and goals. Everything downstream takes an `Instance` and never re-checks.

use crate::core::distance::{DistanceTable, Targets, UNREACHABLE};
use crate::core::formats::scen::Scenario;
use crate::core::grid::{Cell, Coord, Grid};
use std::sync::Arc;
use thiserror::Error;

/// Which end of an agent's task an error is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Endpoint {
    Start,
    Goal,
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Endpoint::Start => "start",
            Endpoint::Goal => "goal",
        })
    }
}

#[derive(Debug, Error, PartialEq, Eq, Clone)]
pub enum InstanceError {
    #[error("the instance has no agents")]
    NoAgents,
    #[error("asked for {requested} agents but the scenario has {available}")]
    NotEnoughAgents { requested: usize, available: usize },
    #[error(
        "agent {agent}: the scenario is for a {scen_width}x{scen_height} map, the map is {map_width}x{map_height}"
    )]
    SizeMismatch { agent: usize, scen_width: u32, scen_height: u32, map_width: u32, map_height: u32 },
    #[error("agent {agent}: {endpoint} {at} is off the map")]
    OffMap { agent: usize, endpoint: Endpoint, at: Coord },
    #[error("agent {agent}: {endpoint} {at} is an obstacle")]
    Blocked { agent: usize, endpoint: Endpoint, at: Coord },
    #[error("agent {agent}: {endpoint} {at} is also agent {other}'s {endpoint}")]
    Duplicate { agent: usize, other: usize, endpoint: Endpoint, at: Coord },
    #[error("agent {agent}: goal {goal} cannot be reached from start {start}")]
    Unreachable { agent: usize, start: Coord, goal: Coord },
}

impl InstanceError {
    /// The agent the error is about, if any.
    pub fn agent(&self) -> Option<usize> {
        match self {
            InstanceError::NoAgents | InstanceError::NotEnoughAgents { .. } => None,
            InstanceError::SizeMismatch { agent, .. }
            | InstanceError::OffMap { agent, .. }
            | InstanceError::Blocked { agent, .. }
            | InstanceError::Duplicate { agent, .. }
            | InstanceError::Unreachable { agent, .. } => Some(*agent),
        }
    }
}

#[derive(Clone, Debug)]
pub struct Instance {
    grid: Arc<Grid>,
    starts: Vec<Cell>,
    goals: Vec<Cell>,
    distances: Arc<DistanceTable>,
}

impl Instance {
    /// Validates agents given as (start, goal) positions on `grid`.
    pub fn new(grid: Arc<Grid>, agents: &[(Coord, Coord)]) -> Result<Instance, InstanceError> {
        if agents.is_empty() {
            return Err(InstanceError::NoAgents);
        }
        let mut starts = Vec::with_capacity(agents.len());
        let mut goals = Vec::with_capacity(agents.len());
        // Owner of each cell as a start / a goal, to find duplicates in O(agents).
        let mut start_owner = vec![usize::MAX; grid.num_cells()];
        let mut goal_owner = vec![usize::MAX; grid.num_cells()];
        for (agent, &(start, goal)) in agents.iter().enumerate() {
            for (endpoint, at, cells, owner) in [
                (Endpoint::Start, start, &mut starts, &mut start_owner),
                (Endpoint::Goal, goal, &mut goals, &mut goal_owner),
            ] {
                let cell = grid.cell(at).ok_or(InstanceError::OffMap { agent, endpoint, at })?;
                if !grid.is_passable(cell) {
                    return Err(InstanceError::Blocked { agent, endpoint, at });
                }
                let other = owner[cell.index()];
                if other != usize::MAX {
                    return Err(InstanceError::Duplicate { agent, other, endpoint, at });
                }
                owner[cell.index()] = agent;
                cells.push(cell);
            }
        }
        let distances = DistanceTable::new(&grid, &goals);
        for (agent, &(start, goal)) in agents.iter().enumerate() {
            if distances.get(agent, starts[agent]) == UNREACHABLE {
                return Err(InstanceError::Unreachable { agent, start, goal });
            }
        }
        Ok(Instance { grid, starts, goals, distances: Arc::new(distances) })
    }

    /// The first `agents` rows of a scenario (all rows when None) on `grid`.
    pub fn from_scenario(
        grid: Arc<Grid>,
        scenario: &Scenario,
        agents: Option<usize>,
    ) -> Result<Instance, InstanceError> {
        let available = scenario.entries.len();
        let k = agents.unwrap_or(available);
        if k > available {
            return Err(InstanceError::NotEnoughAgents { requested: k, available });
        }
        let entries = &scenario.entries[..k];
        for (agent, e) in entries.iter().enumerate() {
            if e.map_width != grid.width() || e.map_height != grid.height() {
                return Err(InstanceError::SizeMismatch {
                    agent,
                    scen_width: e.map_width,
                    scen_height: e.map_height,
                    map_width: grid.width(),
                    map_height: grid.height(),
                });
            }
        }
        let pairs: Vec<(Coord, Coord)> = entries.iter().map(|e| (e.start, e.goal)).collect();
        Instance::new(grid, &pairs)
    }

    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    pub fn shared_grid(&self) -> &Arc<Grid> {
        &self.grid
    }

    pub fn num_agents(&self) -> usize {
        self.starts.len()
    }

    pub fn starts(&self) -> &[Cell] {
        &self.starts
    }

    pub fn goals(&self) -> &[Cell] {
        &self.goals
    }

    pub fn distances(&self) -> &DistanceTable {
        &self.distances
    }

    /// Sum over agents of the shortest start-goal distance: a lower bound on the
    /// sum of costs of any solution.
    pub fn sum_of_distances(&self) -> u64 {
        (0..self.num_agents()).map(|a| self.distances.get(a, self.starts[a]) as u64).sum()
    }
}

impl Targets for Instance {
    fn grid(&self) -> &Grid {
        &self.grid
    }

    fn goals(&self) -> &[Cell] {
        &self.goals
    }

    fn cost_to_go(&self, agent: usize, cell: Cell) -> u32 {
        self.distances.get(agent, cell)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::formats::map::parse_map;
    use crate::core::formats::scen::ScenEntry;

    /// Columns 0..2 connected; (3,0) is an isolated pocket.
    fn grid() -> Arc<Grid> {
        Arc::new(parse_map("type octile\nheight 3\nwidth 4\nmap\n..@.\n..@@\n...@\n").unwrap())
    }

    fn c(x: i32, y: i32) -> Coord {
        Coord::new(x, y)
    }

    #[test]
    fn accepts_a_valid_instance_and_computes_distances() {
        let inst = Instance::new(grid(), &[(c(0, 0), c(1, 2)), (c(1, 0), c(0, 2))]).unwrap();
        assert_eq!(inst.num_agents(), 2);
        assert_eq!(inst.sum_of_distances(), 3 + 3);
    }

    #[test]
    fn start_equal_to_goal_is_allowed() {
        assert!(Instance::new(grid(), &[(c(0, 0), c(0, 0))]).is_ok());
    }

    #[test]
    fn every_error_class_names_the_agent() {
        let g = grid();
        let cases: Vec<(Vec<(Coord, Coord)>, InstanceError)> = vec![
            (vec![], InstanceError::NoAgents),
            (
                vec![(c(0, 0), c(1, 1)), (c(9, 0), c(0, 1))],
                InstanceError::OffMap { agent: 1, endpoint: Endpoint::Start, at: c(9, 0) },
            ),
            (vec![(c(0, 0), c(0, -1))], InstanceError::OffMap { agent: 0, endpoint: Endpoint::Goal, at: c(0, -1) }),
            (vec![(c(2, 0), c(0, 0))], InstanceError::Blocked { agent: 0, endpoint: Endpoint::Start, at: c(2, 0) }),
            (vec![(c(0, 0), c(2, 1))], InstanceError::Blocked { agent: 0, endpoint: Endpoint::Goal, at: c(2, 1) }),
            (
                vec![(c(0, 0), c(1, 1)), (c(0, 0), c(0, 1))],
                InstanceError::Duplicate { agent: 1, other: 0, endpoint: Endpoint::Start, at: c(0, 0) },
            ),
            (
                vec![(c(0, 0), c(1, 1)), (c(0, 1), c(1, 1))],
                InstanceError::Duplicate { agent: 1, other: 0, endpoint: Endpoint::Goal, at: c(1, 1) },
            ),
            (
                vec![(c(0, 0), c(1, 1)), (c(0, 1), c(3, 0))],
                InstanceError::Unreachable { agent: 1, start: c(0, 1), goal: c(3, 0) },
            ),
        ];
        for (agents, expected) in cases {
            let got = Instance::new(g.clone(), &agents).unwrap_err();
            assert_eq!(got, expected);
            assert_eq!(got.agent(), expected.agent());
        }
    }

    fn entry(w: u32, h: u32, s: Coord, g: Coord) -> ScenEntry {
        ScenEntry {
            bucket: 0,
            map_name: "m".into(),
            map_width: w,
            map_height: h,
            start: s,
            goal: g,
            optimal_length: 0.0,
        }
    }

    #[test]
    fn scenarios_are_cut_to_k_agents_and_checked_against_the_map() {
        let scen = Scenario { entries: vec![entry(4, 3, c(0, 0), c(1, 1)), entry(4, 3, c(0, 1), c(3, 0))] };
        // The second agent is unreachable, but only the first is asked for.
        assert_eq!(Instance::from_scenario(grid(), &scen, Some(1)).unwrap().num_agents(), 1);
        assert!(matches!(
            Instance::from_scenario(grid(), &scen, Some(3)),
            Err(InstanceError::NotEnoughAgents { requested: 3, available: 2 })
        ));
        let wrong = Scenario { entries: vec![entry(40, 40, c(0, 0), c(1, 1))] };
        assert!(matches!(
            Instance::from_scenario(grid(), &wrong, None),
            Err(InstanceError::SizeMismatch { agent: 0, .. })
        ));
    }
}
