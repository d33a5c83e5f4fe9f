//! `POST /plan` bodies: the wire form (strict serde, unknown fields rejected)
//! and [`PlanRequest::parse`], which turns it into a validated instance and
//! options, or an [`ApiError`] naming the field at fault. Nothing past this
//! module sees an unchecked request.

use crate::core::formats::map::{parse_map, passable_char};
use crate::core::grid::{Coord, Grid};
use crate::core::instance::{Endpoint, Instance, InstanceError};
use crate::planner::Mode;
use crate::service::config::{Limits, PlanDefaults};
use crate::service::error::ApiError;
use serde::Deserialize;
use std::sync::Arc;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanBody {
    pub map: MapBody,
    pub agents: Vec<AgentBody>,
    #[serde(default)]
    pub options: OptionsBody,
}

/// Exactly one of the two forms.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapBody {
    /// A whole MovingAI `.map` file.
    pub movingai: Option<String>,
    /// Rows of `.` (free) and `@` (obstacle), top row first.
    pub rows: Option<Vec<String>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentBody {
    pub id: Option<String>,
    pub start: CoordBody,
    pub goal: CoordBody,
}

/// MovingAI coordinates: x is the column, y the row.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoordBody {
    pub x: i64,
    pub y: i64,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptionsBody {
    pub step_limit: Option<u64>,
    pub tau: Option<f64>,
    pub history: Option<u64>,
    pub seed: Option<u64>,
    pub prevent_revisit: Option<bool>,
    pub finished_as_obstacles: Option<bool>,
    /// `shielded`, `himap`, `pibt`, `lacam` or `eecbs` (default: the server's).
    pub mode: Option<String>,
}

/// Planner options after defaults and limits.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanOptions {
    pub mode: Mode,
    pub step_limit: usize,
    pub tau: f64,
    pub history: usize,
    pub seed: u64,
    pub prevent_revisit: bool,
    pub finished_as_obstacles: bool,
}

/// A request that can be planned.
#[derive(Clone, Debug)]
pub struct PlanRequest {
    pub instance: Instance,
    /// One id per agent, in agent order (the index when the request gave none).
    pub agent_ids: Vec<String>,
    pub options: PlanOptions,
}

/// Longest accepted agent id.
const MAX_ID_LEN: usize = 128;

impl PlanRequest {
    /// Decodes and validates a body. `seed` is used when the request gives none.
    pub fn parse(bytes: &[u8], limits: &Limits, defaults: &PlanDefaults, seed: u64) -> Result<PlanRequest, ApiError> {
        let body = decode(bytes)?;
        PlanRequest::from_body(body, limits, defaults, seed)
    }

    pub fn from_body(
        body: PlanBody,
        limits: &Limits,
        defaults: &PlanDefaults,
        seed: u64,
    ) -> Result<PlanRequest, ApiError> {
        let options = parse_options(body.options, limits, defaults, seed)?;
        let grid = Arc::new(parse_grid(body.map, limits)?);
        if body.agents.len() > limits.max_agents {
            return Err(ApiError::unprocessable(
                "too_many_agents",
                "agents",
                format!("{} agents; this server plans at most {}", body.agents.len(), limits.max_agents),
            ));
        }
        let agent_steps = body.agents.len() as u64 * options.step_limit as u64;
        if agent_steps > limits.max_agent_steps {
            return Err(ApiError::unprocessable(
                "plan_too_large",
                "options.step_limit",
                format!(
                    "{} agents x step limit {} = {agent_steps} agent-steps; this server plans at most {}",
                    body.agents.len(),
                    options.step_limit,
                    limits.max_agent_steps
                ),
            ));
        }
        let mut agent_ids = Vec::with_capacity(body.agents.len());
        let mut seen = std::collections::HashMap::new();
        let mut pairs = Vec::with_capacity(body.agents.len());
        for (i, agent) in body.agents.iter().enumerate() {
            let id = match &agent.id {
                Some(id) if id.is_empty() || id.len() > MAX_ID_LEN => {
                    return Err(ApiError::unprocessable(
                        "invalid_agent_id",
                        format!("agents[{i}].id"),
                        format!("agent ids must be 1 to {MAX_ID_LEN} bytes long"),
                    ));
                }
                Some(id) => id.clone(),
                None => i.to_string(),
            };
            if let Some(other) = seen.insert(id.clone(), i) {
                return Err(ApiError::unprocessable(
                    "duplicate_agent_id",
                    format!("agents[{i}].id"),
                    format!("agent {i} has id `{id}`, the id of agent {other}"),
                ));
            }
            agent_ids.push(id);
            pairs.push((coord(agent.start, i, Endpoint::Start, &grid)?, coord(agent.goal, i, Endpoint::Goal, &grid)?));
        }
        let instance = Instance::new(grid, &pairs).map_err(instance_error)?;
        Ok(PlanRequest { instance, agent_ids, options })
    }
}

