//! `himap finetune`: a model for one customer's map. The pipeline's stages,
//! pointed at that map and run against a wall-clock budget, in `WORK/`:
//!
//! 1. `eval/`: held-out scenarios on the map (seeded apart from the training
//!    ones; the leak check covers them and any `exclude` folders), drawn
//!    first, so a map that cannot host the robots fails before any work;
//! 2. `pipeline/`: training scenarios on the map, labelled by the expert
//!    (EECBS w = 1.2, LaCAM where EECBS finds no plan), a dataset in the base
//!    model's observation, training from the base model's weights with part
//!    of the budget, then aggregation rounds on fresh scenarios of the map
//!    until the budget ends;
//! 3. the evaluation: the result, the base model (both `shielded`) and
//!    `pibt` on the held-out scenarios (rerun by every invocation);
//! 4. the model file: the last weights, with the map's binding
//!    ([`MapBinding`]), the base model, the data and the figures of step 3
//!    in its metadata, and the same record as `OUT.finetune.json` beside it.
//!
//! Every stage resumes (the pipeline's own rules), and the budget counts the
//! time spent in earlier invocations (`WORK/budget.json`, updated at every
//! progress line). The evaluation runs after the budget and is timed apart.

pub mod console;

use crate::core::fingerprint::map_fingerprint;
use crate::core::generator::{mix_seed, SetSpec};
use crate::core::{Instance, IoError};
use crate::pipeline::aggregate::{self, AggregateConfig};
use crate::pipeline::{
    first_training, prepare, refuse_leaks, test_fingerprints, ExpertConfig, ExpertSolver, PipelineConfig,
    PipelineError, Prepared,
};
use crate::planner::eval::{evaluate, load_folders, Configuration, Evaluation, FolderInstance, RunRecord};
use crate::planner::{EngineConfig, Mode, PlanSettings};
use crate::policy::train::config::{BestBy, LossKind};
use crate::policy::train::dataset::{instance_fingerprint, DatasetOptions};
use crate::policy::train::trainer::{run as train, EpochLog, BEST_MODEL};
use crate::policy::train::TrainConfig;
use crate::policy::{MapBinding, ModelFile, PrecisionChoice};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// What to fine-tune, for whom, and within how long.
#[derive(Clone, Debug)]
pub struct FinetuneSpec {
    /// The customer's map (MovingAI `.map`).
    pub map: PathBuf,
    /// Robot counts to train and evaluate on.
    pub agents: Vec<usize>,
    /// The model file to write.
    pub out: PathBuf,
    /// The model to start from.
    pub base: PathBuf,
    /// Wall-clock budget of data, training and rounds (not the evaluation).
    pub minutes: f64,
    pub seed: u64,
    /// Where every stage keeps its files (resume from there).
    pub work: PathBuf,
    /// Training scenarios per robot count.
    pub scenarios: u32,
    /// Held-out scenarios per robot count for the evaluation.
    pub eval_scenarios: u32,
    /// Aggregation rounds at most (fewer when the budget ends first).
    pub rounds: usize,
    /// Fresh scenarios per robot count in each round.
    pub round_scenarios: u32,
    /// Seconds the expert has per instance (EECBS, then LaCAM again).
    pub expert_seconds: f64,
    /// Training and inference precision (default `auto`: the fastest on this CPU).
    pub precision: PrecisionChoice,
    /// libtorch threads for training and inference, expert threads (0: all cores).
    pub threads: usize,
    /// Test folders no training scenario may equal (e.g. the benchmark's).
    pub exclude: Vec<PathBuf>,
}

impl FinetuneSpec {
    /// Defaults for everything but what a caller must say.
    pub fn new(map: PathBuf, agents: Vec<usize>, out: PathBuf, base: PathBuf) -> FinetuneSpec {
        let work = out.with_extension("work");
        FinetuneSpec {
            map,
            agents,
            out,
            base,
            minutes: 60.0,
            seed: 0,
            work,
            scenarios: 40,
            eval_scenarios: 10,
            rounds: 3,
            round_scenarios: 4,
            expert_seconds: 10.0,
            precision: PrecisionChoice::Auto,
            threads: 0,
            exclude: Vec::new(),
        }
    }
}

