//! On-policy data aggregation (the DAgger family): rounds after the first
//! training that roll the current model out on fresh training-style
//! instances, find where it goes wrong, ask the expert what to do there, and
//! train on. A round, in `OUT/aggregate/round-NN/`, each step skipped when
//! its output exists so an interrupted run resumes where it stopped:
//!
//! 1. `maps/`: fresh instances from the generator (the `[aggregate]` sets,
//!    their seeds mixed with the round number; never the test sets, and the
//!    leak check covers them);
//! 2. `rollouts.json` + `configs/`: the model in paper mode on every instance;
//!    every `check_every` steps the expert (EECBS w = 1.2 from the current
//!    positions, LaCAM when EECBS runs out of time) solves from the current
//!    configuration, and the window since the last check is judged
//!    ([`Trigger`]). A triggered window stores two configurations with the
//!    expert's plan from each, as instance files (`configs/NNNN.map/.scen`)
//!    and solutions: the one where the window began (what the expert would
//!    have done) and the one where it ended (how to recover);
//! 3. `dataset/`: the first `record_steps` steps of each of those plans as
//!    samples;
//! 4. `train/`: training from the last round's best weights on the base
//!    dataset and every round's so far, repeats of known samples left out;
//! 5. `round.json`: what the round did (the manifest's record of it).
//!
//! `OUT/aggregate/manifest.json` lists every finished round.
//!
//! With `rollout = "sessions"` step 2 rolls the model out in all-day
//! operation instead ([`sessions`]): the fleet session in `shielded`, each
//! robot given a new goal as it reaches one, windows judged by throughput
//! and robots held up.

mod episodes;
mod sessions;

use crate::core::formats::folder::{list_instances, solution_path};
use crate::core::formats::{map::write_map, scen::write_scen};
use crate::core::generator::{mix_seed, scenario_for, SetSpec};
use crate::core::{Cell, Coord, Instance, IoError, Solution};
use crate::pipeline::label::Expert;
use crate::pipeline::PipelineError;
use crate::planner::{Mode, PlanSettings};
use crate::policy::train::dataset::{build, sources, DatasetOptions, Manifest};
use crate::policy::train::trainer::{run as train, EpochLog, RunOptions, BEST_MODEL};
use crate::policy::train::TrainConfig;
use crate::policy::{ModelFile, Precision, TorchPolicy};
use crate::solvers::eecbs::EecbsConfig;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// `[aggregate]` of a pipeline config.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct AggregateConfig {
    /// Rounds after the first training; 0 turns aggregation off.
    pub rounds: usize,
    /// The fresh instances of a round: these sets, each seed mixed with the
    /// round number so every round meets new maps.
    pub maps: Vec<SetSpec>,
    /// Steps between two expert checks of a rollout.
    pub check_every: usize,
    /// A window whose rollout cost more than this share of the expert's own
    /// progress over it is a cost jump (0.25: a quarter of the robot-steps wasted).
    pub cost_jump: f64,
    /// Steps of each expert plan recorded as samples.
    pub record_steps: usize,
    /// Seconds the expert has per configuration (EECBS), and again for LaCAM
    /// when EECBS runs out of them.
    pub expert_seconds: f64,
    /// The most triggered windows labelled per rollout (a rollout that
    /// wanders for 200 steps should not fill a round on its own).
    pub max_windows_per_rollout: usize,
    /// Training per round, from the last round's best weights.
    pub epochs: usize,
    pub learning_rate: f64,
    /// What a round rolls out on its instances: one-shot episodes, or sessions.
    pub rollout: RolloutKind,
    /// Sessions: steps of each rollout.
    pub session_steps: usize,
    /// Sessions: a window reaching fewer goals than (1 − this) × the mean of
    /// the earlier windows is a throughput drop.
    pub throughput_drop: f64,
    /// Sessions: a window in which at least this share of the robots heading
    /// for one goal throughout came at most half its steps nearer is delayed.
    pub delayed_share: f64,
}

/// What the rounds roll the model out in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RolloutKind {
    /// One-shot plans in paper mode, every robot to its goal.
    #[default]
    Episodes,
    /// Fleet sessions in `shielded`, each robot given its next goal as it
    /// reaches one (the instance gives the starts and first goals).
    Sessions,
}

