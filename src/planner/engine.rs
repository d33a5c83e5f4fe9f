//! The batched inference engine: N inference threads, each owning its policy
//! (built on that thread from a [`PolicyFactory`], libtorch threads set there),
//! fed by one bounded queue of requests. A request is one episode's step: its
//! observations (an [`ObservationBatch`] the caller lends and gets back) and a
//! `tokio::sync::oneshot` reply channel, so a synchronous caller waits with
//! `blocking_recv` and an async task with `.await`.
//!
//! A worker takes the next request, then drains whatever else is queued up to
//! `max_batch_agents` rows (cross-episode batching; off: one request per
//! forward, for comparison), runs one forward pass and replies to each request
//! with its rows' logits. Counters (requests, forwards, rows, forward time,
//! batch-size histogram) are readable at any time through [`Engine::stats`].
//!
//! Bounds: the queue holds `queue_capacity` requests; a caller submitting to a
//! full queue waits (`blocking_send` / `.await`): backpressure, not memory growth.

use crate::policy::observation::{ObservationBatch, ObservationSpec, NO_OBSERVATION};
use crate::policy::{BatchPolicy, PolicyError, PolicyFactory};
use serde::Serialize;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;
use thiserror::Error;
use tokio::sync::{mpsc, oneshot};

#[derive(Debug, Error, Clone)]
pub enum EngineError {
    #[error("inference worker failed to start: {0}")]
    Start(String),
    #[error("the engine has shut down")]
    Closed,
    #[error("the batch holds the {batch}, the engine's model takes the {engine}")]
    Observation { batch: ObservationSpec, engine: ObservationSpec },
    #[error("inference failed: {0}")]
    Inference(String),
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct EngineConfig {
    /// Inference threads, each with its own model.
    pub workers: usize,
    /// libtorch intra-op threads per worker.
    pub torch_threads: usize,
    /// Most observation rows in one forward pass (a single larger request is
    /// still run whole).
    pub max_batch_agents: usize,
    /// Merge queued requests of different episodes into one forward pass.
    pub cross_episode_batching: bool,
    /// Requests the queue holds before submitters wait.
    pub queue_capacity: usize,
}

/// One worker using every core for its forwards, batches up to 512 agents.
/// Measured side by side on a quiet 2-core machine (BENCHMARKS.md, "Learned
/// planner"): 8,063–8,204 agent-steps/s end to end against 6,225–6,320 for two
/// single-threaded workers, and a 64-agent step in 12.5 ms against 22.7 ms.
/// On a machine whose cores other processes take, multi-threaded forwards
/// stall; there `--workers 2 --threads 1` (one single-threaded worker per
/// core) degrades more gracefully.
impl Default for EngineConfig {
    fn default() -> Self {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        EngineConfig {
            workers: 1,
            torch_threads: cores,
            max_batch_agents: 512,
            cross_episode_batching: true,
            queue_capacity: 1024,
        }
    }
}

/// The reply to a request: logits (`rows × 5`) and the lent buffer.
#[derive(Debug)]
pub struct Inferred {
    pub logits: Vec<f32>,
    pub batch: ObservationBatch,
}

/// A submitted request's reply: `.await` it, or `blocking_recv()` it.
pub type Pending = oneshot::Receiver<Result<Inferred, EngineError>>;

struct Request {
    batch: ObservationBatch,
    reply: oneshot::Sender<Result<Inferred, EngineError>>,
}

/// Upper bounds of the batch-size histogram buckets (rows per forward pass).
pub const BATCH_BUCKETS: [u64; 12] = [1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024, u64::MAX];

#[derive(Default)]
struct Counters {
    requests: AtomicU64,
    forwards: AtomicU64,
    rows: AtomicU64,
    forward_nanos: AtomicU64,
    histogram: [AtomicU64; 12],
}

/// A snapshot of the engine's counters.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EngineStats {
    pub requests: u64,
    pub forwards: u64,
    /// Observation rows inferred (agent-steps).
    pub rows: u64,
    /// Time inside forward passes, summed over workers.
    pub forward_seconds: f64,
    /// Forward passes per batch-size bucket (upper bounds in [`BATCH_BUCKETS`]).
    pub batch_histogram: Vec<u64>,
}

impl EngineStats {
    pub fn mean_batch(&self) -> f64 {
        if self.forwards == 0 {
            0.0
        } else {
            self.rows as f64 / self.forwards as f64
        }
    }
}