/// One configuration's figures at one robot count.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Figures {
    /// `finetuned`, `base` (both shielded) or `pibt`.
    pub config: String,
    /// Held-out instances where every robot got home.
    pub all_home: usize,
    /// Mean sum of costs and makespan over the instances every configuration
    /// got home (`common` of [`CountComparison`]).
    pub sum_of_costs: f64,
    pub makespan: f64,
    pub seconds_per_run: f64,
}

/// The evaluation at one robot count.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CountComparison {
    pub agents: usize,
    pub instances: usize,
    /// Instances every configuration got home, the ones the means are over.
    pub common: usize,
    /// Mean sum of shortest-path lengths over those: no plan costs less.
    pub lower_bound: f64,
    pub figures: Vec<Figures>,
}

impl CountComparison {
    pub fn get(&self, config: &str) -> Option<&Figures> {
        self.figures.iter().find(|f| f.config == config)
    }
}

/// What a fine-tuning did, in the model's metadata and `OUT.finetune.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FinetuneReport {
    pub model_id: String,
    pub base_model_id: String,
    pub base_path: PathBuf,
    pub map: MapBinding,
    pub agents: Vec<usize>,
    pub seed: u64,
    pub budget_minutes: f64,
    /// Data, training and rounds, every invocation together.
    pub spent_minutes: f64,
    pub training_instances: usize,
    pub training_samples: u64,
    pub base_epochs: usize,
    pub best_base_epoch: Option<usize>,
    /// Aggregation rounds that ran (the budget may end them early).
    pub rounds: usize,
    pub round_samples: u64,
    pub eval_seconds: f64,
    pub evaluation: Vec<CountComparison>,
}

/// What a fine-tuning tells its caller as it goes.
pub enum FinetuneProgress<'a> {
    Stage(String),
    Epoch(&'a EpochLog),
    /// One evaluation run finished (`done` of `total`).
    EvalRun {
        done: usize,
        total: usize,
    },
}

/// `WORK/budget.json`: the seconds spent so far, over every invocation.
#[derive(Default, Serialize, Deserialize)]
struct Spent {
    seconds: f64,
}

/// The budget's clock: what earlier invocations spent plus this one's time.
struct Clock {
    path: PathBuf,
    earlier: f64,
    started: Instant,
    budget: f64,
}

impl Clock {
    fn open(work: &Path, minutes: f64) -> Clock {
        let path = work.join("budget.json");
        let earlier = std::fs::read_to_string(&path)
            .ok()
            .and_then(|t| serde_json::from_str::<Spent>(&t).ok())
            .map_or(0.0, |s| s.seconds);
        Clock { path, earlier, started: Instant::now(), budget: minutes * 60.0 }
    }

    fn spent(&self) -> f64 {
        self.earlier + self.started.elapsed().as_secs_f64()
    }

    fn left(&self) -> f64 {
        (self.budget - self.spent()).max(0.0)
    }

    fn deadline(&self) -> Instant {
        Instant::now() + Duration::from_secs_f64(self.left())
    }

    /// Records the time so far (best effort: a lost write gives a resumed run
    /// a little more time, never less).
    fn save(&self) {
        let text = serde_json::to_string(&Spent { seconds: self.spent() }).unwrap_or_default();
        let _ = std::fs::write(&self.path, text);
    }
}

/// Share of the budget left after the data that the first training gets;
/// the rounds get the rest. Set before measuring, not tuned: on the
/// warehouse map with one core it allowed one epoch and left time for all
/// three default rounds, 20 minutes to spare (BENCHMARKS.md, "Fine-tuning
/// for one map").
const BASE_TRAINING_SHARE: f64 = 0.55;

