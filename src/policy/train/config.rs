//! The training recipe, read from TOML (`config/train-paper.toml` is the
//! paper's). Every key has a default, so a file names only what it changes;
//! unknown keys are an error, so a typo cannot silently fall back to a default.

use crate::policy::precision::Precision;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ConfigError {
    #[error(transparent)]
    Io(#[from] crate::core::IoError),
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("bad training config: {0}")]
    Invalid(String),
}

/// The training loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LossKind {
    /// The paper's: mean squared error between softmax(logits) and the one-hot
    /// expert action, averaged over the batch and the five actions (PyTorch's
    /// `MSELoss()` default).
    Mse,
    /// Cross-entropy of the logits against the expert action, batch mean.
    CrossEntropy,
}

/// Which validation figure picks the best checkpoint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BestBy {
    ValAccuracy,
    ValLoss,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Hidden size R (the view comes from the dataset).
    pub hidden: usize,
    pub loss: LossKind,
    /// Adam's initial learning rate.
    pub learning_rate: f64,
    /// The learning rate is multiplied by `lr_decay` every `lr_decay_every` epochs.
    pub lr_decay: f64,
    pub lr_decay_every: usize,
    pub epochs: usize,
    pub batch_size: usize,
    /// Seeds the initial weights, the map split and every epoch's shuffle.
    pub seed: u64,
    /// Share of the maps (not samples) held out for validation.
    pub validation_fraction: f64,
    /// `f32`, or `bf16`: mixed precision (f32 weights and optimiser state,
    /// forward and backward in bfloat16), like PyTorch's bf16 autocast.
    pub precision: Precision,
    /// libtorch intra-op threads; 0 leaves libtorch's default (all cores).
    pub threads: usize,
    pub best_by: BestBy,
    /// Also write each epoch's weights as a model file `epoch-NNN.safetensors`.
    pub keep_epoch_models: bool,
    /// Stop each epoch after this many batches (smoke runs); none by default.
    pub max_batches_per_epoch: Option<usize>,
    /// Start from these weights instead of a random initialisation.
    pub init_model: Option<PathBuf>,
    /// Wall-clock budget of the whole run (resumed parts included): an epoch is
    /// not started when the time spent so far plus the mean epoch so far would
    /// exceed it, and an epoch under way stops between batches when the budget
    /// ends (it still checkpoints, validating on the first 4 096 held-out rows
    /// only once the budget is over). None: always run all `epochs`.
    pub time_budget_minutes: Option<f64>,
    /// Stop when this many epochs in a row bring no better validation figure
    /// (`best_by`); None: never (the paper's recipe runs every epoch).
    pub patience: Option<usize>,
    /// The first part of the model ids it writes (`PREFIX-h128-v9-…`): a
    /// recipe whose models sit beside the shipped ones names them apart, as
    /// a service refuses two models with one id.
    pub id_prefix: String,
}

impl Default for TrainConfig {
    /// The paper's recipe (REFERENCE.md "Training").
    fn default() -> Self {
        TrainConfig {
            hidden: 512,
            loss: LossKind::Mse,
            learning_rate: 5e-5,
            lr_decay: 0.2,
            lr_decay_every: 8,
            epochs: 35,
            batch_size: 256,
            seed: 0,
            validation_fraction: 0.1,
            precision: Precision::F32,
            threads: 0,
            best_by: BestBy::ValAccuracy,
            keep_epoch_models: true,
            max_batches_per_epoch: None,
            init_model: None,
            time_budget_minutes: None,
            patience: None,
            id_prefix: "himap".into(),
        }
    }
}

impl TrainConfig {
    pub fn from_toml(text: &str, path: &Path) -> Result<TrainConfig, ConfigError> {
        let config: TrainConfig =
            toml::from_str(text).map_err(|e| ConfigError::Parse { path: path.to_owned(), message: e.to_string() })?;
        config.check()
    }

    pub fn load(path: &Path) -> Result<TrainConfig, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|error| ConfigError::Io(crate::core::IoError { path: path.to_owned(), error }))?;
        TrainConfig::from_toml(&text, path)
    }

    pub fn check(self) -> Result<TrainConfig, ConfigError> {
        let bad = |m: String| Err(ConfigError::Invalid(m));
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad(format!("learning_rate must be positive, got {}", self.learning_rate));
        }
        if !(self.lr_decay > 0.0 && self.lr_decay <= 1.0) {
            return bad(format!("lr_decay must be in (0, 1], got {}", self.lr_decay));
        }
        if self.lr_decay_every == 0 || self.batch_size == 0 || self.epochs == 0 {
            return bad("lr_decay_every, batch_size and epochs must be positive".into());
        }
        if self.id_prefix.is_empty() || !self.id_prefix.chars().all(|c| c.is_ascii_alphanumeric() || c == '-') {
            return bad(format!("id_prefix must be letters, digits and dashes, got `{}`", self.id_prefix));
        }
        if self.time_budget_minutes.is_some_and(|m| !(m > 0.0 && m.is_finite())) {
            return bad(format!("time_budget_minutes must be positive, got {:?}", self.time_budget_minutes));
        }
        if !(0.0..1.0).contains(&self.validation_fraction) {
            return bad(format!("validation_fraction must be in [0, 1), got {}", self.validation_fraction));
        }
        Ok(self)
    }

    /// The learning rate of (0-based) `epoch`: PyTorch's StepLR.
    pub fn learning_rate_at(&self, epoch: usize) -> f64 {
        self.learning_rate * self.lr_decay.powi((epoch / self.lr_decay_every) as i32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_paper_and_typos_are_errors() {
        let c = TrainConfig::from_toml("", Path::new("x")).unwrap();
        assert_eq!(c, TrainConfig::default());
        assert!((c.learning_rate_at(7) - 5e-5).abs() < 1e-12);
        assert!((c.learning_rate_at(8) - 1e-5).abs() < 1e-12);
        assert!((c.learning_rate_at(34) - 5e-5 * 0.2f64.powi(4)).abs() < 1e-15);
        let c = TrainConfig::from_toml("loss = \"cross-entropy\"\nprecision = \"bf16\"\n", Path::new("x")).unwrap();
        assert_eq!((c.loss, c.precision), (LossKind::CrossEntropy, Precision::Bf16));
        assert!(TrainConfig::from_toml("learnig_rate = 1.0", Path::new("x")).is_err());
        assert!(TrainConfig::from_toml("epochs = 0", Path::new("x")).is_err());
        assert_eq!(c.id_prefix, "himap");
        let c = TrainConfig::from_toml("id_prefix = \"himap-traffic\"", Path::new("x")).unwrap();
        assert_eq!(c.id_prefix, "himap-traffic");
        assert!(TrainConfig::from_toml("id_prefix = \"a b\"", Path::new("x")).is_err());
        assert!(TrainConfig::from_toml("id_prefix = \"\"", Path::new("x")).is_err());
    }
}
