//! The training loop: imitation of the expert's actions with the planner's own
//! network ([`Network::from_parameters`], the same forward pass as inference),
//! Adam with a step learning-rate schedule, validation on held-out maps after
//! every epoch, a checkpoint every epoch, the best model kept, one JSON line
//! per epoch. Runs on the first GPU when libtorch sees one, else on the CPU:
//! the same code either way (tensors are created on the CPU and moved).

use crate::core::Action;
use crate::core::IoError;
use crate::policy::model_file::{ModelFile, ModelFileError, NetConfig};
use crate::policy::network::Network;
use crate::policy::observation::{ObservationKind, GOAL_VECTOR};
use crate::policy::precision::Precision;
use crate::policy::train::checkpoint::{values, write_atomically, Checkpoint, CheckpointError, TrainState};
use crate::policy::train::config::{BestBy, ConfigError, LossKind, TrainConfig};
use crate::policy::train::dataset::DatasetError;
pub use crate::policy::train::epoch_log::EpochLog;
use crate::policy::train::loader::{batches, epoch_order, Batch, Dataset};
use crate::policy::train::optimizer::Adam;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;
use tch::{Device, Kind, Reduction, Tensor};
use thiserror::Error;

pub const CHECKPOINT: &str = "checkpoint.safetensors";
pub const BEST_MODEL: &str = "best.safetensors";
pub const LOG: &str = "train-log.jsonl";