impl Default for AggregateConfig {
    fn default() -> Self {
        AggregateConfig {
            rounds: 0,
            maps: Vec::new(),
            check_every: 16,
            cost_jump: 0.25,
            record_steps: 16,
            expert_seconds: 5.0,
            max_windows_per_rollout: 6,
            epochs: 2,
            learning_rate: 3e-4,
            rollout: RolloutKind::Episodes,
            session_steps: 256,
            throughput_drop: 0.2,
            delayed_share: 0.25,
        }
    }
}

impl AggregateConfig {
    pub fn check(&self) -> Result<(), String> {
        if self.rounds > 0 && self.maps.is_empty() {
            return Err("[aggregate] rounds need [[aggregate.maps]] to roll out on".into());
        }
        if self.check_every == 0 || self.record_steps == 0 || self.epochs == 0 {
            return Err("[aggregate] check_every, record_steps and epochs must be positive".into());
        }
        if !(self.cost_jump >= 0.0 && self.cost_jump.is_finite()) {
            return Err(format!("[aggregate] cost_jump must be a share >= 0, got {}", self.cost_jump));
        }
        if !(self.expert_seconds > 0.0 && self.expert_seconds.is_finite()) {
            return Err(format!("[aggregate] expert_seconds must be positive, got {}", self.expert_seconds));
        }
        if self.rollout == RolloutKind::Sessions && self.session_steps < self.check_every {
            return Err("[aggregate] session_steps must cover at least one check_every window".into());
        }
        let share = |x: f64| (0.0..=1.0).contains(&x);
        if !share(self.throughput_drop) || !share(self.delayed_share) {
            return Err("[aggregate] throughput_drop and delayed_share are shares in [0, 1]".into());
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err(format!("[aggregate] learning_rate must be positive, got {}", self.learning_rate));
        }
        Ok(())
    }
}

/// Why a window of a rollout was labelled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Trigger {
    /// The sum of distances to the goals grew over the window.
    Regression,
    /// It stayed where it was (and not every robot is home).
    Stall,
    /// The expert's cost from the end of the window exceeds its cost from
    /// the start less its own progress by more than `cost_jump` of that progress.
    CostJump,
    /// The rollout hit its step limit with robots away from their goals.
    ShortOfGoal,
    /// Sessions: the window reached markedly fewer goals than the earlier ones.
    ThroughputDrop,
    /// Sessions: many robots came at most half the window nearer their goal.
    Delayed,
}

/// Counts per trigger (a window may have several; each counts).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerCounts {
    pub regression: usize,
    pub stall: usize,
    pub cost_jump: usize,
    pub short_of_goal: usize,
    #[serde(default)]
    pub throughput_drop: usize,
    #[serde(default)]
    pub delayed: usize,
}

impl TriggerCounts {
    fn add(&mut self, t: Trigger) {
        match t {
            Trigger::Regression => self.regression += 1,
            Trigger::Stall => self.stall += 1,
            Trigger::CostJump => self.cost_jump += 1,
            Trigger::ShortOfGoal => self.short_of_goal += 1,
            Trigger::ThroughputDrop => self.throughput_drop += 1,
            Trigger::Delayed => self.delayed += 1,
        }
    }

    fn merge(&mut self, o: &TriggerCounts) {
        self.regression += o.regression;
        self.stall += o.stall;
        self.cost_jump += o.cost_jump;
        self.short_of_goal += o.short_of_goal;
        self.throughput_drop += o.throughput_drop;
        self.delayed += o.delayed;
    }
}

/// What the rollouts of one round found (`rollouts.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RolloutReport {
    pub model: PathBuf,
    pub model_id: String,
    pub rollouts: usize,
    /// Rollouts that got every robot home within the step limit.
    pub all_home: usize,
    /// Robots home at the end, over robots (episodes).
    pub robots_home_share: f64,
    /// Goals reached over every rollout (sessions).
    #[serde(default)]
    pub goals_reached: usize,
    /// Sessions: the share of robots delayed (heading for one goal and
    /// coming at most half the window nearer), over every window judged.
    #[serde(default)]
    pub delayed_share: f64,
    pub checks: usize,
    /// Windows with at least one trigger, up to `max_windows_per_rollout`
    /// per rollout (the ones labelled; later ones are not judged further).
    pub windows_triggered: usize,
    /// The triggers of those windows.
    pub triggers: TriggerCounts,
    /// Configurations written with an expert plan.
    pub configurations: usize,
    /// Checks where neither EECBS nor LaCAM found a plan in time.
    pub expert_failures: usize,
    pub seconds: f64,
}

