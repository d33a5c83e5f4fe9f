//! Lifelong runs in the LoRR start kit's documented output layout, the input
//! of PlanViz (the competition's visualiser; not yet tried on ours), read
//! back by `himap validate --lifelong`.
//!
//! Grid model: `actionModel` is `MAPF` and each robot's `actualPaths` entry
//! is PlanViz's letters, comma-separated: `U` to the next row down (row + 1),
//! `D` to the row above, `L` and `R` a column left and right, `W` a wait.
//! `start` holds `[row, col, "E"]` per robot, `actualSchedule` per robot
//! `s:task` for each change of its task, joined by commas (as the 2024 kit
//! writes them: `s` is the step after the one the task was given at, the
//! first whose errand check reads it; `task` -1 where it was taken back),
//! `events` `[t, task, "assigned" | "finished"]`.
//!
//! Rotation model: `actionModel` is `MAPF_T` and the letters are the kit's,
//! `F` forward, `R` a clockwise and `C` a counter-clockwise quarter turn, `W`
//! a wait ([`crate::core::motion`]); every robot starts facing east. In
//! either model the kit writes `T` for a step its planner timed out on,
//! when every robot waited: read as `W`.

use crate::core::grid::{Cell, Grid};
use crate::core::lifelong::LifelongRun;
use crate::core::motion::{Heading, Pose, Turn};
use serde_json::{json, Value};
use thiserror::Error;

#[derive(Debug, Error, PartialEq, Eq)]
pub enum ResultError {
    #[error("not JSON: {0}")]
    Json(String),
    #[error("`{field}`: {message}")]
    Field { field: String, message: String },
}

/// What a run file says beside the moves: timing and the counts it claims.
#[derive(Clone, Debug, Default)]
pub struct RunTimes {
    /// Seconds each step's planning took.
    pub planner_times: Vec<f64>,
    /// Steps whose planning overran the step budget.
    pub timeouts: usize,
}

/// The letter of the move `from` → `to` (a wait, or one step to a neighbour).
fn letter(grid: &Grid, from: Cell, to: Cell) -> char {
    let (fr, fc) = grid.row_col(from);
    let (tr, tc) = grid.row_col(to);
    match (tr as i64 - fr as i64, tc as i64 - fc as i64) {
        (1, 0) => 'U',
        (-1, 0) => 'D',
        (0, -1) => 'L',
        (0, 1) => 'R',
        _ => 'W',
    }
}

/// The run as the kit's output JSON. `finished` is `(step, task, robot)`.
pub fn to_json(
    grid: &Grid,
    tasks: &[Vec<Cell>],
    run: &LifelongRun,
    finished: &[(usize, usize, usize)],
    times: &RunTimes,
) -> Value {
    let n = run.positions.first().map_or(0, Vec::len);
    let starts: Vec<Value> = (0..n)
        .map(|r| {
            let (row, col) = grid.row_col(run.positions[0][r]);
            json!([row, col, "E"])
        })
        .collect();
    let paths: Vec<String> = (0..n)
        .map(|r| {
            let letters: Vec<String> = (1..run.positions.len())
                .map(|t| {
                    let (from, to) = (run.positions[t - 1][r], run.positions[t][r]);
                    match &run.headings {
                        None => letter(grid, from, to),
                        Some(h) => {
                            Pose::new(from, h[t - 1][r]).turn_to(grid, Pose::new(to, h[t][r])).map_or('?', Turn::letter)
                        }
                    }
                    .to_string()
                })
                .collect();
            letters.join(",")
        })
        .collect();
    // The 2024 kit's layout: `step:task` pairs joined by commas, -1 for
    // none. The kit stamps an assignment made before the move from step t
    // with t + 1, the step whose errand check first reads it.
    let task_text = |task: Option<usize>| task.map_or("-1".to_string(), |k| k.to_string());
    let schedule: Vec<String> = run
        .assignments
        .iter()
        .map(|list| {
            list.iter().map(|&(t, task)| format!("{}:{}", t + 1, task_text(task))).collect::<Vec<_>>().join(",")
        })
        .collect();
    let given = || run.assignments.iter().flatten().filter_map(|&(t, task)| Some((t, task?)));
    let mut events: Vec<(usize, usize, &str)> = given()
        .map(|(t, task)| (t, task, "assigned"))
        .chain(finished.iter().map(|&(t, task, _)| (t, task, "finished")))
        .collect();
    events.sort();
    let mut used: Vec<usize> = given().map(|(_, task)| task).collect();
    used.sort_unstable();
    used.dedup();
    let task_list: Vec<Value> = used
        .iter()
        .map(|&k| {
            let mut v = vec![json!(k)];
            for &c in &tasks[k] {
                let (row, col) = grid.row_col(c);
                v.push(json!(row));
                v.push(json!(col));
            }
            Value::Array(v)
        })
        .collect();
    json!({
        "actionModel": if run.headings.is_some() { "MAPF_T" } else { "MAPF" },
        "version": "himap",
        "teamSize": n,
        "start": starts,
        "numTaskFinished": finished.len(),
        "makespan": run.positions.len().saturating_sub(1),
        "actualPaths": paths,
        "actualSchedule": schedule,
        "events": events.iter().map(|(t, k, what)| json!([t, k, what])).collect::<Vec<_>>(),
        "tasks": task_list,
        "numEntryTimeouts": times.timeouts,
        "plannerTimes": times.planner_times,
    })
}

