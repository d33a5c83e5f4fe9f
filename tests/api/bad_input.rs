//! Every bad-input class gets a 4xx with `{code, message, field}`, and the
//! server keeps serving good requests afterwards.

use crate::helpers::*;
use serde_json::{json, Value};
use std::time::Duration;

async fn expect_error(app: &TestApp, r: reqwest::Response, status: u16, code: &str, field: Option<&str>) {
    assert_eq!(r.status().as_u16(), status, "code {code}");
    assert!(r.headers()["content-type"].to_str().unwrap().starts_with("application/json"));
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["code"], code, "{body}");
    assert!(!body["message"].as_str().unwrap().is_empty());
    match field {
        Some(f) => assert_eq!(body["field"], f, "{body}"),
        None => assert!(body["field"].is_null() || body["field"].is_string(), "{body}"),
    }
    assert_eq!(body.as_object().unwrap().len(), 3, "exactly code, message, field: {body}");
    let _ = app;
}

fn with_agents(agents: Value) -> Value {
    json!({"map": {"rows": rows_10()}, "agents": agents})
}

fn agent(s: (i32, i32), g: (i32, i32)) -> Value {
    json!({"start": xy(s.0, s.1), "goal": xy(g.0, g.1)})
}

#[tokio::test]
async fn every_bad_input_class_is_a_clear_4xx() {
    let app = spawn_greedy(|s| s.limits.max_agents = 9, Duration::ZERO).await;
    expect_error(&app, app.post_raw("{\"map\": ").await, 400, "malformed_json", None).await;
    expect_error(&app, app.post_raw("not json").await, 400, "malformed_json", None).await;
    let mut unknown = plan_body(2, 10);
    unknown["colour"] = json!("red");
    expect_error(&app, app.post_json(&unknown).await, 400, "unknown_field", Some("colour")).await;
    let mut unknown_option = plan_body(2, 10);
    unknown_option["options"]["speed"] = json!(3);
    expect_error(&app, app.post_json(&unknown_option).await, 400, "unknown_field", Some("options.speed")).await;
    let wrong_type = with_agents(json!([{"start": {"x": "a", "y": 0}, "goal": xy(1, 1)}]));
    expect_error(&app, app.post_json(&wrong_type).await, 400, "invalid_body", Some("agents[0].start.x")).await;

    let big_map = json!({"map": {"rows": vec![".".repeat(65); 65]}, "agents": [agent((0, 0), (1, 1))]});
    expect_error(&app, app.post_json(&big_map).await, 422, "map_too_large", Some("map.rows")).await;
    let many: Vec<Value> = (0..10).map(|i| agent((i, 0), (i, 9))).collect();
    expect_error(&app, app.post_json(&with_agents(json!(many))).await, 422, "too_many_agents", Some("agents")).await;
    let huge = format!("{{\"map\": {{\"rows\": [\"{}\"]}}, \"agents\": []}}", ".".repeat(100 * 1024));
    expect_error(&app, app.post_raw(huge).await, 413, "body_too_large", None).await;

    let on_wall = with_agents(json!([agent((3, 5), (9, 9))]));
    expect_error(&app, app.post_json(&on_wall).await, 422, "on_obstacle", Some("agents[0].start")).await;
    let goal_on_wall = with_agents(json!([agent((0, 0), (9, 9)), agent((1, 0), (4, 5))]));
    expect_error(&app, app.post_json(&goal_on_wall).await, 422, "on_obstacle", Some("agents[1].goal")).await;
    let off = with_agents(json!([agent((0, 0), (10, 0))]));
    expect_error(&app, app.post_json(&off).await, 422, "off_map", Some("agents[0].goal")).await;
    let negative = with_agents(json!([agent((0, -1), (1, 0))]));
    expect_error(&app, app.post_json(&negative).await, 422, "off_map", Some("agents[0].start")).await;
    let dup_start = with_agents(json!([agent((0, 0), (9, 9)), agent((0, 0), (9, 8))]));
    expect_error(&app, app.post_json(&dup_start).await, 422, "duplicate_start", Some("agents[1].start")).await;
    let dup_goal = with_agents(json!([agent((0, 0), (9, 9)), agent((0, 1), (9, 9))]));
    expect_error(&app, app.post_json(&dup_goal).await, 422, "duplicate_goal", Some("agents[1].goal")).await;
    let dup_id = with_agents(json!([
        {"id": "a", "start": xy(0, 0), "goal": xy(9, 9)},
        {"id": "a", "start": xy(0, 1), "goal": xy(9, 8)}
    ]));
    expect_error(&app, app.post_json(&dup_id).await, 422, "duplicate_agent_id", Some("agents[1].id")).await;
    let pocket = json!({"map": {"rows": [".@..", "@@..", "...."]}, "agents": [agent((0, 0), (3, 2))]});
    expect_error(&app, app.post_json(&pocket).await, 422, "unreachable_goal", Some("agents[0].goal")).await;
    expect_error(&app, app.post_json(&with_agents(json!([]))).await, 422, "no_agents", Some("agents")).await;
    let bad_char = json!({"map": {"rows": ["..x", "..."]}, "agents": [agent((0, 0), (1, 1))]});
    expect_error(&app, app.post_json(&bad_char).await, 422, "invalid_map", Some("map.rows[0]")).await;
    let both = json!({"map": {"rows": [".."], "movingai": "x"}, "agents": [agent((0, 0), (1, 0))]});
    expect_error(&app, app.post_json(&both).await, 422, "invalid_map", Some("map")).await;
    let mut limit = plan_body(2, 10);
    limit["options"]["step_limit"] = json!(0);
    expect_error(&app, app.post_json(&limit).await, 422, "invalid_step_limit", Some("options.step_limit")).await;
    let mut mode = plan_body(2, 10);
    mode["options"]["mode"] = json!("oracle");
    expect_error(&app, app.post_json(&mode).await, 422, "unknown_mode", Some("options.mode")).await;
    // Plans are in the grid model: the rotation model is refused, not converted.
    for (model, code) in [("rotation", "unsupported_action_model"), ("hex", "invalid_action_model")] {
        let mut body = plan_body(2, 10);
        body["options"]["action_model"] = json!(model);
        expect_error(&app, app.post_json(&body).await, 422, code, Some("options.action_model")).await;
    }
    let mut grid_model = plan_body(2, 20);
    grid_model["options"]["action_model"] = json!("grid");
    assert_eq!(app.post_json(&grid_model).await.status(), 200, "the grid model is what plans are in");

    // Nothing else broke: a good plan still runs, and refusals were counted.
    let ok = app.post_json(&plan_body(2, 20)).await;
    assert_eq!(ok.status(), 200);
    assert!(app.metric(&rejected("invalid", "http")).await >= 18.0);
    assert_eq!(app.metric(&rejected("too_large", "http")).await, 1.0);
}