/// `round.json`: one round as the manifest records it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoundRecord {
    pub round: usize,
    pub instances: usize,
    pub rollouts: RolloutReport,
    /// Samples of this round's dataset (before repeats are left out in training).
    pub new_samples: u64,
    pub model: PathBuf,
    pub best_epoch: Option<usize>,
    /// The best epoch's log: validation loss and accuracy on held-out maps.
    pub validation: Option<EpochLog>,
    pub seconds: f64,
}

/// What the aggregation needs from the rest of the pipeline.
pub struct Context<'a> {
    pub out: &'a Path,
    pub config: &'a AggregateConfig,
    pub train: &'a TrainConfig,
    pub dataset: &'a DatasetOptions,
    /// The base dataset (stage 3).
    pub base_dataset: &'a Path,
    /// The model of the first training.
    pub base_model: &'a Path,
    /// The expert's w (the pipeline's `[expert]`).
    pub suboptimality: f64,
    /// Inference precision of the rollouts (the pipeline's `[eval]`).
    pub precision: Precision,
    /// Whether an instance is also a test instance (the leak check).
    pub is_test_instance: &'a dyn Fn(&Instance) -> bool,
    /// A wall-clock end (`himap finetune`'s budget): a round is not started
    /// when the last one would not fit before it, and a round's training
    /// stops its epochs there. None: every round runs in full.
    pub deadline: Option<Instant>,
}

/// What the rounds left: every finished round's record, in order, and the
/// model of the last (the base model when none ran).
pub struct Rounds {
    pub model: PathBuf,
    pub records: Vec<RoundRecord>,
}

/// Runs every round not done yet (up to the deadline, if any).
pub fn run_rounds(ctx: &Context<'_>, say: &mut dyn FnMut(String)) -> Result<Rounds, PipelineError> {
    ctx.config.check().map_err(PipelineError::Aggregate)?;
    let root = ctx.out.join("aggregate");
    let mut model = ctx.base_model.to_path_buf();
    let mut datasets = Vec::new();
    let mut records = Vec::new();
    for round in 1..=ctx.config.rounds {
        let dir = root.join(format!("round-{round:02}"));
        let record_path = dir.join("round.json");
        let record = match read_json::<RoundRecord>(&record_path) {
            Some(r) => {
                say(format!("aggregate: round {round} already done"));
                r
            }
            None => {
                let left = ctx.deadline.map(|d| d.saturating_duration_since(Instant::now()).as_secs_f64());
                let last = records.last().map(|r: &RoundRecord| r.seconds);
                if let Some(left) = left.filter(|&left| left <= 0.0 || last.is_some_and(|l| l > left)) {
                    say(format!(
                        "aggregate: {left:.0} s of the budget left, not enough for round {round}; stopping after {}",
                        round - 1
                    ));
                    break;
                }
                let Some(r) = run_round(ctx, round, &dir, &model, &datasets, say)? else {
                    say(format!(
                        "aggregate: the budget ended during round {round}'s rollouts; stopping after {} \
                         (a rerun with more budget resumes the round from its rollouts)",
                        round - 1
                    ));
                    break;
                };
                write_json(&record_path, &r)?;
                r
            }
        };
        if record.new_samples > 0 {
            datasets.push(dir.join("dataset"));
        }
        model = record.model.clone();
        records.push(record);
    }
    if !records.is_empty() {
        write_json(&root.join("manifest.json"), &serde_json::json!({ "rounds": records }))?;
    }
    Ok(Rounds { model, records })
}

