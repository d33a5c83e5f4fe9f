use super::*;
use crate::core::lifelong::replay;
use crate::core::motion::Heading;

fn text(file: &ResultFile) -> String {
    serde_json::to_string(file).unwrap()
}

/// A 3 × 2 map, robot 0 from cell 0 and robot 1 from cell 5.
fn grid_run() -> (Grid, LifelongRun, Vec<ListedTask>) {
    let g = Grid::new(3, 2, vec![true; 6]).unwrap();
    // Robot 0: 0 → 1 (R) → 4 (U: a row down) → 4 (W). Robot 1: 5 → 2 (D) → 2 → 2.
    let positions =
        vec![vec![Cell(0), Cell(5)], vec![Cell(1), Cell(2)], vec![Cell(4), Cell(2)], vec![Cell(4), Cell(2)]];
    let errands =
        vec![ErrandEvent { t: 1, robot: 0, task: 0, next: 1 }, ErrandEvent { t: 2, robot: 0, task: 0, next: 2 }];
    let run = LifelongRun {
        positions,
        headings: None,
        assignments: vec![vec![(0, Some(0))], vec![(2, Some(1))]],
        claimed_finished: 1,
        claimed_errands: Some(errands),
    };
    let tasks = vec![
        ListedTask { id: 0, revealed: 0, errands: vec![Cell(1), Cell(4)] },
        ListedTask { id: 1, revealed: 0, errands: vec![Cell(3)] },
    ];
    (g, run, tasks)
}

#[test]
fn a_run_round_trips_through_the_kit_layout() {
    let (g, run, tasks) = grid_run();
    let file = to_file(&g, &run, &tasks, &RunTimes::default());
    let v = file.to_value();
    assert_eq!(v["version"], "2024 LoRR");
    assert_eq!(v["actualPaths"][0], "R,U,W");
    assert_eq!(v["actualPaths"][1], "D,W,W");
    assert_eq!(v["plannerPaths"], v["actualPaths"]);
    assert_eq!(v["actualSchedule"][0], "1:0");
    assert_eq!(v["actualSchedule"][1], "1:-1,3:1", "stamped as the kit does, from its first step");
    assert_eq!(v["events"], serde_json::json!([[1, 0, 0, 1], [2, 0, 0, 2]]));
    assert_eq!(v["tasks"], serde_json::json!([[0, 0, [0, 1, 1, 1]], [1, 0, [1, 0]]]));
    // Robot 0 held task 0 for the moves from steps 0 and 1; robot 1 task 1 for the move from 2.
    assert_eq!(v["makespan"], 2);
    let back = read(&text(&file), &g).unwrap();
    assert_eq!(back.run.positions, run.positions);
    assert_eq!(back.run.assignments, run.assignments);
    assert_eq!(back.run.claimed_finished, 1);
    assert_eq!(back.run.claimed_errands, run.claimed_errands);
    assert_eq!(back.tasks.as_deref(), Some(&tasks[..]));
    assert_eq!(back.first_step, 0);
    let errands: Vec<Vec<Cell>> = tasks.iter().map(|t| t.errands.clone()).collect();
    assert!(replay(&g, &run.positions[0], &errands, 2, &back.run).is_ok());
}

#[test]
fn the_keys_come_in_the_kits_order() {
    let (g, run, tasks) = grid_run();
    let json = text(&to_file(&g, &run, &tasks, &RunTimes::default()));
    let keys = [
        "actionModel",
        "version",
        "teamSize",
        "numTaskFinished",
        "makespan",
        "numPlannerErrors",
        "numScheduleErrors",
        "numEntryTimeouts",
        "start",
        "actualPaths",
        "plannerPaths",
        "plannerTimes",
        "errors",
        "actualSchedule",
        "plannerSchedule",
        "scheduleErrors",
        "events",
        "tasks",
    ];
    let at: Vec<usize> = keys.iter().map(|k| json.find(&format!("\"{k}\":")).expect(k)).collect();
    assert!(at.windows(2).all(|w| w[0] < w[1]), "{json}");
    assert!(!json.contains("himapFirstStep"), "a whole run has no window start");
}

#[test]
fn a_rotation_run_round_trips_as_mapf_t() {
    use crate::core::motion::Heading::{East as E, North as N, South as S};
    let g = Grid::new(3, 2, vec![true; 6]).unwrap();
    // Robot 0: forward east (0 → 1), a clockwise turn to south, forward a
    // row down (1 → 4). Robot 1 on 5: a counter-clockwise turn to north,
    // forward a row up (5 → 2), then waits.
    let positions =
        vec![vec![Cell(0), Cell(5)], vec![Cell(1), Cell(5)], vec![Cell(1), Cell(2)], vec![Cell(4), Cell(2)]];
    let headings = vec![vec![E, E], vec![E, N], vec![S, N], vec![S, N]];
    let run = LifelongRun {
        positions,
        headings: Some(headings),
        assignments: vec![vec![], vec![]],
        claimed_finished: 0,
        claimed_errands: None,
    };
    let v = to_file(&g, &run, &[], &RunTimes::default()).to_value();
    assert_eq!(v["actionModel"], "MAPF_T");
    assert_eq!((v["actualPaths"][0].as_str(), v["actualPaths"][1].as_str()), (Some("F,R,F"), Some("C,F,W")));
    assert_eq!(v["start"][1], serde_json::json!([1, 2, "E"]));
    let back = from_json(&v.to_string(), &g).unwrap();
    assert_eq!((back.positions, back.headings), (run.positions, run.headings));
    assert_eq!(back.claimed_errands, Some(vec![]), "a 2024 file with no errand reached claims none");
}

