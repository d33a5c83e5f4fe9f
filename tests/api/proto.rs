//! proto/himap/v1/api.proto against the server's real output: the schema is
//! compiled here (pure Rust, no protoc) and every JSON body and SSE event the
//! server sends in these tests is decoded into its message with the proto3
//! JSON mapping, unknown fields rejected.

use crate::helpers::*;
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
