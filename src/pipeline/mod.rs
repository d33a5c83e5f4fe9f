//! The whole pipeline, from nothing to a model (`himap pipeline`). Stages, each
//! skipping work already done, so an interrupted run picks up where it stopped:
//!
//! 1. generate maps and scenarios (a set is skipped when its folder has a
//!    `.done` marker written after its last file);
//! 2. label every instance with the expert (an instance is skipped when its
//!    solution file exists or it is listed in `solutions/unsolved.tsv`);
//! 3. build the dataset (skipped when `dataset/manifest.json` exists with the
//!    same options and instances);
//! 4. refuse to train if any training instance equals a test instance;
//! 5. train (`--resume` semantics: a finished run is not repeated);
//! 6. on-policy aggregation rounds (`[aggregate]`, [`aggregate`]): roll the
//!    model out on fresh instances, label where it goes wrong, train on;
//! 7. evaluate the last model on the benchmark folders (`eval.json`, redone
//!    only when the model is newer).

use crate::core::formats::folder::{list_instances, LoadError};
use crate::core::generator::{write_set, GeneratorError, SetSpec};
use crate::core::IoError;
use crate::planner::eval::{load_folders, Configuration, EvalError, Evaluation, Summary};
use crate::planner::{EngineConfig, Mode, PlanSettings};
use crate::policy::train::config::ConfigError;
use crate::policy::train::dataset::{
    build, instance_fingerprint, sources, DatasetError, DatasetOptions, Manifest, MANIFEST,
};
use crate::policy::train::trainer::{run as train, EpochLog, RunOptions, TrainError, BEST_MODEL};
use crate::policy::train::TrainConfig;
use crate::policy::{ModelFile, ModelFileError, PrecisionChoice};
use crate::solvers::eecbs::EecbsConfig;
use label::{Expert, LabelTask};
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use thiserror::Error;

pub mod aggregate;
pub mod finetune;
pub mod label;
pub mod lifelong;

/// The expert's solver, as a pipeline config names it.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(rename_all = "lowercase")]
pub enum ExpertSolver {
    Eecbs,
    Lacam,
    /// EECBS, then LaCAM (with the same time limit) where EECBS finds no plan.
    #[serde(rename = "eecbs-then-lacam")]
    EecbsThenLacam,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ExpertConfig {
    pub solver: ExpertSolver,
    /// EECBS's w.
    pub suboptimality: f64,
    /// Seconds per instance.
    pub time_limit: f64,
    /// Worker threads (0: all cores).
    pub threads: usize,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        ExpertConfig { solver: ExpertSolver::Eecbs, suboptimality: 1.2, time_limit: 60.0, threads: 0 }
    }
}

impl ExpertConfig {
    /// What labels: the configured solver, at least a millisecond per instance.
    pub fn expert(&self) -> Expert {
        let time_limit = Duration::from_secs_f64(self.time_limit.max(0.001));
        match self.solver {
            ExpertSolver::Eecbs => {
                Expert::Eecbs(EecbsConfig { suboptimality: self.suboptimality, time_limit, ..Default::default() })
            }
            ExpertSolver::Lacam => Expert::Lacam { time_limit },
            ExpertSolver::EecbsThenLacam => Expert::EecbsThenLacam {
                eecbs: EecbsConfig { suboptimality: self.suboptimality, time_limit, ..Default::default() },
                lacam_time: time_limit,
            },
        }
    }

    /// The dataset manifest's `expert` (what a rebuilt dataset is compared on).
    pub fn label(&self) -> String {
        self.expert().label()
    }
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Benchmark folders (NNN.map + NNN.scen); the leak check reads them too.
    pub folders: Vec<PathBuf>,
    /// Only the first N instances of each folder.
    pub first: Option<usize>,
    pub seed: u64,
    /// Inference precision of the evaluation and the aggregation rollouts
    /// (default `auto`: the fastest on this CPU).
    pub precision: PrecisionChoice,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig { folders: Vec::new(), first: None, seed: 0, precision: PrecisionChoice::Auto }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    pub out: PathBuf,
    pub maps: Vec<SetSpec>,
    #[serde(default)]
    pub expert: ExpertConfig,
    #[serde(default)]
    pub dataset: DatasetOptions,
    #[serde(default)]
    pub train: TrainConfig,
    #[serde(default)]
    pub eval: EvalConfig,
    /// On-policy aggregation rounds after the first training (none by default).
    #[serde(default)]
    pub aggregate: aggregate::AggregateConfig,
}