/// Runs every stage not done yet and writes the model. Returns its report.
pub fn run(
    spec: &FinetuneSpec,
    show_bars: bool,
    progress: &mut dyn FnMut(FinetuneProgress<'_>),
) -> Result<FinetuneReport, PipelineError> {
    let bad = |m: String| PipelineError::Finetune(m);
    if spec.agents.is_empty() || spec.agents.contains(&0) {
        return Err(bad("give at least one robot count, each positive".into()));
    }
    if !(spec.minutes > 0.0 && spec.minutes.is_finite()) {
        return Err(bad(format!("the budget must be a positive number of minutes, got {}", spec.minutes)));
    }
    let base = ModelFile::load(&spec.base)?;
    std::fs::create_dir_all(&spec.work).map_err(IoError::at(&spec.work))?;
    let clock = Clock::open(&spec.work, spec.minutes);
    let mut say = |text: String| {
        clock.save();
        progress(FinetuneProgress::Stage(text));
    };
    say(format!(
        "finetune: {} robots on {} from {} ({:.0} of {:.0} min left)",
        join(&spec.agents),
        spec.map.display(),
        base.meta.model_id,
        clock.left() / 60.0,
        spec.minutes
    ));

    // 1. Held-out scenarios first: a map too small for the robots fails here.
    let on_map = |scenarios: u32, seed: u64| SetSpec {
        size: 0,
        maps: scenarios,
        map: Some(spec.map.clone()),
        density: 0.3,
        agents: spec.agents.clone(),
        seed,
        style: crate::core::generator::MapStyle::Connected,
    };
    let eval_set = on_map(spec.eval_scenarios, mix_seed(spec.seed, 0xE7A1));
    let (_, eval_folders) =
        crate::pipeline::generate_once(&eval_set, &spec.work.join("eval").join(eval_set.folder_name()))?;
    let grid = eval_set.fixed_map()?.ok_or_else(|| bad("the set names no map".into()))?;
    let binding = MapBinding {
        fingerprint: map_fingerprint(&grid),
        name: spec.map.display().to_string(),
        width: grid.width(),
        height: grid.height(),
    };

    // 2. Data and the first training, from the base model's weights.
    let config = pipeline_config(spec, &base, &on_map)?;
    let mut test_folders = eval_folders.clone();
    test_folders.extend(spec.exclude.iter().cloned());
    let test_ids = test_fingerprints(&test_folders)?;
    let Prepared { dataset, manifest } = prepare(&config, &mut say)?;
    if manifest.instances_solved == 0 {
        return Err(bad(format!(
            "the expert solved none of the {} training scenarios within {} s each (the reasons are in {}); \
             try fewer robots or more --expert-seconds",
            manifest.instances.len(),
            spec.expert_seconds,
            config.out.join("solutions").join("unsolved.tsv").display()
        )));
    }
    refuse_leaks(&manifest, &test_ids)?;
    let left = clock.left();
    let mut train_config = config.train.clone();
    train_config.time_budget_minutes = Some(BASE_TRAINING_SHARE * left / 60.0);
    let run_dir = config.out.join("train");
    let opts = first_training(&dataset, &run_dir, show_bars);
    let summary = train(&train_config, &opts, |log| progress(FinetuneProgress::Epoch(log)))?;
    let mut say = |text: String| {
        clock.save();
        progress(FinetuneProgress::Stage(text));
    };
    say(format!("finetune: first training done, best epoch {:?} of {}", summary.best_epoch, summary.history.len()));

    // 3. Aggregation rounds on fresh scenarios of the map, until the budget ends.
    let is_test_instance = |i: &Instance| test_ids.contains(&instance_fingerprint(i));
    let context = aggregate::Context {
        out: &config.out,
        config: &config.aggregate,
        train: &train_config,
        dataset: &config.dataset,
        base_dataset: &dataset,
        base_model: &run_dir.join(BEST_MODEL),
        suboptimality: config.expert.suboptimality,
        precision: spec.precision.resolve(),
        is_test_instance: &is_test_instance,
        deadline: Some(clock.deadline()),
    };
    let aggregate::Rounds { model: trained, records: rounds } = aggregate::run_rounds(&context, &mut say)?;
    clock.save();
    let spent_minutes = clock.spent() / 60.0;
    say(format!("finetune: training done in {spent_minutes:.1} min of {:.0}, {} round(s)", spec.minutes, rounds.len()));

    // 4. The model: the last weights, named for the map.
    let mut model = ModelFile::load(&trained)?;
    let stem = spec.map.file_stem().map_or_else(|| "map".into(), |s| s.to_string_lossy().into_owned());
    model.meta.model_id = format!("{}-ft-{stem}-{}-s{}", base.meta.model_id, &binding.fingerprint[..8], spec.seed);
    model.meta.map = Some(binding.clone());
    let trained_provenance = model.meta.provenance.clone();

    // 5. Evaluation on the held-out scenarios (after the budget, timed apart).
    let eval_started = Instant::now();
    let instances = load_folders(&eval_folders, None, None)?;
    let evaluation = compare(spec, &model, &base, &instances, progress)?;
    let eval_seconds = eval_started.elapsed().as_secs_f64();

    let report = FinetuneReport {
        model_id: model.meta.model_id.clone(),
        base_model_id: base.meta.model_id.clone(),
        base_path: spec.base.clone(),
        map: binding,
        agents: spec.agents.clone(),
        seed: spec.seed,
        budget_minutes: spec.minutes,
        spent_minutes,
        training_instances: manifest.instances_solved,
        training_samples: manifest.samples,
        base_epochs: summary.history.len(),
        best_base_epoch: summary.best_epoch,
        rounds: rounds.len(),
        round_samples: rounds.iter().map(|r| r.new_samples).sum(),
        eval_seconds,
        evaluation,
    };
    model.meta.provenance = serde_json::json!({
        "kind": "finetune",
        "finetune": &report,
        "trained": trained_provenance,
    });
    if let Some(parent) = spec.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(IoError::at(parent))?;
    }
    model.save(&spec.out)?;
    let record = spec.out.with_extension("finetune.json");
    std::fs::write(&record, serde_json::to_string_pretty(&report)?).map_err(IoError::at(&record))?;
    Ok(report)
}

