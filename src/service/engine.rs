//! The production plan source: the planner's batched inference engine
//! (`planner::Engine`, inference threads owning their model, fed by one
//! channel) and one `planner::Episode` per plan. This is the only service file
//! that knows the planner's API; everything else sees `source::PlanSource`.

use crate::core::grid::Cell;
use crate::planner::{Engine, EngineConfig, EngineStats, Episode, PlannerOptions};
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
        Ok(EngineSource { engine: Arc::new(engine), model: ModelInfo { model_id: meta.model_id, metadata }, view })
    }

    pub fn stats(&self) -> EngineStats {
        self.engine.stats()
    }
}

/// The service's request options in the planner's terms.
pub fn planner_options(request: &PlanRequest) -> PlannerOptions {
    let o = &request.options;
    PlannerOptions {
        history: if o.prevent_revisit { o.history } else { 0 },
        temperature: o.tau as f32,
        finished_as_obstacles: o.finished_as_obstacles,
        greedy: false,
        max_steps: Some(o.step_limit),
        shield: None,
    }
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
        let episode =
            Episode::new(Arc::new(request.instance.clone()), planner_options(request), self.view, request.options.seed)
                .map_err(|e| SourceError::Failed(e.to_string()))?;
        Ok(Box::new(EngineRun { engine: self.engine.clone(), episode, batch: Some(ObservationBatch::new(self.view)) }))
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
    episode: Episode,
    /// The observation buffer, lent to the engine during a step.
    batch: Option<ObservationBatch>,
}

impl PlanRun for EngineRun {
    fn step(&mut self) -> BoxFuture<'_, Result<Vec<Cell>, SourceError>> {
        Box::pin(async move {
            let view = self.episode.view();
            let mut batch = self.batch.take().unwrap_or_else(|| ObservationBatch::new(view));
            batch.clear(view);
            self.episode.observe(&mut batch);
            let inferred = self.engine.infer(batch).await.map_err(|e| SourceError::Failed(e.to_string()))?;
            self.episode.apply(&inferred.logits).map_err(|e| SourceError::Failed(e.to_string()))?;
            self.batch = Some(inferred.batch);
            Ok(self.episode.positions().to_vec())
        })
    }
}
