//! Sessions that outlive the process (issue 41): a real `himap serve` on
//! the default sqlite store, killed with SIGKILL mid-session or stopped with
//! SIGTERM, then started again on the same data directory, takes its
//! sessions up where they were: the same step, positions, work, task
//! counts and event numbers, and a follower's `Last-Event-ID` gets exactly
//! the events it missed, as the first process sent them.

use crate::engine::{serve, ChildServer};
use crate::helpers::*;
use eventsource_stream::Event;
use futures_util::StreamExt;
use himap::core::grid::Grid;
use himap::core::validator::StepChecker;
use serde_json::{json, Value};
use std::time::Duration;

/// Where a test's sessions are kept: the embedded store's directory, and a
/// PostgreSQL database when the test runs on one.
struct Store {
    dir: std::path::PathBuf,
    postgres: Option<String>,
}

impl Store {
    fn sqlite() -> Store {
        Store { dir: fresh_data_dir(), postgres: None }
    }

    /// None: there is no test database (the test skips, saying so).
    fn postgres() -> Option<Store> {
        Some(Store { dir: fresh_data_dir(), postgres: Some(crate::replicas::fresh_database()?) })
    }
}

fn start(store: &Store, snapshot_steps: usize) -> ChildServer {
    let dir = store.dir.to_str().expect("a UTF-8 path").to_owned();
    let steps = snapshot_steps.to_string();
    let mut env = vec![
        ("HIMAP_SESSIONS__DATA_DIR", dir.as_str()),
        ("HIMAP_SESSIONS__SNAPSHOT_STEPS", &steps),
        ("HIMAP_LOG__FORMAT", "json"),
    ];
    if let Some(url) = &store.postgres {
        // A killed holder's lease runs out before its successor takes the
        // session: a short one keeps the test short.
        env.extend([("HIMAP_SESSIONS__STORE", url.as_str()), ("HIMAP_SESSIONS__LEASE_SECONDS", "2")]);
    }
    ChildServer::start(serve(&env))
}

fn client() -> reqwest::Client {
    reqwest::Client::builder().no_proxy().build().unwrap()
}

async fn json_of(r: reqwest::Response, status: u16) -> Value {
    assert_eq!(r.status(), status);
    r.json().await.expect("JSON")
}

