//! League of Robot Runners (LoRR) 2024 problem files, as its start kit reads
//! them (`../shared/lifelong/README.md`, "Formats"):
//!
//! - a problem JSON: `mapFile`, `agentFile`, `taskFile` (paths relative to
//!   the JSON), `teamSize` (the first `teamSize` agents), `numTasksReveal`;
//! - an agents file: a `#` version line, the count, then one start location
//!   a line;
//! - a tasks file: the version line, the count, then one task a line, its
//!   errands' locations comma-separated, to be visited in order.
//!
//! A location is one integer, `row * width + col`: this crate's [`Cell`]
//! index. The map is MovingAI text ([`parse_map`]; LoRR's `E` emitters and
//! `S` service points are free cells). Every error names the file and, for
//! the location files, the line and what was expected there.

use crate::core::formats::map::{parse_map, MapParseError};
use crate::core::grid::{Cell, Grid};
use crate::core::IoError;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum LorrError {
    #[error(transparent)]
    Io(#[from] IoError),
    #[error("{path}: not a LoRR problem: {message}")]
    Problem { path: PathBuf, message: String },
    #[error("{path}: {source}")]
    Map { path: PathBuf, source: MapParseError },
    #[error("{path}, line {line}: expected {expected}, found `{found}`")]
    Line { path: PathBuf, line: usize, expected: String, found: String },
}

/// A problem as the kit runs it: the map, the team's starts and every task
/// in file order (the kit reveals them in that order).
#[derive(Clone, Debug)]
pub struct LorrProblem {
    /// The problem file's stem, e.g. `warehouse_large_5000`.
    pub name: String,
    pub grid: Arc<Grid>,
    /// The first `teamSize` starts of the agents file.
    pub starts: Vec<Cell>,
    /// Each task's errands, in the order they must be reached.
    pub tasks: Vec<Vec<Cell>>,
    /// `numTasksReveal`: the open pool holds this many tasks per robot.
    pub tasks_reveal: f64,
}

/// The problem JSON's keys; unknown ones (e.g. `version`) are allowed, as the kit does.
#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct ProblemFile {
    map_file: PathBuf,
    agent_file: PathBuf,
    task_file: PathBuf,
    team_size: usize,
    num_tasks_reveal: f64,
}

impl LorrProblem {
    /// Reads a problem JSON and the three files it names.
    pub fn load(path: &Path) -> Result<LorrProblem, LorrError> {
        let problem = |message: String| LorrError::Problem { path: path.to_owned(), message };
        let file: ProblemFile = serde_json::from_str(&read(path)?).map_err(|e| problem(e.to_string()))?;
        if !(file.num_tasks_reveal.is_finite() && file.num_tasks_reveal > 0.0) {
            return Err(problem(format!("numTasksReveal must be positive, got {}", file.num_tasks_reveal)));
        }
        if file.team_size == 0 {
            return Err(problem("teamSize must be at least 1".into()));
        }
        let base = path.parent().unwrap_or(Path::new("."));
        let map_path = base.join(&file.map_file);
        let grid = parse_map(&read(&map_path)?).map_err(|source| LorrError::Map { path: map_path, source })?;
        let agents_path = base.join(&file.agent_file);
        let agents = parse_locations(&read(&agents_path)?, &agents_path, &grid, Entry::Start)?;
        if agents.len() < file.team_size {
            return Err(problem(format!(
                "teamSize is {} but {} holds {} starts",
                file.team_size,
                agents_path.display(),
                agents.len()
            )));
        }
        let starts: Vec<Cell> = agents.into_iter().take(file.team_size).map(|mut a| a.remove(0)).collect();
        let tasks_path = base.join(&file.task_file);
        let tasks = parse_locations(&read(&tasks_path)?, &tasks_path, &grid, Entry::Task)?;
        if tasks.is_empty() {
            return Err(problem(format!("{} holds no task", tasks_path.display())));
        }
        let name = path.file_stem().map_or_else(|| "problem".into(), |s| s.to_string_lossy().into_owned());
        Ok(LorrProblem { name, grid: Arc::new(grid), starts, tasks, tasks_reveal: file.num_tasks_reveal })
    }

    /// How many tasks the open pool holds: `numTasksReveal × teamSize`, rounded up.
    pub fn pool_size(&self) -> usize {
        (self.tasks_reveal * self.starts.len() as f64).ceil() as usize
    }
}

fn read(path: &Path) -> Result<String, LorrError> {
    std::fs::read_to_string(path).map_err(|error| LorrError::Io(IoError { path: path.to_owned(), error }))
}

/// What a line of a locations file holds.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Entry {
    /// One location.
    Start,
    /// One or more, comma-separated.
    Task,
}

