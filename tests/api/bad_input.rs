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

    // Nothing else broke: a good plan still runs, and refusals were counted.
    let ok = app.post_json(&plan_body(2, 20)).await;
    assert_eq!(ok.status(), 200);
    assert!(app.metric("himap_plans_rejected_total{reason=\"invalid\"}").await >= 18.0);
    assert_eq!(app.metric("himap_plans_rejected_total{reason=\"too_large\"}").await, 1.0);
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