/// Reads a run file (either model; the kit's own output too) back into
/// positions, headings and assignments.
pub fn from_json(text: &str, grid: &Grid) -> Result<LifelongRun, ResultError> {
    let v: Value = serde_json::from_str(text).map_err(|e| ResultError::Json(e.to_string()))?;
    let bad = |field: &str, message: String| ResultError::Field { field: field.into(), message };
    let model = v["actionModel"].as_str().unwrap_or("");
    let rotation = match model {
        "MAPF" => false,
        "MAPF_T" => true,
        _ => return Err(bad("actionModel", format!("`{model}`: expected `MAPF` (grid) or `MAPF_T` (rotation)"))),
    };
    let starts = v["start"].as_array().ok_or_else(|| bad("start", "expected an array of [row, col, ...]".into()))?;
    let mut at = Vec::with_capacity(starts.len());
    for (r, s) in starts.iter().enumerate() {
        let (row, col) = (s[0].as_u64(), s[1].as_u64());
        let cell = match (row, col) {
            (Some(row), Some(col)) if row < grid.height() as u64 && col < grid.width() as u64 => {
                Cell(row as u32 * grid.width() + col as u32)
            }
            _ => return Err(bad(&format!("start[{r}]"), "expected [row, col, ...] on the map".into())),
        };
        at.push(cell);
    }
    let paths = v["actualPaths"].as_array().ok_or_else(|| bad("actualPaths", "expected an array of strings".into()))?;
    if paths.len() != at.len() {
        return Err(bad("actualPaths", format!("{} paths for {} robots", paths.len(), at.len())));
    }
    let moves: Vec<Vec<&str>> = paths
        .iter()
        .enumerate()
        .map(|(r, p)| {
            let p = p.as_str().ok_or_else(|| bad(&format!("actualPaths[{r}]"), "expected a string".into()))?;
            Ok(if p.is_empty() { Vec::new() } else { p.split(',').collect() })
        })
        .collect::<Result<_, ResultError>>()?;
    let steps = moves.iter().map(Vec::len).max().unwrap_or(0);
    let mut positions = vec![at.clone()];
    // The replay checks that robots start facing east; the file says how they start.
    let mut headings = if rotation {
        let facing = starts
            .iter()
            .enumerate()
            .map(|(r, s)| {
                s[2].as_str().and_then(Heading::from_letter).ok_or_else(|| {
                    bad(&format!("start[{r}]"), "expected [row, col, \"E\" | \"S\" | \"W\" | \"N\"]".into())
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Some(vec![facing])
    } else {
        None
    };
    for t in 0..steps {
        let mut next = Vec::with_capacity(at.len());
        let mut facing = Vec::new();
        for (r, m) in moves.iter().enumerate() {
            let field = || format!("actualPaths[{r}]");
            let (row, col) = grid.row_col(positions[t][r]);
            let (row, col) = (row as i64, col as i64);
            let Some(action) = m.get(t).copied() else {
                return Err(bad(&field(), format!("{} moves, others have {steps}", m.len())));
            };
            // `T`: the kit's planner ran out of time that step, and every robot waited.
            let action = if action == "T" { "W" } else { action };
            let step = match &mut headings {
                None => match action {
                    "U" => Some((1, 0)),
                    "D" => Some((-1, 0)),
                    "L" => Some((0, -1)),
                    "R" => Some((0, 1)),
                    "W" => Some((0, 0)),
                    _ => None,
                },
                Some(h) => {
                    let was = h[t][r];
                    let (now, delta) = match Turn::from_letter(action) {
                        Some(Turn::Forward) => {
                            let (dr, dc) = was.as_move().delta();
                            (was, (i64::from(dr), i64::from(dc)))
                        }
                        Some(Turn::Clockwise) => (was.clockwise(), (0, 0)),
                        Some(Turn::CounterClockwise) => (was.counter_clockwise(), (0, 0)),
                        Some(Turn::Wait) => (was, (0, 0)),
                        None => return Err(bad(&field(), format!("step {t}: `{action}` is not one of F, R, C, W"))),
                    };
                    facing.push(now);
                    Some(delta)
                }
            };
            let Some((dr, dc)) = step else {
                return Err(bad(&field(), format!("step {t}: `{action}` is not one of U, D, L, R, W")));
            };
            let (row, col) = (row + dr, col + dc);
            if row < 0 || col < 0 || row >= grid.height() as i64 || col >= grid.width() as i64 {
                return Err(bad(&field(), format!("step {t}: the move leaves the map")));
            }
            next.push(Cell(row as u32 * grid.width() + col as u32));
        }
        positions.push(next);
        if let Some(h) = &mut headings {
            h.push(facing);
        }
    }
    let schedule =
        v["actualSchedule"].as_array().ok_or_else(|| bad("actualSchedule", "expected an array of strings".into()))?;
    if schedule.len() != at.len() {
        return Err(bad("actualSchedule", format!("{} schedules for {} robots", schedule.len(), at.len())));
    }
    let mut assignments = Vec::with_capacity(at.len());
    for (r, s) in schedule.iter().enumerate() {
        let field = format!("actualSchedule[{r}]");
        let s = s.as_str().ok_or_else(|| bad(&field, "expected a string".into()))?;
        let mut list = Vec::new();
        // Commas in the 2024 kit's files, semicolons in older ones.
        for part in s.split([',', ';']).filter(|p| !p.is_empty()) {
            // `-1`: from that step the robot holds none.
            let task = |k: &str| if k == "-1" { Some(None) } else { k.parse().ok().map(Some) };
            // The kit's step t + 1 (at least 1): the assignment made at step t.
            let step = |t: &str| t.parse::<usize>().ok()?.checked_sub(1);
            let parsed = part.split_once(':').and_then(|(t, k)| Some((step(t)?, task(k)?)));
            list.push(parsed.ok_or_else(|| bad(&field, format!("`{part}` is not `step:task`")))?);
        }
        assignments.push(list);
    }
    let claimed = v["numTaskFinished"].as_u64().ok_or_else(|| bad("numTaskFinished", "expected a count".into()))?;
    Ok(LifelongRun { positions, headings, assignments, claimed_finished: claimed as usize })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_round_trips_through_the_kit_layout() {
        let g = Grid::new(3, 2, vec![true; 6]).unwrap();
        // Robot 0: 0 → 1 (R) → 4 (U: a row down) → 4 (W). Robot 1: 5 → 2 (D) → 2 → 1... kept apart.
        let positions =
            vec![vec![Cell(0), Cell(5)], vec![Cell(1), Cell(2)], vec![Cell(4), Cell(2)], vec![Cell(4), Cell(2)]];
        let run = LifelongRun {
            positions,
            headings: None,
            assignments: vec![vec![(0, Some(0))], vec![(2, Some(1))]],
            claimed_finished: 1,
        };
        let tasks = vec![vec![Cell(4)], vec![Cell(3)]];
        let v = to_json(&g, &tasks, &run, &[(2, 0, 0)], &RunTimes::default());
        assert_eq!(v["actualPaths"][0], "R,U,W");
        assert_eq!(v["actualPaths"][1], "D,W,W");
        assert_eq!(v["actualSchedule"][1], "3:1", "stamped as the kit does: the step after it was made");
        let back = from_json(&v.to_string(), &g).unwrap();
        assert_eq!(back.positions, run.positions);
        assert_eq!(back.assignments, run.assignments);
        assert_eq!(back.claimed_finished, 1);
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
        let run =
            LifelongRun { positions, headings: Some(headings), assignments: vec![vec![], vec![]], claimed_finished: 0 };
        let v = to_json(&g, &[], &run, &[], &RunTimes::default());
        assert_eq!(v["actionModel"], "MAPF_T");
        assert_eq!((v["actualPaths"][0].as_str(), v["actualPaths"][1].as_str()), (Some("F,R,F"), Some("C,F,W")));
        let back = from_json(&v.to_string(), &g).unwrap();
        assert_eq!((back.positions, back.headings), (run.positions, run.headings));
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
        // The kit writes -1 where its scheduler took a task back.
        let run = from_json(&file("1:4,2:-1,3:7"), &g).unwrap();
        assert_eq!(run.assignments, vec![vec![(0, Some(4)), (1, None), (2, Some(7))]]);
        // And T where its planner timed out: a wait.
        let run = from_json(&file("1:4").replace("F,F,W", "F,T,F"), &g).unwrap();
        let cells: Vec<Vec<Cell>> = [0, 1, 1, 2].iter().map(|&c| vec![Cell(c)]).collect();
        assert_eq!(run.positions, cells);
    }
}