#[derive(Debug, Error)]
pub enum TrainError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Model(#[from] ModelFileError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    #[error(transparent)]
    Io(#[from] crate::core::IoError),
    #[error("{0}")]
    Resume(String),
    #[error("the training split is empty ({0} samples in the dataset)")]
    EmptyTrainingSet(usize),
}

/// The network's trainable parameters, optimiser and loss.
pub struct Trainer {
    net: NetConfig,
    loss: LossKind,
    device: Device,
    params: Vec<(String, Tensor)>,
    network: Network,
    adam: Adam,
}

/// Running sums over batches.
#[derive(Clone, Copy, Debug, Default)]
pub struct Totals {
    pub loss_sum: f64,
    pub correct: u64,
    pub samples: u64,
}

impl Totals {
    pub fn loss(&self) -> f64 {
        self.loss_sum / self.samples.max(1) as f64
    }
    pub fn accuracy(&self) -> f64 {
        self.correct as f64 / self.samples.max(1) as f64
    }
}

impl Trainer {
    /// Trainable copies of a model file's weights on `device`.
    pub fn new(init: &ModelFile, loss: LossKind, precision: Precision, device: Device) -> Trainer {
        let params: Vec<(String, Tensor)> = init
            .tensors
            .iter()
            .map(|(name, shape, values)| {
                let dims: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
                let t = Tensor::from_slice(values).reshape(dims.as_slice()).to_device(device).set_requires_grad(true);
                (name.clone(), t)
            })
            .collect();
        Trainer::with_params(init.config(), params, loss, precision, device)
    }

    fn with_params(
        net: NetConfig,
        params: Vec<(String, Tensor)>,
        loss: LossKind,
        precision: Precision,
        device: Device,
    ) -> Trainer {
        let network = Network::from_parameters(net, &params, precision, device);
        let adam = Adam::new(&params);
        Trainer { net, loss, device, params, network, adam }
    }

    /// Restores the weights and the optimiser from a checkpoint.
    pub fn from_checkpoint(ck: &Checkpoint, precision: Precision, device: Device) -> Trainer {
        let tensor = |shape: &[usize], v: &[f32]| {
            let dims: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
            Tensor::from_slice(v).reshape(dims.as_slice()).to_device(device)
        };
        let params =
            ck.params.iter().map(|(n, s, v)| (n.clone(), tensor(s, v).set_requires_grad(true))).collect::<Vec<_>>();
        let mut t = Trainer::with_params(ck.state.net, params, ck.state.config.loss, precision, device);
        t.adam.moments = ck
            .params
            .iter()
            .zip(ck.adam_m.iter().zip(&ck.adam_v))
            .map(|((_, s, _), (m, v))| (tensor(s, m), tensor(s, v)))
            .collect();
        t.adam.step = ck.state.adam_step;
        t
    }

    pub fn network(&self) -> &Network {
        &self.network
    }

    pub fn net_config(&self) -> NetConfig {
        self.net
    }

    pub fn adam_step(&self) -> u64 {
        self.adam.step
    }

    fn inputs(&self, batch: &Batch) -> Result<(Tensor, Tensor, Tensor), tch::TchError> {
        let (b, v) = (batch.rows as i64, self.net.view as i64);
        let channels = self.net.observation.channels() as i64;
        let maps = Tensor::f_from_slice(&batch.maps)?.f_reshape([b, channels, v, v])?;
        let vectors = Tensor::f_from_slice(&batch.vectors)?.f_reshape([b, GOAL_VECTOR as i64])?;
        let targets = Tensor::f_from_slice(&batch.actions)?.f_to_device(self.device)?;
        Ok((maps, vectors, targets))
    }

    /// The loss (a scalar, batch mean) and the number of correct argmax actions.
    fn loss_and_correct(&self, logits: &Tensor, targets: &Tensor) -> Result<(Tensor, Tensor), tch::TchError> {
        let loss = match self.loss {
            LossKind::Mse => {
                let onehot = targets.f_one_hot(Action::COUNT as i64)?.f_to_kind(Kind::Float)?;
                logits.f_softmax(-1, Kind::Float)?.f_mse_loss(&onehot, Reduction::Mean)?
            }
            LossKind::CrossEntropy => {
                logits.f_log_softmax(-1, Kind::Float)?.f_nll_loss(targets, None::<Tensor>, Reduction::Mean, -100)?
            }
        };
        let correct = logits.f_argmax(-1, false)?.f_eq_tensor(targets)?.f_sum(Kind::Int64)?;
        Ok((loss, correct))
    }

    /// One optimiser step on a batch; adds its figures to `totals`.
    pub fn train_batch(&mut self, batch: &Batch, lr: f64, totals: &mut Totals) -> Result<(), tch::TchError> {
        let (maps, vectors, targets) = self.inputs(batch)?;
        let logits = self.network.forward_on_device(&maps, &vectors);
        let (loss, correct) = self.loss_and_correct(&logits, &targets)?;
        Adam::zero_grad(&mut self.params);
        loss.f_backward()?;
        self.adam.step(&mut self.params, lr);
        totals.loss_sum += loss.f_double_value(&[])? * batch.rows as f64;
        totals.correct += correct.f_int64_value(&[])? as u64;
        totals.samples += batch.rows as u64;
        Ok(())
    }

    /// Figures on a batch without training.
    pub fn eval_batch(&self, batch: &Batch, totals: &mut Totals) -> Result<(), tch::TchError> {
        tch::no_grad(|| {
            let (maps, vectors, targets) = self.inputs(batch)?;
            let logits = self.network.forward_on_device(&maps, &vectors);
            let (loss, correct) = self.loss_and_correct(&logits, &targets)?;
            totals.loss_sum += loss.f_double_value(&[])? * batch.rows as f64;
            totals.correct += correct.f_int64_value(&[])? as u64;
            totals.samples += batch.rows as u64;
            Ok(())
        })
    }

    /// Logits (f32, CPU) for a batch, without gradients.
    pub fn logits(&self, batch: &Batch) -> Result<Vec<f32>, tch::TchError> {
        tch::no_grad(|| {
            let (maps, vectors, _) = self.inputs(batch)?;
            values(&self.network.forward_on_device(&maps, &vectors))
        })
    }

    /// The current weights as a model file.
    pub fn model_file(&self, model_id: String, provenance: serde_json::Value) -> Result<ModelFile, TrainError> {
        let mut file = ModelFile::random(self.net, 0, Some(model_id))?;
        for ((name, _, v), (pname, p)) in file.tensors.iter_mut().zip(&self.params) {
            debug_assert_eq!(name, pname);
            *v = values(p)?;
        }
        file.meta.provenance = provenance;
        Ok(file)
    }

    pub fn checkpoint(&self, state: TrainState) -> Result<Checkpoint, TrainError> {
        let mut params = Vec::new();
        for ((name, shape), (_, p)) in self.net.parameters().into_iter().zip(&self.params) {
            params.push((name, shape, values(p)?));
        }
        let adam_m = self.adam.moments.iter().map(|(m, _)| values(m)).collect::<Result<Vec<_>, _>>()?;
        let adam_v = self.adam.moments.iter().map(|(_, v)| values(v)).collect::<Result<Vec<_>, _>>()?;
        Ok(Checkpoint { state, params, adam_m, adam_v })
    }
}

/// Where a run reads and writes.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub dataset: PathBuf,
    /// Aggregated datasets trained on with `dataset`, their repeats of
    /// samples already loaded left out ([`Dataset::load_with`]).
    pub extra_datasets: Vec<PathBuf>,
    pub out: PathBuf,
    /// Appended to the model ids (an aggregation round's `-r2`), so that
    /// models of different rounds never share an id.
    pub model_tag: String,
    /// Continue from `OUT/checkpoint.safetensors` if there is one.
    pub resume: bool,
    /// Draw a progress bar (samples/s) on stderr.
    pub progress: bool,
}