#[test]
fn a_bad_file_names_the_field() {
    let g = Grid::new(3, 2, vec![true; 6]).unwrap();
    let field = |text: &str| match from_json(text, &g) {
        Err(ResultError::Field { field, .. }) => field,
        other => panic!("{other:?}"),
    };
    let base = r#""start": [[0, 0, "E"]], "actualSchedule": [""], "numTaskFinished": 0"#;
    assert_eq!(field(&format!(r#"{{"actionModel": "MAPF_X", {base}, "actualPaths": ["W"]}}"#)), "actionModel");
    assert_eq!(field(&format!(r#"{{"actionModel": "MAPF_T", {base}, "actualPaths": ["U"]}}"#)), "actualPaths[0]");
    let north = r#""start": [[0, 0, "Q"]], "actualSchedule": [""], "numTaskFinished": 0"#;
    assert_eq!(field(&format!(r#"{{"actionModel": "MAPF_T", {north}, "actualPaths": ["W"]}}"#)), "start[0]");
    // Facing east on the east edge, forward leaves the map.
    let edge = r#""start": [[0, 2, "E"]], "actualSchedule": [""], "numTaskFinished": 0"#;
    assert_eq!(field(&format!(r#"{{"actionModel": "MAPF_T", {edge}, "actualPaths": ["F"]}}"#)), "actualPaths[0]");
    assert_eq!(field(&format!(r#"{{"actionModel": "MAPF", {base}, "actualPaths": ["X"]}}"#)), "actualPaths[0]");
    assert_eq!(field(&format!(r#"{{"actionModel": "MAPF", {base}, "actualPaths": ["D"]}}"#)), "actualPaths[0]");
    // The 2024 layout's events and tasks are checked where the file says it is one.
    let v2024 = format!(r#""version": "2024 LoRR", "actionModel": "MAPF", {base}, "actualPaths": ["W"]"#);
    assert_eq!(field(&format!(r#"{{{v2024}, "events": [[1, 0, 0]]}}"#)), "events[0]");
    assert_eq!(field(&format!(r#"{{{v2024}, "tasks": [[0, 0, [0, 7]]]}}"#)), "tasks[0]", "off the map");
    assert_eq!(field(&format!(r#"{{{v2024}, "tasks": [[0, 0, [0]]]}}"#)), "tasks[0]");
}

#[test]
fn older_files_read_with_their_events_and_tasks_left_unread() {
    let g = Grid::new(3, 2, vec![true; 6]).unwrap();
    // As himap wrote them before: the 2023 kit's events and tasks.
    let old = r#"{"actionModel": "MAPF", "version": "himap", "start": [[0, 0, "E"]], "actualPaths": ["R"],
        "actualSchedule": ["1:0"], "numTaskFinished": 1, "events": [[0, 0, "assigned"], [1, 0, "finished"]],
        "tasks": [[0, 0, 1]]}"#;
    let file = read(old, &g).unwrap();
    assert_eq!(file.run.assignments, vec![vec![(0, Some(0))]]);
    assert_eq!((file.run.claimed_errands, file.tasks), (None, None));
}

#[test]
fn reads_the_2024_kits_comma_separated_schedules_and_older_semicolons() {
    let g = Grid::new(3, 2, vec![true; 6]).unwrap();
    let file = |schedule: &str| {
        format!(
            r#"{{"actionModel": "MAPF_T", "start": [[0, 0, "E"]], "actualPaths": ["F,F,W"],
            "actualSchedule": ["{schedule}"], "numTaskFinished": 1}}"#
        )
    };
    for schedule in ["1:4,3:7", "1:4;3:7;"] {
        let run = from_json(&file(schedule), &g).unwrap();
        assert_eq!(run.assignments, vec![vec![(0, Some(4)), (2, Some(7))]], "{schedule}");
    }
    // The kit writes -1 where its scheduler took a task back, and at the
    // first step for a robot given nothing (no change: not read as one).
    let run = from_json(&file("1:4,2:-1,3:7"), &g).unwrap();
    assert_eq!(run.assignments, vec![vec![(0, Some(4)), (1, None), (2, Some(7))]]);
    let run = from_json(&file("1:-1,3:7"), &g).unwrap();
    assert_eq!(run.assignments, vec![vec![(2, Some(7))]]);
    // And T where its planner timed out: a wait.
    let run = from_json(&file("1:4").replace("F,F,W", "F,T,F"), &g).unwrap();
    let cells: Vec<Vec<Cell>> = [0, 1, 1, 2].iter().map(|&c| vec![Cell(c)]).collect();
    assert_eq!(run.positions, cells);
    assert_eq!(run.headings.map(|h| h[3][0]), Some(Heading::East));
}
