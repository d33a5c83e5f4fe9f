//! Fleet-session bodies: create (`POST /sessions`), goals, tasks and position
//! reports, each decoded strictly (the same reader and error contract as
//! `POST /plan`) and validated against the session's map and robots, so the
//! session itself only ever sees cells on its map's free cells and robots
//! it has.

use crate::core::grid::{Cell, Coord, Grid};
use crate::core::motion::ActionModel;
use crate::planner::lifelong::tasks::Errands;
use crate::planner::lifelong::{PositionReport, SessionConfig, SessionConfigError, SESSION_MODES};
use crate::planner::Mode;
use crate::planner::{PolicyOrder, PolicyReach};
use crate::service::body::json::{self, At, Json};
use crate::service::body::shared::{check_id, coord_body, map_body, parse_grid, CoordBody};
use crate::service::config::SessionSettings;
use crate::service::error::ApiError;
use crate::solvers::flow::FlowWeights;
use std::collections::HashMap;
use std::sync::Arc;

/// How a session's steps are paced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    /// One step every `step_seconds`, as robots run.
    Realtime,
    /// Each step as soon as the last is planned (simulation).
    Fast,
}

impl Clock {
    pub fn as_str(self) -> &'static str {
        match self {
            Clock::Realtime => "realtime",
            Clock::Fast => "fast",
        }
    }
}

/// A session's options after defaults and limits.
#[derive(Clone, Debug, PartialEq)]
pub struct SessionSpec {
    /// How it plans (mode, step budget, guides, action model, the policy's
    /// order and reach, seed), as the CLI sets it too; checked.
    pub plan: SessionConfig,
    pub clock: Clock,
    /// Steps after which the session ends by itself; None runs until ended.
    pub horizon: Option<u64>,
    /// Created paused: nothing moves until `POST /sessions/{id}/resume`
    /// (so that a simulation's clients can connect before its first step).
    pub start_paused: bool,
    /// The model a `shielded` session asks for (None: the server picks, as
    /// for plans); the route replaces it with the model chosen.
    pub model: Option<String>,
}

/// The session's robots: ids in robot order and the way back.
#[derive(Clone, Debug)]
pub struct RobotIndex {
    ids: Vec<String>,
    by_id: HashMap<String, usize>,
}

impl RobotIndex {
    pub fn id(&self, robot: usize) -> &str {
        &self.ids[robot]
    }

    pub fn robot(&self, id: &str) -> Option<usize> {
        self.by_id.get(id).copied()
    }

    pub fn len(&self) -> usize {
        self.ids.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }
}

/// A session that can be started.
#[derive(Clone, Debug)]
pub struct CreateSession {
    pub grid: Arc<Grid>,
    pub robots: RobotIndex,
    pub starts: Vec<Cell>,
    /// Tasks open from the start.
    pub tasks: Vec<Errands>,
    pub spec: SessionSpec,
}

const CREATE: &str = "a session, an object with `map`, `robots` and optionally `tasks` and `options`";
const ROBOTS: &str = "an array of robots";
const ROBOT: &str = "a robot, an object with `id` and `at`";
const TASKS: &str = "an array of tasks";
const TASK: &str = "a task, an object with `errands` (positions to reach in order)";
const ERRANDS: &str = "an array of positions";
const OPTIONS: &str = "session options, an object";
const GOALS_BODY: &str = "goals, an object with `goals`";
const GOALS: &str = "an array of goals";
const GOAL: &str = "a goal, an object with `robot` and `goal` (a position, or null to clear it)";
const TASKS_BODY: &str = "tasks, an object with `tasks`";
const POSITIONS_BODY: &str = "position reports, an object with `positions`";
const POSITIONS: &str = "an array of position reports";
const POSITION: &str = "a position report, an object with `robot`, `at` and optionally `moved_by_hand`";

