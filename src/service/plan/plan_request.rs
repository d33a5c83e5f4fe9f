//! `POST /plan` bodies: the wire form and [`PlanRequest::parse`], which turns
//! it into a validated instance and options, or an [`ApiError`] naming the
//! field at fault. Nothing past this module sees an unchecked request, so the
//! planner never fails on what a client sent.
//!
//! Decoding is in two steps: the bytes into a [`json::Json`] tree, then a
//! walk of that tree against the schema (objects where it has objects, only
//! its keys, each once), so every error speaks the schema's terms.

use crate::core::grid::{Coord, Grid};
use crate::core::instance::{Endpoint, Instance, InstanceError};
use crate::core::motion::ActionModel;
use crate::planner::options::{MAX_HISTORY, TAU_RANGE};
use crate::planner::{Mode, PlanSettings, ShieldOptions};
use crate::service::body::json::{self, At, Json};
use crate::service::body::shared::{check_id, coord_body, map_body, parse_grid, CoordBody, MapBody};
use crate::service::config::{Limits, PlanDefaults};
use crate::service::error::ApiError;
use std::sync::Arc;

#[derive(Debug)]
pub struct PlanBody {
    pub map: MapBody,
    pub agents: Vec<AgentBody>,
    pub options: OptionsBody,
}

#[derive(Debug)]
pub struct AgentBody {
    pub id: Option<String>,
    pub start: CoordBody,
    pub goal: CoordBody,
}

#[derive(Debug, Default)]
pub struct OptionsBody {
    pub step_limit: Option<u64>,
    pub tau: Option<f64>,
    pub history: Option<u64>,
    pub seed: Option<u64>,
    pub prevent_revisit: Option<bool>,
    pub finished_as_obstacles: Option<bool>,
    /// `shielded`, `himap`, `pibt`, `lacam` or `eecbs` (default: the server's).
    pub mode: Option<String>,
    /// A model id (default: the model for the request's map, else the server's default).
    pub model: Option<String>,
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
    /// The model asked for by id, checked against the server's models when
    /// the plan's model is picked (`service::models::ModelSet::select`).
    pub model: Option<String>,
}

impl PlanOptions {
    /// The request in the planner's terms; a stall fallback may search
    /// `fallback_seconds` (the service's limit). What a request cannot set
    /// (greedy, the shield's window and patience, the policy order) is the
    /// planner's default.
    pub fn settings(&self, fallback_seconds: f64) -> PlanSettings {
        let d = PlanSettings::default();
        PlanSettings {
            history: if self.prevent_revisit { self.history } else { 0 },
            temperature: self.tau as f32,
            finished_as_obstacles: self.finished_as_obstacles,
            max_steps: Some(self.step_limit),
            shield: ShieldOptions { fallback_seconds, ..d.shield },
            ..d
        }
    }
}

