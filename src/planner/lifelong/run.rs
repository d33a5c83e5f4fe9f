//! A session run to its end in this thread (`himap lifelong`, the
//! benchmarks): every step recorded as the LoRR result file and the
//! replay need it.

use crate::core::lifelong::{ErrandEvent, LifelongRun};
use crate::planner::lifelong::{Session, StepReport};
use crate::planner::RunError;
use crate::policy::BatchPolicy;
use std::time::Instant;

/// A whole run: what `himap lifelong` writes and `validate --lifelong` replays.
#[derive(Clone, Debug)]
pub struct RunRecord {
    /// Positions from the starts on, the assignments made, and every errand
    /// reached (`run.claimed_errands`).
    pub run: LifelongRun,
    /// The step each of the session's first tasks was revealed at, by id,
    /// for those revealed.
    pub revealed: Vec<usize>,
    /// `(step, task, robot)` for every finished task, in order.
    pub finished: Vec<(usize, usize, usize)>,
    /// Wall-clock seconds of each step (table refresh, PIBT, bookkeeping).
    pub step_seconds: Vec<f64>,
    /// Seconds of the first goal tables, before the first step.
    pub prepare_seconds: f64,
    pub overruns: usize,
    /// Policy rows inferred over the run (0 in `pibt`).
    pub policy_rows: u64,
    /// Flow guides planned over the run, the first ones included (0 without).
    pub guides_planned: u64,
}

/// Runs `steps` timesteps of `session` (its first goal tables computed
/// first), calling `on_step` after each.
pub fn run(
    mut session: Session,
    steps: usize,
    mut policy: Option<&mut dyn BatchPolicy>,
    on_step: &mut dyn FnMut(&Session, &StepReport),
) -> Result<RunRecord, RunError> {
    let started = Instant::now();
    session.prepare();
    let n = session.num_robots();
    let mut positions = Vec::with_capacity(steps + 1);
    positions.push(session.positions().to_vec());
    let mut record = RunRecord {
        run: LifelongRun {
            positions,
            headings: session.headings().map(|h| vec![h.to_vec()]),
            assignments: vec![Vec::new(); n],
            claimed_finished: 0,
            claimed_errands: Some(Vec::new()),
        },
        revealed: vec![0; session.revealed_first_tasks()],
        finished: Vec::new(),
        step_seconds: Vec::with_capacity(steps),
        prepare_seconds: started.elapsed().as_secs_f64(),
        overruns: 0,
        policy_rows: 0,
        guides_planned: 0,
    };
    for (r, task) in session.initial_assignments() {
        record.run.assignments[r].push((0, Some(task)));
    }
    for _ in 0..steps {
        let report = session.step(policy.as_deref_mut())?;
        record.run.positions.push(session.positions().to_vec());
        if let (Some(all), Some(now)) = (record.run.headings.as_mut(), session.headings()) {
            all.push(now.to_vec());
        }
        for &(r, task) in &report.assigned {
            record.run.assignments[r].push((report.t, Some(task)));
        }
        record.finished.extend(report.finished.iter().map(|&(r, task)| (report.t, task, r)));
        let t = report.t;
        let errands = report.errands.iter().map(|&(robot, task, next)| ErrandEvent { t, robot, task, next });
        record.run.claimed_errands.get_or_insert_with(Vec::new).extend(errands);
        // Revealed in file order: the ids after those revealed before.
        record.revealed.extend(report.revealed.iter().map(|_| t));
        record.step_seconds.push(report.seconds);
        record.overruns += report.overran as usize;
        record.policy_rows += report.policy_rows as u64;
        on_step(&session, &report);
    }
    record.run.claimed_finished = record.finished.len();
    record.guides_planned = session.guides_planned();
    Ok(record)
}
