//! The `himap` command line: one file per subcommand, each parsing its
//! arguments, calling the library and rendering the result.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod bench_net;
mod dataset;
mod eval;
mod expert;
mod finetune;
mod generate;
mod init_model;
mod lifelong;
mod pipeline;
mod plan;
mod planner_args;
mod plot;
mod render;
mod serve;
mod torch_info;
mod train;
mod validate;

#[derive(Parser)]
#[command(name = "himap", version, about = "HiMAP learned multi-agent pathfinding: pipeline and service")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Expert paths from EECBS for one instance or whole folders (see --help for the results columns).
    Expert(expert::Args),
    /// Encode expert solutions into a training dataset (safetensors shards + manifest).
    Dataset(dataset::Args),
    /// Train a policy on a dataset (imitation of the expert's actions).
    Train(train::Args),
    /// From nothing to a model: generate, label with the expert, build the dataset, train, evaluate.
    Pipeline(pipeline::Args),
    /// A model for one map: scenarios on it, expert labels, fine-tuning within a time budget, evaluation against the base model and PIBT.
    Finetune(finetune::Args),
    /// Generate random maps and scenarios (MovingAI format).
    Generate(generate::Args),
    /// Check a solution file against its instance and print its metrics.
    Validate(validate::Args),
    /// Run a LoRR lifelong problem as a session (robots get their next task as they finish one); write the kit's result layout.
    Lifelong(lifelong::Args),
    /// Plan one instance with a learned model and write the solution.
    Plan(plan::Args),
    /// Draw a plan: an SVG of every path, or an animated PNG with --animate.
    Render(render::Args),
    /// Run a model on MovingAI benchmark folders and report success, costs and throughput.
    Eval(eval::Args),
    /// Time the network's forward pass (side-by-side benchmark with scripts/bench_torch.py).
    BenchNet(bench_net::Args),
    /// Write a randomly initialised model file (for tests, the service and benchmarks).
    InitModel(init_model::Args),
    /// Run the fleet-planning service (HTTP + SSE); see config/default.toml.
    Serve(serve::Args),
    /// Show what the linked libtorch offers and run a tensor self-check.
    TorchInfo(torch_info::Args),
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Serve(_)) {
        die_quietly_on_broken_pipe();
    }
    let result = match cli.command {
        Command::Expert(args) => expert::run(args),
        Command::Dataset(args) => dataset::run(args),
        Command::Train(args) => train::run(args),
        Command::Pipeline(args) => pipeline::run(args),
        Command::Finetune(args) => finetune::run(args),
        Command::Generate(args) => generate::run(args),
        Command::Validate(args) => validate::run(args),
        Command::TorchInfo(args) => torch_info::run(args),
        Command::InitModel(args) => init_model::run(args),
        Command::Plan(args) => plan::run(args),
        Command::Lifelong(args) => lifelong::run(args),
        Command::BenchNet(args) => bench_net::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Render(args) => render::run(args),
        Command::Serve(args) => serve::run(args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Rust ignores SIGPIPE, so `himap expert … | head` would panic in `println!`
/// once `head` exits. The batch commands restore the default (end quietly,
/// like any Unix filter); the server keeps ignoring it, so a client that hangs
/// up gives a write error on that socket instead of killing the process.
fn die_quietly_on_broken_pipe() {
    // SAFETY: called once at start-up before any thread is spawned; setting a
    // signal disposition has no other precondition.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::PrecisionChoice;

    fn parse(args: &[&str]) -> Command {
        Cli::try_parse_from(std::iter::once("himap").chain(args.iter().copied())).expect("the arguments parse").command
    }

    /// Issue 23: `plan` and `eval` defaulted to bf16, the service and the
    /// pipeline to f32, `finetune` to the CPU's. Every entry point now leaves
    /// its precision to the one rule (`PrecisionChoice::Auto`), and a flag or
    /// config key still names one.
    #[test]
    fn every_entry_point_resolves_its_default_precision_through_the_one_rule() {
        let plan = ["plan", "--map", "m.map", "--scen", "s.scen", "--out", "o"];
        let Command::Plan(args) = parse(&plan) else { panic!("plan") };
        assert_eq!(args.inference.precision, PrecisionChoice::Auto);
        assert_eq!(args.inference.precision(), crate::policy::Precision::fastest_here());
        let Command::Plan(args) = parse(&[&plan[..], &["--precision", "bf16"]].concat()) else { panic!("plan") };
        assert_eq!(args.inference.precision(), crate::policy::Precision::Bf16);
        let Command::Eval(args) = parse(&["eval", "dir"]) else { panic!("eval") };
        assert_eq!(args.inference.precision, PrecisionChoice::Auto);
        let Command::Finetune(args) = parse(&["finetune", "--map", "m.map", "--agents", "4", "--out", "o"]) else {
            panic!("finetune")
        };
        assert_eq!(args.spec().precision, PrecisionChoice::Auto);
        assert_eq!(crate::service::Settings::defaults().model.precision, PrecisionChoice::Auto);
        let pipeline: crate::pipeline::EvalConfig = toml::from_str("seed = 1").expect("an [eval] section");
        assert_eq!(pipeline.precision, PrecisionChoice::Auto);
    }
}
