//! Lifelong sessions (issue 24): every run, replayed by the independent
//! checker (`core::lifelong::replay`), is conflict-free and finishes exactly
//! the tasks the session counted, whatever the map, the tasks and the
//! per-step table budget; `himap lifelong` and `validate --lifelong` agree.

mod common;

use common::lifelong::{lifelong_problem as problem, task_stream as stream};
use common::RandomLogits;
use himap::core::formats::lorr_result;
use himap::core::generator::{generate_map, map_rng, MapStyle};

use himap::core::lifelong::replay;
use himap::core::motion::{ActionModel, Heading};
use himap::core::validator::StepChecker;
use himap::core::Cell;
use himap::planner::lifelong::{run, PositionReport, Session, SessionConfig, SessionError, SessionOptions, Work};
use himap::planner::{Mode, PolicyReach};
use himap::policy::BatchPolicy;
use himap::solvers::flow::FlowWeights;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

/// A session's options in `pibt`, or in `shielded` with a stand-in policy
/// (random logits: the shield, not the policy, keeps the steps valid).
fn mode_options(shielded: bool, seed: u64) -> (SessionOptions, Option<RandomLogits>) {
    mode_options_reaching(shielded, PolicyReach::Every, seed)
}

/// As [`mode_options`], the policy ordering only the robots `reach` names.
fn mode_options_reaching(shielded: bool, reach: PolicyReach, seed: u64) -> (SessionOptions, Option<RandomLogits>) {
    if !shielded {
        return (SessionOptions::default(), None);
    }
    let policy = RandomLogits(ChaCha8Rng::seed_from_u64(seed), 5);
    let config = SessionConfig { mode: Mode::Shielded, reach, ..SessionConfig::default() };
    let options = config.options(policy.spec(), SessionOptions::default().table_cache_bytes).expect("a session mode");
    (options, Some(policy))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// No map, task stream, budget, mode, policy reach, guidance or action model yields a conflict or a miscount; with a
    /// budget of 0 s robots whose tables are missing wait, and still nothing breaks.
    #[test]
    fn no_session_yields_a_conflict_or_a_miscount(
        seed in any::<u64>(),
        size in 8u32..20,
        density in 0.05f64..0.6,
        zero_budget in any::<bool>(),
        shielded in any::<bool>(),
        guided in any::<bool>(),
        rotation in any::<bool>(),
        contested in any::<bool>(),
    ) {
        let grid = Arc::new(generate_map(size, 0.2, MapStyle::Connected, &mut map_rng(seed, 0)).expect("a map"));
        let robots = ((grid.free_count() as f64 * density) as usize).clamp(1, grid.free_count() - 1);
        let (starts, tasks) = stream(&grid, seed, robots, 200);
        let pool = (robots * 3).div_ceil(2);
        let reach = if contested { PolicyReach::Contested } else { PolicyReach::Every };
        let (base, mut policy) = mode_options_reaching(shielded, reach, seed);
        let flow = guided.then(FlowWeights::default);
        // The rotation model plans in `pibt` only.
        let model = if rotation && !shielded { ActionModel::Rotation } else { ActionModel::Grid };
        let options = SessionOptions { step_seconds: if zero_budget { 0.0 } else { 1.0 }, seed, flow, model, ..base };
        let policy = policy.as_mut().map(|p| p as &mut dyn BatchPolicy);
        let session = Session::new(grid.clone(), &starts, tasks.clone(), pool, options).expect("a session");
        let record = run(session, 60, policy, &mut |_, _| {}).expect("a run");
        let replayed = replay(&grid, &starts, &tasks, pool, &record.run);
        prop_assert!(replayed.is_ok(), "{:?}", replayed.err());
        prop_assert_eq!(replayed.unwrap().finished, record.finished.clone());
        // The kit's layout carries the same run.
        let json = serde_json::to_string(&record.to_file(&grid, &tasks)).expect("a file");
        let back = lorr_result::from_json(&json, &grid).expect("reads back");
        // With the errands it claims, which the replay checks.
        prop_assert!(replay(&grid, &starts, &tasks, pool, &back).is_ok());
        prop_assert_eq!(back.positions, record.run.positions);
        prop_assert_eq!(back.headings.is_some(), model == ActionModel::Rotation);
        prop_assert_eq!(back.headings, record.run.headings);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// A controller's commands between steps (goals set and cleared, tasks
    /// posted, positions reported by move or by hand, some of them
    /// colliding) never lead to a conflict: a report that would put two
    /// robots on one cell, or jump without saying so, is refused and changes
    /// nothing, and every step passes the validator's check.
    #[test]
    fn no_sequence_of_goals_tasks_and_reports_yields_a_conflict(
        seed in any::<u64>(),
        size in 8u32..16,
        density in 0.05f64..0.5,
        shielded in any::<bool>(),
        guided in any::<bool>(),
    ) {
        let grid = Arc::new(generate_map(size, 0.2, MapStyle::Connected, &mut map_rng(seed, 1)).expect("a map"));
        let robots = ((grid.free_count() as f64 * density) as usize).clamp(2, grid.free_count() - 1);
        let (starts, tasks) = stream(&grid, seed, robots, 20);
        let free: Vec<Cell> = grid.passable_cells().collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
        let (base, mut policy) = mode_options(shielded, seed);
        let options = SessionOptions { seed, flow: guided.then(FlowWeights::default), ..base };
        let mut session = Session::new(grid.clone(), &starts, tasks, 10, options).expect("a session");
        session.prepare();
        let mut checker = StepChecker::new(&grid);
        let mut finished = 0;
        for _ in 0..80 {
            match rng.random_range(0..4) {
                0 => {
                    let robot = rng.random_range(0..robots);
                    let goal = rng.random_bool(0.8).then(|| free[rng.random_range(0..free.len())]);
                    session.set_goals(&[(robot, goal)]).expect("a free cell on a connected map");
                    prop_assert_eq!(session.work(robot) == Work::Idle, goal.is_none());
                }
                1 => {
                    let posted = (0..rng.random_range(1..4))
                        .map(|_| (0..rng.random_range(1..3)).map(|_| free[rng.random_range(0..free.len())]).collect())
                        .collect();
                    session.post_tasks(posted).expect("free cells");
                }
                2 => {
                    let before = session.positions().to_vec();
                    let reports: Vec<PositionReport> = (0..rng.random_range(1..4))
                        .map(|_| {
                            let robot = rng.random_range(0..robots);
                            let by_hand = rng.random_bool(0.3);
                            let at = if by_hand || rng.random_bool(0.2) {
                                free[rng.random_range(0..free.len())]
                            } else {
                                let near: Vec<Cell> = grid.neighbors(before[robot]).chain([before[robot]]).collect();
                                near[rng.random_range(0..near.len())]
                            };
                            PositionReport { robot, at, by_hand }
                        })
                        .collect();
                    match session.report_positions(&reports) {
                        Ok(_) => prop_assert!(checker.check_initial(&grid, session.positions()).is_ok()),
                        Err(e) => {
                            prop_assert!(matches!(e, SessionError::Collision { .. } | SessionError::Jump { .. }), "{e}");
                            prop_assert_eq!(session.positions(), &before[..], "a refused report changes nothing");
                        }
                    }
                }
                _ => {}
            }
            let before = session.positions().to_vec();
            let report = session.step(policy.as_mut().map(|p| p as &mut dyn BatchPolicy)).expect("a step");
            let checked = checker.check(&grid, report.t, &before, session.positions());
            prop_assert!(checked.is_ok(), "{:?}", checked.err());
            for &robot in &report.reached {
                prop_assert!(!matches!(session.work(robot), Work::Goal(_)), "a reached goal is cleared");
            }
            finished += report.finished.len();
        }
        prop_assert_eq!(finished, session.tasks_finished());
    }
}

#[test]
fn robots_finish_tasks_when_there_is_room() {
    let (grid, starts, tasks) = problem(7, 16, 10, 300);
    let record = run(
        Session::new(grid.clone(), &starts, tasks.clone(), 15, SessionOptions::default()).unwrap(),
        200,
        None,
        &mut |_, _| {},
    )
    .unwrap();
    assert!(record.finished.len() >= 40, "{} tasks in 200 steps for 10 robots on 16x16", record.finished.len());
    assert_eq!(record.overruns, 0);
}

/// In the rotation model robots turn before they move, finish tasks, and
/// the run replays valid with its headings; the learned policy, which knows
/// only the grid model's moves, is refused there.
#[test]
fn robots_turn_and_finish_tasks_in_the_rotation_model() {
    let (grid, starts, tasks) = problem(7, 16, 10, 300);
    let options = SessionOptions { model: ActionModel::Rotation, ..SessionOptions::default() };
    let session = Session::new(grid.clone(), &starts, tasks.clone(), 15, options).unwrap();
    let record = run(session, 200, None, &mut |_, _| {}).unwrap();
    let headings = record.run.headings.as_ref().expect("headings in the rotation model");
    assert!(headings.iter().flatten().any(|&h| h != Heading::East), "some robot turned");
    let replayed = replay(&grid, &starts, &tasks, 15, &record.run).expect("a valid rotation run");
    assert_eq!(replayed.finished, record.finished);
    assert!(record.finished.len() >= 20, "{} tasks in 200 steps for 10 turning robots on 16x16", record.finished.len());

    let (base, _) = mode_options(true, 1);
    let shielded = SessionOptions { model: ActionModel::Rotation, ..base };
    let e = Session::new(grid, &starts, tasks, 15, shielded).err();
    assert_eq!(e, Some(SessionError::PolicyNeedsGrid));
}

#[test]
fn bad_starts_and_tasks_are_refused() {
    let (grid, starts, tasks) = problem(3, 10, 4, 10);
    let shared = vec![starts[0], starts[0]];
    let e = Session::new(grid.clone(), &shared, tasks.clone(), 4, SessionOptions::default()).err();
    assert!(matches!(e, Some(SessionError::SharedStart { first: 0, second: 1, .. })), "{e:?}");
    let wall = (0..grid.num_cells() as u32).map(Cell).find(|&c| !grid.is_passable(c)).expect("an obstacle");
    let mut bad = tasks.clone();
    bad[5] = vec![wall];
    let e = Session::new(grid, &starts, bad, 4, SessionOptions::default()).err();
    assert_eq!(e, Some(SessionError::BadTask { task: 5 }));
}

fn himap() -> Command {
    Command::new(env!("CARGO_BIN_EXE_himap"))
}

fn shared_problem(name: &str) -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/lifelong/lorr-2024").join(name);
    if p.exists() {
        return Some(p);
    }
    assert!(std::env::var_os("CI").is_none(), "CI is set but {} is missing", p.display());
    None
}