#[derive(Clone, Debug, Serialize)]
pub struct TrainSummary {
    pub history: Vec<EpochLog>,
    /// 1-based epoch of `best.safetensors`.
    pub best_epoch: Option<usize>,
    pub best_model: PathBuf,
    pub device: String,
    pub train_samples: usize,
    pub val_samples: usize,
}

/// Is `log`'s figure better than the best so far (higher accuracy / lower loss)?
fn figure(log: &EpochLog, by: BestBy) -> f64 {
    let (acc, loss) = match (log.val_accuracy, log.val_loss) {
        (Some(a), Some(l)) => (a, l),
        _ => (log.train_accuracy, log.train_loss),
    };
    match by {
        BestBy::ValAccuracy => acc,
        BestBy::ValLoss => -loss,
    }
}

/// Would one more epoch (at the mean epoch time so far) overrun the budget?
fn out_of_budget(config: &TrainConfig, history: &[EpochLog]) -> bool {
    let (Some(minutes), false) = (config.time_budget_minutes, history.is_empty()) else {
        return false;
    };
    let spent: f64 = history.iter().map(|l| l.seconds).sum();
    spent + spent / history.len() as f64 > minutes * 60.0
}

/// Held-out rows an epoch validates on at least, even past its budget.
const MIN_VALIDATION_ROWS: u64 = 4096;

/// When the budget ends, counting the epochs already run (a resumed run's
/// earlier invocations included); None without a budget.
fn budget_deadline(config: &TrainConfig, history: &[EpochLog]) -> Option<Instant> {
    let minutes = config.time_budget_minutes?;
    let spent: f64 = history.iter().map(|l| l.seconds).sum();
    let left = (minutes * 60.0 - spent).max(0.0);
    Some(Instant::now() + std::time::Duration::from_secs_f64(left))
}

/// True when `patience` epochs have passed since the best one (0-based
/// `best`, `done` epochs finished) without a better validation figure.
fn out_of_patience(config: &TrainConfig, done: usize, best: Option<(usize, f64)>) -> bool {
    match (config.patience, best) {
        (Some(patience), Some((best, _))) => done > best + patience,
        _ => false,
    }
}

