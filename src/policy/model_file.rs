//! Model files: safetensors weights (f32) plus JSON metadata under the header's
//! `himap` key: format, architecture, view side, hidden size, a model id and free
//! training provenance. Pure Rust (no tch): the network builds its tensors from
//! a [`ModelFile`], and random initialisation needs no libtorch.
//!
//! Loading checks the file end to end (header, metadata, every tensor's name,
//! dtype and shape against the architecture), so a wrong, truncated or foreign
//! file is a clear [`ModelFileError`], never a panic at the first forward pass.

use crate::core::Action;
use crate::policy::observation::{ObservationKind, ObservationSpec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The `format` value every himap model file carries.
pub const FORMAT: &str = "himap-policy";
pub const FORMAT_VERSION: u32 = 1;
/// PRIMAL's VGG + single-step LSTM policy without value and blocking heads.
pub const ARCHITECTURE: &str = "primal-vgg-lstm";
/// Key of the metadata JSON inside the safetensors header.
pub const METADATA_KEY: &str = "himap";
/// Width of the goal vector's embedding, concatenated to the conv features.
pub const GOAL_EMBEDDING: usize = 12;

#[derive(Debug, Error)]
pub enum ModelFileError {
    #[error(transparent)]
    Io(#[from] crate::core::IoError),
    #[error("{path}: not a safetensors file ({reason})")]
    NotSafetensors { path: PathBuf, reason: String },
    #[error("{path}: a safetensors file but not a himap model (no `{METADATA_KEY}` metadata)")]
    NotAModel { path: PathBuf },
    #[error("{path}: bad model metadata: {reason}")]
    BadMetadata { path: PathBuf, reason: String },
    #[error("{path}: tensors do not match the {architecture} architecture: {reason}")]
    Mismatch { path: PathBuf, architecture: String, reason: String },
    #[error("invalid architecture: {0}")]
    Config(String),
}

/// The architecture's shape parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetConfig {
    /// Hidden size R (conv widths R/4 and R/2, LSTM width R).
    pub hidden: usize,
    /// Observation side the model takes.
    pub view: usize,
    /// The observation's channels (the first convolution's input); files and
    /// checkpoints from before it was recorded are the paper's.
    #[serde(default)]
    pub observation: ObservationKind,
}

impl NetConfig {
    /// The paper's observation at `view`.
    pub fn paper(hidden: usize, view: usize) -> NetConfig {
        NetConfig { hidden, view, observation: ObservationKind::Paper }
    }

    /// The shape of the observation the network takes.
    pub fn observation_spec(self) -> ObservationSpec {
        ObservationSpec { kind: self.observation, view: self.view }
    }

    /// R must split into quarters and leave room for the goal embedding; the view
    /// must pool twice down to the 2×2 that the last conv reduces to 1×1.
    pub fn check(self) -> Result<NetConfig, ModelFileError> {
        if !self.hidden.is_multiple_of(4) || self.hidden <= GOAL_EMBEDDING {
            return Err(ModelFileError::Config(format!(
                "hidden size {} must be a multiple of 4 above {GOAL_EMBEDDING}",
                self.hidden
            )));
        }
        if self.view.is_multiple_of(2) || self.view / 2 / 2 != 2 {
            return Err(ModelFileError::Config(format!("view side {} is not 9 or 11", self.view)));
        }
        Ok(self)
    }

    /// Every parameter's name and shape, in the order PyTorch's definition
    /// (`scripts/himap_net.py`) registers them: the first convolution takes
    /// the observation's channels, the goal embedding its goal vector, the
    /// policy head one logit per [`Action`].
    pub fn parameters(self) -> Vec<(String, Vec<usize>)> {
        let observation = self.observation;
        let r = self.hidden;
        let (q, h) = (r / 4, r / 2);
        let mut out = Vec::new();
        let mut conv = |name: &str, o: usize, i: usize, k: usize| {
            out.push((format!("{name}.weight"), vec![o, i, k, k]));
            out.push((format!("{name}.bias"), vec![o]));
        };
        conv("conv1a", q, observation.channels(), 3);
        conv("conv1b", q, q, 3);
        conv("conv1c", q, q, 3);
        conv("conv2a", h, q, 3);
        conv("conv2b", h, h, 3);
        conv("conv2c", h, h, 3);
        conv("conv3", r - GOAL_EMBEDDING, h, 2);
        let mut linear = |name: &str, o: usize, i: usize| {
            out.push((format!("{name}.weight"), vec![o, i]));
            out.push((format!("{name}.bias"), vec![o]));
        };
        linear("goal", GOAL_EMBEDDING, observation.goal_vector());
        linear("fc1", r, r);
        linear("fc2", r, r);
        out.push(("lstm.weight_ih_l0".into(), vec![4 * r, r]));
        out.push(("lstm.weight_hh_l0".into(), vec![4 * r, r]));
        out.push(("lstm.bias_ih_l0".into(), vec![4 * r]));
        out.push(("lstm.bias_hh_l0".into(), vec![4 * r]));
        let mut linear = |name: &str, o: usize, i: usize| {
            out.push((format!("{name}.weight"), vec![o, i]));
            out.push((format!("{name}.bias"), vec![o]));
        };
        linear("policy", Action::COUNT, r);
        out
    }

    pub fn parameter_count(self) -> usize {
        self.parameters().iter().map(|(_, s)| s.iter().product::<usize>()).sum()
    }
}

/// The JSON stored under the `himap` metadata key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelMeta {
    pub format: String,
    pub format_version: u32,
    pub architecture: String,
    pub hidden: usize,
    pub view: usize,
    /// The observation the model takes; files from before it was recorded
    /// are the paper's.
    #[serde(default)]
    pub observation: ObservationKind,
    /// Identifies the weights (the service reports it with every plan).
    pub model_id: String,
    /// How the weights came to be: free JSON (`{"kind":"random-init","seed":0}`
    /// here; the trainer records its data and epochs).
    pub provenance: serde_json::Value,
    /// The one map the weights were fine-tuned for (`himap finetune`); none
    /// for a general model. The service prefers such a model for requests on
    /// that map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub map: Option<MapBinding>,
}