/// Strict JSON decoding; the error names the path of the offending field.
pub fn decode(bytes: &[u8]) -> Result<PlanBody, ApiError> {
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.inner();
        use serde_json::error::Category;
        match inner.classify() {
            Category::Syntax | Category::Eof | Category::Io => {
                ApiError::bad_request("malformed_json", format!("the body is not valid JSON: {inner}"))
            }
            Category::Data => {
                let field = if path == "." || path.is_empty() { None } else { Some(path) };
                let mut err = ApiError::bad_request("invalid_body", inner.to_string());
                if inner.to_string().starts_with("unknown field") {
                    err.body.code = "unknown_field".into();
                }
                if let Some(f) = field {
                    err = err.with_field(f);
                }
                err
            }
        }
    })
}

fn parse_options(o: OptionsBody, limits: &Limits, d: &PlanDefaults, seed: u64) -> Result<PlanOptions, ApiError> {
    let mode = match &o.mode {
        None => d.mode,
        Some(text) => Mode::parse(text).ok_or_else(|| {
            let offered: Vec<&str> = Mode::ALL.iter().map(|m| m.as_str()).collect();
            ApiError::unprocessable(
                "unknown_mode",
                "options.mode",
                format!("mode `{text}` is not offered; choose one of {}", offered.join(", ")),
            )
        })?,
    };
    let step_limit = match o.step_limit {
        None => d.step_limit,
        Some(s) if s == 0 || s > limits.max_step_limit as u64 => {
            return Err(ApiError::unprocessable(
                "invalid_step_limit",
                "options.step_limit",
                format!("the step limit must be between 1 and {}", limits.max_step_limit),
            ));
        }
        Some(s) => s as usize,
    };
    let tau = o.tau.unwrap_or(d.tau);
    if !(tau.is_finite() && tau > 0.0 && tau <= 1000.0) {
        return Err(ApiError::unprocessable("invalid_tau", "options.tau", "tau must be a number in (0, 1000]"));
    }
    let history = match o.history {
        None => d.history,
        Some(h) if h > 64 => {
            return Err(ApiError::unprocessable("invalid_history", "options.history", "history must be 0 to 64 steps"))
        }
        Some(h) => h as usize,
    };
    Ok(PlanOptions {
        mode,
        step_limit,
        tau,
        history,
        seed: o.seed.unwrap_or(seed),
        prevent_revisit: o.prevent_revisit.unwrap_or(d.prevent_revisit),
        finished_as_obstacles: o.finished_as_obstacles.unwrap_or(d.finished_as_obstacles),
    })
}

fn parse_grid(map: MapBody, limits: &Limits) -> Result<Grid, ApiError> {
    let too_large = |w: u64, h: u64, field: &str| {
        ApiError::unprocessable(
            "map_too_large",
            field,
            format!("the map is {w}x{h}; this server plans on maps of side at most {}", limits.max_map_side),
        )
    };
    let max = limits.max_map_side as u64;
    match (map.movingai, map.rows) {
        (Some(_), Some(_)) | (None, None) => Err(ApiError::unprocessable(
            "invalid_map",
            "map",
            "give the map as exactly one of `movingai` (a .map file's text) or `rows`",
        )),
        (Some(text), None) => {
            let grid = parse_map(&text).map_err(|e| {
                ApiError::unprocessable("invalid_map", "map.movingai", format!("the map does not parse: {e}"))
            })?;
            if grid.width() as u64 > max || grid.height() as u64 > max {
                return Err(too_large(grid.width() as u64, grid.height() as u64, "map.movingai"));
            }
            Ok(grid)
        }
        (None, Some(rows)) => {
            let height = rows.len() as u64;
            let width = rows.first().map_or(0, |r| r.chars().count()) as u64;
            if height == 0 || width == 0 {
                return Err(ApiError::unprocessable("invalid_map", "map.rows", "the map has no cells"));
            }
            if width > max || height > max {
                return Err(too_large(width, height, "map.rows"));
            }
            let mut passable = Vec::with_capacity((width * height) as usize);
            for (r, row) in rows.iter().enumerate() {
                let field = format!("map.rows[{r}]");
                if row.chars().count() as u64 != width {
                    return Err(ApiError::unprocessable(
                        "invalid_map",
                        field,
                        format!("row {r} has {} cells, row 0 has {width}", row.chars().count()),
                    ));
                }
                for (c, ch) in row.chars().enumerate() {
                    let p = passable_char(ch).ok_or_else(|| {
                        ApiError::unprocessable(
                            "invalid_map",
                            format!("map.rows[{r}]"),
                            format!("column {c}: `{ch}` is not a map character (free: . G S; blocked: @ O T W)"),
                        )
                    })?;
                    passable.push(p);
                }
            }
            Grid::new(width as u32, height as u32, passable)
                .map_err(|e| ApiError::unprocessable("invalid_map", "map.rows", e.to_string()))
        }
    }
}

fn endpoint_field(agent: usize, endpoint: Endpoint) -> String {
    format!("agents[{agent}].{endpoint}")
}

