//! `himap finetune --map M --agents 100,200,400 --out MODEL`: a model for one
//! map. A thin shell over [`crate::pipeline::finetune::run`]: stage lines and
//! progress bars to stderr, the comparison table to stdout.

use crate::pipeline::finetune::{run as finetune, FinetuneProgress, FinetuneReport, FinetuneSpec};
use crate::policy::Precision;
use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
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
    /// Training and inference precision (default: bf16 where the CPU has AMX bf16, else f32).
    #[arg(long, value_enum)]
    precision: Option<Precision>,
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

pub fn run(args: Args) -> Result<ExitCode> {
    let mut spec = FinetuneSpec::new(args.map, args.agents, args.out, args.base);
    spec.minutes = args.minutes;
    spec.seed = args.seed;
    if let Some(work) = args.work {
        spec.work = work;
    }
    spec.scenarios = args.scenarios;
    spec.eval_scenarios = args.eval_scenarios;
    spec.rounds = args.rounds;
    spec.round_scenarios = args.round_scenarios;
    spec.expert_seconds = args.expert_seconds;
    if let Some(precision) = args.precision {
        spec.precision = precision;
    }
    spec.threads = args.threads;
    spec.exclude = args.exclude;
    let quiet = args.quiet;
    let bar = ProgressBar::hidden();
    bar.set_style(
        ProgressStyle::with_template("evaluation {bar:40} {pos}/{len} runs, {elapsed} elapsed, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let report = finetune(&spec, !quiet, &mut |event| match event {
        FinetuneProgress::Stage(line) if !quiet => eprintln!("{line}"),
        FinetuneProgress::Stage(_) => {}
        FinetuneProgress::Epoch(log) if !quiet => eprintln!(
            "train: epoch {} val accuracy {:.4} loss {:.4} ({:.0} s)",
            log.epoch,
            log.val_accuracy.unwrap_or(f64::NAN),
            log.val_loss.unwrap_or(f64::NAN),
            log.seconds
        ),
        FinetuneProgress::Epoch(_) => {}
        FinetuneProgress::EvalRun { done, total } if !quiet => {
            if bar.is_hidden() {
                bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
                bar.set_length(total as u64);
            }
            bar.set_position(done as u64);
        }
        FinetuneProgress::EvalRun { .. } => {}
    })?;
    bar.finish_and_clear();
    print!("{}", table(&report, &spec));
    Ok(ExitCode::SUCCESS)
}

/// The comparison as a plain-text table, and where the model went.
fn table(r: &FinetuneReport, spec: &FinetuneSpec) -> String {
    let mut out = format!(
        "model {} for map {} ({}x{}, fingerprint {}), from {}\n\
         fine-tuned in {:.1} of {:.0} min: {} instances, {} samples, {} base epochs, {} round(s) ({} samples); evaluation {:.0} s\n\
         held-out scenarios, shielded unless named; sum of costs and makespan over the instances all three got home\n\
         {:>7} {:>9} {:>7} {:>12} {:>12} {:>12} {:>10} {:>10}\n",
        r.model_id,
        r.map.name,
        r.map.width,
        r.map.height,
        r.map.fingerprint,
        r.base_model_id,
        r.spent_minutes,
        r.budget_minutes,
        r.training_instances,
        r.training_samples,
        r.base_epochs,
        r.rounds,
        r.round_samples,
        r.eval_seconds,
        "robots",
        "config",
        "home",
        "SoC",
        "/ pibt",
        "/ bound",
        "makespan",
        "s/run"
    );
    for c in &r.evaluation {
        let pibt = c.get("pibt").map_or(f64::NAN, |f| f.sum_of_costs);
        for f in &c.figures {
            out += &format!(
                "{:>7} {:>9} {:>3}/{:<3} {:>12.1} {:>12.3} {:>12.3} {:>10.1} {:>10.2}\n",
                c.agents,
                f.config,
                f.all_home,
                c.instances,
                f.sum_of_costs,
                f.sum_of_costs / pibt,
                f.sum_of_costs / c.lower_bound,
                f.makespan,
                f.seconds_per_run
            );
        }
    }
    out += &format!("wrote {} (and {})\n", spec.out.display(), spec.out.with_extension("finetune.json").display());
    out
}