/// One round: instances, rollouts and labels, its dataset, training. None
/// when the deadline passed before its training could start.
fn run_round(
    ctx: &Context<'_>,
    round: usize,
    dir: &Path,
    model: &Path,
    earlier: &[PathBuf],
    say: &mut dyn FnMut(String),
) -> Result<Option<RoundRecord>, PipelineError> {
    let started = Instant::now();
    // 1. Fresh instances.
    let mut folders = Vec::new();
    for set in &ctx.config.maps {
        let set = SetSpec { seed: mix_seed(set.seed, 1000 + round as u64), ..set.clone() };
        let root = dir.join("maps").join(set.folder_name());
        folders.extend(crate::pipeline::generate_once(&set, &root)?.1);
    }
    let mut instances = Vec::new();
    for folder in &folders {
        for files in list_instances(folder)? {
            let instance = files.load(None)?;
            if (ctx.is_test_instance)(&instance) {
                return Err(PipelineError::Leak(files.scen));
            }
            instances.push(instance);
        }
    }
    let count = instances.len();

    // 2. Rollouts and expert labels.
    let report_path = dir.join("rollouts.json");
    let configs = dir.join("configs");
    let solutions = dir.join("solutions");
    let report = match read_json::<RolloutReport>(&report_path) {
        Some(r) => r,
        None => {
            let _ = std::fs::remove_dir_all(&configs);
            let _ = std::fs::remove_dir_all(&solutions);
            std::fs::create_dir_all(&configs).map_err(IoError::at(&configs))?;
            let r = roll_out(ctx, model, instances, &configs, &solutions)?;
            write_json(&report_path, &r)?;
            r
        }
    };
    let outcome = match ctx.config.rollout {
        RolloutKind::Episodes => format!("{} all home", report.all_home),
        RolloutKind::Sessions => {
            format!("{} goals reached, {:.3} of robots delayed", report.goals_reached, report.delayed_share)
        }
    };
    say(format!(
        "aggregate: round {round}: {} rollouts, {outcome}, {} windows triggered ({:?}), {} configurations labelled, {:.0} s",
        report.rollouts, report.windows_triggered, report.triggers, report.configurations, report.seconds
    ));

    if report.configurations == 0 {
        // A round whose rollouts went well has nothing to teach.
        say(format!("aggregate: round {round}: nothing to label; the model stays as it was"));
        return Ok(Some(RoundRecord {
            round,
            instances: count,
            rollouts: report,
            new_samples: 0,
            model: model.to_path_buf(),
            best_epoch: None,
            validation: None,
            seconds: started.elapsed().as_secs_f64(),
        }));
    }

    // 3. The round's dataset.
    let dataset = dir.join("dataset");
    let options = DatasetOptions { record_steps: Some(ctx.config.record_steps), ..ctx.dataset.clone() };
    let manifest = match Manifest::load(&dataset) {
        Ok(m) if m.options == options => m,
        _ => build(&sources(std::slice::from_ref(&configs), &solutions)?, &options, &dataset)?,
    };
    say(format!("aggregate: round {round}: {} new samples", manifest.samples));

    // 4. Training on everything so far, from the last weights, if the budget
    // has time left for any (the data stays on disk for a resumed run).
    if ctx.deadline.is_some_and(|d| Instant::now() >= d) {
        return Ok(None);
    }
    let train_dir = dir.join("train");
    let config = TrainConfig {
        epochs: ctx.config.epochs,
        learning_rate: ctx.config.learning_rate,
        lr_decay_every: ctx.config.epochs,
        init_model: Some(model.to_path_buf()),
        time_budget_minutes: ctx.deadline.map(|d| d.saturating_duration_since(Instant::now()).as_secs_f64() / 60.0),
        ..ctx.train.clone()
    };
    let mut extra = earlier.to_vec();
    extra.push(dataset);
    let opts = RunOptions {
        dataset: ctx.base_dataset.to_path_buf(),
        extra_datasets: extra,
        out: train_dir.clone(),
        model_tag: format!("-r{round}"),
        resume: true,
        progress: false,
    };
    let summary = train(&config, &opts, |log| {
        say(format!(
            "aggregate: round {round}: epoch {} val accuracy {:.4} loss {:.4} ({:.0} s)",
            log.epoch,
            log.val_accuracy.unwrap_or(f64::NAN),
            log.val_loss.unwrap_or(f64::NAN),
            log.seconds
        ))
    })?;
    let validation = summary.best_epoch.and_then(|e| summary.history.get(e - 1).cloned());
    Ok(Some(RoundRecord {
        round,
        instances: count,
        rollouts: report,
        new_samples: manifest.samples,
        model: train_dir.join(BEST_MODEL),
        best_epoch: summary.best_epoch,
        validation,
        seconds: started.elapsed().as_secs_f64(),
    }))
}

/// One configuration and the expert's plan from it, found by a rollout.
struct Labelled {
    instance: Instance,
    plan: Solution,
}

/// One rollout's findings.
#[derive(Default)]
struct Found {
    labelled: Vec<Labelled>,
    all_home: bool,
    robots: usize,
    home: usize,
    goals_reached: usize,
    /// Sessions: robots heading for one goal over judged windows, and those delayed.
    heading: usize,
    delayed: usize,
    checks: usize,
    windows_triggered: usize,
    triggers: TriggerCounts,
    expert_failures: usize,
}