/// Runs `himap lifelong` with `args` on `problem` into `out`: what it
/// printed and the result file.
fn lifelong_cli(problem: &Path, args: &[&str], out: &Path) -> (String, serde_json::Value) {
    let run = himap()
        .arg("lifelong")
        .args(args)
        .arg("--quiet")
        .arg("--problem")
        .arg(problem)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let said = String::from_utf8_lossy(&run.stdout).to_string();
    (said, serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap())
}

/// The binary on the kit's own example: a result file that the independent
/// replay accepts with the count `lifelong` printed.
#[test]
fn himap_lifelong_writes_a_run_that_validate_replays_to_the_same_count() {
    let Some(problem) = shared_problem("random_32_32_20_100.json") else { return };
    let out = std::env::temp_dir().join(format!("himap-lifelong-{}.json", std::process::id()));
    let (said, v) = lifelong_cli(&problem, &["--steps", "200"], &out);
    assert_eq!(v["actionModel"], "MAPF");
    assert_eq!(v["teamSize"], 100);
    let finished = v["numTaskFinished"].as_u64().unwrap();
    assert!(said.contains(&format!("{finished} tasks finished")), "{said}");
    let check = himap().args(["validate", "--lifelong"]).arg(&out).arg("--problem").arg(&problem).output().unwrap();
    let text = String::from_utf8_lossy(&check.stdout);
    assert!(check.status.success() && text.contains(&format!("tasks finished: {finished}")), "{text}");
    // A file claiming one task more is refused.
    let mut forged = v.clone();
    forged["numTaskFinished"] = serde_json::json!(finished + 1);
    std::fs::write(&out, forged.to_string()).unwrap();
    let check = himap().args(["validate", "--lifelong"]).arg(&out).arg("--problem").arg(&problem).output().unwrap();
    let said = String::from_utf8_lossy(&check.stdout);
    // Exit 2 alone is also a usage error's: the refusal must be the count's.
    assert_eq!(check.status.code(), Some(2), "{said}{}", String::from_utf8_lossy(&check.stderr));
    let refusal = format!("invalid: the run claims {} tasks finished; the replay counts {finished}", finished + 1);
    assert!(said.contains(&refusal), "expected `{refusal}` in: {said}");
    let _ = std::fs::remove_file(&out);
}