pub struct Engine {
    tx: Option<mpsc::Sender<Request>>,
    workers: Vec<JoinHandle<()>>,
    counters: Arc<Counters>,
    spec: ObservationSpec,
    config: EngineConfig,
}

impl Engine {
    /// Starts the workers and waits until each has built its policy; the first
    /// failure is returned (and the others are shut down).
    pub fn start(factory: PolicyFactory, config: EngineConfig) -> Result<Engine, EngineError> {
        let (tx, rx) = mpsc::channel::<Request>(config.queue_capacity.max(1));
        let rx = Arc::new(Mutex::new(rx));
        let counters = Arc::new(Counters::default());
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<ObservationSpec, String>>();
        let mut workers = Vec::new();
        for w in 0..config.workers.max(1) {
            let (factory, rx, counters, ready, config) =
                (factory.clone(), rx.clone(), counters.clone(), ready_tx.clone(), config.clone());
            let handle = std::thread::Builder::new()
                .name(format!("himap-infer-{w}"))
                .spawn(move || {
                    crate::policy::torch::set_threads(config.torch_threads);
                    let policy = match factory() {
                        Ok(p) => {
                            let _ = ready.send(Ok(p.spec()));
                            p
                        }
                        Err(e) => {
                            let _ = ready.send(Err(e.to_string()));
                            return;
                        }
                    };
                    drop(ready);
                    worker_loop(policy, &rx, &counters, &config);
                })
                .map_err(|e| EngineError::Start(e.to_string()))?;
            workers.push(handle);
        }
        drop(ready_tx);
        let mut spec = None;
        let mut failure = None;
        for _ in 0..workers.len() {
            match ready_rx.recv() {
                Ok(Ok(s)) => spec = Some(s),
                Ok(Err(e)) => failure = Some(e),
                Err(_) => failure = Some("a worker exited while starting".into()),
            }
        }
        let mut engine = Engine { tx: Some(tx), workers, counters, spec: spec.unwrap_or(NO_OBSERVATION), config };
        if let Some(e) = failure {
            engine.shutdown();
            return Err(EngineError::Start(e));
        }
        Ok(engine)
    }

    /// The observation the engine's model takes.
    pub fn spec(&self) -> ObservationSpec {
        self.spec
    }

    pub fn config(&self) -> &EngineConfig {
        &self.config
    }

    fn request(&self, batch: ObservationBatch) -> Result<(Request, Pending), EngineError> {
        if batch.spec() != self.spec {
            return Err(EngineError::Observation { batch: batch.spec(), engine: self.spec });
        }
        let (reply, pending) = oneshot::channel();
        Ok((Request { batch, reply }, pending))
    }

    /// Queues a request from synchronous code (waits while the queue is full).
    /// Must not be called from inside an async runtime; use [`Engine::submit`].
    pub fn submit_blocking(&self, batch: ObservationBatch) -> Result<Pending, EngineError> {
        let (req, pending) = self.request(batch)?;
        let tx = self.tx.as_ref().ok_or(EngineError::Closed)?;
        tx.blocking_send(req).map_err(|_| EngineError::Closed)?;
        Ok(pending)
    }

    /// Queues a request from an async task (waits while the queue is full).
    pub async fn submit(&self, batch: ObservationBatch) -> Result<Pending, EngineError> {
        let (req, pending) = self.request(batch)?;
        let tx = self.tx.as_ref().ok_or(EngineError::Closed)?;
        tx.send(req).await.map_err(|_| EngineError::Closed)?;
        Ok(pending)
    }

    /// Submits and waits, synchronously.
    pub fn infer_blocking(&self, batch: ObservationBatch) -> Result<Inferred, EngineError> {
        self.submit_blocking(batch)?.blocking_recv().map_err(|_| EngineError::Closed)?
    }

    /// Submits and awaits.
    pub async fn infer(&self, batch: ObservationBatch) -> Result<Inferred, EngineError> {
        self.submit(batch).await?.await.map_err(|_| EngineError::Closed)?
    }

    pub fn stats(&self) -> EngineStats {
        let c = &self.counters;
        EngineStats {
            requests: c.requests.load(Ordering::Relaxed),
            forwards: c.forwards.load(Ordering::Relaxed),
            rows: c.rows.load(Ordering::Relaxed),
            forward_seconds: c.forward_nanos.load(Ordering::Relaxed) as f64 * 1e-9,
            batch_histogram: c.histogram.iter().map(|h| h.load(Ordering::Relaxed)).collect(),
        }
    }

