//! The policy layer: observations, the network and model files, batch
//! inference. The only part of the crate that touches tch / libtorch
//! (`network`, `inference`, `torch`); `observation` and `model_file` are pure
//! Rust so training and tests can use them without libtorch state. `train`
//! turns expert solutions into datasets and trains the network (its dataset
//! builder is pure Rust too).
pub mod inference;
pub mod model_file;
pub mod network;
pub mod observation;
pub mod precision;
pub mod precision_choice;
pub mod torch;
pub mod train;

pub use inference::{BatchPolicy, PolicyError, PolicyFactory, TorchPolicy};
pub use model_file::{MapBinding, ModelFile, ModelFileError, ModelMeta, NetConfig};
pub use network::Network;
pub use observation::{Encoder, ObservationBatch, World};
pub use precision::{Precision, PrecisionChoice};

/// The shipped model (issue 6), relative to the repository root: the default
/// of `himap plan`, `himap eval` and the service.
pub const DEFAULT_MODEL: &str = "models/himap-default.safetensors";
