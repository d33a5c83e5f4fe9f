//! `himap finetune --map M --agents 100,200,400 --out MODEL`: a model for one
//! map. A thin shell over [`crate::pipeline::finetune::run`]: stage lines and
//! progress bars to stderr, the comparison table to stdout.

use crate::pipeline::finetune::console::{table, Console};
use crate::pipeline::finetune::{run as finetune, FinetuneSpec};
use crate::policy::PrecisionChoice;
use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// The map to fine-tune for (MovingAI .map).
    #[arg(long)]
    map: PathBuf,
    /// Robot counts, comma-separated: training and evaluation scenarios at each.
    #[arg(long, value_delimiter = ',', required = true)]
    agents: Vec<usize>,
    /// The model file to write (its metadata names the map).
    #[arg(long)]
    out: PathBuf,
    /// The model to start from.
    #[arg(long, default_value = crate::policy::DEFAULT_MODEL)]
    base: PathBuf,
    /// Wall-clock budget of data, training and aggregation rounds, in minutes
    /// (earlier invocations on the same work folder count). The evaluation comes after it.
    #[arg(long, default_value_t = 60.0)]
    minutes: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Work folder: every stage's files, and what a rerun resumes from (default: OUT with extension .work).
    #[arg(long)]
    work: Option<PathBuf>,
    /// Training scenarios per robot count.
    #[arg(long, default_value_t = 40)]
    scenarios: u32,
    /// Held-out scenarios per robot count for the evaluation.
    #[arg(long, default_value_t = 10)]
    eval_scenarios: u32,
    /// Aggregation rounds at most (the budget may end them earlier).
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// Fresh scenarios per robot count in each round.
    #[arg(long, default_value_t = 4)]
    round_scenarios: u32,
    /// Seconds the expert has per instance (EECBS, then LaCAM).
    #[arg(long, default_value_t = 10.0)]
    expert_seconds: f64,
    /// Training and inference precision: `auto` is the fastest on this CPU.
    #[arg(long, value_enum, default_value_t = PrecisionChoice::Auto)]
    precision: PrecisionChoice,
    /// Threads for the expert, training and inference (default: every core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Test folders no training scenario may equal (repeat for several).
    #[arg(long)]
    exclude: Vec<PathBuf>,
    /// No progress bars or stage lines.
    #[arg(long)]
    quiet: bool,
}

impl Args {
    pub(super) fn spec(self) -> FinetuneSpec {
        let defaults = FinetuneSpec::new(self.map, self.agents, self.out, self.base);
        FinetuneSpec {
            minutes: self.minutes,
            seed: self.seed,
            work: self.work.unwrap_or_else(|| defaults.work.clone()),
            scenarios: self.scenarios,
            eval_scenarios: self.eval_scenarios,
            rounds: self.rounds,
            round_scenarios: self.round_scenarios,
            expert_seconds: self.expert_seconds,
            precision: self.precision,
            threads: self.threads,
            exclude: self.exclude,
            ..defaults
        }
    }
}

pub fn run(args: Args) -> Result<ExitCode> {
    let mut console = Console::new(args.quiet);
    let spec = args.spec();
    let report = finetune(&spec, !console.is_quiet(), &mut |event| console.show(event))?;
    drop(console);
    print!("{}", table(&report, &spec.out));
    Ok(ExitCode::SUCCESS)
}
