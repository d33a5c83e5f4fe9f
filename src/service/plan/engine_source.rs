//! The production plan source: one batched inference engine per model
//! (`planner::Engine`, inference threads owning their model, fed by one
//! channel) and one `planner::Episode` per plan, stepped on the engine of the
//! model the service chose for it. This is the only service file that knows
//! the planner's API; everything else sees `source::PlanSource`.

use crate::core::grid::Cell;
use crate::planner::pending::StepBuffer;
use crate::planner::{Engine, EngineConfig, EnginePolicy, Episode, Method, SearchControl, WholeSearch};
use crate::policy::observation::ObservationSpec;
use crate::policy::{ModelFile, Precision, TorchPolicy};
use crate::service::config::Settings;
use crate::service::models::ModelSetError;
use crate::service::plan::plan_request::PlanRequest;
use crate::service::source::{
    BatchStats, BoxFuture, Finished, ModelInfo, ModelSet, PlanRun, PlanSource, SearchReport, SessionPolicy, SourceError,
};
use crate::solvers::{Budget, StopFlag};
use std::path::Path;
use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::Arc;
use thiserror::Error;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

#[derive(Debug, Error)]
pub enum EngineLoadError {
    #[error("the model files: {0}")]
    Files(#[from] crate::service::config::ConfigError),
    #[error("model file: {0}")]
    Model(#[from] crate::policy::ModelFileError),
    #[error(transparent)]
    Models(#[from] ModelSetError),
    #[error("inference workers of model `{model_id}`: {source}")]
    Engine { model_id: String, source: crate::planner::EngineError },
}

pub struct EngineSource {
    models: ModelSet,
    /// One per model, in `models.all()` order.
    engines: Vec<ModelEngine>,
    /// Shared by every model's plans: `limits.max_searches` bounds the process.
    searches: SearchPool,
}

struct ModelEngine {
    engine: Arc<Engine>,
    spec: ObservationSpec,
}

/// The bounded pool for CPU-bound searches: at most `limits.max_searches` on
/// the blocking threads at once, each within its time and memory budget, each
/// stopped through its plan's flag when the plan ends.
#[derive(Clone)]
struct SearchPool {
    slots: Arc<Semaphore>,
    running: Arc<AtomicI64>,
    /// Whole-plan searches (lacam, eecbs): the earlier of search_seconds and the plan deadline.
    whole_seconds: f64,
    fallback_seconds: f64,
    max_bytes: usize,
}

impl SearchPool {
    /// Runs `search` on a blocking thread, holding `slot` and counted in
    /// `running` until it returns.
    async fn run<T: Send + 'static>(
        &self,
        slot: OwnedSemaphorePermit,
        search: impl FnOnce() -> T + Send + 'static,
    ) -> Result<T, SourceError> {
        let running = self.running.clone();
        running.fetch_add(1, Ordering::SeqCst);
        tokio::task::spawn_blocking(move || {
            let result = search();
            crate::core::process::release_freed_memory();
            running.fetch_sub(1, Ordering::SeqCst);
            drop(slot);
            result
        })
        .await
        .map_err(|e| SourceError::Failed(format!("search thread: {e}")))
    }
}

impl EngineSource {
    /// Loads and checks every model file (`Settings::model_files`: the default
    /// first) and the set they make, then starts each model's inference
    /// threads and waits until each has built its network. Every file is
    /// checked before any thread starts, so a bad extra model ends start-up
    /// at once. Blocking: call it before serving (or from `spawn_blocking`).
    pub fn load(settings: &Settings) -> Result<EngineSource, EngineLoadError> {
        let precision = settings.model.precision.resolve();
        let w = &settings.workers;
        let config = EngineConfig {
            workers: w.inference_threads,
            torch_threads: w.torch_threads,
            max_batch_agents: w.max_batch,
            cross_episode_batching: w.cross_plan_batching,
            // One step in flight per live plan: the queue never needs more.
            queue_capacity: settings.limits.max_live_plans.max(1),
        };
        let paths = settings.model_files()?;
        let files = paths.iter().map(|p| ModelFile::load(p)).collect::<Result<Vec<_>, _>>()?;
        let models =
            ModelSet::new(files.iter().zip(&paths).map(|(f, p)| model_info(f, p, precision, &config)).collect())?;
        let mut engines = Vec::with_capacity(files.len());
        for (file, info) in files.into_iter().zip(models.all()) {
            let engine = Engine::start(TorchPolicy::factory(file, precision), config.clone())
                .map_err(|source| EngineLoadError::Engine { model_id: info.model_id.clone(), source })?;
            engines.push(ModelEngine { spec: engine.spec(), engine: Arc::new(engine) });
        }
        Ok(EngineSource {
            models,
            engines,
            searches: SearchPool {
                slots: Arc::new(Semaphore::new(settings.limits.max_searches)),
                running: Arc::new(AtomicI64::new(0)),
                whole_seconds: settings.limits.search_seconds.min(settings.limits.plan_deadline_seconds),
                fallback_seconds: settings.limits.fallback_seconds,
                max_bytes: settings.search_memory_bytes(),
            },
        })
    }

    fn engine(&self, model_id: &str) -> Option<&ModelEngine> {
        self.models.position(model_id).and_then(|i| self.engines.get(i))
    }
}

/// What `GET /v1/models` shows of a loaded file: its metadata, plus how this
/// server runs it.
fn model_info(file: &ModelFile, path: &Path, precision: Precision, config: &EngineConfig) -> ModelInfo {
    let mut metadata = serde_json::to_value(&file.meta).unwrap_or(serde_json::Value::Null);
    if let Some(obj) = metadata.as_object_mut() {
        obj.insert("parameters".into(), file.parameter_count().into());
        obj.insert("precision".into(), precision.as_str().into());
        obj.insert("path".into(), path.display().to_string().into());
        obj.insert("engine".into(), serde_json::to_value(config).unwrap_or_default());
    }
    ModelInfo::from_meta(&file.meta, Some(path), metadata)
}

impl PlanSource for EngineSource {
    fn models(&self) -> &ModelSet {
        &self.models
    }

    fn ready(&self) -> bool {
        // Engine::start returned only once every worker had built its network;
        // the workers live as long as the engine.
        true
    }

    fn start(&self, request: &PlanRequest, model: &ModelInfo) -> Result<Box<dyn PlanRun>, SourceError> {
        let chosen = self
            .engine(&model.model_id)
            .ok_or_else(|| SourceError::Failed(format!("model `{}` is not loaded", model.model_id)))?;
        let instance = Arc::new(request.instance.clone());
        let stop = StopFlag::new();
        let settings = request.options.settings(self.searches.fallback_seconds);
        let options = match settings.method(request.options.mode) {
            Method::Stepped(options) => options,
            Method::Whole(search) => {
                return Ok(Box::new(SolverRun {
                    search,
                    current: instance.starts().to_vec(),
                    t: 0,
                    step_limit: request.options.step_limit,
                    instance,
                    seed: request.options.seed,
                    pool: self.searches.clone(),
                    stop,
                    plan: None,
                    reports: Vec::new(),
                }))
            }
        };
        let mut episode = Episode::new(instance, options, chosen.spec, request.options.seed)
            .map_err(|e| SourceError::Failed(e.to_string()))?;
        episode.set_search_control(SearchControl {
            stop: stop.clone(),
            max_bytes: self.searches.max_bytes,
            deferred: true,
        });
        Ok(Box::new(EngineRun {
            engine: chosen.engine.clone(),
            episode: Some(episode),
            buffer: StepBuffer::new(chosen.spec),
            pool: self.searches.clone(),
            stop,
            reports: Vec::new(),
        }))
    }

    fn batch_stats(&self, model_id: &str) -> Option<BatchStats> {
        let s = self.engine(model_id)?.engine.stats();
        let bounds = crate::planner::engine::BATCH_BUCKETS
            .iter()
            .take(crate::planner::engine::BATCH_BUCKETS.len() - 1)
            .map(|&b| b as f64)
            .collect();
        Some(BatchStats { bounds, counts: s.batch_histogram, sum: s.rows as f64, count: s.forwards })
    }

    fn searches_running(&self) -> i64 {
        self.searches.running.load(Ordering::SeqCst)
    }

    fn session_policy(&self, model: &ModelInfo) -> Result<SessionPolicy, SourceError> {
        let chosen = self
            .engine(&model.model_id)
            .ok_or_else(|| SourceError::Failed(format!("model `{}` is not loaded", model.model_id)))?;
        Ok(Box::new(EnginePolicy(chosen.engine.clone())))
    }
}

struct EngineRun {
    engine: Arc<Engine>,
    /// Lent to a blocking thread while a fallback search runs.
    episode: Option<Episode>,
    /// The observation buffer, lent to the engine during a step.
    buffer: StepBuffer,
    pool: SearchPool,
    /// Raised when the plan ends, which stops a fallback search in flight.
    stop: StopFlag,
    reports: Vec<SearchReport>,
}

impl Drop for EngineRun {
    fn drop(&mut self) {
        self.stop.raise();
    }
}

impl PlanRun for EngineRun {
    fn step(&mut self) -> BoxFuture<'_, Result<Vec<Cell>, SourceError>> {
        Box::pin(async move {
            let failed = |e: &dyn std::fmt::Display| SourceError::Failed(e.to_string());
            let mut episode = self.episode.take().ok_or_else(|| failed(&"the plan failed earlier"))?;
            // Steps without rows (PIBT alone, a fallback plan) skip the engine.
            let logits = match self.buffer.observe(&mut episode) {
                Some(batch) => {
                    let inferred = self.engine.infer(batch).await.map_err(|e| failed(&e))?;
                    self.buffer.give_back(inferred.batch);
                    inferred.logits
                }
                None => Vec::new(),
            };
            // PIBT's step is cheap; only a fallback search leaves this thread.
            episode.apply(&logits).map_err(|e| failed(&e))?;
            let positions = episode.positions().to_vec();
            if episode.fallback_due() {
                match self.pool.slots.clone().try_acquire_owned() {
                    Ok(slot) => {
                        let started = std::time::Instant::now();
                        let (back, result) = self
                            .pool
                            .run(slot, move || {
                                let result = episode.run_fallback();
                                (episode, result)
                            })
                            .await?;
                        episode = back;
                        self.reports.push(SearchReport::of("fallback", &result, started.elapsed()));
                    }
                    Err(_) => {
                        episode.postpone_fallback();
                        self.reports.push(SearchReport::postponed());
                    }
                }
            }
            self.episode = Some(episode);
            Ok(positions)
        })
    }

    /// As the episode says (None while a failed step left it lent out).
    fn finished(&self) -> Option<Finished> {
        let episode = self.episode.as_ref().filter(|e| e.is_done())?;
        let home = episode.positions() == episode.instance().goals();
        Some(if home { Finished::Solved } else { Finished::StepLimit })
    }

    fn take_search_reports(&mut self) -> Vec<SearchReport> {
        std::mem::take(&mut self.reports)
    }
}

/// A whole-plan solver (LaCAM, EECBS): solved on the search pool at the first
/// step (waiting for a slot), then streamed one configuration per step.
struct SolverRun {
    search: WholeSearch,
    instance: Arc<crate::core::Instance>,
    /// Where the agents are after `t` steps, against `step_limit`.
    current: Vec<Cell>,
    t: usize,
    step_limit: usize,
    seed: u64,
    pool: SearchPool,
    stop: StopFlag,
    /// The configurations after step 1, 2, ... still to stream.
    plan: Option<std::collections::VecDeque<Vec<Cell>>>,
    reports: Vec<SearchReport>,
}

impl Drop for SolverRun {
    fn drop(&mut self) {
        self.stop.raise();
    }
}

impl SolverRun {
    async fn solve(&mut self) -> Result<std::collections::VecDeque<Vec<Cell>>, SourceError> {
        let slot = self.pool.slots.clone().acquire_owned().await.map_err(|e| SourceError::Failed(e.to_string()))?;
        let budget =
            Budget::seconds(self.pool.whole_seconds).with_stop(self.stop.clone()).with_memory(self.pool.max_bytes);
        let (search, instance, seed) = (self.search, self.instance.clone(), self.seed);
        let started = std::time::Instant::now();
        let result = self.pool.run(slot, move || search.solve(&instance, seed, &budget)).await?;
        self.reports.push(SearchReport::of("whole", &result, started.elapsed()));
        let solution = result.map_err(|e| SourceError::NoPlan(e.to_string()))?;
        let grid = self.instance.grid();
        Ok((1..=solution.horizon())
            .map(|t| solution.configuration(t).unwrap_or_default().into_iter().filter_map(|c| grid.cell(c)).collect())
            .collect())
    }
}

impl PlanRun for SolverRun {
    fn step(&mut self) -> BoxFuture<'_, Result<Vec<Cell>, SourceError>> {
        Box::pin(async move {
            if self.plan.is_none() {
                self.plan = Some(self.solve().await?);
            }
            let plan = self.plan.as_mut().ok_or_else(|| SourceError::Failed("no plan".into()))?;
            // Past the plan's end every agent waits on its goal.
            self.current = plan.pop_front().unwrap_or_else(|| self.instance.goals().to_vec());
            self.t += 1;
            Ok(self.current.clone())
        })
    }

    fn finished(&self) -> Option<Finished> {
        Finished::of(&self.current, self.instance.goals(), self.t, self.step_limit)
    }

    fn take_search_reports(&mut self) -> Vec<SearchReport> {
        std::mem::take(&mut self.reports)
    }
}
