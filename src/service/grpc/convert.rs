//! Between the proto messages and the JSON the HTTP API speaks. Both
//! directions go through JSON on purpose: requests become the JSON body the
//! HTTP parser reads (so validation, limits and the `field` of every error
//! are the HTTP API's own), and answers and events are built from the JSON
//! the HTTP API sends, by the proto3 JSON mapping of the one proto file, so
//! the two transports cannot differ in content. The exception is a plan's
//! `Step`, sent once per time step: converted by hand, and checked against
//! the mapping by a test.

use super::pb;
use crate::service::plan::plan_events::PlanEvent;
use prost_reflect::{DescriptorPool, DynamicMessage};
use serde_json::{json, Map, Value};
use std::sync::LazyLock;
use tonic::Status;

/// The proto file's descriptors, as generated at build time.
static POOL: LazyLock<DescriptorPool> =
    LazyLock::new(|| DescriptorPool::decode(pb::FILE_DESCRIPTOR_SET).expect("the descriptors built with the crate"));

/// The message `name` (`himap.v1.SessionState`) from its JSON. An error is
/// the server's own fault (the JSON it sends does not fit its proto).
pub fn from_json<M: prost::Message + Default>(name: &str, json: Value) -> Result<M, Status> {
    let descriptor =
        POOL.get_message_by_name(name).ok_or_else(|| Status::internal(format!("no message {name} in the proto")))?;
    let message = DynamicMessage::deserialize(descriptor, json)
        .map_err(|e| Status::internal(format!("the answer does not fit {name}: {e}")))?;
    message.transcode_to::<M>().map_err(|e| Status::internal(format!("{name}: {e}")))
}

/// A plan event, as the SSE stream's data (`PlanEvent`'s oneof case is the
/// event's name).
pub fn plan_event(event: &PlanEvent) -> Result<pb::PlanEvent, Status> {
    match event {
        PlanEvent::Step(step) => Ok(pb::PlanEvent { event: Some(pb::plan_event::Event::Step(plan_step(step))) }),
        other => from_json("himap.v1.PlanEvent", tagged(other.name(), other.to_json())),
    }
}

fn plan_step(step: &crate::service::plan::plan_events::Step) -> pb::Step {
    pb::Step {
        step: step.step,
        positions: step.positions.iter().map(|c| pb::Coord { x: c.x, y: c.y }).collect(),
        at_goal: step.at_goal.clone(),
    }
}

/// A session event from the log: its name is `SessionEvent`'s oneof case.
pub fn session_event(name: &str, data: &str) -> Result<pb::SessionEvent, Status> {
    let data: Value =
        serde_json::from_str(data).map_err(|e| Status::internal(format!("a logged event is not JSON: {e}")))?;
    from_json("himap.v1.SessionEvent", tagged(name, data))
}

/// `{name: data}`: a oneof's case in the proto3 JSON mapping.
fn tagged(name: &str, data: Value) -> Value {
    Value::Object(Map::from_iter([(name.to_owned(), data)]))
}

fn coord(c: &pb::Coord) -> Value {
    json!({"x": c.x, "y": c.y})
}

/// A message field the proto lets a client leave out: absent from the JSON
/// too, so the parser names it as missing.
fn put(object: &mut Map<String, Value>, key: &str, value: Option<Value>) {
    if let Some(v) = value {
        object.insert(key.to_owned(), v);
    }
}

/// Proto3 cannot tell an empty string or list from an absent one: the one
/// that is set is the form given (the parser refuses neither or both).
fn map_spec(map: &pb::MapSpec) -> Value {
    let mut o = Map::new();
    put(&mut o, "movingai", (!map.movingai.is_empty()).then(|| json!(map.movingai)));
    put(&mut o, "rows", (!map.rows.is_empty()).then(|| json!(map.rows)));
    Value::Object(o)
}

/// `POST /plan`'s body.
pub fn plan_request(request: &pb::PlanRequest) -> Value {
    let agents: Vec<Value> = request
        .agents
        .iter()
        .map(|a| {
            let mut o = Map::new();
            put(&mut o, "id", a.id.as_ref().map(|id| json!(id)));
            put(&mut o, "start", a.start.as_ref().map(coord));
            put(&mut o, "goal", a.goal.as_ref().map(coord));
            Value::Object(o)
        })
        .collect();
    let mut body = Map::new();
    put(&mut body, "map", request.map.as_ref().map(map_spec));
    body.insert("agents".into(), Value::Array(agents));
    if let Some(o) = &request.options {
        let mut options = Map::new();
        put(&mut options, "step_limit", o.step_limit.map(|v| json!(v)));
        put(&mut options, "tau", o.tau.map(|v| json!(v)));
        put(&mut options, "history", o.history.map(|v| json!(v)));
        put(&mut options, "seed", o.seed.map(|v| json!(v)));
        put(&mut options, "prevent_revisit", o.prevent_revisit.map(|v| json!(v)));
        put(&mut options, "finished_as_obstacles", o.finished_as_obstacles.map(|v| json!(v)));
        put(&mut options, "mode", o.mode.as_ref().map(|v| json!(v)));
        put(&mut options, "model", o.model.as_ref().map(|v| json!(v)));
        put(&mut options, "action_model", o.action_model.as_ref().map(|v| json!(v)));
        body.insert("options".into(), Value::Object(options));
    }
    Value::Object(body)
}

