//! Training pipeline tests: dataset round trip and manifest, symmetry
//! augmentation against the encoder, train/serve parity with the planner's
//! live encoding, a tiny model overfitting a tiny dataset, and checkpoints that
//! reload to identical outputs.

mod common;

use common::paper;
use himap::core::distance::GoalDistances;
use himap::core::formats::{map::write_map, scen::write_scen};
use himap::core::generator::{generate_agents, generate_map, map_rng, scenario_for, scenario_rng, MapStyle};
use himap::core::{Action, Cell, Instance, PlanMetrics, Solution};
use himap::planner::{Episode, PlannerOptions};
use himap::policy::observation::{Encoder, ObservationBatch, ObservationKind, ObservationSpec, World};
use himap::policy::train::augment::Symmetry;
use himap::policy::train::checkpoint::Checkpoint;
use himap::policy::train::dataset::{build, encode_solution, read_all, sources, DatasetOptions, Samples};
use himap::policy::train::loader::{fill_batch, unpack_sample, Batch, Dataset};

use himap::policy::train::trainer::{run, RunOptions, Trainer, BEST_MODEL, CHECKPOINT, LOG};
use himap::policy::train::{LossKind, TrainConfig};
use himap::policy::{BatchPolicy, ModelFile, Precision, TorchPolicy};
use himap::solvers::lacam;
use std::path::{Path, PathBuf};
use std::sync::Arc;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("himap-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `maps` random maps × `agents` counts as `himap generate` writes them under
/// `root/set/agents-NNN/`, each solved by LaCAM into `root/solutions` in the
/// expert's layout. Returns the instance folders.
fn tiny_set(root: &Path, size: u32, maps: u32, agents: &[usize], seed: u64) -> Vec<PathBuf> {
    tiny_set_with(root, size, maps, agents, seed, false)
}

/// Like [`tiny_set`]; with `one_map`, every scenario is drawn on map 0 (a
/// fine-tuning set: one floor, many scenarios).
fn tiny_set_with(root: &Path, size: u32, maps: u32, agents: &[usize], seed: u64, one_map: bool) -> Vec<PathBuf> {
    let set = root.join("set");
    let mut folders = Vec::new();
    for &k in agents {
        let dir = set.join(format!("agents-{k:03}"));
        std::fs::create_dir_all(&dir).unwrap();
        folders.push(dir);
    }
    for m in 0..maps {
        let map_index = if one_map { 0 } else { m as u64 };
        let grid = generate_map(size, 0.2, MapStyle::Connected, &mut map_rng(seed, map_index)).unwrap();
        let name = format!("{m:03}");
        for &k in agents {
            let pairs = generate_agents(&grid, k, &mut scenario_rng(seed, m as u64, k as u64)).unwrap();
            let dir = set.join(format!("agents-{k:03}"));
            std::fs::write(dir.join(format!("{name}.map")), write_map(&grid)).unwrap();
            let scen = scenario_for(&grid, &format!("{name}.map"), &pairs);
            std::fs::write(dir.join(format!("{name}.scen")), write_scen(&scen)).unwrap();
            let instance = Instance::new(Arc::new(grid.clone()), &pairs).unwrap();
            let solution = lacam::solve(&instance, 0, &himap::solvers::Budget::seconds(10.0)).unwrap();
            let out = root.join("solutions").join("set").join(format!("agents-{k:03}"));
            std::fs::create_dir_all(&out).unwrap();
            std::fs::write(out.join(format!("{name}.solution")), format!("# solver=lacam\n{}", solution.to_text()))
                .unwrap();
        }
    }
    folders
}

/// `temp(name)` holding a [`tiny_set`] labelled and built into `root/ds`
/// (view 9, no augmentation). Returns the root and the dataset folder.
fn tiny_dataset(name: &str, size: u32, maps: u32, agents: &[usize], seed: u64) -> (PathBuf, PathBuf) {
    let root = temp(name);
    let folders = tiny_set(&root, size, maps, agents, seed);
    let ds = root.join("ds");
    build(&sources(&folders, &root.join("solutions")).unwrap(), &options(9, false), &ds).unwrap();
    (root, ds)
}

/// A fresh run on `dataset` into `out`, without progress bars.
fn fresh_run(dataset: &Path, out: PathBuf) -> RunOptions {
    RunOptions {
        dataset: dataset.to_path_buf(),
        extra_datasets: Vec::new(),
        model_tag: String::new(),
        out,
        resume: false,
        progress: false,
    }
}

fn options(view: usize, augment: bool) -> DatasetOptions {
    DatasetOptions { view, augment, shard_samples: 50, threads: 2, expert: "lacam (test)".into(), ..Default::default() }
}

/// Every agent's cell at `t`.
fn configuration(instance: &Instance, solution: &Solution, t: usize) -> Vec<Cell> {
    let g = instance.grid();
    (0..instance.num_agents()).map(|a| g.cell(solution.position(a, t).unwrap()).unwrap()).collect()
}

fn load(folder: &Path, solutions: &Path, case: &str) -> (Instance, Solution) {
    let files =
        sources(&[folder.to_path_buf()], solutions).unwrap().into_iter().find(|s| s.files.name == case).unwrap();
    let instance = files.files.load(None).unwrap();
    let solution = Solution::parse(&std::fs::read_to_string(&files.solution).unwrap()).unwrap();
    (instance, solution)
}

#[test]
fn dataset_round_trips_and_counts_samples() {
    let root = temp("roundtrip");
    let folders = tiny_set(&root, 10, 3, &[3, 5], 11);
    // One instance the expert "failed": its solution file is missing.
    std::fs::remove_file(root.join("solutions/set/agents-005/002.solution")).unwrap();
    let opts = options(9, false);
    let m = build(&sources(&folders, &root.join("solutions")).unwrap(), &opts, &root.join("ds")).unwrap();
    assert_eq!((m.instances_total, m.instances_solved, m.instances_unsolved), (6, 5, 1));
    assert!((m.unsolved_share - 1.0 / 6.0).abs() < 1e-12);
    assert!(m.shards.len() > 1, "small shards: {:?}", m.shards);
    let (back_manifest, stored) = read_all(&root.join("ds")).unwrap();
    assert_eq!(back_manifest, m);
    // The same samples, encoded directly in memory, instance by instance.
    let mut expected = Samples::new(paper(9));
    let mut encoder = Encoder::new(paper(9)).unwrap();
    let all = sources(&folders, &root.join("solutions")).unwrap();
    for (i, s) in all.iter().enumerate() {
        if let Ok(text) = std::fs::read_to_string(&s.solution) {
            let instance = s.files.load(None).unwrap();
            let solution = Solution::parse(&text).unwrap();
            let before = expected.len();
            encode_solution(&instance, &solution, &opts, i as u32, &mut encoder, &mut expected);
            // One sample per (agent, step before its arrival): the sum of costs.
            let metrics = PlanMetrics::compute(&instance, &solution, None);
            assert_eq!((expected.len() - before) as u64, metrics.sum_of_costs);
            assert_eq!(m.instances[i].samples, metrics.sum_of_costs);
        }
    }
    assert_eq!(stored, expected);
    assert_eq!(m.samples as usize, stored.len());
    let mut counts = [0u64; 5];
    for &a in &stored.actions {
        counts[a as usize] += 1;
    }
    assert_eq!(counts, m.action_counts);
    // Unpacking gives the encoder's f32 values back.
    let (instance, solution) = load(&folders[0], &root.join("solutions"), "000");
    let mut batch = ObservationBatch::new(paper(9));
    let positions = configuration(&instance, &solution, 0);
    let world = World { targets: &instance, positions: &positions, drawn_as_obstacles: &[] };
    encoder.encode(&world, &[0, 1, 2], &mut batch);
    for row in 0..3 {
        let (map, vector, action) = unpack_sample(&stored, row);
        assert_eq!(stored.origin(row), [0, row as u32, 0, 0]);
        assert_eq!(map, batch.map(row));
        assert_eq!(vector, batch.vector(row));
        let next = solution.position(row, 1).unwrap();
        assert_eq!(
            Some(Action::from_index(action as usize).unwrap()),
            Action::between(solution.position(row, 0).unwrap(), next)
        );
    }
    // Loader batches hold the same rows.
    let data = Dataset::load(&root.join("ds")).unwrap();
    let mut b = Batch::default();
    let table = bit_table_for_test();
    fill_batch(&data, &[2, 0], &table, &mut b);
    assert_eq!(&b.maps[..324], unpack_sample(&stored, 2).0.as_slice());
    assert_eq!(b.actions, vec![stored.actions[2] as i64, stored.actions[0] as i64]);
    let _ = std::fs::remove_dir_all(&root);
}

fn bit_table_for_test() -> [[f32; 8]; 256] {
    let mut t = [[0f32; 8]; 256];
    for (b, row) in t.iter_mut().enumerate() {
        for (k, x) in row.iter_mut().enumerate() {
            *x = ((b >> k) & 1) as f32;
        }
    }
    t
}

#[test]
fn split_by_map_keeps_every_map_on_one_side() {
    let root = temp("split");
    let folders = tiny_set(&root, 8, 5, &[2, 3], 5);
    build(&sources(&folders, &root.join("solutions")).unwrap(), &options(9, false), &root.join("ds")).unwrap();
    let data = Dataset::load(&root.join("ds")).unwrap();
    let (train, valid) = data.split_held_out(0.2, 3);
    assert_eq!(train.len() + valid.len(), data.len());
    assert!(!valid.is_empty() && !train.is_empty());
    let maps = |idx: &[u32]| {
        idx.iter().map(|&i| data.map_of(i as usize).to_string()).collect::<std::collections::BTreeSet<_>>()
    };
    let (tm, vm) = (maps(&train), maps(&valid));
    assert!(tm.is_disjoint(&vm));
    // The same map in two agent-count folders is one map: 5 maps in all, 1 held out.
    assert_eq!((tm.len(), vm.len()), (4, 1));
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_single_map_dataset_is_split_by_instance() {
    let root = temp("split-one-map");
    let folders = tiny_set_with(&root, 8, 10, &[2], 6, true);
    build(&sources(&folders, &root.join("solutions")).unwrap(), &options(9, false), &root.join("ds")).unwrap();
    let data = Dataset::load(&root.join("ds")).unwrap();
    let (train, valid) = data.split_held_out(0.2, 3);
    assert_eq!(train.len() + valid.len(), data.len());
    assert!(!valid.is_empty() && !train.is_empty(), "one map must not put everything on one side");
    let instances = |idx: &[u32]| {
        idx.iter().map(|&i| data.samples.origin(i as usize)[0]).collect::<std::collections::BTreeSet<_>>()
    };
    let (ti, vi) = (instances(&train), instances(&valid));
    assert!(ti.is_disjoint(&vi));
    assert_eq!((ti.len(), vi.len()), (8, 2));
    let _ = std::fs::remove_dir_all(&root);
}

/// Aggregated data joins the base dataset without its repeats: the base
/// again adds nothing, a dataset of other instances adds everything, and its
/// samples keep pointing at their own instances.
#[test]
fn aggregated_datasets_join_without_repeats() {
    let root = temp("load-with");
    let base = tiny_set(&root.join("a"), 10, 2, &[4], 41);
    let more = tiny_set(&root.join("b"), 10, 2, &[4], 42);
    let opts = options(9, false);
    build(&sources(&base, &root.join("a/solutions")).unwrap(), &opts, &root.join("ds-a")).unwrap();
    build(&sources(&more, &root.join("b/solutions")).unwrap(), &opts, &root.join("ds-b")).unwrap();
    let a = Dataset::load(&root.join("ds-a")).unwrap();
    let b = Dataset::load(&root.join("ds-b")).unwrap();
    let (same, left_out) = Dataset::load_with(&root.join("ds-a"), &[root.join("ds-a")]).unwrap();
    assert_eq!((same.len(), left_out), (a.len(), a.len()));
    let (joined, left_out) = Dataset::load_with(&root.join("ds-a"), &[root.join("ds-b")]).unwrap();
    assert_eq!(left_out, 0, "other maps, other samples");
    assert_eq!(joined.len(), a.len() + b.len());
    assert_eq!(joined.manifest.instances.len(), a.manifest.instances.len() + b.manifest.instances.len());
    for i in 0..b.len() {
        let j = a.len() + i;
        assert_eq!(joined.map_of(j), b.map_of(i));
        assert_eq!(joined.samples.packed_map(j), b.samples.packed_map(i));
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn augmented_samples_equal_the_encoding_of_the_transformed_world() {
    augmented_samples_match(ObservationKind::Paper);
}

/// The shorter-move channels are permuted with the moves (a quarter turn
/// makes "down" planes "right" planes), which only this comparison checks.
#[test]
fn augmented_cost_to_go_samples_equal_the_encoding_of_the_transformed_world() {
    augmented_samples_match(ObservationKind::CostToGo);
}

/// The others'-moves channels are a second group of move planes.
#[test]
fn augmented_traffic_samples_equal_the_encoding_of_the_transformed_world() {
    augmented_samples_match(ObservationKind::Traffic);
}

fn augmented_samples_match(kind: ObservationKind) {
    let spec = ObservationSpec::new(kind, 11).unwrap();
    let root = temp(&format!("augment-{kind}"));
    let folders = tiny_set(&root, 9, 1, &[6], 21);
    let opts = DatasetOptions { observation: kind, ..options(11, true) };
    let solutions = root.join("solutions");
    let m = build(&sources(&folders, &solutions).unwrap(), &opts, &root.join("ds")).unwrap();
    let (_, stored) = read_all(&root.join("ds")).unwrap();
    assert_eq!(m.samples as usize, stored.len());
    let (instance, solution) = load(&folders[0], &solutions, "000");
    assert_eq!(stored.len() as u64, 8 * PlanMetrics::compute(&instance, &solution, None).sum_of_costs);
    let arrival: Vec<usize> =
        PlanMetrics::compute(&instance, &solution, None).arrival.iter().map(|a| a.unwrap()).collect();
    let mut encoder = Encoder::new(spec).unwrap();
    let mut checked = [0usize; 8];
    for i in 0..stored.len() {
        let [_, agent, t, s] = stored.origin(i);
        let (agent, t, sym) = (agent as usize, t as usize, Symmetry::ALL[s as usize]);
        let (grid, to) = sym.grid(instance.grid());
        let positions: Vec<Cell> = configuration(&instance, &solution, t).into_iter().map(&to).collect();
        let goals: Vec<Cell> = instance.goals().iter().map(|&g| to(g)).collect();
        let finished: Vec<bool> = arrival.iter().map(|&a| a <= t).collect();
        let targets = GoalDistances::new(&grid, &goals);
        let world = World { targets: &targets, positions: &positions, drawn_as_obstacles: &finished };
        let mut batch = ObservationBatch::new(spec);
        encoder.encode(&world, &[agent], &mut batch);
        let (map, vector, action) = unpack_sample(&stored, i);
        assert_eq!(map, batch.map(0), "sample {i}, symmetry {s}");
        assert_eq!(vector, batch.vector(0), "sample {i}, symmetry {s}");
        let from = grid.coord(positions[agent]);
        let next = grid.coord(to(grid_cell(&instance, &solution, agent, t + 1)));
        assert_eq!(Action::between(from, next), Action::from_index(action as usize), "sample {i}, symmetry {s}");
        checked[s as usize] += 1;
    }
    assert!(checked.iter().all(|&c| c > 0 && c == checked[0]), "{checked:?}");
    let _ = std::fs::remove_dir_all(&root);
}

fn grid_cell(instance: &Instance, solution: &Solution, agent: usize, t: usize) -> Cell {
    instance.grid().cell(solution.position(agent, t).unwrap()).unwrap()
}

#[test]
fn symmetries_form_the_group_of_the_square() {
    for s in Symmetry::ALL {
        let moves: std::collections::BTreeSet<Action> = Action::MOVES.iter().map(|&a| s.action(a)).collect();
        assert_eq!(moves.len(), 4);
        assert_eq!(s.action(Action::Stay), Action::Stay);
    }
    // Rotation by 90°: down (row+1) becomes left... check one by hand: (1,0) -> (0,1).
    assert_eq!(Symmetry::ALL[1].action(Action::Down), Action::Right);
}

/// A stored observation equals the planner's live encoding of the same state:
/// an episode started from the expert's configuration at t (every agent on its
/// goal there has arrived for good) observes exactly the stored rows of step t.
#[test]
fn stored_observations_equal_the_planner_live_encoding() {
    stored_observations_match_live(ObservationKind::Paper);
}

#[test]
fn stored_cost_to_go_observations_equal_the_planner_live_encoding() {
    stored_observations_match_live(ObservationKind::CostToGo);
}

#[test]
fn stored_traffic_observations_equal_the_planner_live_encoding() {
    stored_observations_match_live(ObservationKind::Traffic);
}

fn stored_observations_match_live(kind: ObservationKind) {
    let spec = ObservationSpec::new(kind, 11).unwrap();
    let root = temp(&format!("parity-{kind}"));
    let folders = tiny_set(&root, 10, 2, &[6], 31);
    let solutions = root.join("solutions");
    let opts = DatasetOptions { observation: kind, ..options(11, false) };
    build(&sources(&folders, &solutions).unwrap(), &opts, &root.join("ds")).unwrap();
    let (manifest, stored) = read_all(&root.join("ds")).unwrap();
    let mut compared = 0;
    for (idx, case) in ["000", "001"].iter().enumerate() {
        let (instance, solution) = load(&folders[0], &solutions, case);
        let arrival: Vec<usize> =
            PlanMetrics::compute(&instance, &solution, None).arrival.iter().map(|a| a.unwrap()).collect();
        for t in 0..solution.horizon() {
            let config = configuration(&instance, &solution, t);
            let consistent =
                (0..instance.num_agents()).all(|a| (config[a] == instance.goals()[a]) == (arrival[a] <= t));
            if !consistent {
                continue;
            }
            let g = instance.grid();
            let pairs: Vec<_> =
                (0..instance.num_agents()).map(|a| (g.coord(config[a]), g.coord(instance.goals()[a]))).collect();
            let at_t = Arc::new(Instance::new(instance.shared_grid().clone(), &pairs).unwrap());
            let mut episode = Episode::new(at_t, PlannerOptions::default(), spec, 0).unwrap();
            let mut batch = ObservationBatch::new(spec);
            let rows = episode.observe(&mut batch);
            let acting = episode.acting_agents().to_vec();
            let stored_rows: Vec<usize> = (0..stored.len())
                .filter(|&i| {
                    let [inst, _, step, _] = stored.origin(i);
                    manifest.instances[inst as usize].scen.ends_with(format!("{case}.scen"))
                        && inst as usize == idx
                        && step as usize == t
                })
                .collect();
            assert_eq!(rows, stored_rows.len());
            for (row, &i) in stored_rows.iter().enumerate() {
                assert_eq!(stored.origin(i)[1] as usize, acting[row]);
                let (map, vector, _) = unpack_sample(&stored, i);
                assert_eq!(map, batch.map(row), "{case} t={t} agent {}", acting[row]);
                assert_eq!(vector, batch.vector(row));
                compared += 1;
            }
        }
    }
    assert!(compared > 20, "only {compared} rows compared");
    let _ = std::fs::remove_dir_all(&root);
}

fn tiny_config(epochs: usize) -> TrainConfig {
    TrainConfig {
        hidden: 32,
        loss: LossKind::CrossEntropy,
        learning_rate: 3e-3,
        lr_decay: 0.5,
        lr_decay_every: 40,
        epochs,
        batch_size: 32,
        seed: 1,
        validation_fraction: 0.0,
        threads: 1,
        keep_epoch_models: false,
        ..TrainConfig::default()
    }
}

fn all_rows(data: &Dataset) -> Batch {
    let mut b = Batch::default();
    let idx: Vec<u32> = (0..data.len() as u32).collect();
    fill_batch(data, &idx, &bit_table_for_test(), &mut b);
    b
}

/// A tiny model overfits a tiny dataset (≥ 95 % action accuracy), its saved
/// checkpoint reloads to identical outputs, and the best model file serves the
/// same logits through the planner's inference network.
#[test]
fn tiny_model_overfits_and_checkpoints_reload_identically() {
    let (root, ds) = tiny_dataset("overfit", 8, 2, &[3], 41);
    let out = root.join("run");
    let opts = fresh_run(&ds, out.clone());
    let config = tiny_config(150);
    let summary = run(&config, &opts, |_| {}).unwrap();
    let last = summary.history.last().unwrap();
    let data = Dataset::load(&ds).unwrap();
    assert!(data.len() >= 30, "{} samples", data.len());
    assert_eq!(summary.history.len(), 150);
    let lines = std::fs::read_to_string(out.join(LOG)).unwrap();
    assert_eq!(lines.lines().count(), 150);
    let parsed: serde_json::Value = serde_json::from_str(lines.lines().last().unwrap()).unwrap();
    assert_eq!(parsed["epoch"], 150);
    // Accuracy of the final weights over every sample, from the checkpoint.
    let ck = Checkpoint::load(&out.join(CHECKPOINT)).unwrap();
    let trainer = Trainer::from_checkpoint(&ck, Precision::F32, tch::Device::Cpu);
    let batch = all_rows(&data);
    let logits = trainer.logits(&batch).unwrap();
    let correct = (0..batch.rows)
        .filter(|&r| {
            let l = &logits[r * 5..r * 5 + 5];
            let best = (0..5).fold(0, |b, a| if l[a] > l[b] { a } else { b });
            best as i64 == batch.actions[r]
        })
        .count();
    let accuracy = correct as f64 / batch.rows as f64;
    assert!(accuracy >= 0.95, "accuracy {accuracy} (last epoch trained at {})", last.train_accuracy);
    // Reloading the checkpoint again gives identical outputs.
    let again =
        Trainer::from_checkpoint(&Checkpoint::load(&out.join(CHECKPOINT)).unwrap(), Precision::F32, tch::Device::Cpu);
    assert_eq!(again.logits(&batch).unwrap(), logits);
    // The best model file, served by the planner's inference network.
    let best = ModelFile::load(&out.join(BEST_MODEL)).unwrap();
    assert_eq!(best.meta.provenance["kind"], "trained");
    let best_epoch = summary.best_epoch.unwrap();
    let best_ck_logits = if best_epoch == 150 { Some(logits.clone()) } else { None };
    let mut policy = TorchPolicy::new(&best, Precision::F32);
    let mut obs = ObservationBatch::new(paper(9));
    for r in 0..batch.rows {
        let (m, v) = obs.push_zeroed();
        m.copy_from_slice(&batch.maps[r * 324..(r + 1) * 324]);
        v.copy_from_slice(&batch.vectors[r * 3..r * 3 + 3]);
    }
    let mut served = Vec::new();
    policy.logits(&obs, &mut served).unwrap();
    if let Some(expected) = best_ck_logits {
        let diff = served.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(diff < 1e-5, "served logits differ by {diff}");
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// An interrupted run resumes from its checkpoint: the log continues without
/// repeats and the result equals an uninterrupted run.
#[test]
fn training_resumes_after_interruption() {
    let (root, ds) = tiny_dataset("resume", 8, 2, &[3], 43);
    let straight = fresh_run(&ds, root.join("a"));
    let a = run(&tiny_config(4), &straight, |_| {}).unwrap();
    let split = fresh_run(&ds, root.join("b"));
    run(&tiny_config(2), &split, |_| {}).unwrap();
    // Without --resume an existing run is never overwritten.
    assert!(run(&tiny_config(4), &split, |_| {}).is_err());
    let b = run(&tiny_config(4), &RunOptions { resume: true, ..split }, |_| {}).unwrap();
    assert_eq!(b.history.len(), 4);
    assert_eq!(std::fs::read_to_string(root.join("b").join(LOG)).unwrap().lines().count(), 4);
    for (x, y) in a.history.iter().zip(&b.history) {
        assert_eq!(x.epoch, y.epoch);
        assert!((x.train_loss - y.train_loss).abs() < 1e-4, "{} vs {}", x.train_loss, y.train_loss);
    }
    let ma = ModelFile::load(&root.join("a").join(BEST_MODEL)).unwrap();
    let mb = ModelFile::load(&root.join("b").join(BEST_MODEL)).unwrap();
    let diff = ma
        .tensors
        .iter()
        .zip(&mb.tensors)
        .flat_map(|(x, y)| x.2.iter().zip(&y.2).map(|(p, q)| (p - q).abs()))
        .fold(0f32, f32::max);
    assert!(diff < 1e-4, "weights differ by {diff}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn mse_loss_and_bf16_train_too() {
    let (root, ds) = tiny_dataset("mse", 8, 2, &[3], 47);
    for precision in [Precision::F32, Precision::Bf16] {
        let config = TrainConfig { loss: LossKind::Mse, precision, learning_rate: 3e-3, ..tiny_config(15) };
        let out = root.join(format!("{precision:?}"));
        let s = run(&config, &fresh_run(&ds, out), |_| {}).unwrap();
        let (first, last) = (&s.history[0], s.history.last().unwrap());
        assert!(last.train_loss < first.train_loss, "{precision:?}: {} -> {}", first.train_loss, last.train_loss);
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// Issue 23: `finetune --minutes 5` ran 9 minutes because an epoch, once
/// started, ran to its end. With a budget of a second and an epoch of many
/// more (batches of one row, hidden 128), the epoch stops between batches:
/// one epoch in the history, fewer samples than the training set, and the
/// run back within a few seconds of its budget.
#[test]
fn a_time_budget_holds_within_an_epoch() {
    let (root, ds) = tiny_dataset("budget", 16, 12, &[8], 53);
    let budget_seconds = 1.0;
    let config =
        TrainConfig { hidden: 128, batch_size: 1, time_budget_minutes: Some(budget_seconds / 60.0), ..tiny_config(3) };
    let started = std::time::Instant::now();
    let s = run(&config, &fresh_run(&ds, root.join("run")), |_| {}).unwrap();
    let seconds = started.elapsed().as_secs_f64();
    assert_eq!(s.history.len(), 1, "no epoch starts after the budget");
    let trained = s.history[0].train_samples;
    assert!(
        trained > 0 && trained < s.train_samples as u64,
        "cut between batches: {trained} of {} samples",
        s.train_samples
    );
    // Loading, the validation pass and the checkpoint come on top; an epoch
    // of this set takes many times the budget.
    assert!(seconds < budget_seconds + 5.0, "{seconds:.1} s for a {budget_seconds} s budget");
    let _ = std::fs::remove_dir_all(&root);
}