#[tokio::test]
async fn a_movingai_map_and_the_himap_mode_are_accepted() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let map = "type octile\nheight 3\nwidth 4\nmap\n....\n.@@.\n....\n";
    let body = json!({"map": {"movingai": map}, "agents": [agent((0, 0), (3, 2))], "options": {"mode": "himap"}});
    let r = app.post_json(&body).await;
    assert_eq!(r.status(), 200);
    let doc: Value = r.json().await.unwrap();
    assert_eq!(doc["summary"]["outcome"], "solved");
    let bad = json!({"map": {"movingai": "type octile\nheight 2\n"}, "agents": [agent((0, 0), (1, 0))]});
    let r = app.post_json(&bad).await;
    assert_eq!(r.status(), 422);
    assert_eq!(r.json::<Value>().await.unwrap()["field"], "map.movingai");
}

// ---------- issue 12: the input and answer contract ----------

/// A τ that `as f32` turns into 0.0 (or anything outside the documented
/// range) is refused by the request check; before, 1e-46 passed it and the
/// real planner then failed with a 503 `planner_unavailable`.
#[tokio::test]
async fn a_tau_the_planner_cannot_use_is_a_422() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    for tau in [json!(1e-46), json!(1e-300), json!(0.0), json!(-1.0), json!(1e-7), json!(1000.5)] {
        let mut body = plan_body(2, 10);
        body["options"]["tau"] = tau.clone();
        expect_error(&app, app.post_json(&body).await, 422, "invalid_tau", Some("options.tau")).await;
    }
    let mut edge = plan_body(2, 10);
    edge["options"]["tau"] = json!(1e-6);
    assert_eq!(app.post_json(&edge).await.status(), 200);
}