/// Decodes and validates `POST /sessions`. `seed` is used when the body gives none.
pub fn parse_create(bytes: &[u8], limits: &SessionSettings, seed: u64) -> Result<CreateSession, ApiError> {
    let value = json::parse(bytes)?;
    let o = json::object(&value, &At::root(), CREATE, &["map", "robots", "tasks", "options"])?;
    let (map, at) = o.required("map")?;
    let grid = Arc::new(parse_grid(map_body(map, &at)?, limits.max_map_side)?);
    let spec = match o.optional("options") {
        Some((v, at)) => parse_spec(v, &at, limits, seed)?,
        None => parse_spec(&Json::Object(Vec::new()), &At::root().key("options"), limits, seed)?,
    };
    let (robots, at) = o.required("robots")?;
    let robots = json::array(robots, &at, ROBOTS)?;
    if robots.is_empty() {
        return Err(ApiError::unprocessable("no_robots", "robots", "a session needs at least one robot"));
    }
    if robots.len() > limits.max_robots {
        return Err(ApiError::unprocessable(
            "too_many_robots",
            "robots",
            format!("{} robots; this server runs sessions of at most {}", robots.len(), limits.max_robots),
        ));
    }
    let mut ids = Vec::with_capacity(robots.len());
    let mut by_id = HashMap::with_capacity(robots.len());
    let mut starts = Vec::with_capacity(robots.len());
    let mut standing: HashMap<Cell, usize> = HashMap::with_capacity(robots.len());
    for (i, robot) in robots.iter().enumerate() {
        let at = at.index(i);
        let r = json::object(robot, &at, ROBOT, &["id", "at"])?;
        let (id, id_at) = r.required("id")?;
        let id = check_id(json::string(id, &id_at)?, || format!("robots[{i}].id"), "invalid_robot_id", "robot")?;
        if let Some(other) = by_id.insert(id.to_owned(), i) {
            return Err(ApiError::unprocessable(
                "duplicate_robot_id",
                format!("robots[{i}].id"),
                format!("robot {i} has id `{id}`, the id of robot {other}"),
            ));
        }
        ids.push(id.to_owned());
        let (cell_json, cell_at) = r.required("at")?;
        let cell = free_cell(&grid, cell_json, &cell_at)?;
        if let Some(other) = standing.insert(cell, i) {
            return Err(ApiError::unprocessable(
                "duplicate_start",
                format!("robots[{i}].at"),
                format!("robots `{}` and `{id}` both stand on {}", ids[other], describe(&grid, cell)),
            ));
        }
        starts.push(cell);
    }
    let tasks = match o.optional("tasks") {
        Some((v, at)) => parse_task_list(v, &at, &grid, limits)?,
        None => Vec::new(),
    };
    Ok(CreateSession { grid, robots: RobotIndex { ids, by_id }, starts, tasks, spec })
}