#[derive(Debug, Error)]
pub enum PipelineError {
    #[error(transparent)]
    Io(#[from] crate::core::IoError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Generator(#[from] GeneratorError),
    #[error(transparent)]
    Load(#[from] LoadError),
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error(transparent)]
    ModelFile(#[from] ModelFileError),
    #[error(transparent)]
    Eval(#[from] EvalError),
    #[error("expert thread pool: {0}")]
    ThreadPool(#[from] rayon::ThreadPoolBuildError),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    #[error("refusing to train: test instance {0} is also a training instance")]
    Leak(PathBuf),
    #[error("aggregation: {0}")]
    Aggregate(String),
    #[error("finetune: {0}")]
    Finetune(String),
}

/// What the pipeline tells its caller as it goes.
pub enum Progress<'a> {
    /// A human-readable line about a stage.
    Stage(String),
    /// One epoch of training finished.
    Epoch(&'a EpochLog),
}

/// Runs every stage that is not done yet. Returns the evaluation (None when
/// no benchmark folders are configured or it is up to date in `eval.json`).
pub fn run(
    mut config: PipelineConfig,
    show_bars: bool,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<Option<Vec<Summary>>, PipelineError> {
    config.train = config.train.clone().check()?;
    config.dataset.expert = config.expert.label();
    let out = config.out.clone();
    let mut say = |text: String| progress(Progress::Stage(text));
    let Prepared { dataset, manifest } = prepare(&config, &mut say)?;

    // 4. No training instance may be a test instance (the aggregation
    // rounds' instances are checked against the same set).
    let test_ids = test_fingerprints(&config.eval.folders)?;
    refuse_leaks(&manifest, &test_ids)?;
    let is_test_instance = |instance: &crate::core::Instance| test_ids.contains(&instance_fingerprint(instance));

    // 5. Training (resumes; a finished run is left as it is).
    let run_dir = out.join("train");
    let opts = first_training(&dataset, &run_dir, show_bars);
    let summary = train(&config.train, &opts, |log| progress(Progress::Epoch(log)))?;
    let mut say = |text: String| progress(Progress::Stage(text));
    say(format!("train: best epoch {:?} of {}", summary.best_epoch, summary.history.len()));

    // 6. Aggregation rounds, each training on from the last.
    let context = aggregate::Context {
        out: &out,
        config: &config.aggregate,
        train: &config.train,
        dataset: &config.dataset,
        base_dataset: &dataset,
        base_model: &run_dir.join(BEST_MODEL),
        suboptimality: config.expert.suboptimality,
        precision: config.eval.precision.resolve(),
        is_test_instance: &is_test_instance,
        deadline: None,
    };
    let model = aggregate::run_rounds(&context, &mut say)?.model;

    // 7. Evaluation.
    let eval_path = out.join("eval.json");
    let fresh = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    if config.eval.folders.is_empty() {
        say("eval: no benchmark folders given".into());
        return Ok(None);
    }
    if fresh(&eval_path).zip(fresh(&model)).is_some_and(|(e, m)| e >= m) {
        say(format!("eval: {} is up to date", eval_path.display()));
        return Ok(None);
    }
    let report = evaluate(&config.eval, &model)?;
    std::fs::write(&eval_path, serde_json::to_string_pretty(&report)?).map_err(IoError::at(&eval_path))?;
    Ok(Some(report))
}

/// What stages 1–3 leave: the dataset folder and its manifest.
pub(crate) struct Prepared {
    pub dataset: PathBuf,
    pub manifest: Manifest,
}

/// Stages 1–3 (generate, label, build the dataset), each skipped when done.
/// `config.dataset.expert` must already name the expert.
pub(crate) fn prepare(config: &PipelineConfig, say: &mut dyn FnMut(String)) -> Result<Prepared, PipelineError> {
    let out = &config.out;
    std::fs::create_dir_all(out).map_err(IoError::at(out))?;

    // 1. Maps and scenarios.
    let mut folders = Vec::new();
    for set in &config.maps {
        let root = out.join("maps").join(set.folder_name());
        let started = Instant::now();
        let (written, set_folders) = generate_once(set, &root)?;
        folders.extend(set_folders);
        if !written {
            say(format!("generate: {} already done", root.display()));
            continue;
        }
        let what = match &set.map {
            Some(map) => format!("{} scenarios per count on {}", set.maps, map.display()),
            None => format!("{} maps of {}x{}", set.maps, set.size, set.size),
        };
        say(format!("generate: {what} in {:.1} s", started.elapsed().as_secs_f64()));
    }

    // 2. Expert labels.
    let solutions = out.join("solutions");
    label(&config.expert, &folders, &solutions, say)?;

    // 3. Dataset.
    let dataset = out.join("dataset");
    let found = sources(&folders, &solutions)?;
    let current = Manifest::load(&dataset).ok();
    let same = current.as_ref().is_some_and(|m| {
        m.options == config.dataset
            && m.instances.len() == found.len()
            && m.instances
                .iter()
                .zip(&found)
                .all(|(r, s)| r.scen == s.files.scen && (r.status == "unsolved") != s.solution.exists())
    });
    let manifest = if same {
        say(format!("dataset: {} already built", dataset.display()));
        current.expect("checked")
    } else {
        let _ = std::fs::remove_file(dataset.join(MANIFEST));
        let m = build(&found, &config.dataset, &dataset)?;
        say(format!(
            "dataset: {} samples from {} instances in {:.1} s",
            m.samples, m.instances_solved, m.build_seconds
        ));
        m
    };
    Ok(Prepared { dataset, manifest })
}

/// Refuses a dataset holding any of the test instances (by fingerprint).
pub(crate) fn refuse_leaks(manifest: &Manifest, test_ids: &HashSet<String>) -> Result<(), PipelineError> {
    match manifest.instances.iter().find(|r| test_ids.contains(&r.instance_id)) {
        Some(r) => Err(PipelineError::Leak(r.scen.clone())),
        None => Ok(()),
    }
}

/// The first training's run: on the base dataset alone, into `out`, resuming.
pub(crate) fn first_training(dataset: &Path, out: &Path, progress: bool) -> RunOptions {
    RunOptions {
        dataset: dataset.to_path_buf(),
        extra_datasets: Vec::new(),
        model_tag: String::new(),
        out: out.to_path_buf(),
        resume: true,
        progress,
    }
}

/// Writes `set` under `root` unless a `.done` marker says it is there (the
/// marker holds the set's spec, written after its last file). Returns whether
/// it wrote, and the set's instance folders.
pub(crate) fn generate_once(set: &SetSpec, root: &Path) -> Result<(bool, Vec<PathBuf>), PipelineError> {
    let folders = set.agents.iter().map(|k| root.join(format!("agents-{k:03}"))).collect();
    let marker = root.join(".done");
    let spec = serde_json::to_string(set)?;
    if std::fs::read_to_string(&marker).ok().as_deref() == Some(spec.as_str()) {
        return Ok((false, folders));
    }
    write_set(set, root)?;
    std::fs::write(&marker, spec).map_err(IoError::at(&marker))?;
    Ok((true, folders))
}

/// The fingerprints of every instance in the benchmark folders.
pub(crate) fn test_fingerprints(folders: &[PathBuf]) -> Result<HashSet<String>, PipelineError> {
    let mut ids = HashSet::new();
    for folder in folders {
        for files in list_instances(folder)? {
            ids.insert(instance_fingerprint(&files.load(None)?));
        }
    }
    Ok(ids)
}

/// Solves every instance that has neither a solution nor an `unsolved.tsv` line.
fn label(
    expert: &ExpertConfig,
    folders: &[PathBuf],
    solutions: &Path,
    say: &mut dyn FnMut(String),
) -> Result<(), PipelineError> {
    std::fs::create_dir_all(solutions).map_err(IoError::at(solutions))?;
    let unsolved_path = solutions.join("unsolved.tsv");
    let known: HashSet<String> = std::fs::read_to_string(&unsolved_path)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| l.split('\t').next().map(str::to_string))
        .collect();
    let todo: Vec<LabelTask> = label::tasks(folders, solutions, None, None)?
        .into_iter()
        .filter(|t| !t.solution.exists() && !known.contains(&t.solution.display().to_string()))
        .collect();
    if todo.is_empty() {
        say("expert: every instance already labelled".into());
        return Ok(());
    }
    let started = Instant::now();
    let rows = label::label_all(&todo, &expert.expert(), None, expert.threads, &|_| {})?;
    let failures: Vec<String> = todo
        .iter()
        .zip(&rows)
        .filter_map(|(t, r)| {
            r.outcome.as_ref().err().map(|e| format!("{}\t{}\n", t.solution.display(), e.replace(['\t', '\n'], " ")))
        })
        .collect();
    let mut text = std::fs::read_to_string(&unsolved_path).unwrap_or_default();
    text.extend(failures.iter().map(String::as_str));
    std::fs::write(&unsolved_path, text).map_err(IoError::at(&unsolved_path))?;
    say(format!(
        "expert: {} solved, {} unsolved in {:.1} s",
        todo.len() - failures.len(),
        failures.len(),
        started.elapsed().as_secs_f64()
    ));
    Ok(())
}

/// Runs the best model on the benchmark folders with the paper's defaults
/// (himap mode); the same per-folder statistics as `himap eval`.
fn evaluate(eval: &EvalConfig, model: &Path) -> Result<Vec<Summary>, PipelineError> {
    let file = ModelFile::load(model)?;
    let instances = load_folders(&eval.folders, eval.first, None)?;
    let evaluation = Evaluation {
        configurations: vec![Configuration {
            name: "pipeline".into(),
            mode: Mode::Himap,
            settings: PlanSettings::default(),
        }],
        seeds: 1,
        seed: eval.seed,
        time_limit: 0.0,
        in_flight: Some(8),
        engine: EngineConfig::default(),
        precision: eval.precision.resolve(),
    };
    Ok(crate::planner::eval::evaluate(&evaluation, Some(file), &instances, &mut |_| {})?.summaries)
}
