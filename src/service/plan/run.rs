//! Runs one admitted plan to its end: pulls steps from the plan source, checks
//! every transition with the core's `StepChecker` before it is recorded (and
//! so before any client sees it), watches for cancellation, the deadline and
//! shutdown, and writes the final `done` or `error` event.

use crate::core::grid::{Cell, Coord};
use crate::core::validator::StepChecker;
use crate::core::{PlanMetrics, Solution};
use crate::service::error::{ApiError, ErrorBody, Refusal};
use crate::service::metrics::{GaugeHeld, Transport};
use crate::service::plan::plan_events::{Accepted, AgentSummary, PlanEvent, Step, Summary};
use crate::service::plan::plan_request::PlanRequest;
use crate::service::plan::plan_view::PlanInstance;
use crate::service::plan::store::{PlanEntry, Watcher};
use crate::service::source::{Finished, PlanRun, SearchReport, SourceError};
use crate::service::state::AppState;
use axum::http::StatusCode;
use futures_util::FutureExt;
use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::OwnedSemaphorePermit;
use tracing::Instrument;

/// How a plan ended, as the `outcome` label of `himap_plans_total`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    Solved,
    StepLimit,
    /// A search ended without a plan (its budget, or an unsolvable instance).
    NoPlan,
    Cancelled,
    DeadlineExceeded,
    ShuttingDown,
    Failed,
}

impl Outcome {
    pub fn label(self) -> &'static str {
        match self {
            Outcome::Solved => "solved",
            Outcome::StepLimit => "step_limit",
            Outcome::NoPlan => "no_plan",
            Outcome::Cancelled => "cancelled",
            Outcome::DeadlineExceeded => "deadline_exceeded",
            Outcome::ShuttingDown => "shutting_down",
            Outcome::Failed => "failed",
        }
    }
}

/// Everything a plan run owns; dropped (permit released) when it ends.
pub struct PlanJob {
    pub entry: Arc<PlanEntry>,
    pub request: PlanRequest,
    pub run: Box<dyn PlanRun>,
    pub permit: OwnedSemaphorePermit,
    pub model_id: String,
    /// How the plan was asked for (a label of `himap_plans_total`).
    pub transport: Transport,
}

/// 503 `shutting_down` once the drain has begun: no new plan or session.
pub fn refuse_if_draining(state: &AppState) -> Result<(), Refusal> {
    if state.shutdown.is_begun() {
        return Err(("shutting_down", ApiError::shutting_down()));
    }
    Ok(())
}

/// Starts a plan from its JSON body, the same for every transport: refused
/// while draining, a live-plan permit taken first (503 with Retry-After at
/// once when none is free, never a queue), then the body parsed and its
/// distance tables built on the blocking pool (the costly part, so that it
/// is paid only for an admitted plan and never on the async runtime), its
/// model picked (422 for an unknown `options.model`), the run started and
/// recorded. The watcher it returns keeps the plan alive: the caller's
/// stream holds it.
pub async fn admit(
    state: &Arc<AppState>,
    body: axum::body::Bytes,
    transport: Transport,
    request_id: String,
) -> Result<Watcher, Refusal> {
    refuse_if_draining(state)?;
    let permit = state
        .live
        .clone()
        .try_acquire_owned()
        .map_err(|_| ("overloaded", ApiError::overloaded(state.settings.limits.retry_after_seconds)))?;
    let parsing = state.clone();
    let seed = rand::random::<u32>() as u64;
    let request = tokio::task::spawn_blocking(move || {
        let settings = &parsing.settings;
        PlanRequest::parse(&body, &settings.limits, &settings.defaults, seed)
    })
    .await
    .map_err(|e| ("unavailable", ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string())))?
    .map_err(|e| ("invalid", e))?;
    // Before any metric is labelled with the model: an unknown id never is.
    let model = state
        .source
        .models()
        .select(request.options.model.as_deref(), request.instance.grid())
        .map_err(|e| ("invalid", e.into()))?;
    let plan_run = state.source.start(&request, model).map_err(|e| {
        ("unavailable", ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "planner_unavailable", e.to_string()))
    })?;
    let entry = state.store.create(PlanInstance::of(&request));
    let watcher = entry.watch();
    let job = PlanJob { entry, request, run: plan_run, permit, model_id: model.model_id.clone(), transport };
    spawn(state.clone(), job, request_id);
    Ok(watcher)
}

