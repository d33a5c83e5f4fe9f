//! The one way a driver takes an episode's step, whatever runs its policy:
//! observe into the step's observation buffer; when the step has policy
//! rows, lend the buffer to the inference and get it back with the logits;
//! apply. The synchronous drivers ([`crate::planner::Episode::step_with`]:
//! `himap plan`, the rollouts, lifelong sessions), eval's batched driver and
//! the service's plans on the engine all step through [`StepBuffer`], so the
//! "no rows: no inference, apply at once" rule and the buffer's reuse live
//! here once.

use crate::planner::step::aim::{Aim, Fixed};
use crate::planner::step::episode::{Episode, RunError, StepOutcome};
use crate::policy::observation::{ObservationBatch, ObservationSpec};
use crate::policy::BatchPolicy;

/// The observation buffer of an episode's steps, reused from step to step
/// and lent out while its rows are inferred.
pub struct StepBuffer {
    spec: ObservationSpec,
    /// None while lent to the inference.
    batch: Option<ObservationBatch>,
    /// Rows of the last step observed.
    rows: usize,
}

impl StepBuffer {
    pub fn new(spec: ObservationSpec) -> StepBuffer {
        StepBuffer { spec, batch: Some(ObservationBatch::new(spec)), rows: 0 }
    }

    /// Writes `episode`'s next step's observations. The batch to infer
    /// when the step has policy rows (lent until [`StepBuffer::give_back`]);
    /// None when it has none, and the step is applied with no logits.
    pub fn observe<A: Aim>(&mut self, episode: &mut Episode<A>) -> Option<ObservationBatch> {
        // A batch never given back (its inference failed) is replaced.
        let mut batch = self.batch.take().unwrap_or_else(|| ObservationBatch::new(self.spec));
        batch.clear(self.spec);
        self.rows = episode.observe(&mut batch);
        if self.rows == 0 {
            self.batch = Some(batch);
            return None;
        }
        Some(batch)
    }

    /// Takes the lent batch back for the next step.
    pub fn give_back(&mut self, batch: ObservationBatch) {
        self.batch = Some(batch);
    }

    /// The policy rows of the last step observed.
    pub fn rows(&self) -> usize {
        self.rows
    }
}

/// The observation buffer and logits a synchronous driver reuses from step
/// to step.
pub struct StepBuffers {
    buffer: StepBuffer,
    logits: Vec<f32>,
}

impl StepBuffers {
    pub fn new(spec: ObservationSpec) -> StepBuffers {
        StepBuffers { buffer: StepBuffer::new(spec), logits: Vec::new() }
    }

    /// The policy rows of the last step.
    pub fn rows(&self) -> usize {
        self.buffer.rows()
    }
}

impl<A: Aim> Episode<A> {
    /// One step with a policy in this thread: observe, infer (only when the
    /// step has rows) and apply. The synchronous drivers' step.
    pub fn step_with(
        &mut self,
        policy: Option<&mut (dyn BatchPolicy + '_)>,
        buffers: &mut StepBuffers,
    ) -> Result<StepOutcome, RunError> {
        buffers.logits.clear();
        if let Some(batch) = buffers.buffer.observe(self) {
            let inferred = policy.ok_or(RunError::NoPolicy).and_then(|p| Ok(p.logits(&batch, &mut buffers.logits)?));
            buffers.buffer.give_back(batch);
            inferred?;
        }
        Ok(self.apply(&buffers.logits)?)
    }
}

impl Episode<Fixed> {
    /// Drives the episode to the end with a policy in this thread (tests, or a
    /// single plan without an engine).
    pub fn run_with(&mut self, policy: &mut dyn BatchPolicy) -> Result<(), RunError> {
        self.run_to_end(Some(policy))
    }

    /// Drives the episode to the end; a step with no acting rows (PIBT alone,
    /// a fallback plan) needs no policy, any other step fails without one.
    pub fn run_to_end(&mut self, mut policy: Option<&mut dyn BatchPolicy>) -> Result<(), RunError> {
        let mut buffers = StepBuffers::new(self.spec());
        while !self.is_done() {
            self.step_with(policy.as_deref_mut(), &mut buffers)?;
        }
        Ok(())
    }
}
