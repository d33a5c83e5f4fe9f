//! Labelling instances with the expert, one validated solution file each and
//! one results row per instance: what `himap expert` (one instance or whole
//! folders, sharded, on a thread pool) and the pipeline's second stage run.
//!
//! EECBS is called through its own entry point ([`eecbs::solve_within`]), not
//! the [`Solver`] trait: a results row carries its lower bounds and search
//! counters, which the trait's configurations do not. LaCAM, which has
//! neither, goes through the trait.

use crate::core::formats::folder::{list_instances, solution_path, InstanceFiles, LoadError};
use crate::core::{validate, Instance, PlanMetrics, Solution};
use crate::solvers::eecbs::{self, EecbsConfig, SearchStats};
use crate::solvers::{Budget, LacamSolver, Solver};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The expert that labels.
#[derive(Clone, Debug)]
pub enum Expert {
    Eecbs(EecbsConfig),
    /// LaCAM with seed 0 and this much time per instance.
    Lacam {
        time_limit: Duration,
    },
    /// EECBS, and where it ends without a plan (time, memory), LaCAM with
    /// its own `lacam_time`: dense instances still get a label, if a worse one.
    EecbsThenLacam {
        eecbs: EecbsConfig,
        lacam_time: Duration,
    },
}

impl Expert {
    /// The solver and its settings, as solution files and dataset manifests name them.
    pub fn label(&self) -> String {
        match self {
            Expert::Eecbs(c) => {
                format!("himap-eecbs w={} time_limit={}s", c.suboptimality, c.time_limit.as_secs_f64())
            }
            Expert::Lacam { time_limit } => format!("himap-lacam time_limit={}s", time_limit.as_secs_f64()),
            Expert::EecbsThenLacam { eecbs, lacam_time } => format!(
                "{}, then {}",
                Expert::Eecbs(eecbs.clone()).label(),
                Expert::Lacam { time_limit: *lacam_time }.label()
            ),
        }
    }

    /// The expert's plan for `instance`, or why there is none.
    pub fn plan(&self, instance: &Instance) -> Result<Solution, String> {
        self.solve(instance).0.map(|s| s.solution)
    }

    fn solve(&self, instance: &Instance) -> (Result<Solved, String>, SearchStats) {
        match self {
            Expert::Eecbs(config) => {
                let budget = Budget::until(Instant::now() + config.time_limit);
                match eecbs::solve_within(instance, config, &budget) {
                    Ok(s) => {
                        let solved = Solved {
                            solver: self.label(),
                            solution: s.to_solution(instance.grid()),
                            lower_bound: Some(s.lower_bound),
                            root_lower_bound: Some(s.root_lower_bound),
                        };
                        (Ok(solved), s.stats)
                    }
                    Err(e) => (Err(e.to_string()), e.stats().cloned().unwrap_or_default()),
                }
            }
            Expert::EecbsThenLacam { eecbs, lacam_time } => match Expert::Eecbs(eecbs.clone()).solve(instance) {
                (Ok(solved), stats) => (Ok(solved), stats),
                (Err(_), stats) => (Expert::Lacam { time_limit: *lacam_time }.solve(instance).0, stats),
            },
            Expert::Lacam { time_limit } => {
                let budget = Budget::until(Instant::now() + *time_limit);
                let outcome = LacamSolver { seed: 0 }
                    .solve(instance, &budget)
                    .map(|solution| Solved {
                        solver: self.label(),
                        solution,
                        lower_bound: None,
                        root_lower_bound: None,
                    })
                    .map_err(|e| e.to_string());
                (outcome, SearchStats::default())
            }
        }
    }
}

struct Solved {
    /// Which solver found it (for [`Expert::EecbsThenLacam`], the one of the two that did).
    solver: String,
    solution: Solution,
    lower_bound: Option<u64>,
    root_lower_bound: Option<u64>,
}

/// One instance to label and where its solution goes.
#[derive(Clone, Debug)]
pub struct LabelTask {
    /// The folder as given.
    pub dir: PathBuf,
    pub files: InstanceFiles,
    pub solution: PathBuf,
}

/// Shard i of n (1 ≤ i ≤ n): the tasks whose index in the list is i−1 modulo n.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    index: usize,
    count: usize,
}