    fn shutdown(&mut self) {
        // Dropping the last sender ends every worker's receive loop.
        self.tx = None;
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

impl Drop for Engine {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn worker_loop(
    mut policy: Box<dyn BatchPolicy>,
    rx: &Mutex<mpsc::Receiver<Request>>,
    counters: &Counters,
    config: &EngineConfig,
) {
    let mut carried: Option<Request> = None;
    let mut requests: Vec<Request> = Vec::new();
    let mut batch = ObservationBatch::new(policy.spec());
    let mut logits = Vec::new();
    loop {
        let mut rows = 0;
        if let Some(r) = carried.take() {
            rows = r.batch.rows();
            requests.push(r);
        }
        {
            // One worker at a time takes a batch's worth of requests. A worker
            // holding a request carried over from its last drain must not wait
            // for the queue: another worker may sit in `blocking_recv` holding
            // the lock while the carried request's caller waits for its reply.
            let mut queue = if requests.is_empty() {
                match rx.lock() {
                    Ok(q) => Some(q),
                    Err(_) => return,
                }
            } else {
                rx.try_lock().ok()
            };
            if requests.is_empty() {
                match queue.as_mut().and_then(|q| q.blocking_recv()) {
                    Some(r) => {
                        rows = r.batch.rows();
                        requests.push(r);
                    }
                    None => return,
                }
            }
            while let Some(q) = queue.as_mut() {
                if !config.cross_episode_batching || rows >= config.max_batch_agents {
                    break;
                }
                match q.try_recv() {
                    Ok(r) if rows + r.batch.rows() > config.max_batch_agents => {
                        carried = Some(r);
                        break;
                    }
                    Ok(r) => {
                        rows += r.batch.rows();
                        requests.push(r);
                    }
                    Err(_) => break,
                }
            }
        }
        let result = if requests.len() == 1 {
            run(&mut *policy, &requests[0].batch, &mut logits, counters)
        } else {
            batch.clear(policy.spec());
            for r in &requests {
                batch.extend_from(&r.batch);
            }
            run(&mut *policy, &batch, &mut logits, counters)
        };
        counters.requests.fetch_add(requests.len() as u64, Ordering::Relaxed);
        let mut offset = 0;
        for r in requests.drain(..) {
            let n = r.batch.rows() * crate::core::Action::COUNT;
            let reply = match &result {
                Ok(()) => Ok(Inferred { logits: logits[offset..offset + n].to_vec(), batch: r.batch }),
                Err(e) => Err(EngineError::Inference(e.to_string())),
            };
            offset += n;
            // A caller that gave up (dropped its receiver) is fine.
            let _ = r.reply.send(reply);
        }
    }
}

fn run(
    policy: &mut dyn BatchPolicy,
    batch: &ObservationBatch,
    logits: &mut Vec<f32>,
    counters: &Counters,
) -> Result<(), PolicyError> {
    let start = Instant::now();
    let result = policy.logits(batch, logits);
    let nanos = start.elapsed().as_nanos() as u64;
    let rows = batch.rows() as u64;
    counters.forwards.fetch_add(1, Ordering::Relaxed);
    counters.rows.fetch_add(rows, Ordering::Relaxed);
    counters.forward_nanos.fetch_add(nanos, Ordering::Relaxed);
    let bucket = BATCH_BUCKETS.iter().position(|&b| rows <= b).unwrap_or(BATCH_BUCKETS.len() - 1);
    counters.histogram[bucket].fetch_add(1, Ordering::Relaxed);
    result
}

/// The engine as a [`BatchPolicy`], for a synchronous driver on its own
/// thread (a lifelong session) that shares the engine's workers with
/// everyone else's steps. The batch is copied in: the engine takes its
/// buffers by value.
pub struct EnginePolicy(pub Arc<Engine>);

impl BatchPolicy for EnginePolicy {
    fn spec(&self) -> ObservationSpec {
        self.0.spec()
    }

    fn logits(&mut self, batch: &ObservationBatch, out: &mut Vec<f32>) -> Result<(), PolicyError> {
        let inferred = self.0.infer_blocking(batch.clone()).map_err(|e| PolicyError::Torch(e.to_string()))?;
        out.clear();
        out.extend_from_slice(&inferred.logits);
        Ok(())
    }
}
