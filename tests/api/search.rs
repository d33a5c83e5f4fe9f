//! Searches end with their plans. A whole-plan search stops (CPU idle,
//! memory handed back) within a second of CPU time of its client leaving; SIGTERM during
//! a search exits within the drain time; a search at its memory budget ends
//! the plan with `no_plan`; a stepped plan's fallback never silences its
//! stream for much longer than the fallback budget.
//!
//! The long search is an `eecbs` plan of dcc-40x40 `agents-064/002`, on which
//! EECBS runs out of 60 s and grows by about 25 MB/s. The process tests run
//! `himap serve` as a child so that the CPU time and RSS read from /proc are
//! the server's alone.

use crate::engine::{model, serve, ChildServer};
use crate::helpers::*;
use futures_util::StreamExt;
use serde_json::Value;
use std::time::{Duration, Instant};

use crate::common::hard_search_body;

fn child(extra: &[(&str, &str)]) -> ChildServer {
    let mut env = vec![
        ("HIMAP_MODEL__PATH", model().0.to_str().unwrap()),
        ("HIMAP_LOG__FORMAT", "json"),
        ("HIMAP_LIMITS__SEARCH_SECONDS", "60"),
        ("HIMAP_LIMITS__SEARCH_MEMORY_MB", "4096"),
    ];
    env.extend_from_slice(extra);
    ChildServer::start(serve(&env))
}

#[test]
fn a_search_stops_within_a_second_of_its_client_leaving() {
    let server = child(&[]);
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let before = server.rss_bytes();
        let mut events = server.post_sse(&hard_search_body()).await;
        assert_eq!(events.next().await.unwrap().event, "accepted");
        server.wait_for_metric("himap_searches_running", Duration::from_secs(30), |v| v == 1.0).await;
        // The search grows the server by tens of MB a second on an idle
        // machine; a busy one takes longer, so wait for the growth, not a time.
        let grown = Instant::now();
        let mut during = server.rss_bytes();
        while during <= before + (20 << 20) && grown.elapsed() < Duration::from_secs(20) {
            tokio::time::sleep(Duration::from_millis(100)).await;
            during = server.rss_bytes();
        }
        assert!(during > before + (20 << 20), "the search grew the server: {before} -> {during} bytes");
        // How fast the search stops is read in the server's CPU time, which a
        // loaded machine does not stretch the way it stretches wall time: a
        // search that ignored its stop flag would keep burning a core.
        let cpu_at_leaving = server.cpu_seconds();
        drop(events);
        server.wait_for_metric("himap_searches_running", Duration::from_secs(30), |v| v == 0.0).await;
        let spent_stopping = server.cpu_seconds() - cpu_at_leaving;
        assert!(spent_stopping < 1.0, "the search ran on for {spent_stopping:.3} s of CPU after its client left");
        // Idle: the server spends under 50 ms of CPU in the next half second.
        let cpu = server.cpu_seconds();
        tokio::time::sleep(Duration::from_millis(500)).await;
        let busy = server.cpu_seconds() - cpu;
        assert!(busy < 0.05, "the server kept computing after its client left: {busy:.3} s of CPU in 0.5 s");
        // The freed heap goes back to the OS once the search has stopped.
        let handed_back = before + (during - before) / 2;
        let waited = Instant::now();
        let mut after = server.rss_bytes();
        while after >= handed_back && waited.elapsed() < Duration::from_secs(30) {
            tokio::time::sleep(Duration::from_millis(50)).await;
            after = server.rss_bytes();
        }
        assert!(after < handed_back, "memory handed back: {before} -> {during} -> {after} bytes");
        server
            .wait_for_metric(&plans_series(&model().1, "eecbs", "cancelled"), Duration::from_secs(30), |v| v == 1.0)
            .await;
    });
}

#[test]
fn sigterm_during_a_search_exits_within_the_drain_time() {
    let mut server = child(&[("HIMAP_SHUTDOWN__DRAIN_SECONDS", "1")]);
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let mut events = server.post_sse(&hard_search_body()).await;
        assert_eq!(events.next().await.unwrap().event, "accepted");
        server.wait_for_metric("himap_searches_running", Duration::from_secs(30), |v| v == 1.0).await;
        let signalled = Instant::now();
        server.terminate();
        let last = collect_events(&mut events).await.pop().expect("a final event");
        assert_eq!(last.event, "error");
        assert_eq!(data(&last)["code"], "shutting_down");
        let status = server.wait_exit(Duration::from_secs(5)).expect("the server exits");
        assert!(status.success(), "exit status {status}");
        let took = signalled.elapsed();
        assert!(took < Duration::from_millis(2000), "exited {took:?} after SIGTERM; drain_seconds is 1");
    });
}

