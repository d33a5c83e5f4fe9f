use crate::core::formats::folder::load_instance;
use crate::core::formats::lorr::LorrProblem;
use crate::core::formats::lorr_result;
use crate::core::lifelong::replay;
use crate::core::{validate, PlanMetrics, Solution};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, required_unless_present = "lifelong")]
    map: Option<PathBuf>,
    #[arg(long, required_unless_present = "lifelong")]
    scen: Option<PathBuf>,
    /// Solution file (format in the README).
    #[arg(long, required_unless_present = "lifelong")]
    solution: Option<PathBuf>,
    /// A lifelong run in the LoRR kit's output layout (`himap lifelong --out`, or the kit's own), replayed against --problem.
    #[arg(long, requires = "problem", conflicts_with_all = ["map", "scen", "solution"])]
    lifelong: Option<PathBuf>,
    /// The LoRR problem JSON the lifelong run is of.
    #[arg(long)]
    problem: Option<PathBuf>,
    /// Use the first K agents of the scenario (default: as many as the solution has).
    #[arg(long)]
    agents: Option<usize>,
    /// Cost of an agent that has not arrived (default: the plan's length).
    #[arg(long)]
    step_limit: Option<usize>,
    /// Print the metrics as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    if let (Some(run), Some(problem)) = (&args.lifelong, &args.problem) {
        return lifelong(run, problem);
    }
    let (Some(map), Some(scen), Some(solution)) = (&args.map, &args.scen, &args.solution) else {
        anyhow::bail!("give --map, --scen and --solution, or --lifelong and --problem");
    };
    let text = std::fs::read_to_string(solution).with_context(|| format!("reading {}", solution.display()))?;
    let solution = Solution::parse(&text).with_context(|| format!("parsing {}", solution.display()))?;
    let agents = args.agents.unwrap_or(solution.num_agents());
    let instance = load_instance(map, scen, Some(agents))?;
    if let Err(v) = validate(&instance, &solution) {
        println!("invalid: {v}");
        return Ok(ExitCode::from(2));
    }
    let m = PlanMetrics::compute(&instance, &solution, args.step_limit);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&m)?);
    } else {
        println!("valid: no conflicts");
        println!("agents arrived: {}/{}", m.agents_arrived, m.num_agents());
        println!("all-agents success: {}", m.all_arrived());
        println!("success rate: {:.4}", m.success_rate());
        println!("sum of costs: {}", m.sum_of_costs);
        match m.makespan {
            Some(ms) => println!("makespan: {ms}"),
            None => println!("makespan: - (not all agents arrived)"),
        }
        println!("steps: {}", m.steps);
    }
    Ok(ExitCode::SUCCESS)
}

/// Replays a lifelong run file against its problem (`core::lifelong::replay`).
fn lifelong(run_path: &std::path::Path, problem_path: &std::path::Path) -> Result<ExitCode> {
    let problem = LorrProblem::load(problem_path)?;
    let text = std::fs::read_to_string(run_path).with_context(|| format!("reading {}", run_path.display()))?;
    let run =
        lorr_result::from_json(&text, &problem.grid).with_context(|| format!("reading {}", run_path.display()))?;
    match replay(&problem.grid, &problem.starts, &problem.tasks, problem.pool_size(), &run) {
        Ok(r) => {
            let steps = run.positions.len().saturating_sub(1);
            println!("valid: every move legal, no vertex or swap conflict, every task counted where its errands were reached in order");
            let model = if run.headings.is_some() { "rotation (MAPF_T)" } else { "grid (MAPF)" };
            println!("action model: {model}");
            println!("robots: {}", problem.starts.len());
            println!("steps: {steps}");
            println!("tasks finished: {} (as the file claims)", r.finished.len());
            if run.claimed_errands.is_some() {
                println!("errands reached: {} (as the file's events claim)", r.errands.len());
            }
            println!("throughput: {:.3} tasks per step", r.finished.len() as f64 / steps.max(1) as f64);
            Ok(ExitCode::SUCCESS)
        }
        Err(v) => {
            println!("invalid: {v}");
            Ok(ExitCode::from(2))
        }
    }
}