/// Trains on a dataset folder as `config` says, writing into `opts.out`:
/// `checkpoint.safetensors` (every epoch), `best.safetensors`,
/// `epoch-NNN.safetensors` (with `keep_epoch_models`) and `train-log.jsonl`.
/// `on_epoch` sees every finished epoch.
pub fn run(
    config: &TrainConfig,
    opts: &RunOptions,
    mut on_epoch: impl FnMut(&EpochLog),
) -> Result<TrainSummary, TrainError> {
    if config.threads > 0 {
        crate::policy::torch::set_threads(config.threads);
    }
    let device = crate::policy::torch::best_device();
    let (data, repeats_left_out) = Dataset::load_with(&opts.dataset, &opts.extra_datasets)?;
    let data = Arc::new(data);
    let net = NetConfig { hidden: config.hidden, view: data.spec().view, observation: data.spec().kind }.check()?;
    let (train, valid) = data.split_held_out(config.validation_fraction, config.seed);
    if train.is_empty() {
        return Err(TrainError::EmptyTrainingSet(data.len()));
    }
    std::fs::create_dir_all(&opts.out).map_err(IoError::at(&opts.out))?;
    let ck_path = opts.out.join(CHECKPOINT);
    let mut state;
    let mut trainer;
    if ck_path.exists() {
        if !opts.resume {
            return Err(TrainError::Resume(format!(
                "{} exists: pass --resume to continue that run, or choose another output folder",
                ck_path.display()
            )));
        }
        let mut ck = Checkpoint::load(&ck_path)?;
        if ck.state.net != net || ck.state.dataset_samples != data.len() as u64 {
            return Err(TrainError::Resume(format!(
                "{} was trained with hidden {} view {} ({} observation) on {} samples; now hidden {} view {} ({}) on {} samples",
                ck_path.display(),
                ck.state.net.hidden,
                ck.state.net.view,
                ck.state.net.observation,
                ck.state.dataset_samples,
                net.hidden,
                net.view,
                net.observation,
                data.len()
            )));
        }
        // The recipe of this invocation applies from here on (e.g. more epochs).
        ck.state.config = config.clone();
        trainer = Trainer::from_checkpoint(&ck, config.precision, device);
        state = ck.state;
    } else {
        let init = match &config.init_model {
            Some(p) => ModelFile::load(p)?,
            None => ModelFile::random(net, config.seed, None)?,
        };
        // A model of a narrower observation starts the run widened: its new
        // inputs weigh zero, so training begins from what it knew.
        let init = match init.config().observation {
            from if from != net.observation && net.observation.extends(from) => init.widened(net.observation)?,
            _ => init,
        };
        if init.config() != net {
            return Err(TrainError::Resume(format!("init_model has {:?}, the run needs {net:?}", init.config())));
        }
        trainer = Trainer::new(&init, config.loss, config.precision, device);
        state = TrainState {
            net,
            config: config.clone(),
            epochs_done: 0,
            adam_step: 0,
            best: None,
            history: Vec::new(),
            dataset: opts.dataset.clone(),
            dataset_samples: data.len() as u64,
        };
    }
    // The budget also holds inside an epoch: batches stop at this instant.
    let deadline = budget_deadline(config, &state.history);
    let per_epoch = match config.max_batches_per_epoch {
        Some(b) => train.len().min(b * config.batch_size),
        None => train.len(),
    };
    for epoch in state.epochs_done..config.epochs {
        let past_deadline = deadline.is_some_and(|d| Instant::now() >= d);
        if past_deadline
            || out_of_budget(config, &state.history)
            || out_of_patience(config, state.epochs_done, state.best)
        {
            break;
        }
        let started = Instant::now();
        let lr = config.learning_rate_at(epoch);
        let mut order = epoch_order(&train, config.seed, epoch);
        order.truncate(per_epoch);
        let bar = if opts.progress { ProgressBar::new(order.len() as u64) } else { ProgressBar::hidden() };
        if let Ok(style) = ProgressStyle::with_template(
            "epoch {prefix} [{bar:30}] {human_pos}/{human_len} samples, {per_sec}, {elapsed} ({eta} left) {msg}",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_prefix(format!("{}/{}", epoch + 1, config.epochs));
        let mut totals = Totals::default();
        for (k, batch) in batches(data.clone(), order, config.batch_size, 4).into_iter().enumerate() {
            if deadline.is_some_and(|d| Instant::now() >= d) {
                // A cut epoch still validates and checkpoints: its batches count.
                break;
            }
            trainer.train_batch(&batch, lr, &mut totals)?;
            bar.inc(batch.rows as u64);
            if k % 20 == 0 {
                bar.set_message(format!("loss {:.4} acc {:.3}", totals.loss(), totals.accuracy()));
            }
        }
        bar.finish_and_clear();
        let train_seconds = started.elapsed().as_secs_f64();
        let mut val = Totals::default();
        for batch in batches(data.clone(), valid.clone(), config.batch_size.max(512), 4) {
            // Past the budget, a first slice of the held-out set (always the
            // same rows) gives the epoch its figure within about a second.
            if val.samples >= MIN_VALIDATION_ROWS && deadline.is_some_and(|d| Instant::now() >= d) {
                break;
            }
            trainer.eval_batch(&batch, &mut val)?;
        }
        let has_val = val.samples > 0;
        let mut log = EpochLog {
            epoch: epoch + 1,
            learning_rate: lr,
            train_loss: totals.loss(),
            train_accuracy: totals.accuracy(),
            train_samples: totals.samples,
            val_loss: has_val.then(|| val.loss()),
            val_accuracy: has_val.then(|| val.accuracy()),
            val_samples: val.samples,
            seconds: started.elapsed().as_secs_f64(),
            samples_per_s: totals.samples as f64 / train_seconds.max(1e-9),
            best: false,
        };
        let f = figure(&log, config.best_by);
        log.best = state.best.is_none_or(|(_, b)| f > b);
        // The paper's observation keeps the ids of earlier models; another names itself.
        let observation = match net.observation {
            ObservationKind::Paper => String::new(),
            other => format!("-{other}"),
        };
        let model_id = format!(
            "{}-h{}-v{}{observation}-s{}{}-e{:03}",
            config.id_prefix,
            net.hidden,
            net.view,
            config.seed,
            opts.model_tag,
            epoch + 1
        );
        let provenance = serde_json::json!({
            "kind": "trained",
            "dataset": opts.dataset,
            "aggregated_datasets": opts.extra_datasets,
            "aggregated_repeats_left_out": repeats_left_out,
            "dataset_samples": data.len(),
            "expert": data.manifest.options.expert,
            "epoch": epoch + 1,
            "epochs": config.epochs,
            "config": config,
            "log": log,
        });
        let model = trainer.model_file(model_id, provenance)?;
        if config.keep_epoch_models {
            let p = opts.out.join(format!("epoch-{:03}.safetensors", epoch + 1));
            write_atomically(&p, &model.to_bytes()?)?;
        }
        if log.best {
            state.best = Some((epoch, f));
            write_atomically(&opts.out.join(BEST_MODEL), &model.to_bytes()?)?;
        }
        state.history.push(log.clone());
        state.epochs_done = epoch + 1;
        state.adam_step = trainer.adam_step();
        trainer.checkpoint(state.clone())?.save(&ck_path)?;
        // The log is rewritten from the state, so a resumed run never repeats a line.
        let lines: String =
            state.history.iter().filter_map(|l| serde_json::to_string(l).ok()).map(|l| l + "\n").collect();
        let log_path = opts.out.join(LOG);
        std::fs::write(&log_path, lines).map_err(IoError::at(&log_path))?;
        on_epoch(&log);
    }
    Ok(TrainSummary {
        history: state.history.clone(),
        best_epoch: state.best.map(|(e, _)| e + 1),
        best_model: opts.out.join(BEST_MODEL),
        device: format!("{device:?}"),
        train_samples: train.len(),
        val_samples: valid.len(),
    })
}

/// Training throughput, data loading included: `warmup` optimiser steps, then
/// `batches` timed ones, on the training order of epoch 0.
#[derive(Clone, Debug, Serialize)]
pub struct BenchResult {
    pub hidden: usize,
    pub view: usize,
    pub batch_size: usize,
    pub precision: Precision,
    pub batches: usize,
    pub seconds: f64,
    pub samples_per_s: f64,
    pub device: String,
    pub threads: i32,
}

pub fn benchmark(config: &TrainConfig, dataset: &Path, warmup: usize, timed: usize) -> Result<BenchResult, TrainError> {
    if config.threads > 0 {
        crate::policy::torch::set_threads(config.threads);
    }
    let device = crate::policy::torch::best_device();
    let data = Arc::new(Dataset::load(dataset)?);
    let net = NetConfig { hidden: config.hidden, view: data.spec().view, observation: data.spec().kind }.check()?;
    let mut trainer = Trainer::new(&ModelFile::random(net, config.seed, None)?, config.loss, config.precision, device);
    let (train, _) = data.split_held_out(0.0, config.seed);
    let mut order = Vec::new();
    let need = (warmup + timed) * config.batch_size;
    let mut epoch = 0;
    while order.len() < need {
        order.extend(epoch_order(&train, config.seed, epoch));
        epoch += 1;
    }
    order.truncate(need);
    let mut totals = Totals::default();
    let mut rx = batches(data, order, config.batch_size, 4).into_iter();
    for batch in rx.by_ref().take(warmup) {
        trainer.train_batch(&batch, config.learning_rate, &mut totals)?;
    }
    let started = Instant::now();
    let mut samples = 0;
    for batch in rx {
        trainer.train_batch(&batch, config.learning_rate, &mut totals)?;
        samples += batch.rows;
    }
    let seconds = started.elapsed().as_secs_f64();
    Ok(BenchResult {
        hidden: net.hidden,
        view: net.view,
        batch_size: config.batch_size,
        precision: config.precision,
        batches: timed,
        seconds,
        samples_per_s: samples as f64 / seconds,
        device: format!("{device:?}"),
        threads: tch::get_num_threads(),
    })
}

#[cfg(test)]
mod budget_tests {
    use super::*;

    fn epoch(seconds: f64) -> EpochLog {
        EpochLog {
            epoch: 1,
            learning_rate: 1e-3,
            train_loss: 1.0,
            train_accuracy: 0.5,
            train_samples: 10,
            val_loss: None,
            val_accuracy: None,
            val_samples: 0,
            seconds,
            samples_per_s: 1.0,
            best: false,
        }
    }

    #[test]
    fn training_stops_once_patience_epochs_bring_nothing_better() {
        let config = TrainConfig { patience: Some(2), ..TrainConfig::default() };
        // Best at epoch 0: epochs 1 and 2 were its two chances.
        assert!(!out_of_patience(&config, 2, Some((0, 0.9))));
        assert!(out_of_patience(&config, 3, Some((0, 0.9))));
        assert!(!out_of_patience(&config, 3, Some((1, 0.9))));
        assert!(!out_of_patience(&config, 0, None));
        assert!(!out_of_patience(&TrainConfig::default(), 100, Some((0, 0.9))), "no patience: every epoch");
    }

    #[test]
    fn an_epoch_that_would_overrun_the_budget_is_not_started() {
        let config = TrainConfig { time_budget_minutes: Some(10.0), ..TrainConfig::default() };
        assert!(!out_of_budget(&config, &[]));
        // 2 × 200 s spent, mean 200 s: 600 s fits exactly, 601 would not.
        assert!(!out_of_budget(&config, &[epoch(200.0), epoch(200.0)]));
        assert!(out_of_budget(&config, &[epoch(200.0), epoch(200.5)]));
        assert!(!out_of_budget(&TrainConfig::default(), &[epoch(1e9)]));
    }
}