/// An agents or tasks file: the version line(s) starting with `#`, the
/// count, then exactly that many entries (blank lines after them allowed).
fn parse_locations(text: &str, path: &Path, grid: &Grid, entry: Entry) -> Result<Vec<Vec<Cell>>, LorrError> {
    let error = |line: usize, expected: &str, found: &str| LorrError::Line {
        path: path.to_owned(),
        line,
        expected: expected.to_owned(),
        found: found.chars().take(80).collect(),
    };
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.starts_with('#'));
    let (line, count) = lines.next().ok_or_else(|| error(1, "the number of entries", "end of file"))?;
    let count: usize = count.parse().map_err(|_| error(line, "the number of entries", count))?;
    let what = match entry {
        Entry::Start => "a start location (row * width + col, a free cell)",
        Entry::Task => "a task: errand locations, comma-separated (row * width + col, free cells)",
    };
    // Reserve no more than the text can hold: a count alone must not allocate its claim.
    let mut out = Vec::with_capacity(count.min(text.len() / 2));
    for _ in 0..count {
        let (line, content) = lines.next().ok_or_else(|| error(text.lines().count() + 1, what, "end of file"))?;
        let cells: Option<Vec<Cell>> = content.split(',').map(|s| location(s.trim(), grid)).collect();
        let fits = |cells: &Vec<Cell>| entry == Entry::Task || cells.len() == 1;
        match cells.filter(fits) {
            Some(cells) => out.push(cells),
            None => return Err(error(line, what, content)),
        }
    }
    if let Some((line, extra)) = lines.find(|(_, l)| !l.is_empty()) {
        return Err(error(line, &format!("the end of the file after {count} entries"), extra));
    }
    Ok(out)
}

/// A location on `grid`'s free cells.
fn location(text: &str, grid: &Grid) -> Option<Cell> {
    let index: u32 = text.parse().ok()?;
    let cell = Cell(index);
    (cell.index() < grid.num_cells() && grid.is_passable(cell)).then_some(cell)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A problem in a fresh folder: `map` rows, the agents and tasks files' texts.
    fn folder(name: &str, rows: &[&str], agents: &str, tasks: &str, team: usize) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("himap-lorr-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let map = format!("type octile\nheight {}\nwidth {}\nmap\n{}\n", rows.len(), rows[0].len(), rows.join("\n"));
        std::fs::write(dir.join("m.map"), map).unwrap();
        std::fs::write(dir.join("a.agents"), agents).unwrap();
        std::fs::write(dir.join("t.tasks"), tasks).unwrap();
        let json = format!(
            r#"{{"mapFile": "m.map", "agentFile": "a.agents", "taskFile": "t.tasks", "teamSize": {team},
               "numTasksReveal": 1.5, "version": "2024 LoRR"}}"#
        );
        std::fs::write(dir.join("p.json"), json).unwrap();
        dir.join("p.json")
    }

    const ROWS: [&str; 3] = ["..E.", ".@S.", "...."];
    const VERSION: &str = "# version for LoRR 2024\n";

    #[test]
    fn a_problem_loads_with_its_starts_and_tasks_in_file_order() {
        let agents = format!("{VERSION}3\n0\n3\n11\n");
        let tasks = format!("{VERSION}2\n2,6\n8,0,11\n");
        let p = LorrProblem::load(&folder("ok", &ROWS, &agents, &tasks, 2)).unwrap();
        assert_eq!(p.starts, [Cell(0), Cell(3)], "the first teamSize agents");
        assert_eq!(p.tasks, [vec![Cell(2), Cell(6)], vec![Cell(8), Cell(0), Cell(11)]]);
        assert_eq!(p.pool_size(), 3);
        assert_eq!(p.name, "p");
        assert!(p.grid.is_passable(Cell(2)) && p.grid.is_passable(Cell(6)), "E and S are free");
    }

    #[test]
    fn a_malformed_file_names_the_line_and_what_was_expected() {
        let tasks = format!("{VERSION}1\n2,6\n");
        let case = |agents: String| {
            let e = LorrProblem::load(&folder("bad", &ROWS, &agents, &tasks, 1)).unwrap_err();
            match e {
                LorrError::Line { line, expected, .. } => (line, expected),
                other => panic!("{other}"),
            }
        };
        let (line, expected) = case(format!("{VERSION}two\n0\n"));
        assert_eq!(line, 2);
        assert!(expected.contains("number of entries"), "{expected}");
        // 5 is the obstacle, 12 is off the 4x3 map, a start is one location.
        for (bad, at) in [("5", 3), ("12", 3), ("0,1", 3), ("-1", 3)] {
            let (line, expected) = case(format!("{VERSION}1\n{bad}\n"));
            assert_eq!(line, at, "{bad}");
            assert!(expected.contains("start location"), "{expected}");
        }
        let (line, _) = case(format!("{VERSION}2\n0\n"));
        assert_eq!(line, 4, "a missing entry is reported after the last line");
        let (line, expected) = case(format!("{VERSION}1\n0\n3\n"));
        assert_eq!(line, 4);
        assert!(expected.contains("end of the file"), "{expected}");
    }

    #[test]
    fn the_problem_json_is_checked() {
        let agents = format!("{VERSION}1\n0\n");
        let tasks = format!("{VERSION}1\n2\n");
        let p = folder("team", &ROWS, &agents, &tasks, 2);
        assert!(matches!(LorrProblem::load(&p), Err(LorrError::Problem { .. })), "teamSize beyond the agents");
        std::fs::write(&p, "{\"mapFile\": 3}").unwrap();
        assert!(matches!(LorrProblem::load(&p), Err(LorrError::Problem { .. })));
    }
}
