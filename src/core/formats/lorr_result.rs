//! Lifelong runs in the LoRR start kit's documented output layout, the input
//! of PlanViz (the competition's visualiser; not yet tried on ours), read
//! back by `himap validate --lifelong`.
//!
//! Grid model: `actionModel` is `MAPF` and each robot's `actualPaths` entry
//! is PlanViz's letters, comma-separated: `U` to the next row down (row + 1),
//! `D` to the row above, `L` and `R` a column left and right, `W` a wait.
//! `start` holds `[row, col, "E"]` per robot, `actualSchedule` per robot
//! `t:task;` for each assignment, `events` `[t, task, "assigned" | "finished"]`.

use crate::core::grid::{Cell, Grid};
use crate::core::lifelong::LifelongRun;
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
            let letters: Vec<String> =
                run.positions.windows(2).map(|w| letter(grid, w[0][r], w[1][r]).to_string()).collect();
            letters.join(",")
        })
        .collect();
    let schedule: Vec<String> =
        run.assignments.iter().map(|list| list.iter().map(|(t, task)| format!("{t}:{task};")).collect()).collect();
    let mut events: Vec<(usize, usize, &str)> = run
        .assignments
        .iter()
        .flat_map(|list| list.iter().map(|&(t, task)| (t, task, "assigned")))
        .chain(finished.iter().map(|&(t, task, _)| (t, task, "finished")))
        .collect();
    events.sort();
    let mut used: Vec<usize> = run.assignments.iter().flatten().map(|&(_, task)| task).collect();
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
        "actionModel": "MAPF",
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

/// Reads a run file (grid model) back into positions and assignments.
pub fn from_json(text: &str, grid: &Grid) -> Result<LifelongRun, ResultError> {
    let v: Value = serde_json::from_str(text).map_err(|e| ResultError::Json(e.to_string()))?;
    let bad = |field: &str, message: String| ResultError::Field { field: field.into(), message };
    let model = v["actionModel"].as_str().unwrap_or("");
    if model != "MAPF" {
        return Err(bad("actionModel", format!("`{model}`; this replay reads the grid model, `MAPF`")));
    }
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
    for t in 0..steps {
        let mut next = Vec::with_capacity(at.len());
        for (r, m) in moves.iter().enumerate() {
            let field = || format!("actualPaths[{r}]");
            let here = positions[t][r];
            let (row, col) = grid.row_col(here);
            let (row, col) = (row as i64, col as i64);
            let (row, col) = match m.get(t).copied() {
                Some("U") => (row + 1, col),
                Some("D") => (row - 1, col),
                Some("L") => (row, col - 1),
                Some("R") => (row, col + 1),
                Some("W") => (row, col),
                Some(other) => return Err(bad(&field(), format!("step {t}: `{other}` is not one of U, D, L, R, W"))),
                None => return Err(bad(&field(), format!("{} moves, others have {steps}", m.len()))),
            };
            if row < 0 || col < 0 || row >= grid.height() as i64 || col >= grid.width() as i64 {
                return Err(bad(&field(), format!("step {t}: the move leaves the map")));
            }
            next.push(Cell(row as u32 * grid.width() + col as u32));
        }
        positions.push(next);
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
        for part in s.split(';').filter(|p| !p.is_empty()) {
            let parsed = part.split_once(':').and_then(|(t, k)| Some((t.parse().ok()?, k.parse().ok()?)));
            list.push(parsed.ok_or_else(|| bad(&field, format!("`{part}` is not `step:task`")))?);
        }
        assignments.push(list);
    }
    let claimed = v["numTaskFinished"].as_u64().ok_or_else(|| bad("numTaskFinished", "expected a count".into()))?;
    Ok(LifelongRun { positions, assignments, claimed_finished: claimed as usize })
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
        let run = LifelongRun { positions, assignments: vec![vec![(0, 0)], vec![(2, 1)]], claimed_finished: 1 };
        let tasks = vec![vec![Cell(4)], vec![Cell(3)]];
        let v = to_json(&g, &tasks, &run, &[(2, 0, 0)], &RunTimes::default());
        assert_eq!(v["actualPaths"][0], "R,U,W");
        assert_eq!(v["actualPaths"][1], "D,W,W");
        assert_eq!(v["actualSchedule"][1], "2:1;");
        let back = from_json(&v.to_string(), &g).unwrap();
        assert_eq!(back.positions, run.positions);
        assert_eq!(back.assignments, run.assignments);
        assert_eq!(back.claimed_finished, 1);
    }

    #[test]
    fn a_bad_file_names_the_field() {
        let g = Grid::new(3, 2, vec![true; 6]).unwrap();
        let field = |text: &str| match from_json(text, &g) {
            Err(ResultError::Field { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        let base = r#""start": [[0, 0, "E"]], "actualSchedule": [""], "numTaskFinished": 0"#;
        assert_eq!(field(&format!(r#"{{"actionModel": "MAPF_T", {base}, "actualPaths": ["W"]}}"#)), "actionModel");
        assert_eq!(field(&format!(r#"{{"actionModel": "MAPF", {base}, "actualPaths": ["X"]}}"#)), "actualPaths[0]");
        assert_eq!(field(&format!(r#"{{"actionModel": "MAPF", {base}, "actualPaths": ["D"]}}"#)), "actualPaths[0]");
    }
}