/// The map a fine-tuned model is for, named by its cells
/// ([`crate::core::fingerprint::map_fingerprint`]), not by its file.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct MapBinding {
    pub fingerprint: String,
    /// The map file it was fine-tuned on, as given (for people; matching uses
    /// the fingerprint).
    pub name: String,
    pub width: u32,
    pub height: u32,
}

impl ModelMeta {
    pub fn config(&self) -> NetConfig {
        NetConfig { hidden: self.hidden, view: self.view, observation: self.observation }
    }
}

/// A model in memory: metadata and f32 weights in [`NetConfig::parameters`] order.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelFile {
    pub meta: ModelMeta,
    /// (name, shape, values), in parameter order.
    pub tensors: Vec<(String, Vec<usize>, Vec<f32>)>,
}

impl ModelFile {
    /// Random weights, reproducible from `seed`: PyTorch's default ranges
    /// (uniform ±1/√fan_in for convs and linears, ±1/√R for the LSTM), drawn from
    /// ChaCha8 so the weights do not depend on libtorch's RNG.
    pub fn random(config: NetConfig, seed: u64, model_id: Option<String>) -> Result<ModelFile, ModelFileError> {
        let config = config.check()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Parameters come as (weight, bias) pairs, so a bias takes its layer's
        // fan-in from the weight just before it.
        let mut fan_in = 1usize;
        let mut tensors = Vec::new();
        for (name, shape) in config.parameters() {
            if name.ends_with("weight") || name.contains("weight_") {
                fan_in = shape[1..].iter().product();
            }
            let bound = if name.starts_with("lstm.") {
                1.0 / (config.hidden as f32).sqrt()
            } else {
                1.0 / (fan_in as f32).sqrt()
            };
            let n: usize = shape.iter().product();
            let values: Vec<f32> = (0..n).map(|_| rng.random_range(-bound..bound)).collect();
            tensors.push((name, shape, values));
        }
        let model_id = model_id.unwrap_or_else(|| {
            format!("random-h{}-v{}-s{}-{:08x}", config.hidden, config.view, seed, weights_hash(&tensors) as u32)
        });
        let meta = ModelMeta {
            format: FORMAT.into(),
            format_version: FORMAT_VERSION,
            architecture: ARCHITECTURE.into(),
            hidden: config.hidden,
            view: config.view,
            observation: config.observation,
            model_id,
            provenance: serde_json::json!({ "kind": "random-init", "seed": seed }),
            map: None,
        };
        Ok(ModelFile { meta, tensors })
    }

    pub fn config(&self) -> NetConfig {
        self.meta.config()
    }

    /// This network for an observation that extends its own
    /// ([`ObservationKind::extends`]): the first convolution takes the added
    /// channels with zero weights, so the widened model computes what this
    /// one did on every observation until training gives them weight.
    pub fn widened(&self, observation: ObservationKind) -> Result<ModelFile, ModelFileError> {
        let from = self.config().observation;
        if !observation.extends(from) {
            return Err(ModelFileError::Config(format!("the {observation} observation does not extend the {from}")));
        }
        let (old, new) = (from.channels(), observation.channels());
        let mut widened = self.clone();
        widened.meta.observation = observation;
        for (name, shape, values) in &mut widened.tensors {
            if name != "conv1a.weight" {
                continue;
            }
            let kernel: usize = shape[2..].iter().product();
            let mut out = Vec::with_capacity(shape[0] * new * kernel);
            for filter in values.chunks(old * kernel) {
                out.extend_from_slice(filter);
                out.resize(out.len() + (new - old) * kernel, 0.0);
            }
            shape[1] = new;
            *values = out;
        }
        Ok(widened)
    }