/// A request that can be planned.
#[derive(Clone, Debug)]
pub struct PlanRequest {
    pub instance: Instance,
    /// One id per agent, in agent order (the index when the request gave none).
    pub agent_ids: Vec<String>,
    pub options: PlanOptions,
}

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
        let grid = Arc::new(parse_grid(body.map, limits.max_map_side)?);
        let options = parse_options(body.options, limits, defaults, seed, &grid, body.agents.len())?;
        if body.agents.len() > limits.max_agents {
            return Err(ApiError::unprocessable(
                "too_many_agents",
                "agents",
                format!("{} agents; this server plans at most {}", body.agents.len(), limits.max_agents),
            ));
        }
        let needs = crate::service::plan::plan_footprint::plan_bytes(grid.num_cells(), body.agents.len());
        if needs > limits.max_plan_memory_mb.saturating_mul(1 << 20) {
            return Err(ApiError::unprocessable(
                "plan_too_large",
                "agents",
                format!(
                    "{} agents on a {}x{} map need about {} MiB; this server plans at most {} MiB per plan",
                    body.agents.len(),
                    grid.width(),
                    grid.height(),
                    needs.div_ceil(1 << 20),
                    limits.max_plan_memory_mb
                ),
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
                Some(id) => check_agent_id(id, i)?.to_owned(),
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

/// Strict decoding: the error names the path of the offending field.
pub fn decode(bytes: &[u8]) -> Result<PlanBody, ApiError> {
    body(&json::parse(bytes)?)
}

// What each object is, in the schema's words, for the errors about it.
const BODY: &str = "a plan request, an object with `map`, `agents` and optionally `options`";
const AGENTS: &str = "an array of agents";
const AGENT: &str = "an agent, an object with `start`, `goal` and optionally `id`";
const OPTIONS: &str = "planner options, an object";
const OPTION_KEYS: [&str; 9] = [
    "step_limit",
    "tau",
    "history",
    "seed",
    "prevent_revisit",
    "finished_as_obstacles",
    "mode",
    "model",
    "action_model",
];

fn body(value: &Json) -> Result<PlanBody, ApiError> {
    let o = json::object(value, &At::root(), BODY, &["map", "agents", "options"])?;
    let (map, at) = o.required("map")?;
    let map = map_body(map, &at)?;
    let (agents, at) = o.required("agents")?;
    let agents = json::array(agents, &at, AGENTS)?
        .iter()
        .enumerate()
        .map(|(i, a)| agent_body(a, &at.index(i)))
        .collect::<Result<_, _>>()?;
    let options = match o.optional("options") {
        Some((v, at)) => options_body(v, &at)?,
        None => OptionsBody::default(),
    };
    Ok(PlanBody { map, agents, options })
}

fn agent_body(value: &Json, at: &At) -> Result<AgentBody, ApiError> {
    let o = json::object(value, at, AGENT, &["id", "start", "goal"])?;
    let id = o.optional("id").map(|(v, at)| json::string(v, &at).map(str::to_owned)).transpose()?;
    let (start, start_at) = o.required("start")?;
    let (goal, goal_at) = o.required("goal")?;
    Ok(AgentBody { id, start: coord_body(start, &start_at)?, goal: coord_body(goal, &goal_at)? })
}

fn options_body(value: &Json, at: &At) -> Result<OptionsBody, ApiError> {
    let o = json::object(value, at, OPTIONS, &OPTION_KEYS)?;
    let unsigned = |key| o.optional(key).map(|(v, at)| json::unsigned(v, &at)).transpose();
    let boolean = |key| o.optional(key).map(|(v, at)| json::boolean(v, &at)).transpose();
    if let Some((v, at)) = o.optional("action_model") {
        check_plan_action_model(json::string(v, &at)?, &at)?;
    }
    Ok(OptionsBody {
        step_limit: unsigned("step_limit")?,
        tau: o.optional("tau").map(|(v, at)| json::number(v, &at)).transpose()?,
        history: unsigned("history")?,
        seed: unsigned("seed")?,
        prevent_revisit: boolean("prevent_revisit")?,
        finished_as_obstacles: boolean("finished_as_obstacles")?,
        mode: o.optional("mode").map(|(v, at)| json::string(v, &at).map(str::to_owned)).transpose()?,
        model: o.optional("model").map(|(v, at)| json::string(v, &at).map(str::to_owned)).transpose()?,
    })
}

/// One-shot plans are in the grid model: a request for the rotation model
/// is refused, never silently converted (fleet sessions plan in it).
fn check_plan_action_model(text: &str, at: &At) -> Result<(), ApiError> {
    match ActionModel::parse(text) {
        Some(ActionModel::Grid) => Ok(()),
        Some(ActionModel::Rotation) => Err(at.unprocessable(
            "unsupported_action_model",
            "plans are in the grid model; the rotation model plans in fleet sessions (POST /sessions, mode `pibt`)",
        )),
        None => {
            Err(at.unprocessable("invalid_action_model", format!("action_model `{text}`: give `grid` or `rotation`")))
        }
    }
}

/// Ids travel in SSE data, logs and clients' UIs: 1 to [`MAX_ID_LEN`] bytes
/// of printable text (no control characters, which include NUL and the line
/// breaks, nor the Unicode line and paragraph separators).
fn check_agent_id(id: &str, agent: usize) -> Result<&str, ApiError> {
    check_id(id, || format!("agents[{agent}].id"), "invalid_agent_id", "agent")
}

fn parse_options(
    o: OptionsBody,
    limits: &Limits,
    d: &PlanDefaults,
    seed: u64,
    grid: &Grid,
    agents: usize,
) -> Result<PlanOptions, ApiError> {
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
    let requested = match o.step_limit {
        None => None,
        Some(s) if s == 0 || s > limits.max_step_limit as u64 => {
            return Err(ApiError::unprocessable(
                "invalid_step_limit",
                "options.step_limit",
                format!("the step limit must be between 1 and {}", limits.max_step_limit),
            ));
        }
        Some(s) => Some(s as usize),
    };
    // The planner's rule, as `himap plan` applies it: the map's default,
    // capped so that a default is never refused by the agent-steps limit.
    let agent_steps_cap = (limits.max_agent_steps / agents.max(1) as u64).clamp(1, usize::MAX as u64) as usize;
    let step_limit = crate::planner::step_limit(requested, grid, limits.max_step_limit.min(agent_steps_cap));
    // The configured default is checked too: whatever reaches the planner passed here.
    let tau = o.tau.unwrap_or(d.tau);
    if !TAU_RANGE.contains(&tau) {
        return Err(ApiError::unprocessable(
            "invalid_tau",
            "options.tau",
            format!("tau must be a number from {:e} to {}", TAU_RANGE.start(), TAU_RANGE.end()),
        ));
    }
    let history = match o.history {
        None => d.history,
        Some(h) if h > MAX_HISTORY => {
            return Err(ApiError::unprocessable(
                "invalid_history",
                "options.history",
                format!("history must be 0 to {MAX_HISTORY} steps"),
            ))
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
        model: o.model,
    })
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
        // The map's own default (126 + ⌈3.25 · 3⌉), as `himap plan` gives it.
        assert_eq!(r.options.step_limit, 136);
        assert_eq!(r.instance.num_agents(), 2);
    }

    /// A `rows` map of `width` x `height` free cells with `agents` robots
    /// on the even rows, each heading for the cell below its start.
    fn open_map_body(width: usize, height: usize, agents: usize) -> String {
        let rows = serde_json::to_string(&vec![".".repeat(width); height]).unwrap();
        let agents: Vec<String> = (0..agents)
            .map(|i| (i % width, 2 * (i / width)))
            .map(|(x, y)| format!(r#"{{"start": {{"x": {x}, "y": {y}}}, "goal": {{"x": {x}, "y": {}}}}}"#, y + 1))
            .collect();
        format!(r#"{{"map": {{"rows": {rows}}}, "agents": [{}]}}"#, agents.join(","))
    }

    /// Issue 23: a default server refused the 321 x 123 warehouse and gave
    /// every plan 256 steps; it now takes the map's own limit, as `himap plan`.
    #[test]
    fn a_default_server_plans_a_warehouse_sized_map_to_its_own_step_limit() {
        let r = parse(&open_map_body(321, 123, 800)).expect("accepted by the default limits");
        assert_eq!(r.options.step_limit, 1170);
    }

    #[test]
    fn the_default_step_limit_is_capped_by_the_limits_never_refused() {
        let mut s = Settings::defaults();
        s.limits.max_step_limit = 500;
        let r = PlanRequest::parse(open_map_body(321, 123, 10).as_bytes(), &s.limits, &s.defaults, 7).unwrap();
        assert_eq!(r.options.step_limit, 500, "max_step_limit caps the map's default");
        s.limits.max_agent_steps = 10 * 300;
        let r = PlanRequest::parse(open_map_body(321, 123, 10).as_bytes(), &s.limits, &s.defaults, 7).unwrap();
        assert_eq!(r.options.step_limit, 300, "and so does max_agent_steps / agents");
    }

    /// 1 000 robots on 512 x 512 would hold about 2.4 GB: refused before
    /// any table is built.
    #[test]
    fn a_plan_beyond_the_memory_limit_is_refused_naming_the_agents() {
        let e = parse(&open_map_body(512, 512, 1000)).unwrap_err();
        assert_eq!((e.body.code.as_str(), e.body.field.as_deref()), ("plan_too_large", Some("agents")));
        assert!(e.body.message.contains("MiB"), "{}", e.body.message);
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
        assert_eq!(e.1.as_deref(), Some("agents[0].start.y"));
        let walled =
            r#"{"map": {"rows": [".@.", "@@.", "..."]}, "agents": [{"start": {"x":0,"y":0}, "goal": {"x":2,"y":2}}]}"#;
        assert_eq!(code_and_field(walled), ("unreachable_goal".into(), Some("agents[0].goal".into())));
        let mode =
            format!(r#"{{"map": {ROWS}, "agents": [{}], "options": {{"mode": "oracle"}}}}"#, agent((0, 0), (2, 2)));
        assert_eq!(code_and_field(&mode), ("unknown_mode".into(), Some("options.mode".into())));
    }

    fn one_agent(agent: &str) -> String {
        format!(r#"{{"map": {ROWS}, "agents": [{agent}]}}"#)
    }

    const GOOD_AGENT: &str = r#"{"start": {"x":0,"y":0}, "goal": {"x":2,"y":2}}"#;

    #[test]
    fn arrays_are_refused_where_the_schema_has_objects() {
        let start_array = one_agent(r#"{"start": [0, 0], "goal": {"x":2,"y":2}}"#);
        assert_eq!(code_and_field(&start_array), ("invalid_body".into(), Some("agents[0].start".into())));
        let e = parse(&format!(r#"[{ROWS}, [{GOOD_AGENT}]]"#)).unwrap_err();
        assert_eq!((e.body.code.as_str(), e.body.field.as_deref()), ("invalid_body", None));
        let map_array = r#"{"map": [null, ["..."]], "agents": []}"#;
        assert_eq!(code_and_field(map_array), ("invalid_body".into(), Some("map".into())));
        let agent_array = one_agent(r#"[null, {"x":0,"y":0}, {"x":2,"y":2}]"#);
        assert_eq!(code_and_field(&agent_array), ("invalid_body".into(), Some("agents[0]".into())));
        let options_array = format!(r#"{{"map": {ROWS}, "agents": [{GOOD_AGENT}], "options": [64]}}"#);
        assert_eq!(code_and_field(&options_array), ("invalid_body".into(), Some("options".into())));
    }

    #[test]
    fn missing_and_repeated_keys_are_named() {
        assert_eq!(
            code_and_field(&format!(r#"{{"agents": [{GOOD_AGENT}]}}"#)),
            ("invalid_body".into(), Some("map".into()))
        );
        assert_eq!(code_and_field(&format!(r#"{{"map": {ROWS}}}"#)), ("invalid_body".into(), Some("agents".into())));
        let twice = format!(r#"{{"map": {ROWS}, "agents": [], "map": {ROWS}}}"#);
        assert_eq!(code_and_field(&twice), ("duplicate_field".into(), Some("map".into())));
        let twice_x = one_agent(r#"{"start": {"x":0,"x":1,"y":0}, "goal": {"x":2,"y":2}}"#);
        assert_eq!(code_and_field(&twice_x), ("duplicate_field".into(), Some("agents[0].start.x".into())));
    }

    #[test]
    fn messages_speak_the_schema_not_rust() {
        let bodies = [
            r#"{"map": 3, "agents": []}"#.to_string(),
            r#"[]"#.to_string(),
            one_agent(r#"{"start": [0, 0], "goal": {"x":2,"y":2}}"#),
            one_agent(r#"{"start": {"x": 1.5, "y": 0}, "goal": {"x":2,"y":2}}"#),
            format!(r#"{{"map": {ROWS}, "agents": [{GOOD_AGENT}], "options": {{"step_limit": -1}}}}"#),
            format!(r#"{{"map": {ROWS}, "agents": [{GOOD_AGENT}], "options": {{"seed": 18446744073709551616}}}}"#),
            format!(r#"{{"map": {ROWS}, "agents": [{GOOD_AGENT}], "options": {{"tau": "hot"}}}}"#),
        ];
        for b in &bodies {
            let m = parse(b).unwrap_err().body.message;
            for rust in ["struct", "MapBody", "PlanBody", "CoordBody", "u64", "i64", "f64", "Option"] {
                assert!(!m.contains(rust), "{m}");
            }
        }
        let m = parse(r#"{"map": 3, "agents": []}"#).unwrap_err().body.message;
        assert!(m.contains("`movingai`") && m.contains("`rows`"), "{m}");
    }

    #[test]
    fn trailing_text_after_the_body_is_malformed() {
        let good = format!(r#"{{"map": {ROWS}, "agents": [{GOOD_AGENT}]}}"#);
        assert!(parse(&good).is_ok());
        assert_eq!(code_and_field(&format!("{good} {{}}")).0, "malformed_json");
    }

    #[test]
    fn tau_is_refused_unless_the_planner_can_use_it() {
        let with_tau =
            |tau: &str| format!(r#"{{"map": {ROWS}, "agents": [{GOOD_AGENT}], "options": {{"tau": {tau}}}}}"#);
        for bad in ["1e-46", "1e-300", "0", "-1", "0.0000001", "1000.5", "1e300"] {
            assert_eq!(code_and_field(&with_tau(bad)), ("invalid_tau".into(), Some("options.tau".into())), "{bad}");
        }
        for good in ["1e-6", "1", "2.5", "1000"] {
            let tau = parse(&with_tau(good)).unwrap().options.tau;
            let cast = tau as f32;
            assert!(cast.is_normal() && cast > 0.0, "{good}");
        }
    }

    #[test]
    fn options_model_is_an_id_kept_for_the_model_choice() {
        let with =
            |model: &str| format!(r#"{{"map": {ROWS}, "agents": [{GOOD_AGENT}], "options": {{"model": {model}}}}}"#);
        assert_eq!(parse(&with(r#""tuned-1""#)).unwrap().options.model.as_deref(), Some("tuned-1"));
        assert_eq!(parse(&with("null")).unwrap().options.model, None);
        assert_eq!(code_and_field(&with("7")), ("invalid_body".into(), Some("options.model".into())));
    }

    #[test]
    fn agent_ids_are_printable() {
        for bad in [r"a\u0000b", r"a\nb", r"tab\t", r"\u007f", r"\u2028", r"\u0085"] {
            let body = one_agent(&format!(r#"{{"id": "{bad}", "start": {{"x":0,"y":0}}, "goal": {{"x":2,"y":2}}}}"#));
            assert_eq!(code_and_field(&body), ("invalid_agent_id".into(), Some("agents[0].id".into())), "{bad}");
        }
        let fine = one_agent(r#"{"id": "robot 7 · ü", "start": {"x":0,"y":0}, "goal": {"x":2,"y":2}}"#);
        assert_eq!(parse(&fine).unwrap().agent_ids, ["robot 7 · ü"]);
    }

    #[test]
    fn null_leaves_an_optional_field_unset() {
        let body = format!(
            r#"{{"map": {ROWS}, "agents": [{{"id": null, "start": {{"x":0,"y":0}}, "goal": {{"x":2,"y":2}}}}], "options": {{"tau": null}}}}"#
        );
        let r = parse(&body).unwrap();
        assert_eq!(r.agent_ids, ["0"]);
        assert_eq!(
            code_and_field(&format!(r#"{{"map": null, "agents": [{GOOD_AGENT}]}}"#)),
            ("invalid_body".into(), Some("map".into()))
        );
    }
}