fn roll_out(
    ctx: &Context<'_>,
    model: &Path,
    instances: Vec<Instance>,
    configs: &Path,
    solutions: &Path,
) -> Result<RolloutReport, PipelineError> {
    let started = Instant::now();
    let file = ModelFile::load(model)?;
    let options = PlanSettings::default().for_mode(Mode::Himap).expect("paper mode steps");
    let seconds = Duration::from_secs_f64(ctx.config.expert_seconds);
    let eecbs = EecbsConfig { suboptimality: ctx.suboptimality, time_limit: seconds, ..Default::default() };
    let expert = Expert::EecbsThenLacam { eecbs, lacam_time: seconds };
    let expert = |i: &Instance| expert.plan(i).ok();
    let threads = match ctx.train.threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    let (precision, config) = (ctx.precision, ctx.config);
    let session_rules = sessions::SessionRollout {
        steps: config.session_steps,
        check_every: config.check_every,
        throughput_drop: config.throughput_drop,
        delayed_share: config.delayed_share,
        max_windows: config.max_windows_per_rollout,
    };
    let found: Vec<Result<Found, String>> = pool.install(|| {
        instances
            .into_par_iter()
            .enumerate()
            .map_init(
                || {
                    // One network per worker thread, one libtorch thread each.
                    crate::policy::torch::set_threads(1);
                    TorchPolicy::new(&file, precision)
                },
                |policy, (i, instance)| match config.rollout {
                    RolloutKind::Episodes => {
                        episodes::rollout(Arc::new(instance), policy, &options, config, &expert, i as u64)
                            .map_err(|e| e.to_string())
                    }
                    RolloutKind::Sessions => sessions::rollout(&instance, policy, session_rules, &expert, i as u64),
                },
            )
            .collect()
    });
    let mut report =
        RolloutReport { model: model.to_path_buf(), model_id: file.meta.model_id.clone(), ..RolloutReport::default() };
    let (mut robots, mut home, mut heading, mut delayed) = (0, 0, 0, 0);
    let mut written = 0usize;
    for f in found {
        let f = f.map_err(PipelineError::Aggregate)?;
        report.rollouts += 1;
        report.all_home += f.all_home as usize;
        robots += f.robots;
        home += f.home;
        report.goals_reached += f.goals_reached;
        heading += f.heading;
        delayed += f.delayed;
        report.checks += f.checks;
        report.windows_triggered += f.windows_triggered;
        report.triggers.merge(&f.triggers);
        report.expert_failures += f.expert_failures;
        for l in f.labelled {
            write_configuration(configs, solutions, &format!("{written:05}"), &l)?;
            written += 1;
        }
    }
    report.configurations = written;
    report.robots_home_share = if robots > 0 { home as f64 / robots as f64 } else { 0.0 };
    report.delayed_share = if heading > 0 { delayed as f64 / heading as f64 } else { 0.0 };
    report.seconds = started.elapsed().as_secs_f64();
    Ok(report)
}

/// The instance of robots on `at` heading for `goals` on `instance`'s map
/// (None if one cannot reach its goal, which a valid rollout never produces).
fn configuration(instance: &Instance, at: &[Cell], goals: &[Cell]) -> Option<Instance> {
    let g = instance.grid();
    let pairs: Vec<(Coord, Coord)> = at.iter().zip(goals).map(|(&p, &q)| (g.coord(p), g.coord(q))).collect();
    Instance::new(instance.shared_grid().clone(), &pairs).ok()
}

/// Writes one labelled configuration as `configs/NAME.map/.scen` and its
/// plan where `sources` looks for it.
fn write_configuration(configs: &Path, solutions: &Path, name: &str, l: &Labelled) -> Result<(), PipelineError> {
    let g = l.instance.grid();
    let pairs: Vec<(Coord, Coord)> =
        l.instance.starts().iter().zip(l.instance.goals()).map(|(&s, &q)| (g.coord(s), g.coord(q))).collect();
    let map = configs.join(format!("{name}.map"));
    std::fs::write(&map, write_map(g)).map_err(IoError::at(&map))?;
    let scen = configs.join(format!("{name}.scen"));
    std::fs::write(&scen, write_scen(&scenario_for(g, &format!("{name}.map"), &pairs))).map_err(IoError::at(&scen))?;
    let solution = solution_path(solutions, configs, name);
    if let Some(parent) = solution.parent() {
        std::fs::create_dir_all(parent).map_err(IoError::at(parent))?;
    }
    std::fs::write(&solution, format!("# solver=aggregation expert\n{}", l.plan.to_text()))
        .map_err(IoError::at(&solution))?;
    Ok(())
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Option<T> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), PipelineError> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(IoError::at(parent))?;
    }
    std::fs::write(path, serde_json::to_string_pretty(value)?).map_err(IoError::at(path))?;
    Ok(())
}
