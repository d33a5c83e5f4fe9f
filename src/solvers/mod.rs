//! Search-based MAPF solvers: the EECBS expert that labels training data, and
//! PIBT and LaCAM. Each imports only `core`.
//!
//! Every whole-plan search goes through one interface, [`Solver`]: an
//! [`Instance`], a configuration to start from (the starts, or where a stepped
//! plan stands when it falls back) and a [`Budget`] in; the configurations to
//! the goals or a typed [`SolveError`] out. The solvers' own entry points
//! ([`eecbs::solve_within`], [`pibt::solve`], [`lacam::solve_from`]) stay
//! available for their extra outputs (bounds, counters).
pub mod budget;
pub mod cell_search;
pub mod corridor;
pub mod eecbs;
pub mod flow;
pub mod guidance;
pub mod guides;
pub mod hash;
pub mod lacam;
pub mod pibt;
pub mod preference;
pub mod refine;
pub mod rotation;

pub use budget::{Budget, Exhausted, StopFlag};

use crate::core::{Cell, Coord, Instance, Solution};
use std::time::{Duration, Instant};
use thiserror::Error;

#[derive(Debug, Error, PartialEq, Eq)]
pub enum SolveError {
    #[error("{solver} ran out of time")]
    Timeout { solver: &'static str },
    #[error("{solver} was stopped")]
    Stopped { solver: &'static str },
    #[error("{solver} stopped at its memory budget ({bytes} bytes of search state)")]
    OutOfMemory { solver: &'static str, bytes: usize },
    #[error("{solver} proved the instance unsolvable")]
    Unsolvable { solver: &'static str },
    #[error("{solver} did not bring every agent home within {steps} steps")]
    StepLimit { solver: &'static str, steps: usize },
    #[error("{solver}: {message}")]
    Invalid { solver: &'static str, message: String },
}

impl SolveError {
    /// The error of a search that used up its budget.
    pub fn exhausted(solver: &'static str, why: Exhausted) -> SolveError {
        match why {
            Exhausted::Time => SolveError::Timeout { solver },
            Exhausted::Stopped => SolveError::Stopped { solver },
            Exhausted::Memory { bytes } => SolveError::OutOfMemory { solver, bytes },
        }
    }
}

/// Configurations over time, one cell per agent each; the first is where the
/// search started.
pub type Configurations = Vec<Vec<Cell>>;

/// A MAPF solver: from a configuration to the goals, or a typed failure,
/// within a budget.
pub trait Solver: Send + Sync {
    fn name(&self) -> &'static str;

    /// Plans from `from` (one cell per agent of `instance`) to the instance's
    /// goals. The result starts with `from` and ends on the goals.
    fn solve_from(&self, instance: &Instance, from: &[Cell], budget: &Budget) -> Result<Configurations, SolveError>;

    /// Plans the instance from its starts.
    fn solve(&self, instance: &Instance, budget: &Budget) -> Result<Solution, SolveError> {
        self.solve_from(instance, instance.starts(), budget)
            .map(|configs| configurations_to_solution(instance, &configs))
    }
}

/// EECBS with a suboptimality bound (the expert). Its time limit is the
/// earlier of the config's and the budget's deadline.
#[derive(Clone, Debug, Default)]
pub struct EecbsSolver {
    pub config: eecbs::EecbsConfig,
}

impl Solver for EecbsSolver {
    fn name(&self) -> &'static str {
        "eecbs"
    }

    fn solve_from(&self, instance: &Instance, from: &[Cell], budget: &Budget) -> Result<Configurations, SolveError> {
        let solver = self.name();
        let here = instance_from(instance, from).map_err(|message| SolveError::Invalid { solver, message })?;
        match eecbs::solve_within(&here, &self.config, budget) {
            Ok(s) => Ok(paths_to_configurations(&s.paths)),
            Err(eecbs::EecbsError::NoSolution { .. }) => Err(SolveError::Unsolvable { solver }),
            Err(eecbs::EecbsError::LimitReached { limit: eecbs::Limit::Stopped, .. }) => {
                Err(SolveError::Stopped { solver })
            }
            Err(eecbs::EecbsError::LimitReached { limit: eecbs::Limit::Memory(bytes), .. }) => {
                Err(SolveError::OutOfMemory { solver, bytes })
            }
            Err(eecbs::EecbsError::LimitReached { .. }) => Err(SolveError::Timeout { solver }),
            Err(e) => Err(SolveError::Invalid { solver, message: e.to_string() }),
        }
    }
}

/// PIBT with the shortest-path preference, one step after another.
#[derive(Clone, Debug)]
pub struct PibtSolver {
    pub max_steps: usize,
    pub seed: u64,
}

impl Solver for PibtSolver {
    fn name(&self) -> &'static str {
        "pibt"
    }

    fn solve_from(&self, instance: &Instance, from: &[Cell], budget: &Budget) -> Result<Configurations, SolveError> {
        let solver = self.name();
        pibt::solve_from(instance, from, self.max_steps, self.seed, budget).map_err(|e| match e {
            pibt::PibtError::StepLimit { steps } => SolveError::StepLimit { solver, steps },
            pibt::PibtError::Exhausted { why, .. } => SolveError::exhausted(solver, why),
        })
    }
}

/// LaCAM* with its default configuration ([`lacam::LacamConfig`]): complete
/// search over PIBT-generated configurations, improving its plan until the
/// budget's deadline (or its iteration bound) after the first solution.
#[derive(Clone, Debug, Default)]
pub struct LacamSolver {
    pub seed: u64,
}

impl Solver for LacamSolver {
    fn name(&self) -> &'static str {
        "lacam"
    }

    fn solve_from(&self, instance: &Instance, from: &[Cell], budget: &Budget) -> Result<Configurations, SolveError> {
        ConfiguredLacam { seed: self.seed, ..ConfiguredLacam::default() }.solve_from(instance, from, budget)
    }
}

/// LaCAM with an explicit configuration (ablations, or a caller that wants
/// the first solution only) and an optional step limit: a plan longer than
/// `max_steps` is reported as [`SolveError::StepLimit`], never returned.
#[derive(Clone, Debug, Default)]
pub struct ConfiguredLacam {
    pub seed: u64,
    pub config: lacam::LacamConfig,
    pub max_steps: Option<usize>,
}

impl Solver for ConfiguredLacam {
    fn name(&self) -> &'static str {
        "lacam"
    }

    fn solve_from(&self, instance: &Instance, from: &[Cell], budget: &Budget) -> Result<Configurations, SolveError> {
        let solver = self.name();
        let (configs, _) =
            lacam::solve_from_with(instance, from, self.seed, &self.config, budget).map_err(|e| match e {
                lacam::LacamError::Unsolvable { .. } => SolveError::Unsolvable { solver },
                lacam::LacamError::Exhausted { why, .. } => SolveError::exhausted(solver, why),
            })?;
        match self.max_steps {
            Some(steps) if configs.len() > steps + 1 => Err(SolveError::StepLimit { solver, steps }),
            _ => Ok(configs),
        }
    }
}

/// The instance with the same grid and goals whose agents start at `from`.
fn instance_from(instance: &Instance, from: &[Cell]) -> Result<Instance, String> {
    if from == instance.starts() {
        return Ok(instance.clone());
    }
    let grid = instance.grid();
    let pairs: Vec<(Coord, Coord)> =
        from.iter().zip(instance.goals()).map(|(&s, &g)| (grid.coord(s), grid.coord(g))).collect();
    Instance::new(instance.shared_grid().clone(), &pairs).map_err(|e| e.to_string())
}

/// Per-agent paths (trailing waits trimmed) to time-major configurations, each
/// agent waiting on its last cell once its path ends.
pub fn paths_to_configurations(paths: &[Vec<Cell>]) -> Configurations {
    let steps = paths.iter().map(Vec::len).max().unwrap_or(1);
    (0..steps).map(|t| paths.iter().filter_map(|p| p.get(t).or(p.last()).copied()).collect()).collect()
}

/// Time-major cell configurations to a solution.
pub fn configurations_to_solution(instance: &Instance, configs: &[Vec<Cell>]) -> Solution {
    let g = instance.grid();
    let coords: Vec<Vec<_>> = configs.iter().map(|c| c.iter().map(|&x| g.coord(x)).collect()).collect();
    Solution::from_configurations(&coords)
}

/// A deadline `seconds` from now (saturating for huge values).
pub fn deadline_in(seconds: f64) -> Instant {
    let now = Instant::now();
    now.checked_add(Duration::from_secs_f64(seconds.clamp(0.0, 1e9))).unwrap_or(now + Duration::from_secs(1 << 30))
}
