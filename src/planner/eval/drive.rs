//! The synchronous driver: keeps many episodes in flight on one [`Engine`] so
//! its workers can merge their steps into large batches, in lockstep rounds
//! (every live episode submits its step, then every reply is applied).

use crate::core::Instance;
use crate::planner::engine::{Engine, EngineError};
use crate::planner::pending::StepBuffer;
use crate::planner::step::episode::{Episode, EpisodeError};
use crate::planner::PlannerOptions;
use crate::policy::observation::ObservationBatch;
use std::sync::Arc;
use std::time::Instant;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum DriveError {
    #[error("job {job}: {source}")]
    Episode { job: usize, source: EpisodeError },
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error("job {job} needs the policy, but no engine was given")]
    NoEngine { job: usize },
}

/// One episode to run.
#[derive(Clone, Debug)]
pub struct Job {
    /// The caller's index for this job, handed back with its result.
    pub id: usize,
    pub instance: Arc<Instance>,
    pub seed: u64,
}

/// Where the driver's time went (wall clock of the calling thread).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct DriveTimings {
    pub wall_seconds: f64,
    /// Writing observations.
    pub encode_seconds: f64,
    /// Waiting for the engine (its forward passes plus queueing).
    pub inference_wait_seconds: f64,
    /// Temperature, masking, sampling, conflict resolution and the step check.
    pub apply_seconds: f64,
    /// Observation rows inferred (agent-steps).
    pub agent_steps: u64,
    pub rounds: u64,
}

struct Live {
    job: Job,
    episode: Episode,
    buffer: StepBuffer,
    /// This round's rows, between observing and submitting.
    observed: Option<ObservationBatch>,
    started: Instant,
    agent_steps: u64,
}

/// Runs every job, at most `in_flight` at a time, calling `on_done(job, episode,
/// seconds in flight, agent-steps)` as each finishes.
pub fn drive(
    engine: Option<&Engine>,
    jobs: impl IntoIterator<Item = Job>,
    options: &PlannerOptions,
    in_flight: usize,
    mut on_done: impl FnMut(&Job, &Episode, f64, u64),
) -> Result<DriveTimings, DriveError> {
    let wall = Instant::now();
    let mut timings = DriveTimings::default();
    let mut jobs = jobs.into_iter().peekable();
    let mut live: Vec<Live> = Vec::new();
    let mut pending = Vec::new();
    // Without an engine (PIBT alone) the shape only sizes empty buffers.
    let spec = engine.map_or(crate::policy::observation::NO_OBSERVATION, Engine::spec);
    loop {
        while live.len() < in_flight.max(1) {
            let Some(job) = jobs.next() else { break };
            // A run's time includes setting up its episode (the guide paths).
            let started = Instant::now();
            let episode = Episode::new(job.instance.clone(), options.clone(), spec, job.seed)
                .map_err(|source| DriveError::Episode { job: job.id, source })?;
            live.push(Live { job, episode, buffer: StepBuffer::new(spec), observed: None, started, agent_steps: 0 });
        }
        // Episodes done at the start (every agent already home) finish here.
        let mut i = 0;
        while i < live.len() {
            if live[i].episode.is_done() {
                let l = live.swap_remove(i);
                on_done(&l.job, &l.episode, l.started.elapsed().as_secs_f64(), l.agent_steps);
            } else {
                i += 1;
            }
        }
        if live.is_empty() {
            if jobs.peek().is_none() {
                break;
            }
            continue;
        }
        timings.rounds += 1;
        pending.clear();
        // Encode every live episode first, then submit them in one burst, so
        // the workers find the whole round queued and split it evenly rather
        // than one of them starting on the first request alone.
        let t = Instant::now();
        for l in live.iter_mut() {
            l.observed = l.buffer.observe(&mut l.episode);
            let rows = l.buffer.rows() as u64;
            l.agent_steps += rows;
            timings.agent_steps += rows;
        }
        timings.encode_seconds += t.elapsed().as_secs_f64();
        // Episodes with no rows this step (PIBT alone, a fallback plan being
        // walked) apply at once and need no engine.
        for l in live.iter_mut() {
            let Some(batch) = l.observed.take() else {
                pending.push(None);
                continue;
            };
            let engine = engine.ok_or(DriveError::NoEngine { job: l.job.id })?;
            pending.push(Some(engine.submit_blocking(batch)?));
        }
        for (l, p) in live.iter_mut().zip(pending.drain(..)) {
            let Some(p) = p else {
                let t = Instant::now();
                l.episode.apply(&[]).map_err(|source| DriveError::Episode { job: l.job.id, source })?;
                timings.apply_seconds += t.elapsed().as_secs_f64();
                continue;
            };
            let t = Instant::now();
            let inferred = p.blocking_recv().map_err(|_| EngineError::Closed)??;
            timings.inference_wait_seconds += t.elapsed().as_secs_f64();
            let t = Instant::now();
            l.episode.apply(&inferred.logits).map_err(|source| DriveError::Episode { job: l.job.id, source })?;
            l.buffer.give_back(inferred.batch);
            timings.apply_seconds += t.elapsed().as_secs_f64();
        }
    }
    timings.wall_seconds = wall.elapsed().as_secs_f64();
    Ok(timings)
}