fn parse_spec(value: &Json, at: &At, limits: &SessionSettings, seed: u64) -> Result<SessionSpec, ApiError> {
    let o = json::object(
        value,
        at,
        OPTIONS,
        &[
            "mode",
            "step_seconds",
            "clock",
            "horizon",
            "seed",
            "start_paused",
            "model",
            "guides",
            "action_model",
            "blend",
            "reach",
        ],
    )?;
    let defaults = SessionConfig { seed, ..SessionConfig::default() };
    let text = |key: &str| o.optional(key).map(|(v, at)| json::string(v, &at).map(|t| (t, at))).transpose();
    let mode = match text("mode")? {
        None => defaults.mode,
        Some((text, at)) => Mode::parse(text).ok_or_else(|| {
            let offered: Vec<&str> = SESSION_MODES.iter().map(|m| m.as_str()).collect();
            at.unprocessable(
                "unknown_mode",
                format!("mode `{text}` is not offered; sessions plan in {}", offered.join(", ")),
            )
        })?,
    };
    let step_seconds = match o.optional("step_seconds") {
        None => defaults.step_seconds,
        Some((v, at)) => json::number(v, &at)?,
    };
    if !(limits.min_step_seconds..=limits.max_step_seconds).contains(&step_seconds) {
        return Err(at.key("step_seconds").unprocessable(
            "invalid_step_seconds",
            format!("step_seconds must be from {} to {}", limits.min_step_seconds, limits.max_step_seconds),
        ));
    }
    let clock = match text("clock")? {
        None => Clock::Realtime,
        Some(("realtime", _)) => Clock::Realtime,
        Some(("fast", _)) => Clock::Fast,
        Some((other, at)) => {
            return Err(at.unprocessable("invalid_clock", format!("clock `{other}`: give `realtime` or `fast`")))
        }
    };
    let horizon = match o.optional("horizon") {
        None => None,
        Some((v, at)) => match json::unsigned(v, &at)? {
            0 => {
                return Err(
                    at.unprocessable("invalid_horizon", "the horizon must be at least 1 step (leave it out for none)")
                )
            }
            h => Some(h),
        },
    };
    let seed = o.optional("seed").map(|(v, at)| json::unsigned(v, &at)).transpose()?.unwrap_or(seed);
    let start_paused = o.optional("start_paused").map(|(v, at)| json::boolean(v, &at)).transpose()?.unwrap_or(false);
    let model = text("model")?.map(|(t, _)| t.to_owned());
    let guides = match text("guides")? {
        None => defaults.guides,
        Some(("flow", _)) => Some(FlowWeights::default()),
        Some(("off", _)) => None,
        Some((other, at)) => {
            return Err(at.unprocessable("invalid_guides", format!("guides `{other}`: give `flow` or `off`")))
        }
    };
    let action_model = match text("action_model")? {
        None => defaults.action_model,
        Some((text, at)) => ActionModel::parse(text).ok_or_else(|| {
            at.unprocessable("invalid_action_model", format!("action_model `{text}`: give `grid` or `rotation`"))
        })?,
    };
    let order = match text("blend")? {
        None => defaults.order,
        Some((text, at)) => PolicyOrder::parse(text).map_err(|e| at.unprocessable("invalid_blend", e))?,
    };
    let reach = match text("reach")? {
        None => defaults.reach,
        Some((text, at)) => PolicyReach::parse(text).map_err(|e| at.unprocessable("invalid_reach", e))?,
    };
    let plan = SessionConfig { mode, step_seconds, guides, action_model, order, reach, seed };
    plan.check().map_err(|e| {
        let code = match e {
            SessionConfigError::Mode(_) => "unsupported_mode",
            SessionConfigError::RotationNeedsPibt(_) => "unsupported_action_model",
            SessionConfigError::StepSeconds(_) => "invalid_step_seconds",
        };
        at.key(e.field()).unprocessable(code, e.to_string())
    })?;
    Ok(SessionSpec { plan, clock, horizon, start_paused, model })
}

/// `POST /sessions/{id}/goals`: `(robot, goal)` in body order; a null goal clears it.
pub fn parse_goals(bytes: &[u8], grid: &Grid, robots: &RobotIndex) -> Result<Vec<(usize, Option<Cell>)>, ApiError> {
    let value = json::parse(bytes)?;
    let o = json::object(&value, &At::root(), GOALS_BODY, &["goals"])?;
    let (list, at) = o.required("goals")?;
    let mut goals = Vec::new();
    for (i, item) in json::array(list, &at, GOALS)?.iter().enumerate() {
        let at = at.index(i);
        let g = json::object(item, &at, GOAL, &["robot", "goal"])?;
        let robot = known_robot(&g, robots)?;
        let (goal, goal_at) = g.required("goal")?;
        let goal = match goal {
            Json::Null => None,
            cell => Some(free_cell(grid, cell, &goal_at)?),
        };
        goals.push((robot, goal));
    }
    Ok(goals)
}

/// `POST /sessions/{id}/tasks`: the tasks in body order.
pub fn parse_tasks(bytes: &[u8], grid: &Grid, limits: &SessionSettings) -> Result<Vec<Errands>, ApiError> {
    let value = json::parse(bytes)?;
    let o = json::object(&value, &At::root(), TASKS_BODY, &["tasks"])?;
    let (list, at) = o.required("tasks")?;
    parse_task_list(list, &at, grid, limits)
}

