//! Training checkpoints: everything needed to resume after an interruption —
//! the weights, Adam's moments and step count, and the run's history — in one
//! safetensors file written atomically (a temporary file renamed over the old
//! one, so a crash mid-write leaves the previous checkpoint intact).
//!
//! Tensors: `param/<name>`, `adam_m/<name>`, `adam_v/<name>` (F32); metadata
//! key `himap-checkpoint`: the [`TrainState`] as JSON.

use crate::policy::model_file::NetConfig;
use crate::policy::train::config::TrainConfig;
use crate::policy::train::epoch_log::EpochLog;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use tch::{Device, Tensor};
use thiserror::Error;

pub const METADATA_KEY: &str = "himap-checkpoint";

#[derive(Debug, Error)]
pub enum CheckpointError {
    #[error(transparent)]
    Io(#[from] crate::core::IoError),
    #[error("{path}: not a himap checkpoint ({reason})")]
    Bad { path: PathBuf, reason: String },
    #[error("tensor data: {0}")]
    Torch(#[from] tch::TchError),
}

/// Where a run stands after its last finished epoch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    pub net: NetConfig,
    pub config: TrainConfig,
    /// Epochs finished (the next one to run, 0-based).
    pub epochs_done: usize,
    pub adam_step: u64,
    /// The best epoch so far (0-based) and its figure.
    pub best: Option<(usize, f64)>,
    pub history: Vec<EpochLog>,
    /// The dataset it trains on (its folder and sample count).
    pub dataset: PathBuf,
    pub dataset_samples: u64,
}

/// A checkpoint in memory (tensors on the CPU as f32 vectors).
pub struct Checkpoint {
    pub state: TrainState,
    /// (name, shape, values) of the parameters, then the moments by the same names.
    pub params: Vec<(String, Vec<usize>, Vec<f32>)>,
    pub adam_m: Vec<Vec<f32>>,
    pub adam_v: Vec<Vec<f32>>,
}

/// Copies a tensor's values to the CPU as f32.
pub fn values(t: &Tensor) -> Result<Vec<f32>, tch::TchError> {
    let flat = t.f_to_device(Device::Cpu)?.f_to_kind(tch::Kind::Float)?.f_flatten(0, -1)?.f_contiguous()?;
    Vec::<f32>::try_from(&flat)
}

impl Checkpoint {
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let bytes = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        let mut owned: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        for (i, (name, shape, v)) in self.params.iter().enumerate() {
            owned.push((format!("param/{name}"), shape.clone(), bytes(v)));
            owned.push((format!("adam_m/{name}"), shape.clone(), bytes(&self.adam_m[i])));
            owned.push((format!("adam_v/{name}"), shape.clone(), bytes(&self.adam_v[i])));
        }
        let bad = |reason: String| CheckpointError::Bad { path: path.to_owned(), reason };
        let views = owned
            .iter()
            .map(|(n, s, b)| TensorView::new(Dtype::F32, s.clone(), b).map(|v| (n.clone(), v)))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| bad(format!("{e:?}")))?;
        let meta = serde_json::to_string(&self.state).map_err(|e| bad(e.to_string()))?;
        let info = Some(HashMap::from([(METADATA_KEY.to_string(), meta)]));
        let data = safetensors::serialize(views, &info).map_err(|e| bad(format!("{e:?}")))?;
        write_atomically(path, &data)
    }

    pub fn load(path: &Path) -> Result<Checkpoint, CheckpointError> {
        let data = std::fs::read(path)
            .map_err(|error| CheckpointError::Io(crate::core::IoError { path: path.to_owned(), error }))?;
        let bad = |reason: String| CheckpointError::Bad { path: path.to_owned(), reason };
        let (_, header) = SafeTensors::read_metadata(&data).map_err(|e| bad(format!("{e:?}")))?;
        let st = SafeTensors::deserialize(&data).map_err(|e| bad(format!("{e:?}")))?;
        let json =
            header.metadata().as_ref().and_then(|m| m.get(METADATA_KEY)).ok_or_else(|| bad("no metadata".into()))?;
        let state: TrainState = serde_json::from_str(json).map_err(|e| bad(e.to_string()))?;
        let read = |name: &str, shape: &[usize]| -> Result<Vec<f32>, CheckpointError> {
            let t = st.tensor(name).map_err(|_| bad(format!("missing tensor `{name}`")))?;
            if t.dtype() != Dtype::F32 || t.shape() != shape {
                return Err(bad(format!("tensor `{name}` is {:?} {:?}, expected F32 {shape:?}", t.dtype(), t.shape())));
            }
            Ok(t.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
        };
        let (mut params, mut adam_m, mut adam_v) = (Vec::new(), Vec::new(), Vec::new());
        for (name, shape) in state.net.parameters() {
            params.push((name.clone(), shape.clone(), read(&format!("param/{name}"), &shape)?));
            adam_m.push(read(&format!("adam_m/{name}"), &shape)?);
            adam_v.push(read(&format!("adam_v/{name}"), &shape)?);
        }
        Ok(Checkpoint { state, params, adam_m, adam_v })
    }
}

/// Writes `path` through a temporary file in the same folder and a rename.
pub fn write_atomically(path: &Path, data: &[u8]) -> Result<(), CheckpointError> {
    let tmp = path.with_extension("tmp");
    let io = |error| CheckpointError::Io(crate::core::IoError { path: path.to_owned(), error });
    std::fs::write(&tmp, data).map_err(io)?;
    std::fs::rename(&tmp, path)
        .map_err(|error| CheckpointError::Io(crate::core::IoError { path: path.to_owned(), error }))
}