fn tasks(tasks: &[pb::TaskSpec]) -> Value {
    tasks.iter().map(|t| json!({"errands": t.errands.iter().map(coord).collect::<Vec<_>>()})).collect()
}

/// `POST /sessions`' body.
pub fn session_request(request: &pb::SessionRequest) -> Value {
    let robots: Vec<Value> = request
        .robots
        .iter()
        .map(|r| {
            let mut o = Map::new();
            o.insert("id".into(), json!(r.id));
            put(&mut o, "at", r.at.as_ref().map(coord));
            Value::Object(o)
        })
        .collect();
    let mut body = Map::new();
    put(&mut body, "map", request.map.as_ref().map(map_spec));
    body.insert("robots".into(), Value::Array(robots));
    body.insert("tasks".into(), tasks(&request.tasks));
    if let Some(o) = &request.options {
        let mut options = Map::new();
        put(&mut options, "mode", o.mode.as_ref().map(|v| json!(v)));
        put(&mut options, "step_seconds", o.step_seconds.map(|v| json!(v)));
        put(&mut options, "clock", o.clock.as_ref().map(|v| json!(v)));
        put(&mut options, "horizon", o.horizon.map(|v| json!(v)));
        put(&mut options, "seed", o.seed.map(|v| json!(v)));
        put(&mut options, "start_paused", o.start_paused.map(|v| json!(v)));
        put(&mut options, "model", o.model.as_ref().map(|v| json!(v)));
        put(&mut options, "guides", o.guides.as_ref().map(|v| json!(v)));
        put(&mut options, "action_model", o.action_model.as_ref().map(|v| json!(v)));
        put(&mut options, "blend", o.blend.as_ref().map(|v| json!(v)));
        put(&mut options, "reach", o.reach.as_ref().map(|v| json!(v)));
        put(&mut options, "blend", o.blend.as_ref().map(|v| json!(v)));
        put(&mut options, "reach", o.reach.as_ref().map(|v| json!(v)));
        body.insert("options".into(), Value::Object(options));
    }
    Value::Object(body)
}

/// `POST /sessions/{id}/goals`' body: a goal left out clears the robot's.
pub fn goals_request(request: &pb::GoalsRequest) -> Value {
    let goals: Vec<Value> = request
        .goals
        .iter()
        .map(|g| json!({"robot": g.robot, "goal": g.goal.as_ref().map_or(Value::Null, coord)}))
        .collect();
    json!({ "goals": goals })
}

/// `POST /sessions/{id}/tasks`' body.
pub fn tasks_request(request: &pb::TasksRequest) -> Value {
    json!({ "tasks": tasks(&request.tasks) })
}

/// `POST /sessions/{id}/positions`' body.
pub fn positions_request(request: &pb::PositionsRequest) -> Value {
    let positions: Vec<Value> = request
        .positions
        .iter()
        .map(|p| {
            let mut o = Map::new();
            o.insert("robot".into(), json!(p.robot));
            put(&mut o, "at", p.at.as_ref().map(coord));
            put(&mut o, "moved_by_hand", p.moved_by_hand.map(|v| json!(v)));
            Value::Object(o)
        })
        .collect();
    json!({ "positions": positions })
}

/// A JSON body as the bytes the HTTP parser reads.
pub fn body_bytes(body: &Value) -> Vec<u8> {
    body.to_string().into_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::grid::Coord;
    use crate::service::plan::plan_events::Step;

    #[test]
    fn a_step_converted_by_hand_is_the_step_the_mapping_gives() {
        let step = PlanEvent::Step(Step {
            step: 3,
            positions: vec![Coord { x: 0, y: 2 }, Coord { x: 5, y: 0 }],
            at_goal: vec![false, true],
        });
        let by_hand = plan_event(&step).unwrap();
        let mapped: pb::PlanEvent = from_json("himap.v1.PlanEvent", tagged(step.name(), step.to_json())).unwrap();
        assert_eq!(by_hand, mapped);
    }

    #[test]
    fn proto_requests_become_the_http_bodies() {
        let request = pb::PlanRequest {
            map: Some(pb::MapSpec { movingai: String::new(), rows: vec!["..".into()] }),
            agents: vec![pb::AgentSpec {
                id: None,
                start: Some(pb::Coord { x: 0, y: 0 }),
                goal: Some(pb::Coord { x: 1, y: 0 }),
            }],
            options: Some(pb::PlanOptions { seed: Some(7), ..Default::default() }),
        };
        assert_eq!(
            plan_request(&request),
            json!({"map": {"rows": [".."]}, "agents": [{"start": {"x": 0, "y": 0}, "goal": {"x": 1, "y": 0}}],
                   "options": {"seed": 7}})
        );
        let goals = pb::GoalsRequest { goals: vec![pb::GoalSpec { robot: "a".into(), goal: None }] };
        assert_eq!(goals_request(&goals), json!({"goals": [{"robot": "a", "goal": null}]}));
    }
}
