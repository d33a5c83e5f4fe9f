use crate::policy::train::trainer::{benchmark, run as train, RunOptions};
use crate::policy::train::TrainConfig;
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// The training recipe (TOML; e.g. config/train-paper.toml).
    #[arg(long)]
    config: PathBuf,
    /// The dataset folder (`himap dataset --out`).
    #[arg(long)]
    dataset: PathBuf,
    /// The run folder: checkpoint, models, train-log.jsonl.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue an interrupted run from OUT/checkpoint.safetensors.
    #[arg(long)]
    resume: bool,
    /// Override the config's number of epochs.
    #[arg(long)]
    epochs: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Measure training throughput instead: WARMUP,TIMED batches; prints one JSON line.
    #[arg(long, value_delimiter = ',')]
    bench: Option<Vec<usize>>,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let mut config = TrainConfig::load(&args.config)?;
    if let Some(e) = args.epochs {
        config.epochs = e;
        config = config.check()?;
    }
    if let Some(b) = &args.bench {
        anyhow::ensure!(b.len() == 2, "--bench takes WARMUP,BATCHES");
        let r = benchmark(&config, &args.dataset, b[0], b[1])?;
        println!("{}", serde_json::to_string(&r)?);
        return Ok(ExitCode::SUCCESS);
    }
    let out = args.out.context("--out is required for training")?;
    let opts = RunOptions {
        dataset: args.dataset,
        extra_datasets: Vec::new(),
        model_tag: String::new(),
        out: out.clone(),
        resume: args.resume,
        progress: !args.quiet,
    };
    let summary = train(&config, &opts, |log| {
        if let Ok(line) = serde_json::to_string(log) {
            println!("{line}");
        }
    })
    .with_context(|| format!("training into {}", out.display()))?;
    eprintln!(
        "trained on {} ({} training / {} validation samples); best epoch {:?}: {}",
        summary.device,
        summary.train_samples,
        summary.val_samples,
        summary.best_epoch,
        summary.best_model.display()
    );
    Ok(ExitCode::SUCCESS)
}