    pub fn parameter_count(&self) -> usize {
        self.tensors.iter().map(|(_, _, v)| v.len()).sum()
    }

    pub fn tensor(&self, name: &str) -> Option<(&[usize], &[f32])> {
        self.tensors.iter().find(|(n, _, _)| n == name).map(|(_, s, v)| (s.as_slice(), v.as_slice()))
    }

    pub fn to_bytes(&self) -> Result<Vec<u8>, ModelFileError> {
        let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = self
            .tensors
            .iter()
            .map(|(n, s, v)| (n.clone(), s.clone(), v.iter().flat_map(|x| x.to_le_bytes()).collect()))
            .collect();
        let views = bytes
            .iter()
            .map(|(n, s, b)| {
                TensorView::new(Dtype::F32, s.clone(), b)
                    .map(|v| (n.clone(), v))
                    .map_err(|e| ModelFileError::Config(format!("tensor {n}: {e:?}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let meta = serde_json::to_string(&self.meta).map_err(|e| ModelFileError::Config(e.to_string()))?;
        let info = Some(HashMap::from([(METADATA_KEY.to_string(), meta)]));
        safetensors::serialize(views, &info).map_err(|e| ModelFileError::Config(format!("{e:?}")))
    }

    pub fn save(&self, path: &Path) -> Result<(), ModelFileError> {
        let bytes = self.to_bytes()?;
        std::fs::write(path, bytes)
            .map_err(|error| ModelFileError::Io(crate::core::IoError { path: path.to_owned(), error }))
    }

    pub fn load(path: &Path) -> Result<ModelFile, ModelFileError> {
        let bytes = std::fs::read(path)
            .map_err(|error| ModelFileError::Io(crate::core::IoError { path: path.to_owned(), error }))?;
        ModelFile::from_bytes(&bytes, path)
    }

    /// Parses and checks a model; `path` only names it in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<ModelFile, ModelFileError> {
        let p = || path.to_owned();
        let not_st =
            |e: safetensors::SafeTensorError| ModelFileError::NotSafetensors { path: p(), reason: format!("{e:?}") };
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(not_st)?;
        let st = SafeTensors::deserialize(bytes).map_err(not_st)?;
        let json = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get(METADATA_KEY))
            .ok_or_else(|| ModelFileError::NotAModel { path: p() })?;
        let bad = |reason: String| ModelFileError::BadMetadata { path: p(), reason };
        let meta: ModelMeta = serde_json::from_str(json).map_err(|e| bad(e.to_string()))?;
        if meta.format != FORMAT {
            return Err(bad(format!("format `{}`, expected `{FORMAT}`", meta.format)));
        }
        if meta.format_version != FORMAT_VERSION {
            return Err(bad(format!("format version {} (this build reads {FORMAT_VERSION})", meta.format_version)));
        }
        if meta.architecture != ARCHITECTURE {
            return Err(bad(format!("architecture `{}` (this build knows `{ARCHITECTURE}`)", meta.architecture)));
        }
        let config = meta.config().check().map_err(|e| bad(e.to_string()))?;
        let mismatch =
            |reason: String| ModelFileError::Mismatch { path: p(), architecture: ARCHITECTURE.into(), reason };
        // An unknown observation is refused by serde above, as bad metadata.
        let expected = config.parameters();
        let mut names: Vec<&String> = st.names();
        names.sort();
        if let Some(extra) = names.iter().find(|n| !expected.iter().any(|(e, _)| e == **n)) {
            return Err(mismatch(format!("unexpected tensor `{extra}`")));
        }
        let mut tensors = Vec::with_capacity(expected.len());
        for (name, shape) in expected {
            let view = st.tensor(&name).map_err(|_| mismatch(format!("missing tensor `{name}`")))?;
            if view.dtype() != Dtype::F32 {
                return Err(mismatch(format!("tensor `{name}` is {:?}, expected F32", view.dtype())));
            }
            if view.shape() != shape.as_slice() {
                return Err(mismatch(format!(
                    "tensor `{name}` has shape {:?}, expected {shape:?} for hidden {} view {}",
                    view.shape(),
                    config.hidden,
                    config.view
                )));
            }
            let values = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            tensors.push((name, shape, values));
        }
        Ok(ModelFile { meta, tensors })
    }
}

/// FNV-1a over the weights' bits: a stable short fingerprint for default ids.
fn weights_hash(tensors: &[(String, Vec<usize>, Vec<f32>)]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for (_, _, values) in tensors {
        for x in values {
            for b in x.to_le_bytes() {
                h ^= b as u64;
                h = h.wrapping_mul(0x0100_0000_01b3);
            }
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hidden_512_has_the_paper_parameter_count() {
        let c = NetConfig::paper(512, 11);
        assert_eq!(c.parameter_count(), 4_916_905);
        assert_eq!(NetConfig::paper(512, 9).parameter_count(), 4_916_905);
        let file = ModelFile::random(c, 0, None).unwrap();
        assert_eq!(file.parameter_count(), 4_916_905);
    }

    #[test]
    fn rejects_bad_configs() {
        assert!(NetConfig::paper(30, 11).check().is_err());
        assert!(NetConfig::paper(8, 11).check().is_err());
        assert!(NetConfig::paper(32, 7).check().is_err());
        assert!(NetConfig::paper(32, 13).check().is_err());
        assert!(NetConfig::paper(32, 10).check().is_err());
    }

    #[test]
    fn round_trips_and_is_reproducible() {
        let c = NetConfig::paper(32, 9);
        let a = ModelFile::random(c, 3, None).unwrap();
        let b = ModelFile::random(c, 3, None).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.tensors, ModelFile::random(c, 4, None).unwrap().tensors);
        let bytes = a.to_bytes().unwrap();
        let back = ModelFile::from_bytes(&bytes, Path::new("m")).unwrap();
        assert_eq!(back, a);
        assert!(a.meta.model_id.starts_with("random-h32-v9-s3-"));
        assert_eq!(back.meta.observation, ObservationKind::Paper);
    }

    #[test]
    fn bad_files_fail_with_clear_errors() {
        let a = ModelFile::random(NetConfig::paper(32, 11), 0, None).unwrap();
        let bytes = a.to_bytes().unwrap();
        let p = Path::new("m.safetensors");
        let truncated = ModelFile::from_bytes(&bytes[..bytes.len() - 100], p).unwrap_err();
        assert!(matches!(truncated, ModelFileError::NotSafetensors { .. }), "{truncated}");
        let garbage = ModelFile::from_bytes(b"hello, this is not a model at all", p).unwrap_err();
        assert!(matches!(garbage, ModelFileError::NotSafetensors { .. }), "{garbage}");
        assert!(matches!(ModelFile::from_bytes(&[], p), Err(ModelFileError::NotSafetensors { .. })));
        // A valid safetensors file without our metadata.
        let data = vec![0u8; 8];
        let plain =
            safetensors::serialize([("x", TensorView::new(Dtype::F32, vec![2], &data).unwrap())], &None).unwrap();
        assert!(matches!(ModelFile::from_bytes(&plain, p), Err(ModelFileError::NotAModel { .. })));
        // Metadata claiming another hidden size than the tensors have.
        let mut wrong = a.clone();
        wrong.meta.hidden = 64;
        let err = ModelFile::from_bytes(&wrong.to_bytes().unwrap(), p).unwrap_err();
        assert!(matches!(err, ModelFileError::Mismatch { .. }), "{err}");
        assert!(err.to_string().contains("shape"), "{err}");
        // A missing tensor.
        let mut short = a.clone();
        short.tensors.pop();
        assert!(matches!(ModelFile::from_bytes(&short.to_bytes().unwrap(), p), Err(ModelFileError::Mismatch { .. })));
        // An observation this build has no encoder for.
        let json =
            serde_json::to_string(&a.meta).unwrap().replace(r#""observation":"paper""#, r#""observation":"radar""#);
        assert!(json.contains("radar"));
        let info = Some(HashMap::from([(METADATA_KEY.to_string(), json)]));
        let views: Vec<(String, Vec<u8>, Vec<usize>)> = a
            .tensors
            .iter()
            .map(|(n, s, v)| (n.clone(), v.iter().flat_map(|x| x.to_le_bytes()).collect(), s.clone()))
            .collect();
        let tv = views.iter().map(|(n, b, s)| (n.clone(), TensorView::new(Dtype::F32, s.clone(), b).unwrap()));
        let radar = safetensors::serialize(tv, &info).unwrap();
        let err = ModelFile::from_bytes(&radar, p).unwrap_err();
        assert!(matches!(err, ModelFileError::BadMetadata { .. }), "{err}");
        let mut arch = a;
        arch.meta.architecture = "transformer".into();
        assert!(matches!(ModelFile::from_bytes(&arch.to_bytes().unwrap(), p), Err(ModelFileError::BadMetadata { .. })));
    }
}
