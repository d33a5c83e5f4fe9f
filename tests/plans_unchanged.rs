//! Same seeds, same plans: a fixed set of instances planned in every mode by
//! `himap plan` (the shipped model, f32, one torch thread) must give solution
//! text byte for byte equal to the golden files in
//! `tests/fixtures/golden-plans/`. A refactor must not move a single step;
//! a change meant to alter plans (a new solver, a retrained model) re-blesses
//! them on purpose: `HIMAP_BLESS=1 cargo test --release --test plans_unchanged`.
//!
//! Only the solution text is compared, not `himap plan`'s `#` header line,
//! which describes the options and may change its wording without the plan
//! changing.
//!
//! Lifelong sessions have golden runs too, in both action models: a fixed
//! task stream on a generated 16×16 map, every step's cells (and headings in
//! the rotation model) compared with `lifelong-<model>.run`.

mod common;

use himap::core::generator::{write_set, MapStyle, SetSpec};
use himap::core::motion::ActionModel;
use himap::core::Solution;
use himap::planner::lifelong::{run, Session, SessionOptions};
use std::path::{Path, PathBuf};
use std::process::Command;

const MODES: [&str; 5] = ["shielded", "himap", "pibt", "lacam", "eecbs"];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// (name, map, scen): the shipped example and two generated 40×40 instances.
fn instances(scratch: &Path) -> Vec<(String, PathBuf, PathBuf)> {
    let spec = SetSpec {
        size: 40,
        maps: 1,
        map: None,
        density: 0.3,
        agents: vec![8, 32],
        seed: 13,
        style: MapStyle::Connected,
    };
    write_set(&spec, scratch).expect("the generator writes its set");
    let mut list = vec![("demo".to_string(), root().join("examples/demo.map"), root().join("examples/demo.scen"))];
    for k in &spec.agents {
        let dir = scratch.join(format!("agents-{k:03}"));
        list.push((format!("gen40-seed13-agents{k:03}"), dir.join("000.map"), dir.join("000.scen")));
    }
    list
}

/// The solution text of one `himap plan` run, without its comment lines.
fn plan(mode: &str, map: &Path, scen: &Path, out: &Path) -> String {
    let status = Command::new(env!("CARGO_BIN_EXE_himap"))
        .args(["plan", "--mode", mode, "--precision", "f32", "--threads", "1", "--seed", "1"])
        .arg("--model")
        .arg(root().join("models/himap-default.safetensors"))
        .arg("--map")
        .arg(map)
        .arg("--scen")
        .arg(scen)
        .arg("--out")
        .arg(out)
        .output()
        .expect("himap runs");
    assert!(status.status.success(), "himap plan --mode {mode} failed: {}", String::from_utf8_lossy(&status.stderr));
    let text = std::fs::read_to_string(out).expect("himap plan wrote its solution");
    // Round-trip through the parser so the golden is exactly the solution
    // format, whatever comments the command adds.
    Solution::parse(&text).expect("the solution parses").to_text()
}

#[test]
fn every_mode_plans_the_fixed_instances_as_before() {
    let scratch = std::env::temp_dir().join(format!("himap-golden-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch).unwrap();
    let golden = root().join("tests/fixtures/golden-plans");
    let bless = std::env::var_os("HIMAP_BLESS").is_some();
    let mut differ = Vec::new();
    for (name, map, scen) in instances(&scratch) {
        for mode in MODES {
            let text = plan(mode, &map, &scen, &scratch.join(format!("{name}-{mode}.solution")));
            let path = golden.join(format!("{name}-{mode}.solution"));
            if bless {
                std::fs::create_dir_all(&golden).unwrap();
                std::fs::write(&path, &text).unwrap();
                continue;
            }
            let want = std::fs::read_to_string(&path)
                .unwrap_or_else(|e| panic!("{}: {e} (HIMAP_BLESS=1 writes it)", path.display()));
            if want != text {
                differ.push(format!("{name} {mode}"));
            }
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
    assert!(differ.is_empty(), "plans changed: {}", differ.join(", "));
}

/// A 200-step `pibt` session on a fixed problem in `model`, as text: one
/// line per step, each robot's cell (and heading letter in the rotation
/// model). Ten robots on 16×16 plan in microseconds, far inside every
/// per-step budget, so the run depends on the seed alone.
fn lifelong_run(model: ActionModel) -> String {
    let (grid, starts, tasks) = common::lifelong::lifelong_problem(7, 16, 10, 300);
    let options = SessionOptions { model, ..SessionOptions::default() };
    let session = Session::new(grid, &starts, tasks, 15, options).expect("a session");
    let record = run(session, 200, None, &mut |_, _| {}).expect("a run");
    let mut text = format!("# {} tasks finished\n", record.finished.len());
    for (t, cells) in record.run.positions.iter().enumerate() {
        let line: Vec<String> = match &record.run.headings {
            Some(h) => cells.iter().zip(&h[t]).map(|(c, h)| format!("{}{}", c.0, h.letter())).collect(),
            None => cells.iter().map(|c| c.0.to_string()).collect(),
        };
        text.push_str(&line.join(" "));
        text.push('\n');
    }
    text
}

#[test]
fn lifelong_sessions_run_as_before_in_both_action_models() {
    let golden = root().join("tests/fixtures/golden-plans");
    let bless = std::env::var_os("HIMAP_BLESS").is_some();
    for model in ActionModel::ALL {
        let text = lifelong_run(model);
        let path = golden.join(format!("lifelong-{model}.run"));
        if bless {
            std::fs::write(&path, &text).unwrap();
            continue;
        }
        let want = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("{}: {e} (HIMAP_BLESS=1 writes it)", path.display()));
        assert!(
            want == text,
            "the {model} model's lifelong run changed (first line now: {})",
            text.lines().next().unwrap_or("")
        );
    }
}
