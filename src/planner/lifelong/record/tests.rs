use super::*;
use crate::core::formats::lorr_result::{read, RunFile};
use crate::core::generator::{generate_map, map_rng, MapStyle};
use crate::core::lifelong::replay;
use crate::core::motion::ActionModel;
use crate::planner::lifelong::{PositionReport, SessionOptions};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A session of `robots` robots on a 14 × 14 map with tasks of 1–3 errands.
fn session(seed: u64, robots: usize, model: ActionModel) -> Session {
    let grid = Arc::new(generate_map(14, 0.2, MapStyle::Connected, &mut map_rng(seed, 0)).expect("a map"));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut free: Vec<Cell> = grid.passable_cells().collect();
    free.shuffle(&mut rng);
    let tasks: Vec<Vec<Cell>> = (0..300)
        .map(|_| (0..rng.random_range(1..=3)).map(|_| free[rng.random_range(0..free.len())]).collect())
        .collect();
    let options = SessionOptions { model, seed, ..SessionOptions::default() };
    let mut session = Session::new(grid, &free[..robots], tasks, robots * 3 / 2, options).expect("a session");
    session.prepare();
    session
}

/// The file's tasks by id, every one open: what the replay takes for a window.
fn listed_tasks(file: &RunFile) -> Vec<Vec<Cell>> {
    let listed = file.tasks.as_ref().expect("a 2024 file lists its tasks");
    let mut by_id = vec![Vec::new(); listed.iter().map(|t| t.id + 1).max().unwrap_or(0)];
    for t in listed {
        by_id[t.id] = t.errands.clone();
    }
    by_id
}

fn read_back(recorder: &RunRecorder, grid: &Grid) -> RunFile {
    read(&serde_json::to_string(&recorder.to_file()).unwrap(), grid).expect("reads back")
}

/// A session run through a recorder with a small window, a controller
/// posting tasks and taking one back on the way: the window's file reads
/// back with the session's last positions, and replays without a conflict
/// to the errands and tasks it claims.
#[test]
fn a_window_reads_back_and_replays() {
    let mut s = session(3, 8, ActionModel::Grid);
    let grid = s.grid().clone();
    let mut recorder = RunRecorder::new(&s, 30);
    let mut seen = vec![s.positions().to_vec()];
    let mut taken_back = 0;
    for step in 1..=100 {
        if step % 20 == 0 {
            let free: Vec<Cell> = grid.passable_cells().collect();
            s.post_tasks(vec![vec![free[step % free.len()], free[(7 * step) % free.len()]]]).expect("free cells");
        }
        // Taken back before its first errand (the kit's rule), by giving the
        // robot a goal far off: the task goes to another robot meanwhile.
        let fresh = (0..s.num_robots()).find(|&r| s.held_task(r).is_some_and(|(_, _, reached)| reached == 0));
        if let (true, Some(r)) = (step % 15 == 0, fresh) {
            let here = grid.coord(s.positions()[r]);
            let far = grid.passable_cells().max_by_key(|&c| {
                let there = grid.coord(c);
                (there.x - here.x).abs() + (there.y - here.y).abs()
            });
            assert_eq!(s.set_goals(&[(r, far)]).expect("a free cell").len(), 1);
            taken_back += 1;
        }
        let report = s.step(None).expect("a step");
        recorder.record(&s, &report);
        seen.push(s.positions().to_vec());
    }
    assert!(taken_back > 0);
    assert_eq!((recorder.first_step(), recorder.steps()), (70, 30));
    let file = read_back(&recorder, &grid);
    assert_eq!(file.first_step, 70);
    assert_eq!(file.run.positions, &seen[70..], "the window's positions are the session's");
    let tasks = listed_tasks(&file);
    let replayed = replay(&grid, &file.run.positions[0], &tasks, tasks.len(), &file.run);
    let replayed = replayed.expect("a window replays");
    assert!(!replayed.finished.is_empty(), "tasks finished in the window");
    assert_eq!(replayed.finished.len(), file.run.claimed_finished);
}

/// A recorder's bytes grow with its window, not with the steps recorded.
#[test]
fn a_recorder_holds_its_window_only() {
    let mut s = session(5, 10, ActionModel::Grid);
    let mut recorder = RunRecorder::new(&s, 20);
    let mut bytes = Vec::new();
    for step in 1..=120 {
        let report = s.step(None).expect("a step");
        recorder.record(&s, &report);
        if step % 40 == 0 {
            bytes.push(recorder.bytes());
        }
    }
    assert!(bytes[0] >= 20 * 10, "at least a byte per robot per step: {bytes:?}");
    assert!(bytes.iter().all(|&b| b < bytes[0] * 3 / 2), "{bytes:?}");
    let tasks_named = recorder.tasks.len();
    assert!(tasks_named <= 10 + recorder.steps.iter().map(|s| s.changes.len()).sum::<usize>() + recorder.pending.len());
}

/// In the rotation model the window keeps the headings, its start facing
/// wherever the robots faced then.
#[test]
fn a_rotation_window_keeps_its_headings() {
    let mut s = session(7, 6, ActionModel::Rotation);
    let grid = s.grid().clone();
    let mut recorder = RunRecorder::new(&s, 12);
    let mut seen = vec![(s.positions().to_vec(), s.headings().expect("headings").to_vec())];
    for _ in 0..40 {
        let report = s.step(None).expect("a step");
        recorder.record(&s, &report);
        seen.push((s.positions().to_vec(), s.headings().expect("headings").to_vec()));
    }
    let file = read_back(&recorder, &grid);
    let (positions, headings): (Vec<_>, Vec<_>) = seen[28..].iter().cloned().unzip();
    assert_eq!(file.run.positions, positions);
    assert_eq!(file.run.headings, Some(headings));
    assert_eq!(file.first_step, 28);
}

/// A robot moved by hand further than one action starts the window over.
#[test]
fn a_robot_moved_by_hand_starts_the_window_over() {
    let mut s = session(9, 4, ActionModel::Grid);
    let grid = s.grid().clone();
    let mut recorder = RunRecorder::new(&s, 50);
    for _ in 0..10 {
        let report = s.step(None).expect("a step");
        recorder.record(&s, &report);
    }
    let at = s.positions()[0];
    let far = grid
        .passable_cells()
        .find(|&c| {
            let (a, b) = (grid.coord(at), grid.coord(c));
            (a.x - b.x).abs() + (a.y - b.y).abs() > 3 && !s.positions().contains(&c)
        })
        .expect("a far free cell");
    s.report_positions(&[PositionReport { robot: 0, at: far, by_hand: true }]).expect("a free cell");
    let report = s.step(None).expect("a step");
    recorder.record(&s, &report);
    assert_eq!((recorder.first_step(), recorder.steps()), (11, 0));
    let report = s.step(None).expect("a step");
    recorder.record(&s, &report);
    let file = read_back(&recorder, &grid);
    assert_eq!((file.first_step, file.run.positions.len()), (11, 2));
    let tasks = listed_tasks(&file);
    assert!(replay(&grid, &file.run.positions[0], &tasks, tasks.len(), &file.run).is_ok());
}
