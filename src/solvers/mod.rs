//! Search-based MAPF solvers: the EECBS expert that labels training data, and
//! PIBT and LaCAM. Each imports only `core`.
//!
//! Every solver can be called through one interface, [`Solver`]: an
//! [`Instance`] and a deadline in, a collision-free [`Solution`] or a typed
//! [`SolveError`] out. The solvers' own entry points ([`eecbs::solve`],
//! [`pibt::solve`], [`lacam::solve`]) stay available for their extra outputs
//! (bounds, counters).
pub mod eecbs;
pub mod lacam;
pub mod pibt;

use crate::core::{Instance, Solution};
use std::time::{Duration, Instant};
use thiserror::Error;

#[derive(Debug, Error, PartialEq, Eq)]
pub enum SolveError {
    #[error("{solver} ran out of time")]
    Timeout { solver: &'static str },
    #[error("{solver} proved the instance unsolvable")]
    Unsolvable { solver: &'static str },
    #[error("{solver} did not bring every agent home within {steps} steps")]
    StepLimit { solver: &'static str, steps: usize },
    #[error("{solver}: {message}")]
    Invalid { solver: &'static str, message: String },
}

/// A MAPF solver: instance in, solution or typed failure out, by a deadline.
pub trait Solver: Send + Sync {
    fn name(&self) -> &'static str;
    fn solve(&self, instance: &Instance, deadline: Instant) -> Result<Solution, SolveError>;
}

/// EECBS with a suboptimality bound (the expert). Its time limit is the
/// earlier of the config's and the deadline.
#[derive(Clone, Debug, Default)]
pub struct EecbsSolver {
    pub config: eecbs::EecbsConfig,
}

impl Solver for EecbsSolver {
    fn name(&self) -> &'static str {
        "eecbs"
    }

    fn solve(&self, instance: &Instance, deadline: Instant) -> Result<Solution, SolveError> {
        let left = deadline.saturating_duration_since(Instant::now());
        let config = eecbs::EecbsConfig { time_limit: self.config.time_limit.min(left), ..self.config.clone() };
        let solver = self.name();
        match eecbs::solve(instance, &config) {
            Ok(s) => Ok(Solution::from_cells(instance.grid(), &s.paths)),
            Err(eecbs::EecbsError::NoSolution { .. }) => Err(SolveError::Unsolvable { solver }),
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

    fn solve(&self, instance: &Instance, deadline: Instant) -> Result<Solution, SolveError> {
        let solver = self.name();
        pibt::solve(instance, self.max_steps, self.seed, deadline).map_err(|e| match e {
            pibt::PibtError::StepLimit { steps } => SolveError::StepLimit { solver, steps },
            pibt::PibtError::Timeout { .. } => SolveError::Timeout { solver },
        })
    }
}

/// LaCAM: complete search over PIBT-generated configurations.
#[derive(Clone, Debug, Default)]
pub struct LacamSolver {
    pub seed: u64,
}

impl Solver for LacamSolver {
    fn name(&self) -> &'static str {
        "lacam"
    }

    fn solve(&self, instance: &Instance, deadline: Instant) -> Result<Solution, SolveError> {
        let solver = self.name();
        lacam::solve(instance, self.seed, deadline).map_err(|e| match e {
            lacam::LacamError::Unsolvable { .. } => SolveError::Unsolvable { solver },
            lacam::LacamError::Timeout { .. } => SolveError::Timeout { solver },
        })
    }
}

/// A deadline `seconds` from now (saturating for huge values).
pub fn deadline_in(seconds: f64) -> Instant {
    let now = Instant::now();
    now.checked_add(Duration::from_secs_f64(seconds.clamp(0.0, 1e9))).unwrap_or(now + Duration::from_secs(1 << 30))
}
