//! The tower stack around every route: a handler's panic answered in the
//! contract, gzip for JSON documents (never for SSE), the body limit and the
//! request timeout, and one request id in the header, the gRPC metadata and
//! the server's log (the log half is `engine::request_ids_reach_the_log`).

use crate::helpers::*;
use himap::service::plan::plan_request::PlanRequest;
use himap::service::source::{ModelInfo, ModelSet, PlanRun, PlanSource, SourceError};
use serde_json::{json, Value};
use std::io::Read;
use std::sync::Arc;
use std::time::Duration;

/// The greedy planner, but a plan of exactly three agents makes it panic in
/// the handler's thread (while the request is admitted).
struct PanicsOnThree(GreedySource);

impl PlanSource for PanicsOnThree {
    fn models(&self) -> &ModelSet {
        self.0.models()
    }

    fn ready(&self) -> bool {
        true
    }

    fn start(&self, request: &PlanRequest, model: &ModelInfo) -> Result<Box<dyn PlanRun>, SourceError> {
        assert!(request.instance.num_agents() != 3, "a test source that cannot plan three agents");
        self.0.start(request, model)
    }
}

#[tokio::test]
async fn a_panicking_handler_answers_500_internal_and_the_server_answers_the_next_request() {
    let app = spawn_app(test_settings(), Arc::new(PanicsOnThree(GreedySource::new(Duration::ZERO)))).await;
    let id = "0f6b1c9e-2d3a-4c5b-8e7f-112233445566";
    let r = app
        .client
        .post(app.url("/plan"))
        .header("accept", "application/json")
        .header("x-request-id", id)
        .json(&plan_body(3, 20))
        .send()
        .await
        .expect("an answer, not a dropped connection");
    assert_eq!(r.status(), 500);
    assert_eq!(r.headers()["x-request-id"], id);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["code"], "internal", "{body}");
    assert_eq!(app.metric("himap_live_plans").await, 0.0, "the panic held no plan");
    // The same server (and client connection pool) goes on.
    assert_eq!(app.post_json(&plan_body(2, 20)).await.status(), 200);
    let series = "himap_http_request_duration_seconds_count{route=\"/plan\",status=\"500\"}";
    assert_eq!(app.metric(series).await, 1.0, "the 500 is counted like any answer");

    // Over gRPC: INTERNAL with the request id, and the channel goes on.
    use crate::grpc::{client, plan_request, request};
    let mut grpc = client(&app).await;
    let mut call = request(&app, plan_request(&plan_body(3, 20)));
    call.metadata_mut().insert("x-request-id", id.parse().unwrap());
    let status = grpc.plan(call).await.expect_err("the handler panicked");
    assert_eq!(status.code(), tonic::Code::Internal);
    assert_eq!(status.metadata().get("x-request-id").unwrap(), id);
    let mut stream =
        grpc.plan(request(&app, plan_request(&plan_body(2, 20)))).await.expect("the next call").into_inner();
    while stream.message().await.expect("a clean stream").is_some() {}
}

async fn get_with(app: &TestApp, path: &str, encoding: Option<&str>) -> reqwest::Response {
    let mut r = app.client.get(app.url(path));
    if let Some(e) = encoding {
        r = r.header("accept-encoding", e);
    }
    r.send().await.unwrap()
}

