//! An episode's fallback: when a shielded episode with fixed goals stalls,
//! a whole-plan search (LaCAM's first plan, then EECBS) from where the
//! robots stand, whose plan the next steps walk. How the searches run and
//! are bounded is its driver's choice ([`SearchControl`]).

use super::Episode;
use crate::core::{Cell, Instance};
use crate::planner::step::aim::Aim;
use crate::solvers::lacam::LacamConfig;
use crate::solvers::{Budget, ConfiguredLacam, EecbsSolver, SolveError, Solver, StopFlag};

/// How the episode's fallback searches are run and bounded. The default runs
/// them inside [`Episode::apply`], unbounded in memory, with a flag nobody
/// raises: what `himap plan` and `himap eval` want.
#[derive(Clone, Debug)]
pub struct SearchControl {
    /// Raised by the driver to stop a fallback search at once.
    pub stop: StopFlag,
    /// Memory budget of one fallback search, in estimated bytes.
    pub max_bytes: usize,
    /// Inline: `apply` runs a due fallback itself. Deferred: `apply` only marks
    /// it due ([`Episode::fallback_due`]) and the driver either runs it
    /// ([`Episode::run_fallback`], e.g. on a bounded search pool) or
    /// postpones it ([`Episode::postpone_fallback`]).
    pub deferred: bool,
}

impl Default for SearchControl {
    fn default() -> Self {
        SearchControl { stop: StopFlag::new(), max_bytes: usize::MAX, deferred: false }
    }
}

impl<A: Aim> Episode<A> {
    /// Sets how fallback searches are run and bounded (before the first step).
    pub fn set_search_control(&mut self, control: SearchControl) {
        self.search = control;
    }

    /// A deferred fallback waits: the driver should call [`Episode::run_fallback`]
    /// (blocking, up to the fallback budget) or [`Episode::postpone_fallback`]
    /// before the next `observe`.
    pub fn fallback_due(&self) -> bool {
        self.shield.as_ref().is_some_and(|s| s.fallback_due)
    }

    /// Plans from the current configuration to the goals (LaCAM's first plan, then EECBS)
    /// and queues the plan for the next steps. Blocks for up to the shield's
    /// `fallback_seconds`, less if the search's stop flag is raised. Returns
    /// the search's error when no plan was found.
    pub fn run_fallback(&mut self) -> Result<(), SolveError> {
        let Some(instance) = self.aim.instance() else { return Ok(()) };
        let Some(shield) = self.shield.as_mut().filter(|s| s.fallback_due) else { return Ok(()) };
        shield.fallback_due = false;
        shield.stats.fallbacks += 1;
        let seed = shield.seed ^ (self.t as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let budget = Budget::seconds(shield.options.fallback_seconds)
            .with_stop(self.search.stop.clone())
            .with_memory(self.search.max_bytes);
        let result = fallback_plan(instance, &self.positions, seed, &budget);
        let outcome = match result {
            Ok(configs) => {
                shield.queued.extend(configs.into_iter().skip(1));
                Ok(())
            }
            Err(e) => {
                shield.stats.fallback_failures += 1;
                Err(e)
            }
        };
        shield.progress.reset_stall(self.t);
        // The fallback plan, if any, replaces the policy's rows for the next steps.
        self.after_step();
        outcome
    }

    /// Skips a due fallback (no search capacity now): the episode steps on
    /// and tries again after another stall window.
    pub fn postpone_fallback(&mut self) {
        if let Some(shield) = self.shield.as_mut().filter(|s| s.fallback_due) {
            shield.fallback_due = false;
            shield.stats.fallbacks_postponed += 1;
            shield.progress.reset_stall(self.t);
        }
    }
}

/// A plan from `from` to the goals, as configurations (the first is `from`):
/// LaCAM's first plan (no anytime phase: the robots are waiting) within half
/// the budget, then EECBS (w = 1.2) with the rest. LaCAM first because it
/// finds a first plan far sooner at the same cost where robots are stuck
/// (BENCHMARKS.md, "Figures behind constants"). The error is LaCAM's when it
/// proves the instance unsolvable or is stopped, else EECBS's.
fn fallback_plan(instance: &Instance, from: &[Cell], seed: u64, budget: &Budget) -> Result<Vec<Vec<Cell>>, SolveError> {
    let first_plan = ConfiguredLacam { seed, config: LacamConfig::first_solution(), max_steps: None };
    let half = budget.until_at_most(std::time::Instant::now() + budget.remaining() / 2);
    match first_plan.solve_from(instance, from, &half) {
        Ok(configs) => return Ok(configs),
        Err(e @ (SolveError::Stopped { .. } | SolveError::Unsolvable { .. })) => return Err(e),
        Err(_) => {}
    }
    EecbsSolver::default().solve_from(instance, from, budget)
}
