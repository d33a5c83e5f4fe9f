//! A long fleet session against a real `himap serve` child process: its
//! memory stays bounded over 60 000 steps while tasks are posted and a
//! stream client falls behind.

use crate::helpers::*;
use crate::sessions::{robot, task};
use futures_util::StreamExt;
use serde_json::{json, Value};
use std::time::Duration;

/// A 40 x 40 warehouse-like floor: shelves of three cells on every fourth row.
fn shelves_40() -> Vec<String> {
    (0..40).map(|y| (0..40).map(|x| if y % 4 == 2 && x % 5 != 0 { '@' } else { '.' }).collect()).collect()
}

fn shelf_free_cells() -> Vec<(i32, i32)> {
    let rows = shelves_40();
    (0..40)
        .flat_map(|y| (0..40).map(move |x| (x, y)))
        .filter(|&(x, y)| rows[y as usize].as_bytes()[x as usize] == b'.')
        .collect()
}

/// The most RSS a finished task may add, on the trend over the whole run.
/// A finished task's record (its id, its errands, its robot) is larger than
/// this, so keeping it is caught; the allocator's one-off steps, spread over
/// the tens of thousands of tasks a run finishes, stay well under it.
const LEAK_BYTES_PER_TASK: f64 = 16.0;

/// The least-squares slope of `y` over `x`; None when `x` does not vary.
fn slope(samples: &[(f64, f64)]) -> Option<f64> {
    let n = samples.len() as f64;
    let (mx, my) = samples.iter().fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (sxy, sxx) = samples.iter().fold((0.0, 0.0), |(a, b), (x, y)| (a + (x - mx) * (y - my), b + (x - mx).powi(2)));
    (sxx > 0.0).then(|| sxy / sxx)
}

/// A long session keeps its memory bounded: 60 000 fast steps of 200
/// robots, tasks posted while they run, one stream client that falls
/// behind and catches up from snapshots; the server's RSS (a child `himap
/// serve`, so the figure is the server's alone) grows by less than 16 MiB
/// from step 6 000 to the end, and does not grow with the tasks done: the
/// slope of RSS over tasks finished (a least-squares fit of every sample
/// from step 6 000 on) stays under [`LEAK_BYTES_PER_TASK`], which a leak of
/// one task record per finished task would exceed.
#[test]
fn a_long_session_keeps_its_memory_bounded() {
    use crate::engine::{model, serve, ChildServer};
    let server =
        ChildServer::start(serve(&[("HIMAP_MODEL__PATH", model().0.to_str().unwrap()), ("HIMAP_LOG__FORMAT", "json")]));
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let client = reqwest::Client::builder().no_proxy().build().unwrap();
        let free = shelf_free_cells();
        let robots: Vec<Value> = (0..200).map(|i| robot(&format!("r{i}"), free[i * 6].0, free[i * 6].1)).collect();
        let batch = |k: usize| -> Vec<Value> {
            (0..300).map(|j| task(&[free[(k * 300 + j) * 7 % free.len()], free[(k * 300 + j) * 13 % free.len()]])).collect()
        };
        let horizon = 60_000;
        let body = json!({"map": {"rows": shelves_40()}, "robots": robots, "tasks": batch(0),
            "options": {"clock": "fast", "horizon": horizon, "seed": 5}});
        let r = client.post(server.url("/sessions")).json(&body).send().await.unwrap();
        assert_eq!(r.status(), 201);
        let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
        let r = client.get(server.url(&format!("/sessions/{id}/events"))).header("accept", "text/event-stream").send().await.unwrap();
        let follower = tokio::spawn(async move {
            let mut events = events(r);
            let (mut last_seq, mut snapshots, mut steps) = (0u64, 0, 0);
            while let Some(e) = events.next().await {
                let seq: u64 = e.id.parse().unwrap();
                assert!(seq >= last_seq, "ids never go back: {last_seq} then {seq}");
                last_seq = seq;
                snapshots += (e.event == "snapshot") as usize;
                steps += (e.event == "step") as usize;
                if e.event == "ended" {
                    break;
                }
            }
            (snapshots, steps)
        });
        // The controller: more tasks whenever the open pool runs low.
        let (mut at_start, mut posted) = (None, 1);
        // (tasks done, RSS bytes) from the early sample on.
        let mut samples: Vec<(f64, f64)> = Vec::new();
        let deadline = tokio::time::Instant::now() + Duration::from_secs(600);
        let state = loop {
            assert!(tokio::time::Instant::now() < deadline, "the session did not end");
            let state: Value = client.get(server.url(&format!("/sessions/{id}"))).send().await.unwrap().json().await.unwrap();
            if state["status"] == "ended" {
                break state;
            }
            if at_start.is_none() && state["t"].as_u64() >= Some(horizon / 10) {
                at_start = Some(server.rss_bytes());
            }
            if at_start.is_some() {
                let done = state["tasks"]["done"].as_u64().expect("tasks done") as f64;
                samples.push((done, server.rss_bytes() as f64));
            }
            if state["tasks"]["open"].as_u64() < Some(600) {
                let r = client.post(server.url(&format!("/sessions/{id}/tasks"))).json(&json!({"tasks": batch(posted)})).send().await.unwrap();
                assert!(matches!(r.status().as_u16(), 200 | 409), "{}", r.text().await.unwrap_or_default());
                posted += 1;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        };
        let end = server.rss_bytes();
        let (snapshots, steps) = follower.await.unwrap();
        assert_eq!((state["ended_reason"].as_str(), state["t"].as_u64()), (Some("horizon"), Some(horizon)));
        let done = state["tasks"]["done"].as_u64().unwrap();
        let start = at_start.expect("the early sample was taken");
        eprintln!(
            "session soak: RSS {} MiB at step {}, {} MiB at the end; {done} tasks, {posted} batches; the client saw {steps} steps, {snapshots} snapshots",
            start >> 20,
            horizon / 10,
            end >> 20
        );
        assert!(done > 5000, "{done} tasks done");
        assert!(end < start + (16 << 20), "RSS grew from {start} to {end} bytes");
        let per_task = slope(&samples).expect("tasks were finished between the samples");
        eprintln!("session soak: {per_task:.1} bytes of RSS per finished task over {} samples", samples.len());
        assert!(per_task < LEAK_BYTES_PER_TASK, "RSS grows {per_task:.1} bytes per finished task");
    });
}
