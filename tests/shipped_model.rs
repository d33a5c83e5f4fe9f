//! The shipped default model (models/himap-default.safetensors, cost-to-go observation): it loads as the
//! default of every command, fits the size budget, plans the shipped example
//! in every mode that uses it; and (slow, behind `scripts/test.sh --slow`) it
//! keeps the success rates recorded when it shipped, within a stated margin.

mod common;

use himap::core::formats::folder::{list_instances, load_instance};
use himap::core::validate;
use himap::planner::eval::{drive, Job};
use himap::planner::{Engine, EngineConfig, Episode, Mode, PlanSettings};
use himap::policy::{ModelFile, Precision, TorchPolicy, DEFAULT_MODEL};
use std::path::PathBuf;
use std::sync::Arc;

fn shipped() -> ModelFile {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_MODEL);
    ModelFile::load(&path).unwrap_or_else(|e| panic!("the shipped model {} must load: {e}", path.display()))
}

#[test]
fn the_shipped_model_loads_fits_the_budget_and_says_how_it_was_trained() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_MODEL);
    let bytes = std::fs::metadata(&path).unwrap().len();
    assert!(bytes <= 25 * 1024 * 1024, "{bytes} bytes: over the 25 MB budget");
    let file = shipped();
    assert_eq!(file.meta.provenance["kind"], "trained", "{:?}", file.meta.provenance);
    assert!(file.meta.provenance["expert"].as_str().unwrap_or("").contains("eecbs"));
}

/// The default model takes the cost-to-go observation; the paper model, kept
/// for the paper mode as the paper defines it, takes the paper's.
#[test]
fn both_shipped_models_load_with_their_observations() {
    use himap::policy::observation::ObservationKind;
    assert_eq!(shipped().meta.observation, ObservationKind::CostToGo);
    let paper = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/himap-paper.safetensors");
    let file = ModelFile::load(&paper).unwrap_or_else(|e| panic!("{} must load: {e}", paper.display()));
    assert_eq!(file.meta.observation, ObservationKind::Paper);
    assert_eq!(file.meta.provenance["kind"], "trained");
}

#[test]
fn the_shipped_model_plans_the_example_in_both_learned_modes() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let inst =
        Arc::new(load_instance(&root.join("examples/demo.map"), &root.join("examples/demo.scen"), None).unwrap());
    let file = shipped();
    let mut policy = TorchPolicy::new(&file, Precision::F32);
    for mode in [Mode::Shielded, Mode::Himap] {
        let mut ep = Episode::new(
            inst.clone(),
            PlanSettings::default().for_mode(mode).unwrap(),
            file.config().observation_spec(),
            1,
        )
        .unwrap();
        ep.run_with(&mut policy).unwrap();
        assert_eq!(validate(&inst, &ep.solution()), Ok(()), "{mode}");
        if mode == Mode::Shielded {
            assert!(ep.metrics().all_arrived(), "the shielded mode brings every agent home on the example");
        }
    }
}

/// Mean success over the first `first` instances of `folder`, seed 0.
fn success(dir: &std::path::Path, folder: &str, first: usize, mode: Mode) -> (f64, f64) {
    let file = shipped();
    let engine = Engine::start(
        TorchPolicy::factory(file, Precision::F32),
        EngineConfig { workers: 1, torch_threads: 2, ..Default::default() },
    )
    .unwrap();
    let jobs: Vec<Job> = list_instances(&dir.join(folder))
        .unwrap()
        .into_iter()
        .take(first)
        .enumerate()
        .map(|(id, f)| Job { id, instance: Arc::new(f.load(None).unwrap()), seed: 0 })
        .collect();
    let options = PlanSettings::default().for_mode(mode).expect("a stepped mode");
    let (mut rate, mut all, mut n) = (0.0, 0.0, 0.0);
    drive(Some(&engine), jobs, &options, 16, |job, ep, _, _| {
        assert_eq!(validate(&job.instance, &ep.solution()), Ok(()));
        let m = ep.metrics();
        rate += m.success_rate();
        all += if m.all_arrived() { 1.0 } else { 0.0 };
        n += 1.0;
    })
    .unwrap();
    (rate / n, all / n)
}

