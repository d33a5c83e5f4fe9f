//! `himap lifelong --problem P.json --out RUN.json`: a LoRR problem run as a
//! session, as fast as planning allows (`--step-seconds` is each step's
//! budget, not a wait), written in the kit's output layout (PlanViz opens it).

use crate::cli::planner_args::{load_policy, InferenceArgs};
use crate::core::formats::lorr::LorrProblem;
use crate::core::motion::ActionModel;
use crate::planner::lifelong::config::session_mode;
use crate::planner::lifelong::SessionConfig;
use crate::planner::{Mode, PolicyOrder, PolicyReach};
use crate::policy::observation::NO_OBSERVATION;
use crate::policy::BatchPolicy;
use crate::solvers::flow::FlowWeights;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// A LoRR 2024 problem JSON (it names its map, agents and tasks files).
    #[arg(long)]
    problem: PathBuf,
    /// Timesteps to run.
    #[arg(long, default_value_t = 1000)]
    steps: usize,
    /// Each step's planning budget, in seconds; a step over it counts as an overrun.
    #[arg(long, default_value_t = SessionConfig::default().step_seconds)]
    step_seconds: f64,
    /// How each step is planned: PIBT alone, or the learned policy behind
    /// the PIBT shield (as many robots' rows as the step's budget affords,
    /// the rest by distance).
    #[arg(long, default_value_t = SessionConfig::default().mode, value_parser = session_mode)]
    mode: Mode,
    /// Model file for `shielded` (the shipped model by default).
    #[arg(long, default_value = crate::policy::DEFAULT_MODEL)]
    model: PathBuf,
    #[command(flatten)]
    inference: InferenceArgs,
    /// `shielded`: how the policy orders a robot's cells (as `plan --blend`):
    /// `ties` lets it pick only among cells PIBT's own rules leave equal;
    /// `rank:W` keeps PIBT's order but lets the policy move a cell ahead by
    /// W·ln p; a weight W orders by distance − W·ln p, overruling PIBT.
    #[arg(long, default_value_t = SessionConfig::default().order, value_parser = PolicyOrder::parse)]
    blend: PolicyOrder,
    /// `shielded`: which robots the policy orders: `every` robot off its
    /// goal, or only the `contested` (another robot at most two cells away;
    /// the rest follow PIBT's own order).
    #[arg(long, default_value_t = SessionConfig::default().reach, value_parser = PolicyReach::parse)]
    reach: PolicyReach,
    /// How robots move: `grid` (four moves and a wait) or `rotation`
    /// (LoRR's `MAPF_T`: forward, quarter turns, wait; `pibt` only).
    #[arg(long, value_enum, default_value_t = SessionConfig::default().action_model)]
    action_model: ActionModel,
    #[command(flatten)]
    guides: GuideArgs,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Result file in the LoRR kit's output layout (PlanViz's input).
    #[arg(long)]
    out: PathBuf,
    /// Also compute the congestion-free bound (the same tasks and rules, every
    /// robot walking its shortest path as if alone) and the throughput's share of it.
    #[arg(long)]
    bound: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// How robots are guided (`crate::solvers::flow`).
#[derive(clap::Args)]
struct GuideArgs {
    /// `flow`: each robot follows a guide path planned against the others'
    /// traffic; `off`: robots go by distance alone.
    #[arg(long, default_value = "flow", value_parser = ["flow", "off"])]
    guides: String,
    /// Flow guides: cost, in steps, of each guide met head-on on an edge.
    #[arg(long, default_value_t = FlowWeights::default().contraflow)]
    contraflow: f32,
    /// Flow guides: cost, in steps, of each guide still to pass a cell entered.
    #[arg(long, default_value_t = FlowWeights::default().crowding)]
    crowding: f32,
    /// Flow guides: how many steps longer than its shortest path a guide may be.
    #[arg(long, default_value_t = FlowWeights::default().margin)]
    guide_margin: u32,
    /// Flow guides, rotation model: cost, in steps, of each quarter turn along a guide.
    #[arg(long, default_value_t = FlowWeights::default().turn)]
    turn_cost: f32,
}

impl GuideArgs {
    fn weights(&self) -> Option<FlowWeights> {
        (self.guides == "flow").then_some(FlowWeights {
            contraflow: self.contraflow,
            crowding: self.crowding,
            margin: self.guide_margin,
            turn: self.turn_cost,
        })
    }
}

pub fn run(args: Args) -> Result<ExitCode> {
    let problem = LorrProblem::load(&args.problem)?;
    let config = SessionConfig {
        mode: args.mode,
        step_seconds: args.step_seconds,
        guides: args.guides.weights(),
        action_model: args.action_model,
        order: args.blend,
        reach: args.reach,
        seed: args.seed,
    };
    // The flag at fault is named as the request's field is.
    config.check().map_err(|e| anyhow::anyhow!("--{}: {e}", e.field().replace('_', "-")))?;
    let (mut policy, spec) = if args.mode.uses_model() {
        let (policy, id, spec) = load_policy(&args.model, &args.inference)?;
        eprintln!("model {id}, {:?}", args.inference.precision());
        (Some(policy), spec)
    } else {
        (None, NO_OBSERVATION)
    };
    let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(args.steps as u64) };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps, {elapsed} elapsed, eta {eta}  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let policy = policy.as_mut().map(|p| p as &mut dyn BatchPolicy);
    let (file, summary) = crate::pipeline::lifelong::run_problem(
        &problem,
        &config,
        args.steps,
        policy,
        spec,
        args.bound,
        &mut |s, r| {
            bar.inc(1);
            if r.t % 10 == 0 {
                bar.set_message(format!("{} tasks", s.tasks_finished()));
            }
        },
    )?;
    bar.finish_and_clear();
    std::fs::write(&args.out, serde_json::to_string(&file)?)
        .with_context(|| format!("writing {}", args.out.display()))?;
    print!("{summary}");
    println!("wrote {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}
