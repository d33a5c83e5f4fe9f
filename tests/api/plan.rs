//! A streamed plan replays into a valid solution; JSON mode returns the same plan whole;
//! a finished plan is retrievable and resumable by Last-Event-ID.

use crate::helpers::*;
use himap::core::formats::map::parse_map;
use himap::core::{validate, Coord, Instance, PlanMetrics, Solution};
use std::sync::Arc;
use std::time::Duration;

/// The instance of `plan_body(agents, _)`, rebuilt on the client side.
pub fn instance(agents: usize) -> Instance {
    let body = plan_body(agents, 1);
    let text = format!("type octile\nheight 10\nwidth 10\nmap\n{}\n", rows_10().join("\n"));
    let grid = Arc::new(parse_map(&text).unwrap());
    let pairs: Vec<(Coord, Coord)> =
        body["agents"].as_array().unwrap().iter().map(|a| (coord(&a["start"]), coord(&a["goal"]))).collect();
    Instance::new(grid, &pairs).unwrap()
}

#[tokio::test]
async fn a_streamed_plan_replays_into_a_valid_solution() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let (status, headers, mut events) = app.post_sse(&plan_body(8, 64)).await;
    assert_eq!(status, 200);
    assert!(headers["content-type"].to_str().unwrap().starts_with("text/event-stream"));
    let events = collect_events(&mut events).await;
    assert_eq!(events[0].event, "accepted");
    let accepted = data(&events[0]);
    assert_eq!(accepted["plan_id"].as_str().unwrap(), headers["x-plan-id"].to_str().unwrap());
    assert_eq!(accepted["agent_ids"][3], "robot-3");
    let done = events.last().unwrap();
    assert_eq!(done.event, "done", "{:?}", done);
    let steps: Vec<_> = events.iter().filter(|e| e.event == "step").collect();
    let mut configs = Vec::new();
    for (t, e) in steps.iter().enumerate() {
        assert_eq!(e.id, t.to_string(), "event id = step number");
        let d = data(e);
        assert_eq!(d["step"], t as u64);
        configs.push(coords(&d["positions"]));
    }
    let inst = instance(8);
    let solution = Solution::from_configurations(&configs);
    validate(&inst, &solution).expect("the streamed plan is valid");
    let m = PlanMetrics::compute(&inst, &solution, Some(64));
    let summary = data(done);
    assert_eq!(summary["outcome"], "solved");
    assert_eq!(summary["all_agents_success"], true);
    assert_eq!(summary["success_rate"], 1.0);
    assert_eq!(summary["sum_of_costs"], m.sum_of_costs);
    assert_eq!(summary["makespan"], m.makespan.unwrap() as u64);
    assert_eq!(summary["steps"], (steps.len() - 1) as u64);
    assert_eq!(summary["model_id"], "test-greedy");
    assert_eq!(summary["seed"], 3);
    assert_eq!(summary["agents"].as_array().unwrap().len(), 8);
    assert!(summary["agents"].as_array().unwrap().iter().all(|a| a["arrived"] == true));
    assert!(summary["wall_time_seconds"].as_f64().unwrap() >= 0.0);
}

#[tokio::test]
async fn json_mode_returns_the_whole_plan_and_it_stays_retrievable() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let r = app.post_json(&plan_body(4, 64)).await;
    assert_eq!(r.status(), 200);
    let doc: serde_json::Value = r.json().await.unwrap();
    assert_eq!(doc["state"], "done");
    let id = doc["plan_id"].as_str().unwrap().to_string();
    let configs: Vec<Vec<Coord>> = doc["steps"].as_array().unwrap().iter().map(|s| coords(&s["positions"])).collect();
    validate(&instance(4), &Solution::from_configurations(&configs)).expect("valid");
    assert_eq!(doc["summary"]["outcome"], "solved");

    let again: serde_json::Value = app.get(&format!("/plans/{id}")).await.json().await.unwrap();
    assert_eq!(again["steps"], doc["steps"]);
    assert_eq!(app.get("/plans/00000000-0000-0000-0000-000000000000").await.status(), 404);
    assert_eq!(app.get("/plans/not-a-uuid").await.status(), 404);
}