/// Spawns the plan onto the runtime, in a span carrying its plan id. A
/// panic in the run is contained here: the plan ends with an `internal`
/// error event (its followers are not left waiting), and is counted.
pub fn spawn(state: Arc<AppState>, job: PlanJob, request_id: String) {
    let span = tracing::info_span!("plan", plan_id = %job.entry.id, request_id = %request_id);
    let entry = job.entry.clone();
    let mode = job.request.options.mode.as_str();
    let labels = [job.model_id.clone(), mode.to_owned(), job.transport.label().to_owned()];
    let guarded = async move {
        let Err(panic) = AssertUnwindSafe(run(state.clone(), job)).catch_unwind().await else { return };
        let message = crate::service::layers::panic_message(panic.as_ref());
        tracing::error!(panic = %message, "a plan's task panicked; the plan ended with an internal error");
        state.metrics.panics.with_label_values(&["plan"]).inc();
        let [model_id, mode, transport] = &labels;
        state.metrics.plans.with_label_values(&[model_id, mode, Outcome::Failed.label(), transport]).inc();
        if !entry.is_finished() {
            let message = "the planner failed on this plan (an internal error, logged)".to_owned();
            entry.push(PlanEvent::Error(ErrorBody { code: "internal".into(), message, field: None }));
        }
        state.store.finished(entry.id);
    };
    tokio::spawn(guarded.instrument(span));
}