/// 405 and axum's own rejections carry the contract body; 405 keeps `Allow`.
#[tokio::test]
async fn framework_errors_have_the_contract_body() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let plan = format!("/plans/{}", uuid::Uuid::new_v4());
    let cases = [
        ("GET", "/plan", "POST"),
        ("PUT", "/plan", "POST"),
        ("DELETE", plan.as_str(), "GET"),
        ("POST", "/healthz", "GET"),
        ("PATCH", "/v1/model", "GET"),
    ];
    for (method, path, allowed) in cases {
        let r = app.send_raw(method, path, &[], "").await;
        let allow = r.headers().get("allow").map(|v| v.to_str().unwrap().to_owned()).unwrap_or_default();
        assert!(allow.contains(allowed), "{method} {path}: Allow `{allow}`");
        expect_error(&app, r, 405, "method_not_allowed", None).await;
    }
    // A path segment that percent-decodes to invalid UTF-8: axum's rejection was a text body.
    expect_error(&app, app.get("/plans/%FF%FE").await, 404, "not_found", Some("id")).await;
    expect_error(&app, app.get("/no/such/route").await, 404, "not_found", None).await;
}

#[tokio::test]
async fn a_body_not_declared_as_json_is_a_415() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let body = plan_body(2, 10);
    for ct in
        [None, Some("text/plain"), Some("application/x-www-form-urlencoded"), Some("application/json; charset=latin1")]
    {
        let r = app.post_typed(&body, ct).await;
        expect_error(&app, r, 415, "unsupported_media_type", Some("Content-Type")).await;
    }
    for ct in ["application/json; charset=utf-8", "Application/JSON"] {
        assert_eq!(app.post_typed(&body, Some(ct)).await.status(), 200, "{ct}");
    }
    assert_eq!(app.metric(&rejected("invalid", "http")).await, 4.0);
}

/// Objects where the schema has objects; missing and repeated keys named;
/// messages in the schema's words, never Rust's.
#[tokio::test]
async fn the_body_must_have_the_schemas_shape() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let start_array = with_agents(json!([{"start": [0, 0], "goal": xy(9, 9)}]));
    expect_error(&app, app.post_json(&start_array).await, 400, "invalid_body", Some("agents[0].start")).await;
    let whole_array = json!([{"rows": rows_10()}, [agent((0, 0), (9, 9))]]);
    let r = app.post_json(&whole_array).await;
    assert_eq!(r.status(), 400);
    let b: Value = r.json().await.unwrap();
    assert_eq!((b["code"].as_str(), b["field"].is_null()), (Some("invalid_body"), true), "{b}");
    let message = b["message"].as_str().unwrap();
    assert!(message.contains("`map`") && !message.contains("struct"), "{message}");

    let missing_map = json!({"agents": [agent((0, 0), (9, 9))]});
    expect_error(&app, app.post_json(&missing_map).await, 400, "invalid_body", Some("map")).await;
    let missing_agents = json!({"map": {"rows": rows_10()}});
    expect_error(&app, app.post_json(&missing_agents).await, 400, "invalid_body", Some("agents")).await;
    let map_array = json!({"map": [["..."]], "agents": [agent((0, 0), (1, 0))]});
    let r = app.post_json(&map_array).await;
    let b: Value = r.json().await.unwrap();
    let message = b["message"].as_str().unwrap();
    assert!(message.contains("`movingai`") && message.contains("`rows`") && !message.contains("MapBody"), "{b}");

    // serde_json::Value cannot hold a repeated key, so these go as text.
    let good = plan_body(2, 10).to_string();
    let twice = good.replacen('{', r#"{"agents": [],"#, 1);
    expect_error(&app, app.post_raw(twice).await, 400, "duplicate_field", Some("agents")).await;
    let seed_twice = good.replacen(r#""seed":3"#, r#""seed":3,"seed":4"#, 1);
    assert_ne!(seed_twice, good);
    expect_error(&app, app.post_raw(seed_twice).await, 400, "duplicate_field", Some("options.seed")).await;
    expect_error(&app, app.post_raw(format!("{good} {{}}")).await, 400, "malformed_json", None).await;
}

#[tokio::test]
async fn agent_ids_must_be_printable() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    for id in ["a\0b", "line\nbreak", "cr\r", "\u{7f}", "\u{2028}"] {
        let body = with_agents(json!([{"id": id, "start": xy(0, 0), "goal": xy(9, 9)}]));
        expect_error(&app, app.post_json(&body).await, 422, "invalid_agent_id", Some("agents[0].id")).await;
    }
    let fine = with_agents(json!([{"id": "robot 7 / ü", "start": xy(0, 0), "goal": xy(9, 9)}]));
    assert_eq!(app.post_json(&fine).await.status(), 200);
}