#[tokio::test]
async fn a_plan_document_is_gzip_encoded_when_asked_and_plain_otherwise() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let doc: Value = app.post_json(&plan_body(8, 64)).await.json().await.unwrap();
    let path = format!("/plans/{}", doc["plan_id"].as_str().unwrap());

    let plain = get_with(&app, &path, None).await;
    assert_eq!(plain.status(), 200);
    assert!(plain.headers().get("content-encoding").is_none());
    let plain = plain.bytes().await.unwrap();

    let zipped = get_with(&app, &path, Some("gzip")).await;
    assert_eq!(zipped.headers()["content-encoding"], "gzip");
    assert!(zipped.headers()["vary"].to_str().unwrap().to_ascii_lowercase().contains("accept-encoding"));
    let zipped = zipped.bytes().await.unwrap();
    assert!(zipped.len() < plain.len(), "{} gzip bytes for {} plain", zipped.len(), plain.len());
    let mut unzipped = Vec::new();
    flate2::read::GzDecoder::new(&zipped[..]).read_to_end(&mut unzipped).unwrap();
    assert_eq!(unzipped, plain, "the same document");

    // An error answer to a client that did not ask for gzip stays plain JSON in the contract.
    let missing = get_with(&app, "/plans/00000000-0000-0000-0000-000000000000", None).await;
    assert_eq!(missing.json::<Value>().await.unwrap()["code"], "not_found");
}

#[tokio::test]
async fn sse_is_never_compressed() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let r = app
        .client
        .post(app.url("/plan"))
        .header("accept", "text/event-stream")
        .header("accept-encoding", "gzip")
        .json(&plan_body(4, 40))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert!(r.headers().get("content-encoding").is_none(), "{:?}", r.headers());
    let mut events = events(r);
    let all = collect_events(&mut events).await;
    assert_eq!(all.last().unwrap().event, "done", "the stream reads as plain SSE");

    // A session's event stream neither.
    let created: Value = app
        .send_raw("POST", "/sessions", &[("content-type", "application/json")], small_session().to_string())
        .await
        .json()
        .await
        .unwrap();
    let id = created["id"].as_str().unwrap();
    let r = app
        .client
        .get(app.url(&format!("/sessions/{id}/events")))
        .header("accept-encoding", "gzip")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert!(r.headers().get("content-encoding").is_none(), "{:?}", r.headers());
}

fn small_session() -> Value {
    json!({"map": {"rows": rows_10()}, "robots": [{"id": "a", "at": xy(0, 0)}],
           "tasks": [], "options": {"start_paused": true}})
}

#[tokio::test]
async fn the_body_limit_is_per_route_and_answered_in_the_contract() {
    // Plans: 64 KiB in the tests; sessions: their own, larger limit.
    let app = spawn_greedy(|s| s.sessions.body_limit_bytes = 256 * 1024, Duration::ZERO).await;
    let mut body = small_session();
    body["padding"] = json!("x".repeat(100 * 1024));
    let text = body.to_string();
    let plan = app.post_raw(text.clone()).await;
    assert_eq!(plan.status(), 413);
    assert_eq!(plan.json::<Value>().await.unwrap()["code"], "body_too_large");
    assert_eq!(app.metric(&rejected("too_large", "http")).await, 1.0);
    // Under the session limit: read and parsed, and refused for its unknown field.
    let session = app.send_raw("POST", "/sessions", &[("content-type", "application/json")], text).await;
    assert_eq!(session.status(), 400, "parsed, not refused for its size");
    assert_eq!(session.json::<Value>().await.unwrap()["field"], "padding");
}

/// The request timeout (0.3 s here) is for short requests: a plan's stream
/// and a JSON-mode plan run past it.
#[tokio::test]
async fn the_request_timeout_never_cuts_a_plan() {
    let app = spawn_greedy(|s| s.server.request_timeout_seconds = 0.3, Duration::from_millis(20)).await;
    let mut body = never_finishing_body();
    body["options"]["step_limit"] = json!(30);
    // 30 steps x 20 ms.
    let (status, _, mut events) = app.post_sse(&body).await;
    assert_eq!(status, 200);
    let all = collect_events(&mut events).await;
    assert_eq!(all.last().unwrap().event, "done");
    assert_eq!(all.iter().filter(|e| e.event == "step").count(), 31, "the starts and 30 steps");
    let doc = app.post_json(&body).await;
    assert_eq!(doc.status(), 200);
    assert_eq!(doc.json::<Value>().await.unwrap()["steps"].as_array().map(Vec::len), Some(31));
}
