//! `himap lifelong`'s job: a LoRR problem run as a session as fast as
//! planning allows (each step's budget is a budget, not a wait), its result
//! in the kit's layout, and the figures the benchmarks read off its
//! summary (`scripts/bench-lifelong.sh` parses [`LifelongSummary`]'s text).

use crate::core::formats::lorr::LorrProblem;
use crate::core::formats::lorr_result::ResultFile;
use crate::core::motion::ActionModel;
use crate::planner::eval::quantile;
use crate::planner::lifelong::bound::congestion_free_tasks;
use crate::planner::lifelong::{self, RunRecord, Session, SessionConfig, SessionOptions, StepReport};
use crate::policy::observation::ObservationSpec;
use crate::policy::BatchPolicy;
use std::fmt;

/// A run's figures.
pub struct LifelongSummary {
    problem: String,
    robots: usize,
    steps: usize,
    config: SessionConfig,
    record: RunRecord,
    /// Seconds from the session's creation to its first step.
    before_first_step: f64,
    peak_rss_mib: f64,
    uses_model: bool,
    /// The congestion-free bound, when asked for.
    bound: Option<usize>,
}

/// Runs `problem` for `steps` steps as `config` says, with `policy` (which
/// observes `spec`) where the mode runs one, calling `on_step` after each
/// step; the result file and the summary. With `bound`, the
/// congestion-free bound of the same tasks too.
pub fn run_problem(
    problem: &LorrProblem,
    config: &SessionConfig,
    steps: usize,
    policy: Option<&mut dyn BatchPolicy>,
    spec: ObservationSpec,
    bound: bool,
    on_step: &mut dyn FnMut(&Session, &StepReport),
) -> anyhow::Result<(ResultFile, LifelongSummary)> {
    let table_cache_bytes = SessionOptions::default().table_cache_bytes;
    let options = config.options(spec, table_cache_bytes)?;
    // The first assignments (in `Session::new`) and their tables count as
    // the time before the first step.
    let building = std::time::Instant::now();
    let session =
        Session::new(problem.grid.clone(), &problem.starts, problem.tasks.clone(), problem.pool_size(), options)?;
    let built_seconds = building.elapsed().as_secs_f64();
    let record = lifelong::run(session, steps, policy, on_step)?;
    let file = record.to_file(&problem.grid, &problem.tasks);
    let bound = bound.then(|| {
        congestion_free_tasks(
            problem.grid.clone(),
            &problem.starts,
            problem.tasks.clone(),
            problem.pool_size(),
            steps,
            table_cache_bytes,
        )
    });
    let summary = LifelongSummary {
        problem: problem.name.clone(),
        robots: problem.starts.len(),
        steps,
        config: config.clone(),
        before_first_step: built_seconds + record.prepare_seconds,
        peak_rss_mib: crate::core::process::peak_resident_bytes().map_or(0.0, |b| b as f64 / f64::from(1 << 20)),
        uses_model: config.mode.uses_model(),
        record,
        bound,
    };
    Ok((file, summary))
}

impl fmt::Display for LifelongSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let record = &self.record;
        let steps = self.steps.max(1) as f64;
        let mut sorted = record.step_seconds.clone();
        sorted.sort_by(f64::total_cmp);
        let q = |p: f64| quantile(&sorted, p);
        let done = record.finished.len();
        let (config, model) = (&self.config, self.config.action_model);
        writeln!(
            f,
            "{}: {} robots, {} steps ({} s per step, {model} model): {done} tasks finished, {:.3} per step",
            self.problem,
            self.robots,
            self.steps,
            config.step_seconds,
            done as f64 / steps
        )?;
        writeln!(
            f,
            "step time p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms; {} overruns; {:.1} s before the first step; peak RSS {:.0} MiB",
            q(0.5) * 1e3,
            q(0.99) * 1e3,
            sorted.last().copied().unwrap_or(0.0) * 1e3,
            record.overruns,
            self.before_first_step,
            self.peak_rss_mib
        )?;
        if self.uses_model {
            writeln!(
                f,
                "policy rows: {:.0} a step on average of {} robots (the rest by distance)",
                record.policy_rows as f64 / steps,
                self.robots
            )?;
        }
        if record.guides_planned > 0 {
            writeln!(
                f,
                "flow guides: {} planned, {:.1} a step",
                record.guides_planned,
                record.guides_planned as f64 / steps
            )?;
        }
        if let Some(free) = self.bound {
            // In the rotation model the grid model's bound still bounds
            // throughput (turns only cost), but loosely.
            let turns = if model == ActionModel::Rotation { " (grid-model bound: turns not counted)" } else { "" };
            writeln!(
                f,
                "congestion-free bound: {free} tasks ({:.3} per step); throughput / bound = {:.3}{turns}",
                free as f64 / steps,
                done as f64 / free.max(1) as f64
            )?;
        }
        Ok(())
    }
}
