//! The live-plan bound (503 with Retry-After at once), cancellation on
//! disconnect, the per-plan deadline and the agents x steps limit.

use crate::helpers::*;
use futures_util::StreamExt;
use serde_json::Value;
use std::time::{Duration, Instant};

#[tokio::test]
async fn beyond_the_live_plan_bound_the_answer_is_503_at_once() {
    let app = spawn_greedy(|s| s.limits.max_live_plans = 2, Duration::from_millis(50)).await;
    let mut streams = Vec::new();
    for _ in 0..2 {
        let (status, _, mut ev) = app.post_sse(&plan_body(2, 200)).await;
        assert_eq!(status, 200);
        assert_eq!(ev.next().await.unwrap().event, "accepted");
        streams.push(ev);
    }
    let t = Instant::now();
    let r = app.post_json(&plan_body(2, 10)).await;
    assert!(t.elapsed() < Duration::from_secs(2), "no queueing: {:?}", t.elapsed());
    assert_eq!(r.status(), 503);
    assert_eq!(r.headers()["retry-after"], "1");
    assert_eq!(r.json::<Value>().await.unwrap()["code"], "overloaded");
    assert_eq!(app.metric(&rejected("overloaded", "http")).await, 1.0);
    assert_eq!(app.metric("himap_live_plans").await, 2.0);
    drop(streams);
    app.wait_for_metric("himap_live_plans", Duration::from_secs(30), |v| v == 0.0).await;
    assert_eq!(app.post_json(&plan_body(2, 10)).await.status(), 200);
}

/// A stream client that goes away ends its plan: no live plan, no search
/// left running, no step after, counted as cancelled.
async fn a_client_that_disconnects_cancels_its_plan_on(s: Subject) {
    let app = &s.app;
    let (_, _, mut ev) = app.post_sse(&s.live_body).await;
    for _ in 0..4 {
        ev.next().await.unwrap();
    }
    assert_eq!(app.metric("himap_live_plans").await, 1.0);
    drop(ev);
    let within = Duration::from_secs(30);
    app.wait_for_metric("himap_live_plans", within, |v| v == 0.0).await;
    app.wait_for_metric("himap_searches_running", within, |v| v == 0.0).await;
    let steps = app.metric(&s.agent_steps()).await;
    assert!(steps > 0.0, "the plan stepped before its client left");
    tokio::time::sleep(Duration::from_millis(150)).await;
    assert_eq!(app.metric(&s.agent_steps()).await, steps, "agent-steps stopped growing");
    assert_eq!(app.metric(&s.plans_total("cancelled")).await, 1.0);
}

/// Budgets (time, memory, the plan's deadline) under which a search runs for
/// minutes, far past a test's 30 s wait for it to end: only its plan's end
/// can stop it in time.
fn outlasting_searches(s: &mut himap::service::Settings) {
    s.limits.plan_deadline_seconds = 600.0;
    s.limits.search_seconds = 600.0;
    s.limits.fallback_seconds = 600.0;
    s.limits.search_memory_mb = 8192;
}

#[tokio::test]
async fn a_client_that_disconnects_cancels_its_plan() {
    a_client_that_disconnects_cancels_its_plan_on(greedy_subject(|_| {}, Duration::from_millis(20)).await).await;
}

#[tokio::test]
async fn a_client_that_disconnects_cancels_its_plan_on_the_real_engine() {
    let s = crate::engine::engine_subject(|_| {}).await;
    a_client_that_disconnects_cancels_its_plan_on(s).await;
}

/// A JSON client that gives up before its plan ends cancels it too.
async fn a_json_client_that_disconnects_cancels_its_plan_on(s: Subject, body: &Value) {
    let app = &s.app;
    let client = reqwest::Client::builder().no_proxy().timeout(Duration::from_millis(150)).build().unwrap();
    let r = client.post(app.url("/plan")).json(body).send().await;
    assert!(r.is_err(), "timed out on the client side");
    app.wait_for_metric(&s.plans_total("cancelled"), Duration::from_secs(30), |v| v == 1.0).await;
    app.wait_for_metric("himap_live_plans", Duration::from_secs(30), |v| v == 0.0).await;
}

#[tokio::test]
async fn a_json_client_that_disconnects_cancels_its_plan_too() {
    let mut blocked = plan_body(2, 1000);
    // Agent 1 parks on agent 0's only way: agent 0 waits for ever.
    blocked["map"]["rows"] = serde_json::json!(["..........", "@@@@@@@@@@"]);
    blocked["agents"] = serde_json::json!([
        {"start": {"x": 0, "y": 0}, "goal": {"x": 9, "y": 0}},
        {"start": {"x": 5, "y": 0}, "goal": {"x": 5, "y": 0}}
    ]);
    let s = greedy_subject(|_| {}, Duration::from_millis(20)).await;
    a_json_client_that_disconnects_cancels_its_plan_on(s, &blocked).await;
}

