//! The one way a driver takes an episode's step, whatever runs its policy:
//! observe into the step's observation buffer; when the step has policy
//! rows, lend the buffer to the inference and get it back with the logits;
//! apply. The synchronous drivers ([`crate::planner::Episode::step_with`]:
//! `himap plan`, the rollouts, lifelong sessions), eval's batched driver and
//! the service's plans on the engine all step through [`StepBuffer`], so the
//! "no rows: no inference, apply at once" rule and the buffer's reuse live
//! here once.

use crate::planner::step::aim::Aim;
use crate::planner::step::episode::Episode;
use crate::policy::observation::{ObservationBatch, ObservationSpec};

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