impl Shard {
    /// `i/n`, e.g. `3/8`.
    pub fn parse(text: &str) -> Result<Shard, String> {
        let (i, n) = text.split_once('/').ok_or("expected i/n, e.g. 3/8")?;
        let index: usize = i.trim().parse().map_err(|_| format!("`{i}` is not a number"))?;
        let count: usize = n.trim().parse().map_err(|_| format!("`{n}` is not a number"))?;
        if count == 0 || index == 0 || index > count {
            return Err(format!("shard {index}/{count}: need 1 <= i <= n"));
        }
        Ok(Shard { index, count })
    }

    fn keeps(&self, i: usize) -> bool {
        i % self.count == self.index - 1
    }
}

/// The instances of `dirs` (each folder sorted by name, the first `first` of
/// each), those of `shard` only, with their solutions under `out`.
pub fn tasks(
    dirs: &[PathBuf],
    out: &Path,
    first: Option<usize>,
    shard: Option<Shard>,
) -> Result<Vec<LabelTask>, LoadError> {
    let mut tasks = Vec::new();
    for dir in dirs {
        let files = list_instances(dir)?;
        let keep = first.unwrap_or(files.len());
        tasks.extend(files.into_iter().take(keep).map(|files| LabelTask {
            solution: solution_path(out, dir, &files.name),
            dir: dir.clone(),
            files,
        }));
    }
    if let Some(shard) = shard {
        tasks = tasks.into_iter().enumerate().filter(|(i, _)| shard.keeps(*i)).map(|(_, t)| t).collect();
    }
    Ok(tasks)
}

/// A solved instance's numbers.
#[derive(Clone, Debug, PartialEq)]
pub struct Bounds {
    pub sum_of_costs: u64,
    pub makespan: usize,
    /// EECBS only: proven lower bounds on the optimal sum of costs.
    pub lower_bound: Option<u64>,
    pub root_lower_bound: Option<u64>,
}

/// What labelling one instance gave: a results row.
#[derive(Clone, Debug)]
pub struct Labelled {
    pub dir: String,
    pub case: String,
    pub agents: usize,
    /// Wall time to load and solve.
    pub seconds: f64,
    /// Why it is unsolved, when it is.
    pub outcome: Result<Bounds, String>,
    pub stats: SearchStats,
}

/// Loads, solves, validates (a solver bug must never reach a file) and writes one instance.
pub fn label_one(task: &LabelTask, expert: &Expert, agents: Option<usize>) -> Labelled {
    let started = Instant::now();
    let mut row = Labelled {
        dir: task.dir.display().to_string(),
        case: task.files.name.clone(),
        agents: 0,
        seconds: 0.0,
        outcome: Err(String::new()),
        stats: SearchStats::default(),
    };
    let instance = match task.files.load(agents) {
        Ok(i) => i,
        Err(e) => {
            row.outcome = Err(e.to_string());
            return row;
        }
    };
    row.agents = instance.num_agents();
    let (solved, stats) = expert.solve(&instance);
    row.seconds = started.elapsed().as_secs_f64();
    row.stats = stats;
    row.outcome = solved.and_then(|s| write_solution(&instance, &s, &task.solution));
    row
}

fn write_solution(instance: &Instance, solved: &Solved, out: &Path) -> Result<Bounds, String> {
    let solution = &solved.solution;
    validate(instance, solution).map_err(|v| format!("the expert produced an invalid plan (a solver bug): {v}"))?;
    let metrics = PlanMetrics::compute(instance, solution, None);
    let bound = solved.lower_bound.map_or(String::new(), |b| format!(" lower_bound={b}"));
    let text =
        format!("# solver={}{bound} sum_of_costs={}\n{}", solved.solver, metrics.sum_of_costs, solution.to_text());
    let write = || -> std::io::Result<()> {
        if let Some(parent) = out.parent() {
            std::fs::create_dir_all(parent)?;
        }
        std::fs::write(out, text)
    };
    write().map_err(|e| format!("writing {}: {e}", out.display()))?;
    Ok(Bounds {
        sum_of_costs: metrics.sum_of_costs,
        makespan: metrics.makespan.unwrap_or(0),
        lower_bound: solved.lower_bound,
        root_lower_bound: solved.root_lower_bound,
    })
}

