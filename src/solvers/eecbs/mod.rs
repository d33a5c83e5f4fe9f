//! EECBS: Explicit Estimation Conflict-Based Search (Li, Ruml, Koenig, AAAI 2021),
//! a bounded-suboptimal MAPF solver: the sum of costs it returns is at most
//! `suboptimality` × the optimum, under stay-at-target.
//!
//! - `high_level`: Explicit Estimation Search over the constraint tree, with
//!   OPEN (by estimated cost f̂), FOCAL (by conflicts, within w × min f̂) and
//!   CLEANUP (by lower bound f), the cost estimate learned online; bypassing.
//! - `low_level`: space-time focal search bounded by w, ties broken by
//!   conflicts with the other agents' paths (`avoidance`).
//! - `conflicts`: detection, classes (via `mdd`) and splits, including target
//!   conflicts (`constraints`: what a split adds).
//! - `heuristic`: the admissible high-level heuristic.
//!
//! Every improvement has a switch in [`Switches`]; the search reports its
//! counters in [`SearchStats`]. Given the same input and no time-out, the result
//! is the same on every run (no hash-order or clock dependence in the search).

mod avoidance;
mod conflicts;
mod constraints;
mod ct_node;
mod heuristic;
mod high_level;
mod low_level;
mod mdd;
mod paths;

use crate::core::{Cell, Grid, Instance, Solution};
use crate::solvers::budget::Budget;
use serde::Serialize;
use std::time::{Duration, Instant};
use thiserror::Error;

pub use conflicts::Cardinality;

/// The improvements over plain ECBS-style search, each of which can be switched off.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Switches {
    /// Adopt a child's paths instead of splitting when they have no higher cost
    /// and fewer conflicts (ICBS's bypass).
    pub bypass: bool,
    /// Split cardinal conflicts first, then semi-cardinal (classified with MDDs);
    /// off: the earliest conflict.
    pub prioritize_conflicts: bool,
    /// The admissible DG heuristic on the high level's lower bound (and the
    /// lower bounds raised while building the MDDs it needs).
    pub heuristic: bool,
    /// Split a conflict with a parked agent by its path length, banning its goal
    /// to everyone else in the second branch; off: split it as a vertex conflict.
    pub target_reasoning: bool,
}

impl Switches {
    pub const ALL: Switches =
        Switches { bypass: true, prioritize_conflicts: true, heuristic: true, target_reasoning: true };
}

impl Default for Switches {
    fn default() -> Self {
        Switches::ALL
    }
}

#[derive(Clone, Debug)]
pub struct EecbsConfig {
    /// w ≥ 1: the solution's sum of costs is at most w × the optimum.
    pub suboptimality: f64,
    pub time_limit: Duration,
    /// Stop after this many high-level expansions (None: no limit).
    pub node_limit: Option<u64>,
    pub switches: Switches,
}

impl Default for EecbsConfig {
    fn default() -> Self {
        EecbsConfig {
            suboptimality: 1.2,
            time_limit: Duration::from_secs(60),
            node_limit: None,
            switches: Switches::ALL,
        }
    }
}

/// Counters of one search.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct SearchStats {
    pub nodes_expanded: u64,
    /// Constraint-tree nodes generated, the root included.
    pub nodes_generated: u64,
    pub picks_focal: u64,
    pub picks_open: u64,
    pub picks_cleanup: u64,
    pub bypasses: u64,
    /// Conflicts split (or bypassed), by class.
    pub cardinal: u64,
    pub semi_cardinal: u64,
    pub non_cardinal: u64,
    /// Split conflicts that were not classified (prioritisation and heuristic off).
    pub unclassified: u64,
    /// Split conflicts by kind.
    pub vertex: u64,
    pub edge: u64,
    pub target: u64,
    pub low_level_searches: u64,
    pub low_level_expansions: u64,
}

/// A solution within the bound.
#[derive(Clone, Debug)]
pub struct EecbsSolution {
    /// One path per agent, time-indexed, trailing waits on the goal trimmed.
    pub paths: Vec<Vec<Cell>>,
    /// Sum of arrival times (the trimmed lengths).
    pub sum_of_costs: u64,
    /// A lower bound on the optimal sum of costs: sum_of_costs ≤ w × lower_bound.
    pub lower_bound: u64,
    /// The root's lower bound (at least the sum of shortest-path distances).
    pub root_lower_bound: u64,
    pub stats: SearchStats,
    pub elapsed: Duration,
}

impl EecbsSolution {
    pub fn to_solution(&self, grid: &Grid) -> Solution {
        Solution::from_cells(grid, &self.paths)
    }
}

/// Which limit stopped the search.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Limit {
    Time(Duration),
    Nodes(u64),
    /// The caller raised the budget's stop flag.
    Stopped,
    /// The constraint tree outgrew the budget's memory limit (estimated bytes).
    Memory(usize),
}

impl std::fmt::Display for Limit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Limit::Time(d) => write!(f, "time limit of {:.3} s", d.as_secs_f64()),
            Limit::Nodes(n) => write!(f, "limit of {n} expanded nodes"),
            Limit::Stopped => write!(f, "stop request"),
            Limit::Memory(bytes) => write!(f, "memory budget ({bytes} bytes of constraint tree)"),
        }
    }
}

#[derive(Debug, Error)]
pub enum EecbsError {
    #[error("suboptimality must be a finite number >= 1, got {0}")]
    InvalidSuboptimality(f64),
    #[error("no solution within the limit: {limit} reached (lower bound {lower_bound})")]
    LimitReached { limit: Limit, lower_bound: u64, stats: Box<SearchStats> },
    #[error("no solution exists: every branch of the constraint tree is infeasible")]
    NoSolution { stats: Box<SearchStats> },
}

impl EecbsError {
    /// The counters of the failed search, if it started.
    pub fn stats(&self) -> Option<&SearchStats> {
        match self {
            EecbsError::InvalidSuboptimality(_) => None,
            EecbsError::LimitReached { stats, .. } | EecbsError::NoSolution { stats } => Some(stats),
        }
    }
}

/// Solves `instance` within `config.suboptimality` of the optimal sum of costs,
/// by `config.time_limit`.
pub fn solve(instance: &Instance, config: &EecbsConfig) -> Result<EecbsSolution, EecbsError> {
    solve_within(instance, config, &Budget::until(Instant::now() + config.time_limit))
}

/// [`solve`] that also stops at the budget (the earlier of its deadline and
/// `config.time_limit`, its stop flag, its memory limit).
pub fn solve_within(instance: &Instance, config: &EecbsConfig, budget: &Budget) -> Result<EecbsSolution, EecbsError> {
    let w = config.suboptimality;
    if !w.is_finite() || w < 1.0 {
        return Err(EecbsError::InvalidSuboptimality(w));
    }
    let started = Instant::now();
    let budget = budget.until_at_most(started + config.time_limit);
    let mut search = high_level::Search::new(instance, config, budget);
    let mut solution = search.run()?;
    solution.elapsed = started.elapsed();
    Ok(solution)
}