/// `--mode shielded` runs the shipped model under the shield: a result the
/// replay accepts with the count printed, the policy's rows reported.
#[test]
fn himap_lifelong_shielded_runs_the_shipped_model_to_a_valid_run() {
    let Some(problem) = shared_problem("random_32_32_20_100.json") else { return };
    let out = std::env::temp_dir().join(format!("himap-lifelong-shielded-{}.json", std::process::id()));
    let (said, v) = lifelong_cli(&problem, &["--mode", "shielded", "--steps", "60", "--precision", "f32"], &out);
    assert!(said.contains("policy rows:"), "{said}");
    let finished = v["numTaskFinished"].as_u64().unwrap();
    assert!(finished > 0 && said.contains(&format!("{finished} tasks finished")), "{said}");
    let check = himap().args(["validate", "--lifelong"]).arg(&out).arg("--problem").arg(&problem).output().unwrap();
    let text = String::from_utf8_lossy(&check.stdout);
    assert!(check.status.success() && text.contains(&format!("tasks finished: {finished}")), "{text}");
    let _ = std::fs::remove_file(&out);
    // A mode that cannot plan a session is refused by the argument parser.
    let refused =
        himap().args(["lifelong", "--mode", "lacam", "--out", "x.json", "--problem"]).arg(&problem).output().unwrap();
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("pibt, shielded"));
}

/// A malformed tasks file: the error names the file, the line and what was expected.
#[test]
fn a_malformed_lorr_file_is_an_error_naming_its_line() {
    let dir = std::env::temp_dir().join(format!("himap-lorr-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("m.map"), "type octile\nheight 2\nwidth 3\nmap\n...\n.@.\n").unwrap();
    std::fs::write(dir.join("a.agents"), "# version for LoRR 2024\n1\n0\n").unwrap();
    std::fs::write(dir.join("t.tasks"), "# version for LoRR 2024\n2\n2,5\n1;3\n").unwrap();
    let p = dir.join("p.json");
    let json =
        r#"{"mapFile": "m.map", "agentFile": "a.agents", "taskFile": "t.tasks", "teamSize": 1, "numTasksReveal": 1.5}"#;
    std::fs::write(&p, json).unwrap();
    let out = himap()
        .args(["lifelong", "--quiet", "--problem"])
        .arg(&p)
        .arg("--out")
        .arg(dir.join("r.json"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("t.tasks, line 4") && err.contains("expected a task"), "{err}");
    let _ = std::fs::remove_dir_all(Path::new(&dir));
}
