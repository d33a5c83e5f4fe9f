//! Reading a run file back: positions, headings and assignments for the
//! replay, and in the 2024 layout the errand events it claims and the tasks
//! it lists.

use super::{ListedTask, ResultError, VERSION_2024};
use crate::core::grid::{Cell, Grid};
use crate::core::lifelong::{ErrandEvent, LifelongRun};
use crate::core::motion::{Heading, Turn};
use serde_json::Value;

/// A run file as read.
#[derive(Clone, Debug)]
pub struct RunFile {
    /// The run, with the errand events it claims (2024 layout) for the replay to check.
    pub run: LifelongRun,
    /// The tasks it lists (2024 layout); None in older files, or where the
    /// kit was told to leave them out.
    pub tasks: Option<Vec<ListedTask>>,
    /// `himapFirstStep`: a session window's first step; 0 for a whole run.
    pub first_step: usize,
}

fn bad(field: &str, message: String) -> ResultError {
    ResultError::Field { field: field.into(), message }
}

/// Reads a run file (either model; the kit's own output too) back into
/// positions, headings and assignments.
pub fn from_json(text: &str, grid: &Grid) -> Result<LifelongRun, ResultError> {
    read(text, grid).map(|file| file.run)
}

/// Reads a run file, with the events and tasks of the 2024 layout.
pub fn read(text: &str, grid: &Grid) -> Result<RunFile, ResultError> {
    let v: Value = serde_json::from_str(text).map_err(|e| ResultError::Json(e.to_string()))?;
    let model = v["actionModel"].as_str().unwrap_or("");
    let rotation = match model {
        "MAPF" => false,
        "MAPF_T" => true,
        _ => return Err(bad("actionModel", format!("`{model}`: expected `MAPF` (grid) or `MAPF_T` (rotation)"))),
    };
    let starts = v["start"].as_array().ok_or_else(|| bad("start", "expected an array of [row, col, ...]".into()))?;
    let at = starts
        .iter()
        .enumerate()
        .map(|(r, s)| {
            cell(grid, &s[0], &s[1])
                .ok_or_else(|| bad(&format!("start[{r}]"), "expected [row, col, ...] on the map".into()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let facing = if rotation {
        let facing = starts
            .iter()
            .enumerate()
            .map(|(r, s)| {
                s[2].as_str().and_then(Heading::from_letter).ok_or_else(|| {
                    bad(&format!("start[{r}]"), "expected [row, col, \"E\" | \"S\" | \"W\" | \"N\"]".into())
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Some(facing)
    } else {
        None
    };
    let (positions, headings) = moves(&v, grid, at, facing)?;
    let assignments = schedules(&v, positions[0].len())?;
    let claimed = v["numTaskFinished"].as_u64().ok_or_else(|| bad("numTaskFinished", "expected a count".into()))?;
    let layout_2024 = v["version"].as_str() == Some(VERSION_2024);
    let claimed_errands = if layout_2024 && !v["events"].is_null() { Some(events(&v["events"])?) } else { None };
    let tasks = if layout_2024 && !v["tasks"].is_null() { Some(tasks(&v["tasks"], grid)?) } else { None };
    let first_step = match &v["himapFirstStep"] {
        Value::Null => 0,
        step => step.as_u64().ok_or_else(|| bad("himapFirstStep", "expected a step".into()))? as usize,
    };
    let run = LifelongRun { positions, headings, assignments, claimed_finished: claimed as usize, claimed_errands };
    Ok(RunFile { run, tasks, first_step })
}

/// `[row, col]` as a cell of `grid`.
fn cell(grid: &Grid, row: &Value, col: &Value) -> Option<Cell> {
    let (row, col) = (row.as_u64()?, col.as_u64()?);
    (row < grid.height() as u64 && col < grid.width() as u64).then(|| Cell(row as u32 * grid.width() + col as u32))
}

type Moves = (Vec<Vec<Cell>>, Option<Vec<Vec<Heading>>>);

/// `actualPaths` walked from the starts: every step's positions (and headings).
fn moves(v: &Value, grid: &Grid, at: Vec<Cell>, facing: Option<Vec<Heading>>) -> Result<Moves, ResultError> {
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
    let mut positions = vec![at];
    let mut headings = facing.map(|f| vec![f]);
    for t in 0..steps {
        let mut next = Vec::with_capacity(moves.len());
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
            let (dr, dc) = match &headings {
                None => match action {
                    "U" => (1, 0),
                    "D" => (-1, 0),
                    "L" => (0, -1),
                    "R" => (0, 1),
                    "W" => (0, 0),
                    _ => return Err(bad(&field(), format!("step {t}: `{action}` is not one of U, D, L, R, W"))),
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
                    delta
                }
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
    Ok((positions, headings))
}

/// One robot's `(step, task)` changes.
type Schedule = Vec<(usize, Option<usize>)>;

/// `actualSchedule`: per robot its `(step, task)` changes, in the replay's
/// steps (the kit's stamp less one).
fn schedules(v: &Value, robots: usize) -> Result<Vec<Schedule>, ResultError> {
    let schedule =
        v["actualSchedule"].as_array().ok_or_else(|| bad("actualSchedule", "expected an array of strings".into()))?;
    if schedule.len() != robots {
        return Err(bad("actualSchedule", format!("{} schedules for {robots} robots", schedule.len())));
    }
    let mut assignments = Vec::with_capacity(robots);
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
            let change = parsed.ok_or_else(|| bad(&field, format!("`{part}` is not `step:task`")))?;
            // A robot that starts with nothing is listed as given nothing at
            // its first step: no change.
            if !(list.is_empty() && change == (0, None)) {
                list.push(change);
            }
        }
        assignments.push(list);
    }
    Ok(assignments)
}

/// `events`: `[t, robot, task, next]` each.
fn events(events: &Value) -> Result<Vec<ErrandEvent>, ResultError> {
    let list = events.as_array().ok_or_else(|| bad("events", "expected an array of [t, robot, task, next]".into()))?;
    list.iter()
        .enumerate()
        .map(|(i, e)| {
            let n = |k: usize| e.get(k).and_then(Value::as_u64).map(|x| x as usize);
            match (e.as_array().map(Vec::len), n(0), n(1), n(2), n(3)) {
                (Some(4), Some(t), Some(robot), Some(task), Some(next)) => Ok(ErrandEvent { t, robot, task, next }),
                _ => Err(bad(&format!("events[{i}]"), "expected [t, robot, task, next], four counts".into())),
            }
        })
        .collect()
}

/// `tasks`: `[id, t_revealed, [row, col, ...]]` each.
fn tasks(tasks: &Value, grid: &Grid) -> Result<Vec<ListedTask>, ResultError> {
    let list = tasks.as_array().ok_or_else(|| bad("tasks", "expected an array of [id, t, [row, col, ...]]".into()))?;
    list.iter()
        .enumerate()
        .map(|(i, t)| {
            let wrong = || bad(&format!("tasks[{i}]"), "expected [id, t_revealed, [row, col, ...]] on the map".into());
            let (Some(id), Some(revealed), Some(flat)) = (t[0].as_u64(), t[1].as_u64(), t[2].as_array()) else {
                return Err(wrong());
            };
            if flat.is_empty() || flat.len() % 2 != 0 {
                return Err(wrong());
            }
            let errands = flat.chunks(2).map(|rc| cell(grid, &rc[0], &rc[1])).collect::<Option<Vec<_>>>();
            Ok(ListedTask { id: id as usize, revealed: revealed as usize, errands: errands.ok_or_else(wrong)? })
        })
        .collect()
}