fn parse_task_list(value: &Json, at: &At, grid: &Grid, limits: &SessionSettings) -> Result<Vec<Errands>, ApiError> {
    let list = json::array(value, at, TASKS)?;
    if list.len() > limits.max_open_tasks {
        return Err(at.unprocessable(
            "too_many_tasks",
            format!("{} tasks; a session holds at most {} open", list.len(), limits.max_open_tasks),
        ));
    }
    let mut tasks = Vec::with_capacity(list.len());
    let mut total = 0usize;
    for (i, item) in list.iter().enumerate() {
        let at = at.index(i);
        let t = json::object(item, &at, TASK, &["errands"])?;
        let (errands, errands_at) = t.required("errands")?;
        let errands = json::array(errands, &errands_at, ERRANDS)?;
        if errands.is_empty() {
            return Err(errands_at.unprocessable("no_errands", "a task needs at least one errand"));
        }
        if errands.len() > limits.max_task_errands {
            return Err(errands_at.unprocessable(
                "too_many_errands",
                format!("{} errands; a task has at most {}", errands.len(), limits.max_task_errands),
            ));
        }
        total += errands.len();
        if total > limits.max_errands {
            return Err(errands_at.unprocessable(
                "too_many_errands",
                format!(
                    "the tasks up to this one have {total} errands; a session holds at most {}",
                    limits.max_errands
                ),
            ));
        }
        let cells = errands
            .iter()
            .enumerate()
            .map(|(k, e)| free_cell(grid, e, &errands_at.index(k)))
            .collect::<Result<Vec<_>, _>>()?;
        tasks.push(cells);
    }
    Ok(tasks)
}

/// `POST /sessions/{id}/positions`: the reports in body order.
pub fn parse_positions(bytes: &[u8], grid: &Grid, robots: &RobotIndex) -> Result<Vec<PositionReport>, ApiError> {
    let value = json::parse(bytes)?;
    let o = json::object(&value, &At::root(), POSITIONS_BODY, &["positions"])?;
    let (list, at) = o.required("positions")?;
    let mut reports = Vec::new();
    for (i, item) in json::array(list, &at, POSITIONS)?.iter().enumerate() {
        let at = at.index(i);
        let p = json::object(item, &at, POSITION, &["robot", "at", "moved_by_hand"])?;
        let robot = known_robot(&p, robots)?;
        let (cell, cell_at) = p.required("at")?;
        let at_cell = free_cell(grid, cell, &cell_at)?;
        let by_hand = p.optional("moved_by_hand").map(|(v, at)| json::boolean(v, &at)).transpose()?.unwrap_or(false);
        reports.push(PositionReport { robot, at: at_cell, by_hand });
    }
    Ok(reports)
}

fn known_robot(o: &json::Object<'_>, robots: &RobotIndex) -> Result<usize, ApiError> {
    let (id, at) = o.required("robot")?;
    let id = json::string(id, &at)?;
    robots.robot(id).ok_or_else(|| at.unprocessable("unknown_robot", format!("this session has no robot `{id}`")))
}

/// A position on `grid`'s free cells: `off_map` or `on_obstacle` otherwise.
fn free_cell(grid: &Grid, value: &Json, at: &At) -> Result<Cell, ApiError> {
    let CoordBody { x, y } = coord_body(value, at)?;
    let on = x >= 0 && y >= 0 && x < grid.width() as i64 && y < grid.height() as i64;
    let cell = on.then(|| grid.cell(Coord::new(x as i32, y as i32))).flatten();
    match cell {
        None => {
            Err(at.unprocessable("off_map", format!("({x},{y}) is off the {}x{} map", grid.width(), grid.height())))
        }
        Some(c) if !grid.is_passable(c) => Err(at.unprocessable("on_obstacle", format!("({x},{y}) is an obstacle"))),
        Some(c) => Ok(c),
    }
}