#[tokio::test]
async fn a_step_limit_ends_the_plan_with_agents_not_arrived() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let doc: serde_json::Value = app.post_json(&plan_body(4, 3)).await.json().await.unwrap();
    let s = &doc["summary"];
    assert_eq!(s["outcome"], "step_limit");
    assert_eq!(s["steps"], 3);
    assert_eq!(s["all_agents_success"], false);
    assert!(s["makespan"].is_null());
    assert_eq!(s["sum_of_costs"], 4 * 3, "non-arrived agents count as the step limit");
    assert!(s["agents"].as_array().unwrap().iter().all(|a| a["arrived"] == false && a["arrival_step"].is_null()));
}

#[tokio::test]
async fn resume_by_last_event_id_continues_after_that_step() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let (_, headers, mut events) = app.post_sse(&plan_body(6, 64)).await;
    let all = collect_events(&mut events).await;
    let id = headers["x-plan-id"].to_str().unwrap().to_string();
    let total_steps = all.iter().filter(|e| e.event == "step").count();
    let mut resumed = app.get_sse(&format!("/plans/{id}"), Some("3")).await;
    let rest = collect_events(&mut resumed).await;
    assert_eq!(rest[0].event, "step");
    assert_eq!(rest[0].id, "4");
    assert_eq!(rest.iter().filter(|e| e.event == "step").count(), total_steps - 4);
    assert_eq!(rest.last().unwrap().event, "done");
    assert_eq!(rest.last().unwrap().data, all.last().unwrap().data);
    // Without Last-Event-ID: the whole stream again.
    let mut replay = app.get_sse(&format!("/plans/{id}"), None).await;
    assert_eq!(collect_events(&mut replay).await.len(), all.len());
}

#[tokio::test]
async fn a_second_client_follows_a_running_plan_live() {
    let app = spawn_greedy(|_| {}, Duration::from_millis(20)).await;
    let (_, headers, mut first) = app.post_sse(&plan_body(4, 64)).await;
    let id = headers["x-plan-id"].to_str().unwrap().to_string();
    let mut follower = app.get_sse(&format!("/plans/{id}"), Some("0")).await;
    let a = collect_events(&mut first).await;
    let b = collect_events(&mut follower).await;
    assert_eq!(a.last().unwrap().data, b.last().unwrap().data);
    assert_eq!(b[0].id, "1");
}

#[tokio::test]
async fn a_step_the_validator_rejects_is_never_sent() {
    let mut source = GreedySource::new(Duration::ZERO);
    source.faulty = true;
    let app = spawn_app(test_settings(), Arc::new(source)).await;
    let (_, _, mut events) = app.post_sse(&plan_body(4, 64)).await;
    let events = collect_events(&mut events).await;
    let last = events.last().unwrap();
    assert_eq!(last.event, "error");
    assert_eq!(data(last)["code"], "failed");
    assert!(data(last)["message"].as_str().unwrap().contains("jumps"), "{}", last.data);
    // Steps 0 and 1 went out; the bad step 2 did not.
    assert_eq!(events.iter().filter(|e| e.event == "step").count(), 2);
    app.wait_for_metric(&plans_total("failed"), Duration::from_secs(30), |v| v == 1.0).await;
}

#[tokio::test]
async fn a_finished_plan_is_dropped_after_its_retention_time() {
    // Long enough that the first read falls inside it even on a loaded machine.
    let retention = Duration::from_secs(2);
    let app = spawn_greedy(|s| s.plans.retention_seconds = retention.as_secs_f64(), Duration::ZERO).await;
    // The plan ends on the server after this instant: its retention runs from then.
    let posted = std::time::Instant::now();
    let doc: serde_json::Value = app.post_json(&plan_body(2, 20)).await.json().await.unwrap();
    let id = doc["plan_id"].as_str().unwrap();
    let first = app.get(&format!("/plans/{id}")).await.status();
    if posted.elapsed() < retention {
        assert_eq!(first, 200, "retrievable within its retention time");
    }
    // Then it goes: wait for that (bounded), never for a fixed time.
    let deadline = std::time::Instant::now() + retention + Duration::from_secs(30);
    loop {
        match app.get(&format!("/plans/{id}")).await.status().as_u16() {
            404 => break,
            200 => assert!(std::time::Instant::now() < deadline, "still retained 30 s past its retention time"),
            other => panic!("status {other}"),
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(
        posted.elapsed() >= retention,
        "dropped {:?} after it was asked for, within its retention time",
        posted.elapsed()
    );
}
