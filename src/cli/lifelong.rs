//! `himap lifelong --problem P.json --out RUN.json`: a LoRR problem run as a
//! session, as fast as planning allows (`--step-seconds` is each step's
//! budget, not a wait), written in the kit's output layout (PlanViz opens it).

use crate::cli::planner_args::{load_policy, InferenceArgs};
use crate::core::formats::lorr::LorrProblem;
use crate::core::motion::ActionModel;
use crate::planner::eval::quantile;
use crate::planner::lifelong::bound::congestion_free_tasks;
use crate::planner::lifelong::{self, Session, SessionOptions, SESSION_MODES};
use crate::planner::{Mode, PlanSettings, PolicyOrder, PolicyReach, ShieldOptions};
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
    #[arg(long, default_value_t = SessionOptions::default().step_seconds)]
    step_seconds: f64,
    /// How each step is planned: PIBT alone, or the learned policy behind
    /// the PIBT shield (as many robots' rows as the step's budget affords,
    /// the rest by distance).
    #[arg(long, default_value = "pibt", value_parser = parse_session_mode)]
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
    #[arg(long, default_value_t = PlanSettings::default().order, value_parser = PolicyOrder::parse)]
    blend: PolicyOrder,
    /// `shielded`: which robots the policy orders: `every` robot off its
    /// goal, or only the `contested` (another robot at most two cells away;
    /// the rest follow PIBT's own order).
    #[arg(long, default_value_t = ShieldOptions::default().reach, value_parser = PolicyReach::parse)]
    reach: PolicyReach,
    /// How robots move: `grid` (four moves and a wait) or `rotation`
    /// (LoRR's `MAPF_T`: forward, quarter turns, wait; `pibt` only).
    #[arg(long, default_value = "grid", value_parser = parse_action_model)]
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

fn parse_action_model(text: &str) -> Result<ActionModel, String> {
    ActionModel::parse(text).ok_or_else(|| "expected grid or rotation".to_string())
}

/// The modes a session plans in.
fn parse_session_mode(text: &str) -> Result<Mode, String> {
    match Mode::parse(text) {
        Some(mode) if SESSION_MODES.contains(&mode) => Ok(mode),
        _ => Err(format!("expected one of {}", SESSION_MODES.map(Mode::as_str).join(", "))),
    }
}

pub fn run(args: Args) -> Result<ExitCode> {
    let problem = LorrProblem::load(&args.problem)?;
    let (mut policy, spec) = if args.mode.uses_model() {
        let (policy, id, spec) = load_policy(&args.model, &args.inference)?;
        eprintln!("model {id}, {:?}", args.inference.precision());
        (Some(policy), spec)
    } else {
        (None, NO_OBSERVATION)
    };
    let defaults = PlanSettings::default();
    let shield = ShieldOptions { reach: args.reach, ..defaults.shield.clone() };
    let settings = PlanSettings { order: args.blend, shield, ..defaults };
    let base = SessionOptions::for_mode(args.mode, &settings, spec)
        .with_context(|| format!("{} does not plan sessions", args.mode))?;
    let options = SessionOptions {
        step_seconds: args.step_seconds,
        seed: args.seed,
        flow: args.guides.weights(),
        model: args.action_model,
        ..base
    };
    let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(args.steps as u64) };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps, {elapsed} elapsed, eta {eta}  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    // The first assignments (in `Session::new`) and their tables count as
    // the time before the first step.
    let building = std::time::Instant::now();
    let session =
        Session::new(problem.grid.clone(), &problem.starts, problem.tasks.clone(), problem.pool_size(), options)?;
    let built_seconds = building.elapsed().as_secs_f64();
    let record = lifelong::run(
        session,
        args.steps,
        policy.as_mut().map(|p| p as &mut dyn BatchPolicy),
        &mut |session, report| {
            bar.inc(1);
            if report.t % 10 == 0 {
                bar.set_message(format!("{} tasks", session.tasks_finished()));
            }
        },
    )?;
    bar.finish_and_clear();
    let file = record.to_file(&problem.grid, &problem.tasks);
    std::fs::write(&args.out, serde_json::to_string(&file)?)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let mut sorted = record.step_seconds.clone();
    sorted.sort_by(f64::total_cmp);
    let q = |p: f64| quantile(&sorted, p);
    let done = record.finished.len();
    println!(
        "{}: {} robots, {} steps ({} s per step, {} model): {} tasks finished, {:.3} per step",
        problem.name,
        problem.starts.len(),
        args.steps,
        args.step_seconds,
        args.action_model,
        done,
        done as f64 / args.steps.max(1) as f64
    );
    println!(
        "step time p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms; {} overruns; {:.1} s before the first step; peak RSS {:.0} MiB",
        q(0.5) * 1e3,
        q(0.99) * 1e3,
        sorted.last().copied().unwrap_or(0.0) * 1e3,
        record.overruns,
        built_seconds + record.prepare_seconds,
        peak_rss_mib()
    );
    if args.mode.uses_model() {
        println!(
            "policy rows: {:.0} a step on average of {} robots (the rest by distance)",
            record.policy_rows as f64 / args.steps.max(1) as f64,
            problem.starts.len()
        );
    }
    if record.guides_planned > 0 {
        println!(
            "flow guides: {} planned, {:.1} a step",
            record.guides_planned,
            record.guides_planned as f64 / args.steps.max(1) as f64
        );
    }
    if args.bound {
        let free = congestion_free_tasks(
            problem.grid.clone(),
            &problem.starts,
            problem.tasks.clone(),
            problem.pool_size(),
            args.steps,
            SessionOptions::default().table_cache_bytes,
        );
        // In the rotation model the grid model's bound still bounds
        // throughput (turns only cost), but loosely.
        let turns =
            if args.action_model == ActionModel::Rotation { " (grid-model bound: turns not counted)" } else { "" };
        println!(
            "congestion-free bound: {free} tasks ({:.3} per step); throughput / bound = {:.3}{turns}",
            free as f64 / args.steps.max(1) as f64,
            done as f64 / free.max(1) as f64
        );
    }
    println!("wrote {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}

/// Peak resident set of this process, in MiB; 0 where unreadable.
fn peak_rss_mib() -> f64 {
    crate::service::metrics::peak_resident_bytes().map_or(0.0, |b| b as f64 / f64::from(1 << 20))
}