/// A cell as a person reads it: `(x,y)`.
pub fn describe(grid: &Grid, cell: Cell) -> String {
    let c = grid.coord(cell);
    format!("({},{})", c.x, c.y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::config::Settings;

    fn create(body: &str) -> Result<CreateSession, ApiError> {
        parse_create(body.as_bytes(), &Settings::defaults().sessions, 3)
    }

    fn code_and_field(r: Result<impl std::fmt::Debug, ApiError>) -> (String, Option<String>) {
        let e = r.unwrap_err();
        (e.body.code, e.body.field)
    }

    const MAP: &str = r#"{"rows": ["...", ".@.", "..."]}"#;

    #[test]
    fn a_valid_session_gets_defaults() {
        let s = create(&format!(r#"{{"map": {MAP}, "robots": [{{"id": "a", "at": {{"x": 0, "y": 0}}}}]}}"#)).unwrap();
        assert_eq!(
            s.spec,
            SessionSpec {
                plan: SessionConfig { seed: 3, ..SessionConfig::default() },
                clock: Clock::Realtime,
                horizon: None,
                start_paused: false,
                model: None,
            }
        );
        assert_eq!((s.robots.robot("a"), s.starts.len()), (Some(0), 1));
    }

    #[test]
    fn the_request_sets_what_the_cli_sets() {
        let body = format!(
            r#"{{"map": {MAP}, "robots": [{{"id": "a", "at": {{"x": 0, "y": 0}}}}],
                "options": {{"mode": "shielded", "blend": "rank:2", "reach": "contested", "guides": "off", "seed": 9}}}}"#
        );
        let plan = create(&body).unwrap().spec.plan;
        let expected = SessionConfig {
            mode: Mode::Shielded,
            guides: None,
            order: PolicyOrder::parse("rank:2").unwrap(),
            reach: PolicyReach::parse("contested").unwrap(),
            seed: 9,
            ..SessionConfig::default()
        };
        assert_eq!(plan, expected);
    }

    #[test]
    fn each_bad_create_names_its_field() {
        let robot = |id: &str, x: i64, y: i64| format!(r#"{{"id": "{id}", "at": {{"x": {x}, "y": {y}}}}}"#);
        let with = |robots: &[String], rest: &str| {
            create(&format!(r#"{{"map": {MAP}, "robots": [{}]{rest}}}"#, robots.join(",")))
        };
        let cases: Vec<(Result<CreateSession, ApiError>, &str, &str)> = vec![
            (with(&[robot("a", 0, 0), robot("a", 2, 0)], ""), "duplicate_robot_id", "robots[1].id"),
            (with(&[robot("a", 0, 0), robot("b", 0, 0)], ""), "duplicate_start", "robots[1].at"),
            (with(&[robot("a", 1, 1)], ""), "on_obstacle", "robots[0].at"),
            (with(&[robot("a", 3, 0)], ""), "off_map", "robots[0].at"),
            (with(&[], ""), "no_robots", "robots"),
            (with(&[robot("a", 0, 0)], r#", "options": {"mode": "himap"}"#), "unsupported_mode", "options.mode"),
            (with(&[robot("a", 0, 0)], r#", "options": {"mode": "lacam"}"#), "unsupported_mode", "options.mode"),
            (with(&[robot("a", 0, 0)], r#", "options": {"model": 7}"#), "invalid_body", "options.model"),
            (with(&[robot("a", 0, 0)], r#", "options": {"mode": "oracle"}"#), "unknown_mode", "options.mode"),
            (with(&[robot("a", 0, 0)], r#", "options": {"clock": "slow"}"#), "invalid_clock", "options.clock"),
            (with(&[robot("a", 0, 0)], r#", "options": {"guides": "lanes"}"#), "invalid_guides", "options.guides"),
            (
                with(&[robot("a", 0, 0)], r#", "options": {"step_seconds": 0}"#),
                "invalid_step_seconds",
                "options.step_seconds",
            ),
            (with(&[robot("a", 0, 0)], r#", "options": {"horizon": 0}"#), "invalid_horizon", "options.horizon"),
            (with(&[robot("a", 0, 0)], r#", "options": {"blend": "loud"}"#), "invalid_blend", "options.blend"),
            (with(&[robot("a", 0, 0)], r#", "options": {"reach": "far"}"#), "invalid_reach", "options.reach"),
            (
                with(&[robot("a", 0, 0)], r#", "options": {"mode": "shielded", "action_model": "rotation"}"#),
                "unsupported_action_model",
                "options.action_model",
            ),
            (with(&[robot("a", 0, 0)], r#", "tasks": [{"errands": []}]"#), "no_errands", "tasks[0].errands"),
            (
                with(&[robot("a", 0, 0)], r#", "tasks": [{"errands": [{"x": 0, "y": 0}, {"x": 1, "y": 1}]}]"#),
                "on_obstacle",
                "tasks[0].errands[1]",
            ),
        ];
        for (result, code, field) in cases {
            assert_eq!(code_and_field(result), (code.to_owned(), Some(field.to_owned())));
        }
    }

    #[test]
    fn errands_are_bounded_per_task_and_per_session() {
        let mut limits = Settings::defaults().sessions;
        limits.max_task_errands = 2;
        limits.max_errands = 3;
        let s = create(&format!(r#"{{"map": {MAP}, "robots": [{{"id": "a", "at": {{"x": 0, "y": 0}}}}]}}"#)).unwrap();
        let task = |n: usize| format!(r#"{{"errands": [{}]}}"#, vec![r#"{"x": 0, "y": 2}"#; n].join(","));
        let post = |tasks: &[String]| {
            parse_tasks(format!(r#"{{"tasks": [{}]}}"#, tasks.join(",")).as_bytes(), &s.grid, &limits)
        };
        assert_eq!(post(&[task(2), task(1)]).unwrap().len(), 2, "at both bounds");
        assert_eq!(code_and_field(post(&[task(3)])), ("too_many_errands".into(), Some("tasks[0].errands".into())));
        assert_eq!(
            code_and_field(post(&[task(2), task(2)])),
            ("too_many_errands".into(), Some("tasks[1].errands".into()))
        );
    }

    #[test]
    fn too_many_robots_or_too_large_a_map_is_refused() {
        let mut limits = Settings::defaults().sessions;
        limits.max_robots = 1;
        limits.max_map_side = 2;
        let two = format!(r#"{{"map": {MAP}, "robots": [{{"id": "a", "at": {{"x": 0, "y": 0}}}}]}}"#);
        let e = parse_create(two.as_bytes(), &limits, 0).unwrap_err();
        assert_eq!((e.body.code.as_str(), e.body.field.as_deref()), ("map_too_large", Some("map.rows")));
        limits.max_map_side = 8;
        let body = format!(
            r#"{{"map": {MAP}, "robots": [{{"id": "a", "at": {{"x": 0, "y": 0}}}}, {{"id": "b", "at": {{"x": 2, "y": 0}}}}]}}"#
        );
        let e = parse_create(body.as_bytes(), &limits, 0).unwrap_err();
        assert_eq!((e.body.code.as_str(), e.body.field.as_deref()), ("too_many_robots", Some("robots")));
    }

    #[test]
    fn goals_tasks_and_reports_name_the_robot_or_cell_at_fault() {
        let s = create(&format!(
            r#"{{"map": {MAP}, "robots": [{{"id": "a", "at": {{"x": 0, "y": 0}}}}, {{"id": "b", "at": {{"x": 2, "y": 0}}}}]}}"#
        ))
        .unwrap();
        let g = &s.grid;
        let goals = parse_goals(
            br#"{"goals": [{"robot": "b", "goal": {"x": 2, "y": 2}}, {"robot": "a", "goal": null}]}"#,
            g,
            &s.robots,
        );
        assert_eq!(goals.unwrap(), [(1, g.cell(Coord::new(2, 2))), (0, None)]);
        let unknown = parse_goals(br#"{"goals": [{"robot": "z", "goal": null}]}"#, g, &s.robots);
        assert_eq!(code_and_field(unknown), ("unknown_robot".into(), Some("goals[0].robot".into())));
        let off = parse_goals(br#"{"goals": [{"robot": "a", "goal": {"x": -1, "y": 0}}]}"#, g, &s.robots);
        assert_eq!(code_and_field(off), ("off_map".into(), Some("goals[0].goal".into())));
        let tasks = parse_tasks(
            br#"{"tasks": [{"errands": [{"x": 1, "y": 0}]}, {"errands": [{"x": 9, "y": 0}]}]}"#,
            g,
            &Settings::defaults().sessions,
        );
        assert_eq!(code_and_field(tasks), ("off_map".into(), Some("tasks[1].errands[0]".into())));
        let reports = parse_positions(
            br#"{"positions": [{"robot": "a", "at": {"x": 1, "y": 0}, "moved_by_hand": true}]}"#,
            g,
            &s.robots,
        );
        assert_eq!(reports.unwrap(), [PositionReport { robot: 0, at: Cell(1), by_hand: true }]);
        let blocked = parse_positions(br#"{"positions": [{"robot": "a", "at": {"x": 1, "y": 1}}]}"#, g, &s.robots);
        assert_eq!(code_and_field(blocked), ("on_obstacle".into(), Some("positions[0].at".into())));
    }
}