async fn run(state: Arc<AppState>, job: PlanJob) {
    let PlanJob { entry, request, mut run, permit, model_id, transport } = job;
    let started = Instant::now();
    let metrics = &state.metrics;
    // The plan's series, labelled once with its model (chosen from the loaded ones).
    let by_model = [model_id.as_str()];
    let step_duration = metrics.step_duration.with_label_values(&by_model);
    let agent_steps = metrics.agent_steps.with_label_values(&by_model);
    let live = GaugeHeld::new(&metrics.live_plans);
    let instance = &request.instance;
    let grid = instance.grid();
    let opts = &request.options;
    tracing::info!(
        mode = opts.mode.as_str(),
        model_id = %model_id,
        agents = instance.num_agents(),
        step_limit = opts.step_limit,
        seed = opts.seed,
        "plan accepted"
    );
    entry.push(PlanEvent::Accepted(Accepted {
        plan_id: entry.id,
        model_id: model_id.clone(),
        seed: opts.seed,
        step_limit: opts.step_limit as u32,
        agent_ids: request.agent_ids.clone(),
        mode: opts.mode.as_str().into(),
    }));

    let goals = instance.goals();
    let mut checker = StepChecker::new(grid);
    let mut current: Vec<Cell> = instance.starts().to_vec();
    let mut configs: Vec<Vec<Coord>> = Vec::with_capacity(opts.step_limit + 1);
    let step_event = |t: usize, cells: &[Cell]| Step {
        step: t as u32,
        positions: cells.iter().map(|&c| grid.coord(c)).collect(),
        at_goal: cells.iter().zip(goals).map(|(c, g)| c == g).collect(),
    };

    // Step 0 is the starts, checked like every other configuration.
    let outcome = if let Err(v) = checker.check_initial(grid, &current) {
        Err((Outcome::Failed, format!("invalid start configuration: {v}")))
    } else {
        let first = step_event(0, &current);
        configs.push(first.positions.clone());
        entry.push(PlanEvent::Step(first));
        let deadline = tokio::time::Instant::from_std(started + state.settings.plan_deadline());
        let mut t = 0;
        loop {
            match run.finished() {
                Some(Finished::Solved) => break Ok(Outcome::Solved),
                Some(Finished::StepLimit) => break Ok(Outcome::StepLimit),
                None => {}
            }
            // The run's contract, not a second rule: it says it is done by then.
            if t == opts.step_limit {
                break Err((Outcome::Failed, format!("the planner ran past the step limit of {}", opts.step_limit)));
            }
            if entry.is_cancelled() {
                break Err((Outcome::Cancelled, "the client went away".into()));
            }
            let step_started = Instant::now();
            let next = tokio::select! {
                biased;
                _ = entry.cancelled() => break Err((Outcome::Cancelled, "the client went away".into())),
                _ = state.shutdown.forced() => {
                    break Err((Outcome::ShuttingDown, "the server is shutting down; the plan was stopped".into()))
                }
                _ = tokio::time::sleep_until(deadline) => break Err((
                    Outcome::DeadlineExceeded,
                    format!("the plan ran past its deadline of {} s", state.settings.limits.plan_deadline_seconds),
                )),
                r = run.step() => r,
            };
            record_searches(metrics, run.take_search_reports());
            let next = match next {
                Ok(n) => n,
                Err(e @ SourceError::NoPlan(_)) => break Err((Outcome::NoPlan, e.to_string())),
                Err(e) => break Err((Outcome::Failed, e.to_string())),
            };
            if next.len() != current.len() {
                break Err((
                    Outcome::Failed,
                    format!("the planner returned {} positions for {} agents", next.len(), current.len()),
                ));
            }
            t += 1;
            if let Err(v) = checker.check(grid, t, &current, &next) {
                tracing::error!(step = t, violation = %v, "planner produced an invalid step; plan stopped");
                break Err((Outcome::Failed, format!("the planner produced an invalid step: {v}")));
            }
            if t == 1 {
                metrics.time_to_first_step.with_label_values(&by_model).observe(started.elapsed().as_secs_f64());
            }
            step_duration.observe(step_started.elapsed().as_secs_f64());
            agent_steps.inc_by(next.len() as u64);
            current = next;
            let ev = step_event(t, &current);
            configs.push(ev.positions.clone());
            entry.push(PlanEvent::Step(ev));
        }
    };
    // Dropping the run raises its stop flag: a search still in flight (the
    // step future was dropped by the select above) ends within milliseconds.
    drop(run);

    let wall = started.elapsed().as_secs_f64();
    let label = match outcome {
        Ok(outcome) => {
            let solution = Solution::from_configurations(&configs);
            let m = PlanMetrics::compute(instance, &solution, Some(opts.step_limit));
            let summary = Summary {
                plan_id: entry.id,
                outcome: outcome.label().into(),
                success_rate: m.success_rate(),
                all_agents_success: m.all_arrived(),
                makespan: m.makespan.map(|v| v as u32),
                sum_of_costs: m.sum_of_costs,
                steps: m.steps as u32,
                step_limit: opts.step_limit as u32,
                wall_time_seconds: wall,
                agents: request
                    .agent_ids
                    .iter()
                    .zip(&m.arrival)
                    .map(|(id, a)| AgentSummary {
                        id: id.clone(),
                        arrived: a.is_some(),
                        arrival_step: a.map(|v| v as u32),
                    })
                    .collect(),
                model_id: model_id.clone(),
                seed: opts.seed,
            };
            metrics.success_ratio.with_label_values(&by_model).observe(summary.success_rate);
            tracing::info!(
                outcome = outcome.label(),
                steps = summary.steps,
                success_rate = summary.success_rate,
                sum_of_costs = summary.sum_of_costs,
                wall_time_seconds = wall,
                "plan finished"
            );
            entry.push(PlanEvent::Done(summary));
            outcome
        }
        Err((outcome, message)) => {
            tracing::warn!(outcome = outcome.label(), steps = configs.len().saturating_sub(1), %message, "plan ended early");
            entry.push(PlanEvent::Error(ErrorBody { code: outcome.label().into(), message, field: None }));
            outcome
        }
    };
    metrics.plans.with_label_values(&[model_id.as_str(), opts.mode.as_str(), label.label(), transport.label()]).inc();
    metrics.plan_duration.with_label_values(&by_model).observe(wall);
    drop(live);
    // Packed before the store counts it, so its retention is counted packed.
    let packing = entry.clone();
    let _ = tokio::task::spawn_blocking(move || packing.pack()).await;
    state.store.finished(entry.id);
    drop(permit);
    // The last live plan of a burst: what the burst's tasks freed goes back
    // to the OS, or glibc's arenas keep the burst's high-water mark for good
    // (BENCHMARKS.md, "The soak with gRPC").
    if state.live.available_permits() == state.settings.limits.max_live_plans {
        tokio::task::spawn_blocking(crate::core::process::release_freed_memory);
    }
}

fn record_searches(metrics: &crate::service::metrics::Metrics, reports: Vec<SearchReport>) {
    for r in reports {
        metrics.searches.with_label_values(&[r.kind, r.result]).inc();
        if r.result != "postponed" {
            metrics.search_duration.with_label_values(&[r.kind]).observe(r.seconds);
        }
    }
}
