//! `himap eval`: parse, call [`crate::planner::eval::evaluate`], render.

use crate::cli::planner_args::{InferenceArgs, PlanArgs};
use crate::planner::eval::{configurations, evaluate, load_folders, report, Evaluation};
use crate::planner::{EngineConfig, Mode};
use crate::policy::ModelFile;
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// Model file (safetensors with himap metadata); the shipped model by default.
    #[arg(long, default_value = crate::policy::DEFAULT_MODEL)]
    model: PathBuf,
    /// Planner mode(s), comma-separated; one report line per mode and folder.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [crate::planner::DEFAULT_MODE])]
    mode: Vec<Mode>,
    /// Whole-plan solvers (lacam, eecbs): seconds per instance.
    #[arg(long, default_value_t = 30.0)]
    time_limit: f64,
    /// MovingAI folders (`NNN.map` + `NNN.scen`), e.g. dcc-40x40-d0.3/agents-016.
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Runs per instance, with seeds `seed`, `seed + 1`, ...
    #[arg(long, default_value_t = 1)]
    seeds: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Only the first N instances of each folder.
    #[arg(long)]
    limit: Option<usize>,
    /// Use the first K agents of each scenario (default: all).
    #[arg(long)]
    agents: Option<usize>,
    #[command(flatten)]
    settings: PlanArgs,
    /// Also run the ablations of the given configuration (himap mode): no
    /// history, no TCAO, neither, greedy and τ = 1 (one plot line each).
    #[arg(long)]
    ablations: bool,
    #[command(flatten)]
    pub(super) inference: InferenceArgs,
    /// Inference worker threads, each with its own model (default: one).
    #[arg(long)]
    workers: Option<usize>,
    /// Most agents in one forward pass.
    #[arg(long, default_value_t = 512)]
    max_batch: usize,
    /// Episodes in flight (default: enough to fill a batch).
    #[arg(long)]
    in_flight: Option<usize>,
    /// One episode per forward pass (to measure what cross-episode batching gains).
    #[arg(long)]
    no_cross_batching: bool,
    /// Per-run results as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Per-run results as CSV.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Success against agent count, one line per configuration (SVG).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    if let Some(p) = &args.plot {
        if p.extension().and_then(|e| e.to_str()) != Some("svg") {
            bail!("--plot writes SVG only; give a .svg file name");
        }
    }
    let eval = Evaluation {
        configurations: configurations(&args.mode, &args.settings.settings(), args.ablations),
        seeds: args.seeds,
        seed: args.seed,
        time_limit: args.time_limit,
        in_flight: args.in_flight,
        engine: EngineConfig {
            workers: args.workers.unwrap_or_else(|| EngineConfig::default().workers),
            torch_threads: args.inference.threads(),
            max_batch_agents: args.max_batch,
            cross_episode_batching: !args.no_cross_batching,
            ..Default::default()
        },
        precision: args.inference.precision(),
    };
    let file = match eval.needs_model() {
        true => {
            Some(ModelFile::load(&args.model).with_context(|| format!("loading the model {}", args.model.display()))?)
        }
        false => None,
    };
    let model_id = file.as_ref().map_or_else(|| "none".to_string(), |f| f.meta.model_id.clone());
    let instances = load_folders(&args.dirs, args.limit, args.agents)?;
    let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(eval.runs(instances.len()) as u64) };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} instances, {elapsed} elapsed, eta {eta}  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let (mut config, mut arrived, mut done) = (String::new(), 0.0, 0usize);
    let report = evaluate(&eval, file, &instances, &mut |r| {
        if r.config != config {
            (config, arrived, done) = (r.config.clone(), 0.0, 0);
        }
        arrived += r.success_rate;
        done += 1;
        bar.inc(1);
        bar.set_message(format!("{config}: success {:.1}%", 100.0 * arrived / done as f64));
    })?;
    bar.finish_and_clear();
    println!("model {model_id}, precision {:?}, {} seed(s); 95 % CIs over instances", eval.precision, args.seeds);
    print!("{}{}", report::summary_table(&report), report::throughput_lines(&report));
    if let Some(p) = &args.json {
        let out = serde_json::json!({ "model_id": model_id, "runs": report.records, "summaries": report.summaries });
        std::fs::write(p, serde_json::to_string_pretty(&out)?).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.csv {
        std::fs::write(p, report::records_csv(&report)).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.plot {
        std::fs::write(p, crate::cli::plot::success_svg(&report.summaries))
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}
