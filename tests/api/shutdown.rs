//! Graceful shutdown: stop accepting, let live plans finish within the drain
//! time, end the rest with an `error` event, return cleanly; on the greedy
//! source and on the real engine, whose steps compute while the drain runs.

use crate::engine::engine_subject;
use crate::helpers::*;
use futures_util::StreamExt;
use serde_json::Value;
use std::time::Duration;

/// A plan that can end within the drain time runs to its end.
async fn live_plans_finish_within_the_drain_time_on(mut s: Subject, body: &Value) {
    let (_, _, mut ev) = s.app.post_sse(body).await;
    assert_eq!(ev.next().await.unwrap().event, "accepted");
    s.app.trigger_stop();
    wait_until_draining(&s.app).await;
    // New plans are refused with 503 (or find the listener closed).
    let late = s.app.client.post(s.app.url("/plan")).json(&plan_body(1, 10)).send().await;
    assert!(late.map(|r| r.status() == 503).unwrap_or(true));
    let events = collect_events(&mut ev).await;
    assert_eq!(events.last().unwrap().event, "done", "the live plan ran to its end");
    let server = s.app.server.take().unwrap();
    tokio::time::timeout(Duration::from_secs(30), server).await.expect("server returned").unwrap().unwrap();
}

#[tokio::test]
async fn live_plans_finish_within_the_drain_time() {
    let s = greedy_subject(|s| s.shutdown.drain_seconds = 10.0, Duration::from_millis(30)).await;
    live_plans_finish_within_the_drain_time_on(s, &plan_body(3, 64)).await;
}

#[tokio::test]
async fn live_plans_finish_within_the_drain_time_on_the_real_engine() {
    let s = engine_subject(|s| s.shutdown.drain_seconds = 30.0).await;
    live_plans_finish_within_the_drain_time_on(s, &plan_body(3, 64)).await;
}

/// A plan still live when the drain time is up ends with `shutting_down`.
async fn plans_past_the_drain_time_end_with_an_error_event_on(mut s: Subject) {
    let (_, _, mut ev) = s.app.post_sse(&s.live_body).await;
    assert_eq!(ev.next().await.unwrap().event, "accepted");
    s.app.trigger_stop();
    let events = collect_events(&mut ev).await;
    let last = events.last().unwrap();
    assert_eq!(last.event, "error", "{}", last.data);
    assert_eq!(data(last)["code"], "shutting_down");
    let server = s.app.server.take().unwrap();
    tokio::time::timeout(Duration::from_secs(30), server).await.expect("server returned").unwrap().unwrap();
}

#[tokio::test]
async fn plans_past_the_drain_time_end_with_an_error_event() {
    let s = greedy_subject(|s| s.shutdown.drain_seconds = 0.3, Duration::from_millis(30)).await;
    plans_past_the_drain_time_end_with_an_error_event_on(s).await;
}

#[tokio::test]
async fn plans_past_the_drain_time_end_with_an_error_event_on_the_real_engine() {
    let s = engine_subject(|s| s.shutdown.drain_seconds = 0.3).await;
    plans_past_the_drain_time_end_with_an_error_event_on(s).await;
}
