//! `himap pipeline`, `dataset` and `train` run as a user would: every stage
//! from nothing to an evaluated model, resumability, and the leak check.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn himap() -> Command {
    Command::new(env!("CARGO_BIN_EXE_himap"))
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("himap-cli-train-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn ok(out: Output) -> String {
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{text}");
    text
}

/// Two generated 10x10 instances with 3 agents in `dir/test`, the "test set".
fn test_set(dir: &Path) -> PathBuf {
    let test_set = dir.join("test");
    ok(himap()
        .args(["generate", "--size", "10", "--maps", "2", "--agents", "3", "--seed", "99", "--out"])
        .arg(&test_set)
        .output()
        .unwrap());
    test_set
}

fn config(dir: &Path, eval_folder: &Path) -> PathBuf {
    let text = format!(
        r#"out = "{out}"
[[maps]]
size = 10
maps = 3
agents = [3, 5]
seed = 7
[expert]
solver = "eecbs"
suboptimality = 1.2
time_limit = 5.0
[dataset]
view = 9
[train]
hidden = 32
epochs = 2
batch_size = 32
learning_rate = 1e-3
validation_fraction = 0.3
threads = 1
[eval]
folders = ["{eval}"]
first = 2
"#,
        out = dir.join("run").display(),
        eval = eval_folder.display()
    );
    let path = dir.join("pipeline.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn pipeline_goes_from_nothing_to_an_evaluated_model_and_resumes() {
    let dir = scratch("pipeline");
    let test_set = test_set(&dir);
    let cfg = config(&dir, &test_set.join("agents-003"));
    ok(himap().arg("pipeline").arg("--config").arg(&cfg).arg("--quiet").output().unwrap());
    let run = dir.join("run");
    for f in ["dataset/manifest.json", "train/best.safetensors", "train/checkpoint.safetensors", "eval.json"] {
        assert!(run.join(f).is_file(), "{f} missing");
    }
    let log = std::fs::read_to_string(run.join("train/train-log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 2);
    // The labels came from the paper's expert, and the manifest says so.
    let manifest = std::fs::read_to_string(run.join("dataset/manifest.json")).unwrap();
    assert!(manifest.contains("himap-eecbs w=1.2"), "{manifest}");
    let eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("eval.json")).unwrap()).unwrap();
    assert_eq!(eval[0]["instances"], 2);
    // Everything is done: a second run skips every stage.
    let again = ok(himap().arg("pipeline").arg("--config").arg(&cfg).output().unwrap());
    for stage in ["already done", "already labelled", "already built", "up to date"] {
        assert!(again.contains(stage), "{stage}: {again}");
    }
    assert_eq!(std::fs::read_to_string(run.join("train/train-log.jsonl")).unwrap(), log);
    // `train` alone on the pipeline's dataset; --resume with more epochs continues.
    let recipe = dir.join("train.toml");
    std::fs::write(&recipe, "hidden = 32\nepochs = 1\nbatch_size = 32\nthreads = 1\nvalidation_fraction = 0.3\n")
        .unwrap();
    let out = dir.join("solo");
    let train = |extra: &[&str]| {
        himap()
            .arg("train")
            .arg("--config")
            .arg(&recipe)
            .arg("--dataset")
            .arg(run.join("dataset"))
            .arg("--out")
            .arg(&out)
            .arg("--quiet")
            .args(extra)
            .output()
            .unwrap()
    };
    let first = ok(train(&[]));
    let line: serde_json::Value = serde_json::from_str(first.lines().next().unwrap()).unwrap();
    assert_eq!(line["epoch"], 1);
    assert!(line["val_accuracy"].is_number());
    assert!(!train(&[]).status.success(), "a second run without --resume must refuse");
    ok(train(&["--resume", "--epochs", "2"]));
    assert_eq!(std::fs::read_to_string(out.join("train-log.jsonl")).unwrap().lines().count(), 2);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn pipeline_refuses_to_train_on_test_instances() {
    let dir = scratch("leak");
    // The benchmark folder is one of the pipeline's own training folders.
    let cfg = config(&dir, &dir.join("run/maps/size010-seed7/agents-003"));
    let out = himap().arg("pipeline").arg("--config").arg(&cfg).arg("--quiet").output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("refusing to train"), "{err}");
    assert!(!dir.join("run/train").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Aggregation rounds: the pipeline rolls its model out on fresh instances,
/// labels where it went wrong, trains on, records each round, resumes, and
/// refuses rollout instances that are test instances.
#[test]
fn pipeline_aggregation_rounds_label_the_models_mistakes_and_resume() {
    let dir = scratch("aggregate");
    let test_set = test_set(&dir);
    let cfg = config(&dir, &test_set.join("agents-003"));
    // A 2-epoch hidden-32 model makes mistakes on 12x12 maps with 6 agents.
    let aggregate = "[dataset]\nview = 9\nobservation = \"cost-to-go\"\n\
        [aggregate]\nrounds = 2\ncheck_every = 4\nrecord_steps = 4\nepochs = 1\nexpert_seconds = 2.0\n\
        [[aggregate.maps]]\nsize = 12\nmaps = 4\nagents = [6]\nseed = 5\n";
    let text = std::fs::read_to_string(&cfg).unwrap().replace("[dataset]\nview = 9\n", aggregate);
    std::fs::write(&cfg, text).unwrap();
    ok(himap().arg("pipeline").arg("--config").arg(&cfg).arg("--quiet").output().unwrap());
    let run = dir.join("run");
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("aggregate/manifest.json")).unwrap()).unwrap();
    let rounds = manifest["rounds"].as_array().unwrap();
    assert_eq!(rounds.len(), 2);
    for (k, r) in rounds.iter().enumerate() {
        assert_eq!(r["round"], k + 1);
        assert_eq!(r["instances"], 4);
        assert_eq!(r["rollouts"]["rollouts"], 4);
        let labelled = r["rollouts"]["configurations"].as_u64().unwrap();
        let samples = r["new_samples"].as_u64().unwrap();
        assert!(labelled > 0 && samples > 0, "round {}: {r}", k + 1);
        // At most record_steps samples per robot and labelled configuration.
        assert!(samples <= labelled * 6 * 4, "round {}: {r}", k + 1);
        assert!(r["validation"]["val_accuracy"].is_number(), "{r}");
    }
    // Each labelled configuration is written once (a window's start is the
    // last window's end: when both windows are labelled, it is one file).
    for round in ["round-01", "round-02"] {
        let configs = run.join("aggregate").join(round).join("configs");
        let mut seen = std::collections::HashSet::new();
        for entry in std::fs::read_dir(&configs).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "scen") {
                // Starts and goals, without the per-file map name.
                let text = std::fs::read_to_string(&path).unwrap();
                let rows: Vec<String> =
                    text.lines().skip(1).map(|l| l.split('\t').skip(4).collect::<Vec<_>>().join("\t")).collect();
                assert!(seen.insert(rows), "{} repeats an earlier configuration", path.display());
            }
        }
        assert!(!seen.is_empty(), "{round}: no configurations");
    }
    // Round 2 started from round 1's model, and its ids say which round made them.
    let second = &rounds[1]["rollouts"];
    assert!(second["model_id"].as_str().unwrap().contains("-r1-"), "{second}");
    let best = run.join("aggregate/round-02/train/best.safetensors");
    let meta = himap::policy::ModelFile::load(&best).unwrap().meta;
    assert!(meta.model_id.contains("-r2-"), "{}", meta.model_id);
    assert_eq!(meta.observation, himap::policy::observation::ObservationKind::CostToGo);
    // The evaluation used the last round's model.
    let eval = std::fs::read_to_string(run.join("eval.json")).unwrap();
    assert!(eval.contains("instances"), "{eval}");
    let again = ok(himap().arg("pipeline").arg("--config").arg(&cfg).output().unwrap());
    assert!(again.contains("round 1 already done") && again.contains("round 2 already done"), "{again}");
    // A round whose fresh instances include a test instance is refused.
    let leaky = dir.join("leaky.toml");
    let text = std::fs::read_to_string(&cfg).unwrap().replace(
        &format!("folders = [\"{}\"]", test_set.join("agents-003").display()),
        &format!("folders = [\"{}\"]", run.join("aggregate/round-01/maps").display()),
    );
    std::fs::write(&leaky, text).unwrap();
    let out = himap().arg("pipeline").arg("--config").arg(&leaky).arg("--quiet").output().unwrap();
    assert!(!out.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs the pipeline in a scratch folder `name` with session rollouts on
/// two 12 × 12 maps of 6 robots, windows of 4 steps, one epoch a round:
/// `aggregate` adds its own `[aggregate]` keys and `train` its `[train]`
/// keys. Returns the folder and the aggregation manifest.
fn run_session_pipeline(name: &str, aggregate: &str, train: &str) -> (PathBuf, serde_json::Value) {
    let dir = scratch(name);
    let test_set = test_set(&dir);
    let cfg = config(&dir, &test_set.join("agents-003"));
    let sessions = format!(
        "[dataset]\nview = 9\nobservation = \"cost-to-go\"\n\
         [aggregate]\nrollout = \"sessions\"\ncheck_every = 4\nepochs = 1\n{aggregate}\
         [[aggregate.maps]]\nsize = 12\nmaps = 2\nagents = [6]\nseed = 5\n"
    );
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("[dataset]\nview = 9\n", &sessions)
        .replace("[train]\n", &format!("[train]\n{train}"));
    std::fs::write(&cfg, text).unwrap();
    ok(himap().arg("pipeline").arg("--config").arg(&cfg).arg("--quiet").output().unwrap());
    let manifest = std::fs::read_to_string(dir.join("run/aggregate/manifest.json")).unwrap();
    (dir, serde_json::from_str(&manifest).unwrap())
}

/// Aggregation with session rollouts: the model runs each generated
/// instance as a fleet session (robots given new goals as they reach
/// theirs), its delayed windows are labelled from where they began and ended,
/// and the round trains on those labels.
#[test]
fn pipeline_session_rollouts_label_delayed_windows() {
    // delayed_share = 0: every window counts as delayed, so every one is
    // labelled (up to max_windows_per_rollout).
    let (dir, manifest) = run_session_pipeline(
        "aggregate-sessions",
        "rounds = 1\nsession_steps = 24\ndelayed_share = 0.0\nmax_windows_per_rollout = 3\n\
         record_steps = 4\nexpert_seconds = 2.0\n",
        "id_prefix = \"himap-traffic\"\n",
    );
    let run = dir.join("run");
    let round = &manifest["rounds"][0];
    // The recipe's ids stand apart from the shipped models'.
    let meta = himap::policy::ModelFile::load(&run.join("aggregate/round-01/train/best.safetensors")).unwrap().meta;
    assert!(meta.model_id.starts_with("himap-traffic-h32-v9-cost-to-go-s"), "{}", meta.model_id);
    let rollouts = &round["rollouts"];
    assert_eq!(rollouts["rollouts"], 2, "{round}");
    // 6 robots on a 12x12 map for 24 steps reach goals and are given new ones.
    assert!(rollouts["goals_reached"].as_u64().unwrap() > 6, "{round}");
    // Three windows labelled per rollout, back to back: the first from its
    // start, each from its end (the next one's start), so 4 configurations.
    assert_eq!(rollouts["windows_triggered"], 6, "{round}");
    assert_eq!(rollouts["triggers"]["delayed"], 6, "{round}");
    let labelled = rollouts["configurations"].as_u64().unwrap();
    assert_eq!(labelled + rollouts["expert_failures"].as_u64().unwrap(), 8, "{round}");
    assert!(labelled > 0 && round["new_samples"].as_u64().unwrap() > 0, "{round}");
    // Each configuration is a one-shot instance: distinct goals, one per robot.
    for entry in std::fs::read_dir(run.join("aggregate/round-01/configs")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "scen") {
            let text = std::fs::read_to_string(&path).unwrap();
            let goals: std::collections::HashSet<String> =
                text.lines().skip(1).map(|l| l.split('\t').skip(6).take(2).collect::<Vec<_>>().join(",")).collect();
            assert_eq!(goals.len(), 6, "{}", path.display());
        }
    }
    assert!(round["validation"]["val_accuracy"].is_number(), "{round}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Rounds whose rollouts find nothing to label keep the model they started
/// from and add no dataset, and the next round trains on nothing new either
/// (before, the round failed on an empty configurations folder).
#[test]
fn session_rounds_with_nothing_to_label_keep_their_model() {
    // No window may be labelled at all.
    let (dir, manifest) =
        run_session_pipeline("aggregate-nothing", "rounds = 2\nsession_steps = 16\nmax_windows_per_rollout = 0\n", "");
    let run = dir.join("run");
    let rounds = manifest["rounds"].as_array().unwrap();
    assert_eq!(rounds.len(), 2, "{manifest}");
    let first_training = run.join("train/best.safetensors");
    for r in rounds {
        assert_eq!(r["rollouts"]["configurations"], 0, "{r}");
        assert_eq!(r["new_samples"], 0, "{r}");
        assert!(r["rollouts"]["goals_reached"].as_u64().unwrap() > 0, "{r}");
        assert_eq!(r["model"].as_str().unwrap(), first_training.display().to_string(), "{r}");
        assert!(r["best_epoch"].is_null(), "{r}");
    }
    assert!(!run.join("aggregate/round-01/dataset").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `himap finetune` on one small map: a model bound to that map by its
/// cells, with the base, the data and the comparison in its metadata; a
/// rerun resumes from the work folder; a map too small for the robots and a
/// base model that does not exist fail before any work.
#[test]
fn finetune_writes_a_model_bound_to_its_map_and_resumes() {
    let dir = scratch("finetune");
    ok(himap()
        .args(["generate", "--size", "12", "--maps", "1", "--agents", "4", "--seed", "31", "--out"])
        .arg(dir.join("floor"))
        .output()
        .unwrap());
    let map = dir.join("floor/agents-004/000.map");
    let base = dir.join("base.safetensors");
    ok(himap()
        .args(["init-model", "--hidden", "16", "--view", "9", "--observation", "cost-to-go", "--seed", "3", "--out"])
        .arg(&base)
        .output()
        .unwrap());
    let out = dir.join("tuned.safetensors");
    let finetune = |extra: &[&str]| {
        let mut cmd = himap();
        cmd.arg("finetune")
            .arg("--map")
            .arg(&map)
            .args(["--agents", "4,6", "--out"])
            .arg(&out)
            .arg("--base")
            .arg(&base);
        cmd.args(["--minutes", "3", "--scenarios", "4", "--eval-scenarios", "2", "--rounds", "1"]);
        cmd.args(["--round-scenarios", "1", "--expert-seconds", "2", "--threads", "1", "--precision", "f32"]);
        cmd.args(extra).output().unwrap()
    };
    let first = ok(finetune(&[]));
    let file = himap::policy::ModelFile::load(&out).unwrap();
    let grid = himap::core::formats::map::parse_map(&std::fs::read_to_string(&map).unwrap()).unwrap();
    let binding = file.meta.map.clone().expect("a fine-tuned model names its map");
    assert_eq!(binding.fingerprint, himap::core::fingerprint::map_fingerprint(&grid));
    assert_eq!((binding.width, binding.height), (12, 12));
    let base_id = himap::policy::ModelFile::load(&base).unwrap().meta.model_id;
    assert!(file.meta.model_id.starts_with(&format!("{base_id}-ft-000-")), "{}", file.meta.model_id);
    assert_eq!(file.meta.provenance["kind"], "finetune");
    let report = &file.meta.provenance["finetune"];
    assert_eq!(report["base_model_id"], base_id.as_str());
    assert!(report["training_samples"].as_u64().unwrap() > 0, "{report}");
    let evaluation = report["evaluation"].as_array().unwrap();
    assert_eq!(evaluation.len(), 2, "one comparison per robot count: {report}");
    for c in evaluation {
        assert_eq!(c["instances"], 2);
        let configs: Vec<&str> =
            c["figures"].as_array().unwrap().iter().map(|f| f["config"].as_str().unwrap()).collect();
        assert_eq!(configs, ["finetuned", "base", "pibt"]);
        // Every plan that got its robots home costs at least the lower bound.
        for f in c["figures"].as_array().unwrap() {
            if c["common"].as_u64().unwrap() > 0 {
                assert!(f["sum_of_costs"].as_f64().unwrap() >= c["lower_bound"].as_f64().unwrap(), "{c}");
            }
        }
    }
    assert!(first.contains("finetuned") && first.contains("/ pibt"), "{first}");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("tuned.finetune.json")).unwrap()).unwrap();
    assert_eq!(&record, report);
    // A rerun resumes: nothing is generated or labelled again.
    let again = ok(finetune(&[]));
    assert!(again.contains("already done") && again.contains("every instance already labelled"), "{again}");
    // The held-out scenarios are not training scenarios (the leak check would
    // refuse them): excluding the training folder itself is refused.
    let training = dir.join("tuned.work/pipeline/maps");
    let leak_dir = std::fs::read_dir(&training).unwrap().next().unwrap().unwrap().path().join("agents-004");
    let out_leak = finetune(&["--exclude", leak_dir.to_str().unwrap()]);
    assert!(!out_leak.status.success());
    assert!(String::from_utf8_lossy(&out_leak.stderr).contains("test instance"), "{out_leak:?}");
    // Too many robots for the map: an error naming it, before any work.
    let crowded = himap()
        .arg("finetune")
        .arg("--map")
        .arg(&map)
        .args(["--agents", "1000", "--out"])
        .arg(dir.join("crowded.safetensors"))
        .arg("--base")
        .arg(&base)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&crowded.stderr);
    assert!(!crowded.status.success() && text.contains("too few for 1000 robots"), "{text}");
    assert!(!dir.join("crowded.work/pipeline").exists(), "no training work before the check");
    let _ = std::fs::remove_dir_all(&dir);
}