#[tokio::test]
async fn a_json_client_that_disconnects_cancels_its_plan_on_the_real_engine() {
    let s = crate::engine::engine_subject(|_| {}).await;
    let body = s.live_body.clone();
    a_json_client_that_disconnects_cancels_its_plan_on(s, &body).await;
}

/// Past its deadline a plan ends with `deadline_exceeded`: an `error` event
/// on a stream, a 504 in the error contract in JSON mode; its search (if
/// one runs) stops with it.
async fn a_plan_past_its_deadline_ends_with_an_error_on(s: Subject, body: &Value) {
    let app = &s.app;
    let (_, _, mut ev) = app.post_sse(body).await;
    let events = collect_events(&mut ev).await;
    let last = events.last().unwrap();
    assert_eq!(last.event, "error", "{}", last.data);
    assert_eq!(data(last)["code"], "deadline_exceeded");
    let r = app.post_json(body).await;
    assert_eq!(r.status(), 504);
    let (_, error) = contract_error(r).await.expect("the error contract");
    assert_eq!(error["code"], "deadline_exceeded");
    app.wait_for_metric(&s.plans_total("deadline_exceeded"), Duration::from_secs(30), |v| v == 2.0).await;
    app.wait_for_metric("himap_searches_running", Duration::from_secs(30), |v| v == 0.0).await;
}

#[tokio::test]
async fn a_plan_past_its_deadline_ends_with_an_error_event() {
    // The greedy plan solves in 9 steps (270 ms) > 200 ms deadline.
    let s = greedy_subject(|s| s.limits.plan_deadline_seconds = 0.2, Duration::from_millis(30)).await;
    a_plan_past_its_deadline_ends_with_an_error_on(s, &plan_body(2, 1000)).await;
}

#[tokio::test]
async fn a_plan_past_its_deadline_ends_with_an_error_event_on_the_real_engine() {
    let s = crate::engine::engine_subject(|s| s.limits.plan_deadline_seconds = 0.5).await;
    let body = s.live_body.clone();
    a_plan_past_its_deadline_ends_with_an_error_on(s, &body).await;
}

#[tokio::test]
async fn agents_times_steps_is_bounded() {
    let app = spawn_greedy(|s| s.limits.max_agent_steps = 100, Duration::ZERO).await;
    let r = app.post_json(&plan_body(4, 26)).await;
    assert_eq!(r.status(), 422);
    let b: Value = r.json().await.unwrap();
    assert_eq!(b["code"], "plan_too_large");
    assert_eq!(b["field"], "options.step_limit");
    assert_eq!(app.post_json(&plan_body(4, 25)).await.status(), 200);
}

#[tokio::test]
async fn long_streams_carry_keep_alive_comments() {
    let app = spawn_greedy(|s| s.server.keepalive_seconds = 0.05, Duration::from_millis(200)).await;
    let r = app
        .client
        .post(app.url("/plan"))
        .header("accept", "text/event-stream")
        .json(&plan_body(1, 3))
        .send()
        .await
        .unwrap();
    let mut body = r.bytes_stream();
    let mut text = String::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while let Ok(Some(Ok(chunk))) = tokio::time::timeout_at(deadline, body.next()).await {
        text.push_str(&String::from_utf8_lossy(&chunk));
        if text.contains("event: done") {
            break;
        }
    }
    // Steps come every 200 ms, keep-alives after 50 ms of silence.
    assert!(text.contains(": keep-alive"), "{text}");
}

/// A whole-plan search sends nothing until it ends: its stream still carries
/// keep-alives while the search computes, and the search stops when the
/// client leaves.
#[tokio::test]
async fn a_stream_silent_during_a_search_carries_keep_alive_comments() {
    let s = crate::engine::engine_subject(|s| {
        s.server.keepalive_seconds = 0.05;
        outlasting_searches(s);
    })
    .await;
    let mut body = s.live_body.clone();
    body["options"]["mode"] = "eecbs".into();
    let r =
        s.app.client.post(s.app.url("/plan")).header("accept", "text/event-stream").json(&body).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let mut stream = r.bytes_stream();
    let mut text = String::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    while let Ok(Some(Ok(chunk))) = tokio::time::timeout_at(deadline, stream.next()).await {
        text.push_str(&String::from_utf8_lossy(&chunk));
        if text.contains(": keep-alive") {
            break;
        }
    }
    assert!(text.contains(": keep-alive"), "{text}");
    // The search of an unsolvable instance is still on: its acceptance and
    // the start (step 0) went out, nothing since.
    assert!(text.contains("event: accepted") && text.matches("event: step").count() <= 1, "{text}");
    s.app.wait_for_metric("himap_searches_running", Duration::from_secs(30), |v| v == 1.0).await;
    drop(stream);
    s.app.wait_for_metric("himap_searches_running", Duration::from_secs(30), |v| v == 0.0).await;
    s.app
        .wait_for_metric(&plans_series(&s.model_id, "eecbs", "cancelled"), Duration::from_secs(30), |v| v == 1.0)
        .await;
}
