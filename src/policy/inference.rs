//! Batch inference: the one interface through which the planner sees a policy.
//!
//! [`BatchPolicy`] maps a batch of observations to logits. [`TorchPolicy`] is the
//! network behind it. A policy is not `Send` (tch tensors are not `Sync` and
//! libtorch state is per thread), so an inference thread builds its own from a
//! [`PolicyFactory`] and keeps it for its lifetime.

use crate::core::Action;
use crate::policy::model_file::{ModelFile, ModelFileError};
use crate::policy::network::Network;
use crate::policy::observation::{ObservationBatch, ObservationSpec, GOAL_VECTOR};
use crate::policy::precision::Precision;
use std::path::Path;
use std::sync::Arc;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum PolicyError {
    #[error(transparent)]
    ModelFile(#[from] ModelFileError),
    #[error("the batch holds the {batch} but the model takes the {model}")]
    ObservationMismatch { batch: ObservationSpec, model: ObservationSpec },
    #[error("inference failed: {0}")]
    Torch(String),
}

/// Observations in, logits (`rows × 5`, action order of `core::Action`) out.
pub trait BatchPolicy {
    /// The observation the policy takes.
    fn spec(&self) -> ObservationSpec;
    /// Overwrites `out` with `batch.rows() * 5` logits.
    fn logits(&mut self, batch: &ObservationBatch, out: &mut Vec<f32>) -> Result<(), PolicyError>;
}

/// Builds one policy per inference thread, on that thread.
pub type PolicyFactory = Arc<dyn Fn() -> Result<Box<dyn BatchPolicy>, PolicyError> + Send + Sync>;

/// The network on the CPU (or the first GPU when present).
pub struct TorchPolicy {
    network: Network,
    spec: ObservationSpec,
    /// Rows padded to a bucketed batch size (see [`padded_rows`]).
    maps: Vec<f32>,
    vectors: Vec<f32>,
}

/// The batch size a forward pass runs at: powers of two up to 16, then
/// multiples of 16. oneDNN builds (and caches) kernels per input shape, and
/// building one costs far more than a forward pass: with the planner's
/// ever-changing agent counts (finished agents leave the batch), unpadded
/// batches made bf16 inference several times slower. Padding keeps the set of
/// shapes small (≤ 36 up to 512 rows) at a waste of under 16 rows.
pub fn padded_rows(rows: usize) -> usize {
    if rows <= 16 {
        rows.next_power_of_two()
    } else {
        rows.div_ceil(16) * 16
    }
}

impl TorchPolicy {
    pub fn new(file: &ModelFile, precision: Precision) -> TorchPolicy {
        let network = Network::new(file, precision, crate::policy::torch::best_device());
        TorchPolicy { network, spec: file.config().observation_spec(), maps: Vec::new(), vectors: Vec::new() }
    }

    pub fn load(path: &Path, precision: Precision) -> Result<TorchPolicy, PolicyError> {
        Ok(TorchPolicy::new(&ModelFile::load(path)?, precision))
    }

    /// A factory that loads the model once and gives each thread its own network.
    pub fn factory(file: ModelFile, precision: Precision) -> PolicyFactory {
        let file = Arc::new(file);
        Arc::new(move || Ok(Box::new(TorchPolicy::new(&file, precision)) as Box<dyn BatchPolicy>))
    }

    pub fn network(&self) -> &Network {
        &self.network
    }
}

/// The most rows one forward pass takes; a larger batch runs in passes of
/// this many. Every full pass then has one shape (oneDNN builds a kernel per
/// shape, far dearer than a pass: a lifelong session's thousands of rows a
/// step, in steps of 16, would each meet a new one), and the activations
/// held at once stay those of one pass. 512 is `EngineConfig`'s default
/// merged batch; the service's `workers.max_batch` (1024 by default) now
/// runs as two passes, a change not measured against one pass of 1024.
pub const MAX_FORWARD_ROWS: usize = 512;

impl TorchPolicy {
    /// One forward pass over `rows` of `batch`, its logits into `out`.
    fn forward(
        &mut self,
        batch: &ObservationBatch,
        rows: std::ops::Range<usize>,
        out: &mut [f32],
    ) -> Result<(), PolicyError> {
        let (v, channels) = (self.spec.view as i64, self.spec.channels() as i64);
        let (map_len, count) = (batch.map_len(), rows.len());
        let padded = padded_rows(count);
        self.maps.clear();
        self.maps.extend_from_slice(&batch.maps()[rows.start * map_len..rows.end * map_len]);
        self.maps.resize(padded * map_len, 0.0);
        self.vectors.clear();
        self.vectors.extend_from_slice(&batch.vectors()[rows.start * GOAL_VECTOR..rows.end * GOAL_VECTOR]);
        self.vectors.resize(padded * GOAL_VECTOR, 0.0);
        let (maps, vectors) = (&self.maps, &self.vectors);
        let network = &self.network;
        let logits = tch::no_grad(|| -> Result<tch::Tensor, tch::TchError> {
            let maps = tch::Tensor::f_from_slice(maps)?.f_reshape([padded as i64, channels, v, v])?;
            let vectors = tch::Tensor::f_from_slice(vectors)?.f_reshape([padded as i64, GOAL_VECTOR as i64])?;
            Ok(network.forward(&maps, &vectors).narrow(0, 0, count as i64).contiguous())
        })
        .map_err(|e| PolicyError::Torch(e.to_string()))?;
        logits.f_copy_data(out, count * Action::COUNT).map_err(|e| PolicyError::Torch(e.to_string()))
    }
}

impl BatchPolicy for TorchPolicy {
    fn spec(&self) -> ObservationSpec {
        self.spec
    }

    fn logits(&mut self, batch: &ObservationBatch, out: &mut Vec<f32>) -> Result<(), PolicyError> {
        if batch.spec() != self.spec {
            return Err(PolicyError::ObservationMismatch { batch: batch.spec(), model: self.spec });
        }
        out.clear();
        let rows = batch.rows();
        if rows == 0 {
            return Ok(());
        }
        out.resize(rows * Action::COUNT, 0.0);
        for first in (0..rows).step_by(MAX_FORWARD_ROWS) {
            let chunk = first..rows.min(first + MAX_FORWARD_ROWS);
            self.forward(batch, chunk.clone(), &mut out[chunk.start * Action::COUNT..chunk.end * Action::COUNT])?;
        }
        Ok(())
    }
}