/// The pipeline the stages run: the map's scenarios, the expert, the base
/// model's observation, fine-tuning hyper-parameters and the rounds.
fn pipeline_config(
    spec: &FinetuneSpec,
    base: &ModelFile,
    on_map: &dyn Fn(u32, u64) -> SetSpec,
) -> Result<PipelineConfig, PipelineError> {
    let expert = ExpertConfig {
        solver: ExpertSolver::EecbsThenLacam,
        suboptimality: 1.2,
        time_limit: spec.expert_seconds,
        threads: spec.threads,
    };
    let dataset = DatasetOptions {
        view: base.meta.view,
        observation: base.meta.observation,
        finished_as_obstacles: true,
        augment: false,
        threads: spec.threads,
        expert: expert.label(),
        ..DatasetOptions::default()
    };
    // Fine-tuning: a third of the base recipe's learning rate, halved every
    // second epoch; the budget or two epochs without a better validation
    // accuracy end it, not the epoch count.
    let train = TrainConfig {
        hidden: base.meta.hidden,
        loss: LossKind::CrossEntropy,
        learning_rate: 3e-4,
        lr_decay: 0.5,
        lr_decay_every: 2,
        epochs: 1000,
        batch_size: 256,
        seed: spec.seed,
        validation_fraction: 0.1,
        precision: spec.precision.resolve(),
        threads: spec.threads,
        best_by: BestBy::ValAccuracy,
        keep_epoch_models: false,
        max_batches_per_epoch: None,
        init_model: Some(spec.base.clone()),
        time_budget_minutes: None,
        patience: Some(2),
        // Renamed for the map once trained (step 4).
        id_prefix: TrainConfig::default().id_prefix,
    }
    .check()?;
    let aggregate = AggregateConfig {
        rounds: spec.rounds,
        maps: vec![on_map(spec.round_scenarios, mix_seed(spec.seed, 0xA66))],
        epochs: 1,
        learning_rate: 1e-4,
        expert_seconds: spec.expert_seconds.min(5.0),
        ..AggregateConfig::default()
    };
    Ok(PipelineConfig {
        out: spec.work.join("pipeline"),
        maps: vec![on_map(spec.scenarios, spec.seed)],
        expert,
        dataset,
        train,
        eval: Default::default(),
        aggregate,
    })
}