/// Labels every task on `jobs` threads (0: every core), in input order,
/// calling `on_done` as each finishes.
pub fn label_all(
    tasks: &[LabelTask],
    expert: &Expert,
    agents: Option<usize>,
    jobs: usize,
    on_done: &(dyn Fn(&Labelled) + Sync),
) -> Result<Vec<Labelled>, rayon::ThreadPoolBuildError> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build()?;
    Ok(pool.install(|| {
        tasks
            .par_iter()
            .map(|task| {
                let row = label_one(task, expert, agents);
                on_done(&row);
                row
            })
            .collect()
    }))
}

/// `himap expert --help`'s description of the results file.
pub const RESULTS_HELP: &str = "\
Batch mode writes one solution per solved instance to
  OUT/<folder's parent name>/<folder name>/<case>.solution
and one TSV row per instance (solved or not), in input order, to the results file
(default OUT/results.tsv). Columns:
  solver            himap-eecbs
  dir               the folder as given
  case              the instance's file stem (NNN)
  agents            number of agents
  solved            1 or 0
  seconds           wall time to load and solve the instance
  soc               sum of costs (sum of arrival times; empty when unsolved)
  makespan          latest arrival (empty when unsolved)
  lower_bound       proven lower bound on the optimal sum of costs
  root_lower_bound  the root node's lower bound (>= sum of shortest paths)
  nodes_expanded, nodes_generated      constraint-tree nodes
  picks_focal, picks_open, picks_cleanup   which EES list each expansion came from
  bypasses          conflicts resolved by adopting a child's paths
  cardinal, semi_cardinal, non_cardinal, unclassified   split conflicts by class
  vertex, edge, target                  split conflicts by kind
  low_level_searches, low_level_expansions
  message           why it is unsolved (empty when solved)
The first eight columns match shared/docs/peer-results-dcc40.tsv.";

/// The results file's columns ([`RESULTS_HELP`]).
pub const RESULTS_HEADER: &str =
    "solver\tdir\tcase\tagents\tsolved\tseconds\tsoc\tmakespan\tlower_bound\troot_lower_bound\t\
nodes_expanded\tnodes_generated\tpicks_focal\tpicks_open\tpicks_cleanup\tbypasses\tcardinal\tsemi_cardinal\t\
non_cardinal\tunclassified\tvertex\tedge\ttarget\tlow_level_searches\tlow_level_expansions\tmessage";

impl Labelled {
    /// This row in [`RESULTS_HEADER`]'s column order.
    pub fn tsv_row(&self) -> String {
        let s = &self.stats;
        let opt = |v: Option<u64>| v.map_or(String::new(), |v| v.to_string());
        let (solved, soc, makespan, lb, root, message) = match &self.outcome {
            Ok(b) => (
                "1",
                b.sum_of_costs.to_string(),
                b.makespan.to_string(),
                opt(b.lower_bound),
                opt(b.root_lower_bound),
                "",
            ),
            Err(m) => ("0", String::new(), String::new(), String::new(), String::new(), m.as_str()),
        };
        let counters = [
            s.nodes_expanded,
            s.nodes_generated,
            s.picks_focal,
            s.picks_open,
            s.picks_cleanup,
            s.bypasses,
            s.cardinal,
            s.semi_cardinal,
            s.non_cardinal,
            s.unclassified,
            s.vertex,
            s.edge,
            s.target,
            s.low_level_searches,
            s.low_level_expansions,
        ]
        .map(|c| c.to_string())
        .join("\t");
        let message = message.replace(['\t', '\n'], " ");
        format!(
            "himap-eecbs\t{}\t{}\t{}\t{solved}\t{:.4}\t{soc}\t{makespan}\t{lb}\t{root}\t{counters}\t{message}",
            self.dir, self.case, self.agents, self.seconds
        )
    }
}

/// The whole results file: the header and one row per instance.
pub fn results_tsv(rows: &[Labelled]) -> String {
    let mut text = String::from(RESULTS_HEADER);
    text.push('\n');
    for row in rows {
        text.push_str(&row.tsv_row());
        text.push('\n');
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_one_based_and_split_by_index() {
        assert_eq!(Shard::parse("3/8"), Ok(Shard { index: 3, count: 8 }));
        assert!(Shard::parse("0/8").is_err());
        assert!(Shard::parse("9/8").is_err());
        assert!(Shard::parse("x").is_err());
        let s = Shard::parse("1/2").unwrap();
        assert_eq!((0..6).filter(|&i| s.keeps(i)).collect::<Vec<_>>(), [0, 2, 4]);
    }
}
