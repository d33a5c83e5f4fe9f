//! The production plan source: the planner's batched inference engine
//! (`planner::Engine`, inference threads owning their model, fed by one
//! channel) and one `planner::Episode` per plan. This is the only service file
//! that knows the planner's API; everything else sees `source::PlanSource`.

use crate::core::grid::Cell;
use crate::planner::{solve_whole, Engine, EngineConfig, EngineStats, Episode, Mode, PlannerOptions, ShieldOptions};
use crate::policy::observation::ObservationBatch;
use crate::policy::{ModelFile, Precision, TorchPolicy};
use crate::service::config::Settings;
use crate::service::request::PlanRequest;
use crate::service::source::{BatchStats, BoxFuture, ModelInfo, PlanRun, PlanSource, SourceError};
use std::sync::Arc;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum EngineLoadError {
    #[error("model file: {0}")]
    Model(#[from] crate::policy::ModelFileError),
    #[error("model.precision `{0}` is not `f32` or `bf16`")]
    Precision(String),
    #[error("inference workers: {0}")]
    Engine(#[from] crate::planner::EngineError),
}

pub struct EngineSource {
    engine: Arc<Engine>,
    model: ModelInfo,
    view: usize,
    /// Time a whole-plan solver (lacam, eecbs) may take: the plan deadline.
    solver_seconds: f64,
}

impl EngineSource {
    /// Loads and checks the model file, then starts the inference threads and
    /// waits until each has built its network. Blocking: call it before serving
    /// (or from `spawn_blocking`).
    pub fn load(settings: &Settings) -> Result<EngineSource, EngineLoadError> {
        let precision = match settings.model.precision.as_str() {
            "f32" => Precision::F32,
            "bf16" => Precision::Bf16,
            other => return Err(EngineLoadError::Precision(other.into())),
        };
        let file = ModelFile::load(&settings.model.path)?;
        let meta = file.meta.clone();
        let parameters = file.parameter_count();
        let w = &settings.workers;
        let config = EngineConfig {
            workers: w.inference_threads,
            torch_threads: w.torch_threads,
            max_batch_agents: w.max_batch,
            cross_episode_batching: w.cross_plan_batching,
            // One step in flight per live plan: the queue never needs more.
            queue_capacity: settings.limits.max_live_plans.max(1),
        };
        let engine = Engine::start(TorchPolicy::factory(file, precision), config.clone())?;
        let mut metadata = serde_json::to_value(&meta).unwrap_or(serde_json::Value::Null);
        if let Some(obj) = metadata.as_object_mut() {
            obj.insert("parameters".into(), parameters.into());
            obj.insert("precision".into(), settings.model.precision.clone().into());
            obj.insert("path".into(), settings.model.path.display().to_string().into());
            obj.insert("engine".into(), serde_json::to_value(&config).unwrap_or_default());
        }
        let view = engine.view();
        Ok(EngineSource {
            engine: Arc::new(engine),
            model: ModelInfo { model_id: meta.model_id, metadata },
            view,
            solver_seconds: settings.limits.plan_deadline_seconds,
        })
    }

    pub fn stats(&self) -> EngineStats {
        self.engine.stats()
    }
}

/// The service's request options in the planner's terms (the step rule of
/// the request's mode included).
pub fn planner_options(request: &PlanRequest) -> PlannerOptions {
    let o = &request.options;
    let base = PlannerOptions {
        history: if o.prevent_revisit { o.history } else { 0 },
        temperature: o.tau as f32,
        finished_as_obstacles: o.finished_as_obstacles,
        greedy: false,
        max_steps: Some(o.step_limit),
        shield: Some(ShieldOptions::default()),
    };
    o.mode.apply(&base)
}

impl PlanSource for EngineSource {
    fn model(&self) -> &ModelInfo {
        &self.model
    }

    fn ready(&self) -> bool {
        // Engine::start returned only once every worker had built its network;
        // the workers live as long as the engine.
        true
    }

    fn start(&self, request: &PlanRequest) -> Result<Box<dyn PlanRun>, SourceError> {
        let instance = Arc::new(request.instance.clone());
        let mode = request.options.mode;
        if !mode.is_stepped() {
            return Ok(Box::new(SolverRun {
                mode,
                instance,
                seed: request.options.seed,
                seconds: self.solver_seconds,
                plan: None,
            }));
        }
        let options = planner_options(request);
        // A step may run LaCAM for seconds: keep it off the async workers.
        let may_block = options.shield.as_ref().is_some_and(|s| s.stall_window > 0);
        let episode = Episode::new(instance, options, self.view, request.options.seed)
            .map_err(|e| SourceError::Failed(e.to_string()))?;
        Ok(Box::new(EngineRun {
            engine: self.engine.clone(),
            episode: Some(episode),
            batch: Some(ObservationBatch::new(self.view)),
            may_block,
        }))
    }

    fn batch_stats(&self) -> Option<BatchStats> {
        let s = self.engine.stats();
        let bounds = crate::planner::engine::BATCH_BUCKETS
            .iter()
            .take(crate::planner::engine::BATCH_BUCKETS.len() - 1)
            .map(|&b| b as f64)
            .collect();
        Some(BatchStats { bounds, counts: s.batch_histogram, sum: s.rows as f64, count: s.forwards })
    }
}

struct EngineRun {
    engine: Arc<Engine>,
    /// Lent to a blocking thread while a step that may fall back runs.
    episode: Option<Episode>,
    /// The observation buffer, lent to the engine during a step.
    batch: Option<ObservationBatch>,
    may_block: bool,
}

impl PlanRun for EngineRun {
    fn step(&mut self) -> BoxFuture<'_, Result<Vec<Cell>, SourceError>> {
        Box::pin(async move {
            let failed = |e: &dyn std::fmt::Display| SourceError::Failed(e.to_string());
            let mut episode = self.episode.take().ok_or_else(|| failed(&"the plan failed earlier"))?;
            let view = episode.view();
            let mut batch = self.batch.take().unwrap_or_else(|| ObservationBatch::new(view));
            batch.clear(view);
            // Steps without rows (PIBT alone, a fallback plan) skip the engine.
            let logits = if episode.observe(&mut batch) > 0 {
                let inferred = self.engine.infer(batch).await.map_err(|e| failed(&e))?;
                batch = inferred.batch;
                inferred.logits
            } else {
                Vec::new()
            };
            self.batch = Some(batch);
            let episode = if self.may_block {
                tokio::task::spawn_blocking(move || episode.apply(&logits).map(|_| episode))
                    .await
                    .map_err(|e| failed(&e))?
            } else {
                episode.apply(&logits).map(|_| episode)
            }
            .map_err(|e| failed(&e))?;
            let positions = episode.positions().to_vec();
            self.episode = Some(episode);
            Ok(positions)
        })
    }
}

/// A whole-plan solver (LaCAM, EECBS): solved on a blocking thread at the
/// first step, then streamed one configuration per step.
struct SolverRun {
    mode: Mode,
    instance: Arc<crate::core::Instance>,
    seed: u64,
    seconds: f64,
    /// The configurations after step 1, 2, ... still to stream.
    plan: Option<std::collections::VecDeque<Vec<Cell>>>,
}

impl PlanRun for SolverRun {
    fn step(&mut self) -> BoxFuture<'_, Result<Vec<Cell>, SourceError>> {
        Box::pin(async move {
            if self.plan.is_none() {
                let (mode, instance, seed, seconds) = (self.mode, self.instance.clone(), self.seed, self.seconds);
                let solution = tokio::task::spawn_blocking(move || {
                    let deadline = crate::solvers::deadline_in(seconds);
                    solve_whole(mode, &instance, seed, deadline).map(|s| {
                        let grid = instance.grid();
                        let steps = s.horizon();
                        (1..=steps)
                            .map(|t| {
                                s.configuration(t)
                                    .unwrap_or_default()
                                    .into_iter()
                                    .filter_map(|c| grid.cell(c))
                                    .collect::<Vec<Cell>>()
                            })
                            .collect::<std::collections::VecDeque<_>>()
                    })
                })
                .await
                .map_err(|e| SourceError::Failed(e.to_string()))?
                .map_err(|e| SourceError::Failed(e.to_string()))?;
                self.plan = Some(solution);
            }
            let plan = self.plan.as_mut().ok_or_else(|| SourceError::Failed("no plan".into()))?;
            // Past the plan's end every agent waits on its goal.
            Ok(plan.pop_front().unwrap_or_else(|| self.instance.goals().to_vec()))
        })
    }
}