/// The fine-tuned and the base model under the shield, and PIBT, on the
/// held-out instances, per robot count.
fn compare(
    spec: &FinetuneSpec,
    tuned: &ModelFile,
    base: &ModelFile,
    instances: &[FolderInstance],
    progress: &mut dyn FnMut(FinetuneProgress<'_>),
) -> Result<Vec<CountComparison>, PipelineError> {
    let engine = EngineConfig {
        torch_threads: if spec.threads == 0 { EngineConfig::default().torch_threads } else { spec.threads },
        ..EngineConfig::default()
    };
    let evaluation = |name: &str, mode: Mode| Evaluation {
        configurations: vec![Configuration { name: name.into(), mode, settings: PlanSettings::default() }],
        seeds: 1,
        seed: spec.seed,
        time_limit: 0.0,
        in_flight: None,
        engine: engine.clone(),
        precision: spec.precision.resolve(),
    };
    let total = 3 * instances.len();
    let mut done = 0;
    let mut records: Vec<RunRecord> = Vec::new();
    let runs = [
        ("finetuned", Mode::Shielded, Some(tuned.clone())),
        ("base", Mode::Shielded, Some(base.clone())),
        ("pibt", Mode::Pibt, None),
    ];
    let names: Vec<&str> = runs.iter().map(|(name, _, _)| *name).collect();
    for (name, mode, model) in runs {
        let report = evaluate(&evaluation(name, mode), model, instances, &mut |_| {
            done += 1;
            progress(FinetuneProgress::EvalRun { done, total });
        })?;
        records.extend(report.records);
    }
    Ok(comparisons(&names, &spec.agents, instances, &records))
}

/// Per robot count: all-home counts, and means over the instances every
/// configuration got home.
fn comparisons(
    configs: &[&str],
    agents: &[usize],
    instances: &[FolderInstance],
    records: &[RunRecord],
) -> Vec<CountComparison> {
    agents
        .iter()
        .map(|&k| {
            let at_k: Vec<&FolderInstance> = instances.iter().filter(|i| i.instance.num_agents() == k).collect();
            let key = |i: &FolderInstance| (i.folder.clone(), i.name.clone());
            let run = |config: &str, i: &FolderInstance| {
                records.iter().find(|r| r.config == config && (r.folder.clone(), r.instance.clone()) == key(i))
            };
            let common: Vec<&FolderInstance> = at_k
                .iter()
                .copied()
                .filter(|i| configs.iter().all(|c| run(c, i).is_some_and(|r| r.all_arrived)))
                .collect();
            let mean = |values: Vec<f64>| {
                if values.is_empty() {
                    f64::NAN
                } else {
                    values.iter().sum::<f64>() / values.len() as f64
                }
            };
            let figures = configs
                .iter()
                .map(|&c| {
                    let runs: Vec<&RunRecord> = at_k.iter().filter_map(|i| run(c, i)).collect();
                    let on_common: Vec<&RunRecord> = common.iter().filter_map(|i| run(c, i)).collect();
                    Figures {
                        config: c.to_string(),
                        all_home: runs.iter().filter(|r| r.all_arrived).count(),
                        sum_of_costs: mean(on_common.iter().map(|r| r.sum_of_costs as f64).collect()),
                        makespan: mean(on_common.iter().filter_map(|r| r.makespan.map(|m| m as f64)).collect()),
                        seconds_per_run: mean(runs.iter().map(|r| r.seconds).collect()),
                    }
                })
                .collect();
            CountComparison {
                agents: k,
                instances: at_k.len(),
                common: common.len(),
                lower_bound: mean(common.iter().map(|i| i.instance.sum_of_distances() as f64).collect()),
                figures,
            }
        })
        .collect()
}

fn join(agents: &[usize]) -> String {
    agents.iter().map(usize::to_string).collect::<Vec<_>>().join("/")
}