/// The session's state; while it changes hands (a killed holder's lease
/// has not run out), the 503 is waited out.
async fn state(s: &ChildServer, id: &str) -> Value {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    loop {
        let r = client().get(s.url(&format!("/sessions/{id}"))).send().await.unwrap();
        if r.status() != 503 || tokio::time::Instant::now() >= deadline {
            return json_of(r, 200).await;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

async fn wait_state(s: &ChildServer, id: &str, pred: impl Fn(&Value) -> bool) -> Value {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        let now = state(s, id).await;
        if pred(&now) {
            return now;
        }
        assert!(tokio::time::Instant::now() < deadline, "the session never got there: {now}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

async fn follow(s: &ChildServer, id: &str, after: Option<u64>) -> Events {
    let mut r = client().get(s.url(&format!("/sessions/{id}/events"))).header("accept", "text/event-stream");
    if let Some(after) = after {
        r = r.header("last-event-id", after.to_string());
    }
    let r = r.send().await.unwrap();
    assert_eq!(r.status(), 200);
    events(r)
}

/// Events until one with id `last` (included), 60 s at most; None when the
/// stream ends first.
async fn events_through(events: &mut Events, last: u64) -> Option<Vec<Event>> {
    let mut out = Vec::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    while let Ok(Some(e)) = tokio::time::timeout_at(deadline, events.next()).await {
        let id: u64 = e.id.parse().expect("a numeric id");
        out.push(e);
        if id >= last {
            return Some(out);
        }
    }
    None
}

async fn post_json(s: &ChildServer, path: &str, body: &Value) -> reqwest::Response {
    client().post(s.url(path)).json(body).send().await.unwrap()
}

fn grid() -> Grid {
    let rows = rows_10();
    Grid::new(10, 10, rows.iter().flat_map(|r| r.chars().map(|c| c == '.')).collect()).expect("grid")
}

/// Six robots, thirty tasks, a realtime clock of 20 steps a second.
fn fleet() -> Value {
    let cells: Vec<(i32, i32)> = (0..10).filter(|&y| y != 5).flat_map(|y| (0..10).map(move |x| (x, y))).collect();
    let robots: Vec<Value> = (0..6).map(|i| json!({"id": format!("r{i}"), "at": xy(i, 0)})).collect();
    let task = |k: usize| json!({"errands": [xy(cells[(k * 37 + 11) % 90].0, cells[(k * 37 + 11) % 90].1), xy(cells[(k * 53 + 70) % 90].0, cells[(k * 53 + 70) % 90].1)]});
    let tasks: Vec<Value> = (0..30).map(task).collect();
    json!({"map": {"rows": rows_10()}, "robots": robots, "tasks": tasks,
        "options": {"mode": "pibt", "step_seconds": 0.05, "seed": 1}})
}

/// What must survive the process: everything of the state but the tables
/// (a cache, rebuilt on the next steps).
fn lasting(state: &Value) -> Value {
    let mut s = state.clone();
    s.as_object_mut().unwrap().remove("goal_tables");
    s
}

fn ids(events: &[Event]) -> Vec<u64> {
    events.iter().map(|e| e.id.parse().unwrap()).collect()
}

/// A session run on one process, paused, the process killed, and the next
/// one's view of it: the same lasting state, and the events after `from`
/// exactly as the first process sent them.
async fn killed_and_taken_up(dir: Store, snapshot_steps: usize) {
    let first = start(&dir, snapshot_steps);
    let created = json_of(post_json(&first, "/sessions", &fleet()).await, 201).await;
    let id = created["id"].as_str().unwrap().to_owned();
    let mut stream = follow(&first, &id, Some(0)).await;
    let posted = json!({"tasks": [{"errands": [xy(9, 9)]}, {"errands": [xy(0, 9), xy(9, 0)]}]});
    let tasks_url = |s: &ChildServer| s.url(&format!("/sessions/{id}/tasks"));
    let keyed = |s: &ChildServer| client().post(tasks_url(s)).header("idempotency-key", "shift-1").json(&posted);
    let answer = json_of(keyed(&first).send().await.unwrap(), 200).await;
    let goal = json!({"goals": [{"robot": "r5", "goal": xy(3, 8)}]});
    json_of(post_json(&first, &format!("/sessions/{id}/goals"), &goal).await, 200).await;
    wait_state(&first, &id, |s| s["t"].as_u64() >= Some(40)).await;
    let r = client().post(first.url(&format!("/sessions/{id}/pause"))).json(&json!({})).send().await.unwrap();
    assert!(r.status().is_success(), "{}", r.status());
    let before = wait_state(&first, &id, |s| s["status"] == "paused").await;
    let last = before["last_event_id"].as_u64().unwrap();
    let sent = events_through(&mut stream, last).await.expect("the first process sent every event");
    assert_eq!(ids(&sent), (1..=last).collect::<Vec<_>>(), "every event, once, in order");
    drop(first); // SIGKILL: no shutdown, no last write

    let second = start(&dir, snapshot_steps);
    let after = state(&second, &id).await;
    assert_eq!(lasting(&after), lasting(&before), "taken up as it was");
    assert_eq!(answer["task_ids"], json!([30, 31]), "{answer}");
    assert_eq!(after["tasks"]["known"], 32, "the posted tasks were taken up");
    // The controller never saw its answer (say): its retry, with the same
    // key, to the next process gets the first answer and adds nothing.
    let retried = json_of(keyed(&second).send().await.unwrap(), 200).await;
    assert_eq!(retried, answer, "the first try's answer");
    assert_eq!(state(&second, &id).await["tasks"]["known"], 32, "applied once");
    // A follower that had seen all but the last few events gets exactly those.
    let from = last.saturating_sub(3);
    let mut resumed = follow(&second, &id, Some(from)).await;
    let missed = events_through(&mut resumed, last).await.expect("the missed events");
    let first_sent: Vec<(String, String, String)> = sent
        .iter()
        .filter(|e| e.id.parse::<u64>().unwrap() > from)
        .map(|e| (e.id.clone(), e.event.clone(), e.data.clone()))
        .collect();
    let again: Vec<(String, String, String)> =
        missed.iter().map(|e| (e.id.clone(), e.event.clone(), e.data.clone())).collect();
    assert_eq!(again, first_sent, "the missed events as the first process sent them");

    // It goes on from there: the next events number on, and its steps are
    // valid moves from where it was.
    let r = client().post(second.url(&format!("/sessions/{id}/resume"))).json(&json!({})).send().await.unwrap();
    assert!(r.status().is_success());
    let next = events_through(&mut resumed, last + 30).await.expect("the session goes on");
    assert_eq!(ids(&next), (last + 1..=last + 30).collect::<Vec<_>>());
    assert_eq!(next[0].event, "resumed");
    let grid = grid();
    let mut at: Vec<_> = after["robots"].as_array().unwrap().iter().map(|r| grid.cell(coord(r)).unwrap()).collect();
    let index = |id: &str| id.trim_start_matches('r').parse::<usize>().unwrap();
    let mut checker = StepChecker::new(&grid);
    let mut t = after["t"].as_u64().unwrap() as usize;
    for e in next.iter().filter(|e| e.event == "step") {
        let d = data(e);
        t += 1;
        assert_eq!(d["t"].as_u64(), Some(t as u64), "steps go on from the step it was taken up at");
        let before = at.clone();
        let moved = &d["moved"];
        for (k, robot) in moved["robots"].as_array().unwrap().iter().enumerate() {
            let c = himap::core::grid::Coord::new(
                moved["x"][k].as_i64().unwrap() as i32,
                moved["y"][k].as_i64().unwrap() as i32,
            );
            at[index(robot.as_str().unwrap())] = grid.cell(c).unwrap();
        }
        checker.check(&grid, t, &before, &at).unwrap_or_else(|v| panic!("step {t}: {v}"));
    }
    assert!(t > after["t"].as_u64().unwrap() as usize, "it stepped");
}

#[tokio::test]
async fn a_killed_server_takes_its_session_up_from_the_journal_alone() {
    // No state is due before the kill: creation and every entry replayed.
    killed_and_taken_up(Store::sqlite(), 1000).await;
}

#[tokio::test]
async fn a_killed_server_takes_its_session_up_from_its_last_state_and_the_entries_after() {
    killed_and_taken_up(Store::sqlite(), 7).await;
}

#[tokio::test]
async fn a_killed_server_on_postgres_takes_its_session_up_once_its_lease_runs_out() {
    let Some(store) = Store::postgres() else { return };
    killed_and_taken_up(store, 7).await;
}

#[tokio::test]
async fn a_stopped_server_leaves_its_running_session_to_the_next_and_its_stream_ends_without_ended() {
    stopped_and_taken_up(Store::sqlite()).await;
}

#[tokio::test]
async fn a_stopped_server_on_postgres_leaves_its_running_session_to_the_next() {
    let Some(store) = Store::postgres() else { return };
    stopped_and_taken_up(store).await;
}

async fn stopped_and_taken_up(dir: Store) {
    let mut first = start(&dir, 300);
    let created = json_of(post_json(&first, "/sessions", &fleet()).await, 201).await;
    let id = created["id"].as_str().unwrap().to_owned();
    wait_state(&first, &id, |s| s["t"].as_u64() >= Some(10)).await;
    let mut stream = follow(&first, &id, None).await;
    first.terminate();
    let mut tail = Vec::new();
    while let Ok(Some(e)) = tokio::time::timeout(Duration::from_secs(30), stream.next()).await {
        tail.push(e);
    }
    assert!(tail.iter().all(|e| e.event != "ended"), "the session did not end: {:?}", tail.last().map(|e| &e.event));
    let status = first.wait_exit(Duration::from_secs(30)).expect("the server stops");
    assert!(status.success(), "{status}");
    let seen = tail.iter().filter_map(|e| e.id.parse::<u64>().ok()).max().unwrap_or(0);

    let second = start(&dir, 300);
    let taken_up = state(&second, &id).await;
    assert_eq!(taken_up["status"], "running");
    assert!(taken_up["last_event_id"].as_u64().unwrap() >= seen, "nothing it sent is taken back");
    let t = taken_up["t"].as_u64().unwrap();
    wait_state(&second, &id, |s| s["t"].as_u64() > Some(t + 5)).await;
    let metrics = client().get(second.url("/metrics")).send().await.unwrap().text().await.unwrap();
    assert_eq!(metric_value(&metrics, "himap_sessions_resumed_total"), 1.0);
}
