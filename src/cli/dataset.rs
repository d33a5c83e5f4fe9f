use crate::policy::observation::ObservationKind;
use crate::policy::train::dataset::{build, sources, DatasetOptions};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// A folder of NNN.map + NNN.scen instances (repeat for several).
    #[arg(long = "instances", required = true)]
    instances: Vec<PathBuf>,
    /// Where the expert's solutions are, in `himap expert` batch layout
    /// (SOLUTIONS/<folder's parent>/<folder>/NNN.solution); a missing file is an
    /// instance the expert did not solve.
    #[arg(long)]
    solutions: PathBuf,
    /// The expert's name and settings, recorded in the manifest.
    #[arg(long, default_value = "himap-eecbs w=1.2")]
    expert: String,
    /// Observation side (the model's view).
    #[arg(long, default_value_t = 11)]
    view: usize,
    /// Observation: `paper` (the paper's four channels) or `cost-to-go`
    /// (plus four shorter-move channels).
    #[arg(long, default_value = "paper")]
    observation: ObservationKind,
    /// Draw finished agents as ordinary agents (the planner's technique 3 off).
    #[arg(long)]
    finished_as_agents: bool,
    /// Also store the 7 rotated / mirrored images of every sample.
    #[arg(long)]
    augment: bool,
    /// Samples per shard file.
    #[arg(long, default_value_t = 1 << 18)]
    shard_samples: usize,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// The dataset folder to write.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let options = DatasetOptions {
        view: args.view,
        observation: args.observation,
        finished_as_obstacles: !args.finished_as_agents,
        augment: args.augment,
        record_steps: None,
        shard_samples: args.shard_samples,
        threads: args.threads,
        expert: args.expert,
    };
    let found = sources(&args.instances, &args.solutions)?;
    let m = build(&found, &options, &args.out).with_context(|| format!("building {}", args.out.display()))?;
    println!(
        "{} samples from {}/{} instances ({} unsolved, {} invalid) in {:.1} s; actions down/right/up/left/stay {:?}; {}",
        m.samples,
        m.instances_solved,
        m.instances_total,
        m.instances_unsolved,
        m.instances_invalid,
        m.build_seconds,
        m.action_counts,
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