/// Range check before the core sees the value: anything off the map is named here.
fn coord(c: CoordBody, agent: usize, endpoint: Endpoint, grid: &Grid) -> Result<Coord, ApiError> {
    let on = c.x >= 0 && c.y >= 0 && c.x < grid.width() as i64 && c.y < grid.height() as i64;
    if !on {
        return Err(ApiError::unprocessable(
            "off_map",
            endpoint_field(agent, endpoint),
            format!("agent {agent}: {endpoint} ({},{}) is off the {}x{} map", c.x, c.y, grid.width(), grid.height()),
        ));
    }
    Ok(Coord::new(c.x as i32, c.y as i32))
}

/// Maps the core's instance errors onto codes and fields.
fn instance_error(e: InstanceError) -> ApiError {
    let message = e.to_string();
    match e {
        InstanceError::NoAgents => ApiError::unprocessable("no_agents", "agents", message),
        InstanceError::NotEnoughAgents { .. } => ApiError::unprocessable("no_agents", "agents", message),
        InstanceError::SizeMismatch { agent, .. } => {
            ApiError::unprocessable("invalid_agent", format!("agents[{agent}]"), message)
        }
        InstanceError::OffMap { agent, endpoint, .. } => {
            ApiError::unprocessable("off_map", endpoint_field(agent, endpoint), message)
        }
        InstanceError::Blocked { agent, endpoint, .. } => {
            ApiError::unprocessable("on_obstacle", endpoint_field(agent, endpoint), message)
        }
        InstanceError::Duplicate { agent, endpoint, .. } => {
            let code = match endpoint {
                Endpoint::Start => "duplicate_start",
                Endpoint::Goal => "duplicate_goal",
            };
            ApiError::unprocessable(code, endpoint_field(agent, endpoint), message)
        }
        InstanceError::Unreachable { agent, .. } => {
            ApiError::unprocessable("unreachable_goal", endpoint_field(agent, Endpoint::Goal), message)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::config::Settings;

    fn parse(json: &str) -> Result<PlanRequest, ApiError> {
        let s = Settings::defaults();
        PlanRequest::parse(json.as_bytes(), &s.limits, &s.defaults, 7)
    }

    const ROWS: &str = r#"{"rows": ["...", ".@.", "..."]}"#;

    #[test]
    fn a_valid_request_gets_defaults_and_ids() {
        let r = parse(&format!(
            r#"{{"map": {ROWS}, "agents": [{{"start": {{"x":0,"y":0}}, "goal": {{"x":2,"y":2}}}},
                {{"id": "b", "start": {{"x":2,"y":0}}, "goal": {{"x":0,"y":2}}}}]}}"#
        ))
        .unwrap();
        assert_eq!(r.agent_ids, ["0", "b"]);
        assert_eq!(r.options.seed, 7);
        assert_eq!(r.options.step_limit, 256);
        assert_eq!(r.instance.num_agents(), 2);
    }

    fn code_and_field(json: &str) -> (String, Option<String>) {
        let e = parse(json).unwrap_err();
        (e.body.code, e.body.field)
    }

    #[test]
    fn each_bad_input_names_its_field() {
        let agent = |s: (i32, i32), g: (i32, i32)| {
            format!(r#"{{"start": {{"x":{},"y":{}}}, "goal": {{"x":{},"y":{}}}}}"#, s.0, s.1, g.0, g.1)
        };
        let req = |agents: &[String]| format!(r#"{{"map": {ROWS}, "agents": [{}]}}"#, agents.join(","));
        assert_eq!(code_and_field("{").0, "malformed_json");
        assert_eq!(
            code_and_field(&format!(r#"{{"map": {ROWS}, "agents": [], "colour": 1}}"#)),
            ("unknown_field".into(), Some("colour".into()))
        );
        assert_eq!(
            code_and_field(&req(&[agent((0, 0), (1, 1))])),
            ("on_obstacle".into(), Some("agents[0].goal".into()))
        );
        assert_eq!(code_and_field(&req(&[agent((3, 0), (0, 0))])), ("off_map".into(), Some("agents[0].start".into())));
        assert_eq!(
            code_and_field(&req(&[agent((0, 0), (2, 2)), agent((0, 0), (2, 1))])),
            ("duplicate_start".into(), Some("agents[1].start".into()))
        );
        assert_eq!(code_and_field(&req(&[])).0, "no_agents");
        let e =
            code_and_field(r#"{"map": {"rows": ["..", ".."]}, "agents": [{"start": {"x":0}, "goal": {"x":1,"y":1}}]}"#);
        assert_eq!(e.0, "invalid_body");
        assert_eq!(e.1.as_deref(), Some("agents[0].start"));
        let walled =
            r#"{"map": {"rows": [".@.", "@@.", "..."]}, "agents": [{"start": {"x":0,"y":0}, "goal": {"x":2,"y":2}}]}"#;
        assert_eq!(code_and_field(walled), ("unreachable_goal".into(), Some("agents[0].goal".into())));
        let mode =
            format!(r#"{{"map": {ROWS}, "agents": [{}], "options": {{"mode": "oracle"}}}}"#, agent((0, 0), (2, 2)));
        assert_eq!(code_and_field(&mode), ("unknown_mode".into(), Some("options.mode".into())));
    }
}
