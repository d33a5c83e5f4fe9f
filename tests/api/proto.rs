//! proto/himap/v1/api.proto against the server's real output: the schema is
//! compiled here (pure Rust, no protoc) and every JSON body and SSE event the
//! server sends in these tests is decoded into its message with the proto3
//! JSON mapping, unknown fields rejected.

use crate::helpers::*;
use futures_util::StreamExt;
use prost_reflect::{DescriptorPool, DynamicMessage, ReflectMessage};
use serde_json::{json, Value};
use std::time::Duration;

fn pool() -> DescriptorPool {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/proto");
    protox::Compiler::new([root])
        .expect("compiler")
        .open_file("himap/v1/api.proto")
        .expect("the schema compiles")
        .descriptor_pool()
}

/// Decodes `value` as `himap.v1.<message>`, panicking with the reason if the schema does not fit.
fn decode(pool: &DescriptorPool, message: &str, value: &Value) -> DynamicMessage {
    let desc =
        pool.get_message_by_name(&format!("himap.v1.{message}")).unwrap_or_else(|| panic!("no message {message}"));
    let text = value.to_string();
    let mut de = serde_json::Deserializer::from_str(&text);
    DynamicMessage::deserialize(desc, &mut de)
        .unwrap_or_else(|e| panic!("{message} does not fit the schema: {e}\n{text}"))
}

