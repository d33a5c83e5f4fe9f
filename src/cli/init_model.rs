use crate::policy::observation::ObservationKind;
use crate::policy::{ModelFile, NetConfig};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// Hidden size R (512 in the paper).
    #[arg(long, default_value_t = 512)]
    hidden: usize,
    /// Observation side (9 in the paper, 11 in the reference code).
    #[arg(long, default_value_t = 11)]
    view: usize,
    /// Observation: `paper` (the paper's four channels) or `cost-to-go`
    /// (plus four shorter-move channels).
    #[arg(long, default_value = "paper")]
    observation: ObservationKind,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Model id to record (default: derived from the config, seed and weights).
    #[arg(long)]
    model_id: Option<String>,
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let config = NetConfig { hidden: args.hidden, view: args.view, observation: args.observation };
    let file = ModelFile::random(config, args.seed, args.model_id)?;
    file.save(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
    println!(
        "wrote {} ({} parameters, hidden {}, {} observation, view {}, model id {})",
        args.out.display(),
        file.parameter_count(),
        args.hidden,
        args.observation,
        args.view,
        file.meta.model_id
    );
    Ok(ExitCode::SUCCESS)
}