#[tokio::test]
async fn a_bad_last_event_id_is_a_400_not_a_full_replay() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let r = app.post_json(&plan_body(2, 20)).await;
    assert_eq!(r.status(), 200);
    let path = format!("/plans/{}", r.headers()["x-plan-id"].to_str().unwrap());
    for bad in ["abc", "-1", "1.5", "4294967296", "+2"] {
        let r = app.send_raw("GET", &path, &[("accept", "text/event-stream"), ("last-event-id", bad)], "").await;
        expect_error(&app, r, 400, "invalid_last_event_id", Some("Last-Event-ID")).await;
    }
    // A good id still resumes: only the steps after it, then `done`.
    let events = collect_events(&mut app.get_sse(&path, Some("3")).await).await;
    assert_eq!(events.first().map(|e| e.id.as_str()), Some("4"));
    assert_eq!(events.last().map(|e| e.event.as_str()), Some("done"));
}

/// A `.map` header claiming 2^32-1 squared cells used to reserve them before
/// reading a row: a panic that dropped the connection without an answer.
#[tokio::test]
async fn a_huge_movingai_header_is_a_422() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let map = "type octile\nheight 4294967295\nwidth 4294967295\nmap\n....\n";
    let body = json!({"map": {"movingai": map}, "agents": [agent((0, 0), (3, 0))]});
    expect_error(&app, app.post_json(&body).await, 422, "invalid_map", Some("map.movingai")).await;
    assert_eq!(app.get("/healthz").await.status(), 200);
}

/// A planner that will not start: its 503 says when to come back, like every 503.
struct Unstartable(himap::service::source::ModelSet);

impl himap::service::source::PlanSource for Unstartable {
    fn models(&self) -> &himap::service::source::ModelSet {
        &self.0
    }

    fn ready(&self) -> bool {
        true
    }

    fn start(
        &self,
        _: &himap::service::plan::plan_request::PlanRequest,
        _: &himap::service::source::ModelInfo,
    ) -> Result<Box<dyn himap::service::source::PlanRun>, himap::service::source::SourceError> {
        Err(himap::service::source::SourceError::Unavailable("test: no workers".into()))
    }
}

#[tokio::test]
async fn every_503_carries_retry_after() {
    let models = himap::service::source::ModelSet::single(test_model("none"));
    let app = spawn_app(test_settings(), std::sync::Arc::new(Unstartable(models))).await;
    let r = app.post_json(&plan_body(2, 10)).await;
    assert_eq!(r.headers().get("retry-after").map(|v| v.to_str().unwrap().to_owned()), Some("1".into()));
    expect_error(&app, r, 503, "planner_unavailable", None).await;
}