/// Recorded at ship time (the cost-to-go model of issue 15, BENCHMARKS.md
/// "The learned policy (issue 15)"): mean success rate and all-agents success
/// on the first 25 instances, seed 0, f32.
const RECORDED: [(&str, Mode, f64, f64); 4] = [
    ("agents-032", Mode::Himap, 0.9625, 0.44),
    ("agents-064", Mode::Himap, 0.8944, 0.04),
    ("agents-032", Mode::Shielded, 1.0, 1.0),
    ("agents-064", Mode::Shielded, 1.0, 1.0),
];
/// Allowed drop: sampling and float rounding move single runs, so the mean
/// success rate may fall by 0.02 and all-agents success by 0.08 (2 of 25).
const MARGIN: (f64, f64) = (0.02, 0.08);

#[test]
#[ignore = "slow: run with scripts/test.sh --slow"]
fn the_shipped_model_keeps_its_recorded_success() {
    let Some(dir) = common::dcc_benchmarks() else { return };
    for (folder, mode, rate, all) in RECORDED {
        let (r, a) = success(&dir, folder, 25, mode);
        eprintln!("{folder} {mode}: success {r:.4} (recorded {rate}), all-agents {a:.3} (recorded {all})");
        assert!(r >= rate - MARGIN.0, "{folder} {mode}: success {r:.4} fell below {rate} - {}", MARGIN.0);
        assert!(a >= all - MARGIN.1, "{folder} {mode}: all-agents {a:.3} fell below {all} - {}", MARGIN.1);
    }
}

/// Widened to the traffic observation (as the traffic recipe starts), the
/// shipped model computes what it did: the added channels weigh zero, so the
/// logits of a traffic encoding equal those of its cost-to-go prefix.
#[test]
fn the_shipped_model_widened_to_the_traffic_observation_keeps_its_logits() {
    use himap::core::distance::GoalDistances;
    use himap::policy::observation::{Encoder, ObservationBatch, ObservationKind, ObservationSpec, World};
    use himap::policy::BatchPolicy;
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let inst = load_instance(&root.join("examples/demo.map"), &root.join("examples/demo.scen"), None).unwrap();
    let file = shipped();
    let wide = file.widened(ObservationKind::Traffic).unwrap();
    assert_eq!(wide.config().observation, ObservationKind::Traffic);
    assert!(wide.widened(ObservationKind::CostToGo).is_err(), "no narrowing");
    let targets = GoalDistances::new(inst.grid(), inst.goals());
    let world = World { targets: &targets, positions: inst.starts(), drawn_as_obstacles: &[] };
    let agents: Vec<usize> = (0..inst.num_agents()).collect();
    let logits = |model: &ModelFile| {
        let spec: ObservationSpec = model.config().observation_spec();
        let mut batch = ObservationBatch::new(spec);
        Encoder::new(spec).unwrap().encode(&world, &agents, &mut batch);
        let mut out = Vec::new();
        TorchPolicy::new(model, Precision::F32).logits(&batch, &mut out).unwrap();
        (out, batch)
    };
    let ((narrow, _), (widened, batch)) = (logits(&file), logits(&wide));
    let others_moves = (0..batch.rows()).any(|row| {
        use himap::policy::observation::CH_OTHERS_MOVES;
        let plane = batch.view() * batch.view();
        batch.map(row)[CH_OTHERS_MOVES * plane..].contains(&1.0)
    });
    assert!(others_moves, "the example shows some robot another's wanted moves");
    assert_eq!(narrow.len(), widened.len());
    for (a, b) in narrow.iter().zip(&widened) {
        assert!((a - b).abs() <= 1e-4 * (1.0 + a.abs()), "{a} against {b}");
    }
}