#[tokio::test]
async fn the_servers_json_and_sse_output_decodes_into_the_schema() {
    let pool = pool();
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let mut body = plan_body(3, 30);
    body["options"] = json!({"step_limit": 30, "tau": 2.0, "history": 5, "seed": 11, "prevent_revisit": true,
        "finished_as_obstacles": true, "mode": "himap", "model": GREEDY_MODEL});
    let request = decode(&pool, "PlanRequest", &body);
    assert_eq!(request.descriptor().name(), "PlanRequest");

    // SSE: each event's data decodes into the message its name says, and into PlanEvent.
    let (_, headers, mut events) = app.post_sse(&body).await;
    let events = collect_events(&mut events).await;
    for e in &events {
        let message = match e.event.as_str() {
            "accepted" => "Accepted",
            "step" => "Step",
            "done" => "Summary",
            "error" => "Error",
            other => panic!("unexpected event {other}"),
        };
        decode(&pool, message, &data(e));
        decode(&pool, "PlanEvent", &json!({ e.event.clone(): data(e) }));
    }
    let step = decode(&pool, "Step", &data(&events[1]));
    assert_eq!(step.get_field_by_name("step").unwrap().as_u32(), Some(0));

    // JSON answers: the whole plan (both the POST and the GET), the model, errors.
    let doc: Value = app.post_json(&body).await.json().await.unwrap();
    decode(&pool, "PlanDocument", &doc);
    let id = headers["x-plan-id"].to_str().unwrap();
    decode(&pool, "PlanDocument", &app.get(&format!("/plans/{id}")).await.json::<Value>().await.unwrap());
    decode(&pool, "ModelInfo", &app.get("/v1/model").await.json::<Value>().await.unwrap());
    decode(&pool, "ModelList", &app.get("/v1/models").await.json::<Value>().await.unwrap());
    let mut bad = plan_body(1, 10);
    bad["agents"][0]["goal"] = xy(3, 5);
    let err: Value = app.post_json(&bad).await.json().await.unwrap();
    let e = decode(&pool, "Error", &err);
    assert_eq!(e.get_field_by_name("field").unwrap().as_str(), Some("agents[0].goal"));
    decode(&pool, "Error", &app.post_raw("{").await.json::<Value>().await.unwrap());

    // And the schema is strict: a field the server does not send is an error.
    let desc = pool.get_message_by_name("himap.v1.Step").unwrap();
    let mut de = serde_json::Deserializer::from_str(r#"{"step": 1, "speed": 2}"#);
    assert!(DynamicMessage::deserialize(desc, &mut de).is_err());
}

#[tokio::test]
async fn a_failed_plans_error_event_decodes_too() {
    let pool = pool();
    let app = spawn_greedy(|s| s.limits.plan_deadline_seconds = 0.05, Duration::from_millis(30)).await;
    let (_, _, mut events) = app.post_sse(&plan_body(2, 100)).await;
    let events = collect_events(&mut events).await;
    let last = events.last().unwrap();
    assert_eq!(last.event, "error");
    decode(&pool, "Error", &data(last));
    decode(&pool, "PlanEvent", &json!({"error": data(last)}));
}

#[tokio::test]
async fn a_sessions_bodies_answers_and_events_decode_into_the_schema() {
    let pool = pool();
    let app = spawn_greedy(|s| s.sessions.event_window_steps = 1000, Duration::ZERO).await;
    let post = |path: String, body: Value| {
        let app = &app;
        async move {
            app.send_raw("POST", &path, &[("content-type", "application/json")], body.to_string())
                .await
                .json::<Value>()
                .await
                .unwrap()
        }
    };
    let body = json!({"map": {"rows": rows_10()},
        "robots": [{"id": "a", "at": xy(0, 0)}, {"id": "b", "at": xy(9, 0)}],
        "tasks": [{"errands": [xy(9, 9), xy(0, 9)]}],
        "options": {"mode": "pibt", "step_seconds": 0.02, "clock": "realtime", "horizon": 400, "seed": 2, "start_paused": true, "guides": "flow", "action_model": "rotation"}});
    decode(&pool, "SessionRequest", &body);
    let created = post("/sessions".into(), body).await;
    decode(&pool, "SessionState", &created);
    let id = created["id"].as_str().unwrap().to_owned();
    let path = |tail: &str| format!("/sessions/{id}{tail}");
    decode(&pool, "SessionState", &post(path("/resume"), json!({})).await);

    let goals = json!({"goals": [{"robot": "b", "goal": xy(9, 9)}]});
    decode(&pool, "GoalsRequest", &goals);
    decode(&pool, "GoalsReply", &post(path("/goals"), goals).await);
    let tasks = json!({"tasks": [{"errands": [xy(1, 1)]}]});
    decode(&pool, "TasksRequest", &tasks);
    decode(&pool, "TasksReply", &post(path("/tasks"), tasks).await);
    // Carried by hand to a cell of the map's far half no robot is near.
    let reports = json!({"positions": [{"robot": "a", "at": xy(4, 8), "moved_by_hand": true}]});
    decode(&pool, "PositionsRequest", &reports);
    decode(&pool, "PositionsReply", &post(path("/positions"), reports).await);
    decode(&pool, "SessionState", &post(path("/pause"), json!({})).await);
    decode(&pool, "SessionState", &post(path("/resume"), json!({})).await);
    decode(&pool, "SessionState", &app.get(&path("")).await.json::<Value>().await.unwrap());
    tokio::time::sleep(Duration::from_millis(300)).await;
    decode(&pool, "SessionState", &app.send_raw("DELETE", &path(""), &[], "").await.json::<Value>().await.unwrap());

    // Every event from the first, and the snapshot a new client gets.
    let mut names = std::collections::BTreeSet::new();
    for last_event_id in ["0", ""] {
        let mut events = app.get_sse(&path("/events"), Some(last_event_id)).await;
        while let Ok(Some(e)) = tokio::time::timeout(Duration::from_secs(30), events.next()).await {
            let message = match e.event.as_str() {
                "snapshot" => "SessionState",
                "step" => "SessionStep",
                "reported" => "PositionsReported",
                "task_assigned" | "task_done" => "TaskEvent",
                "goal_reached" => "GoalReached",
                "overrun" => "Overrun",
                "paused" | "resumed" => "SessionMark",
                "ended" => "SessionEnded",
                other => panic!("unexpected event {other}"),
            };
            decode(&pool, message, &data(&e));
            decode(&pool, "SessionEvent", &json!({ e.event.clone(): data(&e) }));
            names.insert(e.event.clone());
            if e.event == "ended" || (e.event == "snapshot" && data(&e)["status"] == "ended") {
                break;
            }
        }
    }
    for expected in ["snapshot", "step", "reported", "task_assigned", "paused", "resumed", "ended"] {
        assert!(names.contains(expected), "no `{expected}` event among {names:?}");
    }
}