#[tokio::test]
async fn a_search_at_its_memory_budget_ends_the_plan_with_no_plan() {
    let app = crate::engine::spawn_engine(|s| {
        s.limits.search_memory_mb = 16;
        s.limits.search_seconds = 60.0;
    })
    .await;
    let (_, _, mut events) = app.post_sse(&hard_search_body()).await;
    let last = collect_events(&mut events).await.pop().expect("a final event");
    assert_eq!(last.event, "error", "{}", last.data);
    assert_eq!(data(&last)["code"], "no_plan");
    assert!(data(&last)["message"].as_str().unwrap().contains("memory budget"), "{}", last.data);
    assert_eq!(app.metric("himap_searches_total{kind=\"whole\",result=\"memory\"}").await, 1.0);
    assert_eq!(app.metric("himap_search_duration_seconds_count{kind=\"whole\"}").await, 1.0);
    // JSON clients get the same end as a 422 in the error contract.
    let r = app.post_json(&hard_search_body()).await;
    assert_eq!(r.status(), 422);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["code"], "no_plan");
    assert_eq!(app.metric("himap_searches_running").await, 0.0);
}

#[tokio::test]
async fn a_stepped_plans_fallback_never_silences_its_stream_for_long() {
    // Two robots that must trade ends of a corridor: PIBT stalls, and every
    // fallback spends EECBS's half of the budget before LaCAM proves the swap
    // impossible; the plan runs to its step limit.
    let app = crate::engine::spawn_engine(|s| s.limits.fallback_seconds = 0.5).await;
    let body = serde_json::json!({
        "map": {"rows": ["......"]},
        "agents": [{"start": xy(0, 0), "goal": xy(5, 0)}, {"start": xy(5, 0), "goal": xy(0, 0)}],
        "options": {"mode": "pibt", "step_limit": 80}
    });
    let (_, _, mut events) = app.post_sse(&body).await;
    let mut last = Instant::now();
    let mut longest = Duration::ZERO;
    let mut steps = 0;
    while let Some(e) = tokio::time::timeout(Duration::from_secs(10), events.next()).await.expect("an event") {
        longest = longest.max(last.elapsed());
        last = Instant::now();
        steps += (e.event == "step") as usize;
        if e.event == "done" || e.event == "error" {
            assert_eq!(e.event, "done", "{}", e.data);
            break;
        }
    }
    assert!(steps > 1);
    assert!(longest < Duration::from_millis(1500), "{longest:?} between two events; the fallback budget is 0.5 s");
    let text = app.metrics().await;
    let mut fallbacks = 0.0;
    for result in ["found", "timeout", "unsolvable", "memory", "postponed"] {
        fallbacks += metric_or_zero(&text, &format!("himap_searches_total{{kind=\"fallback\",result=\"{result}\"}}"));
    }
    assert!(fallbacks >= 1.0, "the plan fell back at least once");
}

/// Draining: readiness fails and new plans are refused at once, the live
/// plans (a stream and a JSON one) end with `shutting_down` when the drain
/// time is up, then the listener closes.
async fn draining_answers_new_plans_then_closes_the_listener_on(mut s: Subject) {
    let app = &s.app;
    let (_, _, mut live) = app.post_sse(&s.live_body).await;
    assert_eq!(live.next().await.unwrap().event, "accepted");
    let json_client = app.client.clone();
    let json_url = app.url("/plan");
    let json_body = s.live_body.clone();
    let json_plan = tokio::spawn(async move { json_client.post(json_url).json(&json_body).send().await });
    app.wait_for_metric("himap_live_plans", Duration::from_secs(30), |v| v == 2.0).await;
    s.app.trigger_stop();
    let app = &s.app;
    wait_until_draining(app).await;
    // Draining: new plans are answered 503 with Retry-After.
    let late = app.post_json(&plan_body(1, 10)).await;
    assert_eq!(late.status(), 503);
    assert!(late.headers().contains_key("retry-after"));
    let body: Value = late.json().await.unwrap();
    assert_eq!(body["code"], "shutting_down");
    // Past the drain time the live plans end; the JSON one as a 503 with Retry-After.
    let last = collect_events(&mut live).await.pop().unwrap();
    assert_eq!(data(&last)["code"], "shutting_down", "{}", last.data);
    let r = json_plan.await.unwrap().expect("the JSON plan is answered");
    assert_eq!(r.status(), 503);
    assert!(r.headers().contains_key("retry-after"));
    // Then the listener closes.
    let server = s.app.server.take().unwrap();
    tokio::time::timeout(Duration::from_secs(30), server).await.expect("server returned").unwrap().unwrap();
    assert!(tokio::net::TcpStream::connect(s.app.addr).await.is_err(), "the listener is closed");
}

#[tokio::test]
async fn draining_answers_new_plans_then_closes_the_listener() {
    // Long enough for the checks of the drain to fall inside it on a loaded machine.
    let s = greedy_subject(|s| s.shutdown.drain_seconds = 2.0, Duration::from_millis(20)).await;
    draining_answers_new_plans_then_closes_the_listener_on(s).await;
}

#[tokio::test]
async fn draining_answers_new_plans_then_closes_the_listener_on_the_real_engine() {
    let s = crate::engine::engine_subject(|s| s.shutdown.drain_seconds = 2.0).await;
    draining_answers_new_plans_then_closes_the_listener_on(s).await;
}

#[tokio::test]
async fn a_json_plan_past_its_deadline_is_a_504_in_the_contract() {
    let app = spawn_greedy(|s| s.limits.plan_deadline_seconds = 0.3, Duration::from_millis(20)).await;
    let r = app.post_json(&never_finishing_body()).await;
    assert_eq!(r.status(), 504);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["code"], "deadline_exceeded");
    assert_eq!(body.as_object().unwrap().len(), 3, "{body}");
}
