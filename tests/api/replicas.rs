//! Replicas on one PostgreSQL database (issue 41): each live session has one
//! holder under a lease; a holder killed with SIGKILL has its session taken
//! over by another replica within the lease; a holder stopped with SIGTERM
//! hands it over at once; a stale holder's writes are refused (fenced); any
//! replica answers for any session, so a controller posting through both
//! pods sees each command applied exactly once, and a follower reconnecting
//! to the other pod with `Last-Event-ID` gets every event once, in order.
//!
//! The database is `HIMAP_TEST_POSTGRES` (scripts/test.sh starts a throwaway
//! server, scripts/postgres.sh); each test makes a database of its own.

use crate::engine::{serve, ChildServer};
use crate::helpers::*;
use eventsource_stream::Event;
use futures_util::StreamExt;
use himap::service::session::store::postgres::PostgresStore;
use himap::service::session::store::{Creation, Replica, SessionStore, Write};
use serde_json::{json, Value};
use std::time::{Duration, Instant};
use uuid::Uuid;

/// A fresh database on the test server; None (the test says it skipped)
/// where there is none and this is not CI.
pub fn fresh_database() -> Option<String> {
    let Ok(base) = std::env::var("HIMAP_TEST_POSTGRES") else {
        assert!(
            std::env::var_os("CI").is_none(),
            "HIMAP_TEST_POSTGRES is not set: scripts/test.sh starts a PostgreSQL for these tests"
        );
        eprintln!("skipped: HIMAP_TEST_POSTGRES is not set (scripts/test.sh starts a PostgreSQL)");
        return None;
    };
    let name = format!("himap_{}", Uuid::new_v4().simple());
    let (server, _) = base.rsplit_once('/').expect("a URL with a database");
    let (url, create) = (base.clone(), format!("CREATE DATABASE {name}"));
    // The blocking client runs a runtime of its own: not on a test's.
    std::thread::spawn(move || {
        postgres::Client::connect(&url, postgres::NoTls).unwrap().batch_execute(&create).unwrap()
    })
    .join()
    .unwrap();
    Some(format!("{server}/{name}"))
}

fn replica(name: &str, lease: Duration) -> Replica {
    let address = format!("http://{name}.invalid");
    Replica { id: format!("{name}-{}", Uuid::new_v4().simple()), address, grpc_address: None, lease }
}

fn blocking<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    std::thread::spawn(f).join().unwrap()
}

#[test]
fn a_lapsed_lease_is_taken_over_the_stale_holders_writes_are_refused_and_a_release_hands_over_at_once() {
    let Some(url) = fresh_database() else { return };
    blocking(move || {
        let lease = Duration::from_secs(1);
        let a = PostgresStore::open(&url, replica("a", lease)).unwrap();
        let b = PostgresStore::open(&url, replica("b", lease)).unwrap();
        let id = Uuid::new_v4();
        let creation = Creation { body: b"{}".to_vec(), seed: 3, model: None };
        let entry = |index: u64| Write::Entry { id, index, entry: vec![index as u8] };
        assert!(a.write(&[Write::Create { id, creation: creation.clone() }, entry(1)]).unwrap().is_empty());
        assert!(b.take_up(10).unwrap().is_empty(), "a live lease is not taken");
        let held = b.holder(id).unwrap().unwrap();
        assert!(held.live && !held.mine && !held.at_this_address && held.address == "http://a.invalid", "{held:?}");

        // A stalls past its lease (no write renews it): B takes the session
        // over from what was durable.
        std::thread::sleep(lease + Duration::from_millis(300));
        let taken = b.take_up(10).unwrap();
        assert_eq!(taken.len(), 1);
        assert_eq!((taken[0].id, &taken[0].creation), (id, &creation));
        assert_eq!(taken[0].entries, vec![(1, vec![1])]);
        assert!(b.holder(id).unwrap().unwrap().mine);
        // A wakes and writes on: refused, and named, so it stops the session.
        assert_eq!(a.write(&[entry(2)]).unwrap(), vec![id]);
        assert_eq!(a.leases(), 0);
        assert!(b.write(&[entry(2)]).unwrap().is_empty(), "the new holder writes");

        // B stops and lets the session go: a third replica takes it at once.
        let c = PostgresStore::open(&url, replica("c", Duration::from_secs(60))).unwrap();
        assert!(c.take_up(10).unwrap().is_empty());
        b.write(&[Write::Release { id }]).unwrap();
        let taken = c.take_up(10).unwrap();
        assert_eq!(taken.len(), 1, "released: no lease to wait out");
        assert_eq!(taken[0].entries, vec![(1, vec![1]), (2, vec![2])], "only the holders' writes");

        // A database whose schema is newer than this build is refused.
        let mut admin = postgres::Client::connect(&url, postgres::NoTls).unwrap();
        admin.batch_execute("UPDATE himap_schema SET version = 99").unwrap();
        let err = PostgresStore::open(&url, replica("d", lease)).err().unwrap().to_string();
        assert!(err.contains("version 99"), "{err}");
    });
}

fn start(url: &str, lease_seconds: &str) -> ChildServer {
    ChildServer::start(serve(&[
        ("HIMAP_SESSIONS__STORE", url),
        ("HIMAP_SESSIONS__LEASE_SECONDS", lease_seconds),
        ("HIMAP_LOG__FORMAT", "json"),
    ]))
}

fn client() -> reqwest::Client {
    reqwest::Client::builder().no_proxy().build().unwrap()
}

/// `robots` robots on an open `side`×`side` map, each with a task, and as
/// many tasks again; PIBT on a realtime clock of `step_seconds`.
fn fleet(side: i32, robots: i32, step_seconds: f64) -> Value {
    let rows: Vec<String> = (0..side).map(|_| ".".repeat(side as usize)).collect();
    let at = |k: i32| xy(k % side, k / side);
    let starts: Vec<Value> = (0..robots).map(|i| json!({"id": format!("r{i}"), "at": at(i * 2)})).collect();
    let cells = side * side;
    let tasks: Vec<Value> = (0..2 * robots)
        .map(|k| json!({"errands": [at((k * 7919 + 13) % cells), at((k * 104_729 + 5) % cells)]}))
        .collect();
    json!({"map": {"rows": rows}, "robots": starts, "tasks": tasks,
        "options": {"mode": "pibt", "step_seconds": step_seconds, "seed": 5}})
}

/// As [`fleet`], with every task a cell or two from a robot's start, so
/// that tasks are done (and new ones taken) from the first steps on.
fn busy_fleet(side: i32, robots: i32, step_seconds: f64) -> Value {
    let mut body = fleet(side, robots, step_seconds);
    let at = |k: i32| xy(k % side, k / side);
    let tasks: Vec<Value> =
        (0..3 * robots).map(|k| json!({"errands": [at((2 * k + 1 + (k / robots) * side) % (side * side))]})).collect();
    body["tasks"] = json!(tasks);
    body
}

/// Two replicas on a fresh database with `lease_seconds`, and a small
/// realtime session created on the first; None where there is no database.
async fn two_replicas_and_a_session(lease_seconds: &str) -> Option<(ChildServer, ChildServer, String)> {
    let url = fresh_database()?;
    let (a, b) = (start(&url, lease_seconds), start(&url, lease_seconds));
    let r = client().post(a.url("/sessions")).json(&fleet(16, 20, 0.05)).send().await.unwrap();
    assert_eq!(r.status(), 201);
    let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
    Some((a, b, id))
}

async fn state_via(s: &ChildServer, id: &str) -> reqwest::Response {
    client().get(s.url(&format!("/sessions/{id}"))).send().await.unwrap()
}

/// Posts one task with `key` through `s`; its answer, retried (same key)
/// while the session is changing hands (503) or the pod cannot be reached.
async fn post_task(s: &ChildServer, id: &str, key: &str, task: &Value) -> Value {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let sent = client()
            .post(s.url(&format!("/sessions/{id}/tasks")))
            .header("idempotency-key", key)
            .json(&json!({"tasks": [task]}))
            .send()
            .await;
        match sent {
            Ok(r) if r.status() == 200 => return r.json().await.unwrap(),
            Ok(r) => assert!(r.status() == 503 || r.status() == 502, "{key}: {} {:?}", r.status(), r.text().await),
            Err(e) => assert!(e.is_connect() || e.is_request(), "{key}: {e}"),
        }
        assert!(Instant::now() < deadline, "{key} was never answered");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn follow(s: &ChildServer, id: &str, after: u64) -> Events {
    let r = client()
        .get(s.url(&format!("/sessions/{id}/events")))
        .header("accept", "text/event-stream")
        .header("last-event-id", after.to_string())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    events(r)
}

/// Events until the stream ends, or until one numbered `last` or later.
async fn read_until(events: &mut Events, last: u64, into: &mut Vec<Event>) {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    while let Ok(Some(e)) = tokio::time::timeout_at(deadline, events.next()).await {
        let id: u64 = e.id.parse().expect("a numeric id");
        into.push(e);
        if id >= last {
            return;
        }
    }
}

#[tokio::test]
async fn a_killed_holders_session_is_taken_over_and_every_command_through_either_pod_is_applied_once() {
    let Some(url) = fresh_database() else { return };
    let lease = 2.0;
    let a = start(&url, "2");
    let b = start(&url, "2");
    let body = fleet(64, 1000, 0.25);
    let r = client().post(a.url("/sessions")).json(&body).send().await.unwrap();
    assert_eq!(r.status(), 201, "{:?}", r.text().await);
    let created: Value = r.json().await.unwrap();
    let id = created["id"].as_str().unwrap().to_owned();
    let known_at_start = created["tasks"]["known"].as_u64().unwrap();

    // A follower on B (the session is A's: B passes the stream on).
    let mut seen = Vec::new();
    let mut stream = follow(&b, &id, 0).await;
    read_until(&mut stream, 20, &mut seen).await;
    assert!(seen.len() >= 20, "B streams A's session");

    // A controller posting through both pods, each task under its own key.
    let task = |k: usize| json!({"errands": [xy((k % 60) as i32, 3), xy(5, (k % 60) as i32)]});
    let mut answers = Vec::new();
    for k in 0..6 {
        let via = if k % 2 == 0 { &a } else { &b };
        answers.push(post_task(via, &id, &format!("task-{k}"), &task(k)).await);
    }
    let before_kill = client().get(a.url(&format!("/sessions/{id}"))).send().await.unwrap();
    let t_before = before_kill.json::<Value>().await.unwrap()["t"].as_u64().unwrap();
    drop(a); // SIGKILL
    let killed = Instant::now();

    // Through B only now: the first answer waits out the takeover.
    answers.push(post_task(&b, &id, "task-6", &task(6)).await);
    let took = killed.elapsed().as_secs_f64();
    eprintln!("taken over {took:.2} s after the kill");
    // The lease, a sweep, and a margin for a loaded machine.
    assert!(took < lease + 1.0 + 3.0, "taken over in {took:.2} s");
    // The controller never saw task-5's answer (say): its retry through B,
    // with the same key, gets the first answer and adds nothing.
    assert_eq!(post_task(&b, &id, "task-5", &task(5)).await, answers[5], "the first answer again");
    for k in 7..10 {
        answers.push(post_task(&b, &id, &format!("task-{k}"), &task(k)).await);
    }
    let now: Value = state_via(&b, &id).await.json().await.unwrap();
    assert!(now["t"].as_u64().unwrap() >= t_before, "it steps on from where it was");
    assert_eq!(now["tasks"]["known"].as_u64().unwrap(), known_at_start + 10, "each command applied once: {now}");
    let mut task_ids: Vec<u64> = answers.iter().map(|a| a["task_ids"][0].as_u64().unwrap()).collect();
    task_ids.sort_unstable();
    task_ids.dedup();
    assert_eq!(task_ids.len(), 10, "ten tasks, each its own id: {answers:?}");

    // The follower's stream ended with A; it reconnects to B from the last
    // event it saw and gets every event after it once, in order.
    read_until(&mut stream, u64::MAX, &mut seen).await;
    let last_seen: u64 = seen.last().unwrap().id.parse().unwrap();
    let target = now["last_event_id"].as_u64().unwrap() + 10;
    let mut again = follow(&b, &id, last_seen).await;
    read_until(&mut again, target, &mut seen).await;
    let ids: Vec<u64> = seen.iter().map(|e| e.id.parse().unwrap()).collect();
    assert_eq!(ids, (1..=*ids.last().unwrap()).collect::<Vec<_>>(), "every event once, in order, across the takeover");
    assert!(*ids.last().unwrap() >= target);
    assert!(b.metrics().await.contains("himap_session_takeovers_total 1"), "B counts the takeover");
}

#[tokio::test]
async fn a_stopping_replica_hands_its_session_to_another_at_once() {
    // A long lease: the hand-over must not wait for it.
    let Some((mut a, b, id)) = two_replicas_and_a_session("30").await else { return };
    let r = client().post(b.url(&format!("/sessions/{id}/pause"))).json(&json!({})).send().await.unwrap();
    assert!(r.status().is_success(), "a command through B reaches A: {}", r.status());
    let paused: Value = client().get(a.url(&format!("/sessions/{id}"))).send().await.unwrap().json().await.unwrap();
    assert_eq!(paused["status"], "paused");
    let stopping = Instant::now();
    a.terminate();
    let exit = a.wait_exit(Duration::from_secs(30)).expect("A stops");
    assert!(exit.success(), "A: {exit}; {:?}", a.log().iter().rev().take(5).collect::<Vec<_>>());
    let deadline = Instant::now() + Duration::from_secs(20);
    let taken = loop {
        let r = state_via(&b, &id).await;
        if r.status() == 200 {
            let s: Value = r.json().await.unwrap();
            break s;
        }
        assert!(Instant::now() < deadline, "B never took the session: {}", r.status());
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let took = stopping.elapsed().as_secs_f64();
    eprintln!("handed over {took:.2} s after SIGTERM");
    // A sweep (1 s) and a margin: nothing waits for the 30 s lease.
    assert!(took < 6.0, "handed over in {took:.2} s, well inside the 30 s lease");
    for key in ["t", "status", "last_event_id", "robots", "tasks"] {
        assert_eq!(taken[key], paused[key], "{key} as A left it");
    }
    let r = client().post(b.url(&format!("/sessions/{id}/resume"))).json(&json!({})).send().await.unwrap();
    assert!(r.status().is_success());
    let t = taken["t"].as_u64().unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while state_via(&b, &id).await.json::<Value>().await.unwrap()["t"].as_u64().unwrap() < t + 5 {
        assert!(Instant::now() < deadline, "B steps it on");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The replicas a rolling restart has up, by address: where the controller
/// and the follower send their requests (any of them answers for the session).
#[derive(Clone, Default)]
struct Up(std::sync::Arc<std::sync::Mutex<Vec<String>>>);

impl Up {
    fn set(&self, addrs: &[&ChildServer]) {
        *self.0.lock().unwrap() = addrs.iter().map(|s| s.addr.clone()).collect();
    }

    /// The `k`-th replica up, in turn.
    fn pick(&self, k: usize) -> String {
        let up = self.0.lock().unwrap();
        up[k % up.len()].clone()
    }
}

/// Posts one task under `key` until some replica answers it, trying the
/// replicas up in turn (the same key each time, as a controller retries).
async fn post_anywhere(up: &Up, id: &str, key: &str, task: &Value) -> Value {
    let deadline = Instant::now() + Duration::from_secs(60);
    for k in 0.. {
        let sent = client()
            .post(format!("http://{}/sessions/{id}/tasks", up.pick(k)))
            .header("idempotency-key", key)
            .json(&json!({"tasks": [task]}))
            .send()
            .await;
        if let Ok(r) = sent {
            if r.status() == 200 {
                return r.json().await.unwrap();
            }
            assert!([502, 503].contains(&r.status().as_u16()), "{key}: {} {:?}", r.status(), r.text().await);
        }
        assert!(Instant::now() < deadline, "{key} was never answered");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    unreachable!()
}

/// Follows the session's stream through whichever replica is up,
/// reconnecting with `Last-Event-ID` whenever a stream ends, until an event
/// numbered `until` or later has come (`until` is read as it goes).
async fn follow_anywhere(up: Up, id: String, until: std::sync::Arc<std::sync::atomic::AtomicU64>) -> Vec<Event> {
    use std::sync::atomic::Ordering;
    let mut seen: Vec<Event> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(240);
    for k in 0.. {
        let last = seen.last().map_or(0, |e| e.id.parse::<u64>().unwrap());
        if last >= until.load(Ordering::SeqCst) {
            return seen;
        }
        assert!(Instant::now() < deadline, "the follower never got to the end (at {last})");
        let sent = client()
            .get(format!("http://{}/sessions/{id}/events", up.pick(k)))
            .header("accept", "text/event-stream")
            .header("last-event-id", last.to_string())
            .send()
            .await;
        match sent {
            Ok(r) if r.status() == 200 => {
                let mut stream = events(r);
                while let Ok(Some(e)) = tokio::time::timeout(Duration::from_secs(10), stream.next()).await {
                    let n: u64 = e.id.parse().unwrap();
                    seen.push(e);
                    if n >= until.load(Ordering::SeqCst) {
                        return seen;
                    }
                }
            }
            _ => tokio::time::sleep(Duration::from_millis(50)).await,
        }
    }
    unreachable!()
}

/// Waits until `s` itself holds the session (it answers without passing
/// the request on: its `himap_session_leases` counts it).
async fn wait_holding(s: &ChildServer) {
    s.wait_for_metric("himap_session_leases", Duration::from_secs(30), |n| n >= 1.0).await;
}

/// One step of a rolling update: `going` stops (SIGTERM) while only
/// `staying` takes requests, `staying` holds the session, and `going`'s
/// replacement comes up and takes requests beside it.
async fn replace(up: &Up, url: &str, going: &mut ChildServer, staying: &ChildServer) -> ChildServer {
    up.set(&[staying]);
    going.terminate();
    let exit = going.wait_exit(Duration::from_secs(30)).expect("the replica stops");
    assert!(exit.success(), "{exit}; {:?}", going.log().iter().rev().take(5).collect::<Vec<_>>());
    wait_holding(staying).await;
    let replacement = start(url, "3");
    up.set(&[&replacement, staying]);
    replacement
}

#[tokio::test]
async fn a_rolling_restart_under_a_5000_robot_session_loses_no_task_and_applies_none_twice() {
    let Some(url) = fresh_database() else { return };
    let (mut a, mut b) = (start(&url, "3"), start(&url, "3"));
    let side = 128;
    let body = busy_fleet(side, 5000, 0.5);
    let r = client().post(a.url("/sessions")).json(&body).send().await.unwrap();
    assert_eq!(r.status(), 201, "{:?}", r.text().await);
    let created: Value = r.json().await.unwrap();
    let id = created["id"].as_str().unwrap().to_owned();
    let known_at_start = created["tasks"]["known"].as_u64().unwrap();
    let start_cells: Vec<_> = created["robots"].as_array().unwrap().iter().map(coord).collect();

    let up = Up::default();
    up.set(&[&a, &b]);
    let until = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(u64::MAX));
    let follower = tokio::spawn(follow_anywhere(up.clone(), id.clone(), until.clone()));
    // The controller posts a task every 100 ms through the replicas in
    // turn, all through the restart, until told to stop.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let controller = {
        let (up, id, stop) = (up.clone(), id.clone(), stop.clone());
        tokio::spawn(async move {
            let mut answers = Vec::new();
            let mut k = 0usize;
            while !stop.load(std::sync::atomic::Ordering::SeqCst) {
                let task = json!({"errands": [xy((k * 17 % 128) as i32, (k * 29 % 128) as i32)]});
                answers.push(post_anywhere(&up, &id, &format!("rolling-{k}"), &task).await);
                k += 1;
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            answers
        })
    };
    let steps_on = |s: &ChildServer, by: u64| {
        let (url, id) = (s.url(&format!("/sessions/{id}")), id.clone());
        async move {
            // The step it is at, once it answers (a 503 while it moves is waited out).
            let t_now = || async {
                let r = client().get(&url).send().await.unwrap();
                match r.status().as_u16() {
                    200 => Some(r.json::<Value>().await.unwrap()["t"].as_u64().unwrap()),
                    503 => None,
                    other => panic!("{id}: {other}"),
                }
            };
            let deadline = Instant::now() + Duration::from_secs(60);
            let mut first = None;
            loop {
                match (first, t_now().await) {
                    (None, t) => first = t,
                    (Some(f), Some(t)) if t >= f + by => return,
                    _ => {}
                }
                assert!(Instant::now() < deadline, "{id} does not step on");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    };
    steps_on(&a, 6).await;

    // A rolling update: A goes (SIGTERM), its replacement comes up, then B.
    let a2 = replace(&up, &url, &mut a, &b).await;
    steps_on(&b, 6).await;
    let b2 = replace(&up, &url, &mut b, &a2).await;
    steps_on(&b2, 6).await;

    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let answers = controller.await.unwrap();
    let r = client().post(b2.url(&format!("/sessions/{id}/pause"))).json(&json!({})).send().await.unwrap();
    assert!(r.status().is_success());
    let end: Value = client().get(b2.url(&format!("/sessions/{id}"))).send().await.unwrap().json().await.unwrap();
    assert_eq!(end["status"], "paused");
    until.store(end["last_event_id"].as_u64().unwrap(), std::sync::atomic::Ordering::SeqCst);
    let seen = follower.await.unwrap();

    // 0 lost, 0 duplicate tasks: every post known once, each its own id,
    // and no task done twice.
    assert!(answers.len() >= 20, "the controller posted through the restart: {}", answers.len());
    assert_eq!(end["tasks"]["known"].as_u64().unwrap(), known_at_start + answers.len() as u64, "{}", end["tasks"]);
    let mut posted: Vec<u64> = answers.iter().map(|a| a["task_ids"][0].as_u64().unwrap()).collect();
    posted.sort_unstable();
    posted.dedup();
    assert_eq!(posted.len(), answers.len(), "each post its own task");
    let mut done: Vec<u64> =
        seen.iter().filter(|e| e.event == "task_done").map(|e| data(e)["task"].as_u64().unwrap()).collect();
    let finished = done.len();
    done.sort_unstable();
    done.dedup();
    assert_eq!(done.len(), finished, "no task done twice");
    assert!(finished > 0);

    // Every event once, in order, across both hand-overs; and the whole
    // shift's moves, as the follower saw them, valid step after step.
    let ids: Vec<u64> = seen.iter().map(|e| e.id.parse().unwrap()).collect();
    assert_eq!(ids, (1..=*ids.last().unwrap()).collect::<Vec<_>>(), "every event once, in order");
    let rows: Vec<String> = (0..side).map(|_| ".".repeat(side as usize)).collect();
    let grid = himap::core::Grid::new(
        side as u32,
        side as u32,
        rows.iter().flat_map(|r| r.chars().map(|c| c == '.')).collect(),
    )
    .unwrap();
    let mut at: Vec<_> = start_cells.iter().map(|&c| grid.cell(c).unwrap()).collect();
    let mut checker = himap::core::validator::StepChecker::new(&grid);
    let mut t = 0u64;
    for e in seen.iter().filter(|e| e.event == "step") {
        let d = data(e);
        t += 1;
        assert_eq!(d["t"].as_u64(), Some(t), "each step once, in order");
        let before = at.clone();
        let moved = &d["moved"];
        for (k, robot) in moved["robots"].as_array().unwrap().iter().enumerate() {
            let r: usize = robot.as_str().unwrap().trim_start_matches('r').parse().unwrap();
            let c = himap::core::grid::Coord::new(
                moved["x"][k].as_i64().unwrap() as i32,
                moved["y"][k].as_i64().unwrap() as i32,
            );
            at[r] = grid.cell(c).unwrap();
        }
        checker.check(&grid, t as usize, &before, &at).unwrap_or_else(|v| panic!("step {t}: {v}"));
    }
    assert_eq!(t, end["t"].as_u64().unwrap(), "the follower saw every step of the shift");
    let last: Vec<_> = end["robots"].as_array().unwrap().iter().map(coord).collect();
    assert_eq!(at.iter().map(|&c| grid.coord(c)).collect::<Vec<_>>(), last, "the shift ends where the session is");
}

/// A PostgreSQL of the test's own (scripts/postgres.sh in a directory of
/// its own), to stop and start under a session; removed when dropped.
struct OwnPostgres {
    dir: std::path::PathBuf,
}

impl OwnPostgres {
    fn script(&self, command: &str) -> String {
        let out = std::process::Command::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/postgres.sh"))
            .arg(command)
            .env("HIMAP_PG_DIR", &self.dir)
            .env_remove("HIMAP_PG_PORT")
            .output()
            .expect("scripts/postgres.sh runs");
        assert!(out.status.success(), "postgres.sh {command}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap().trim().to_owned()
    }
}

impl Drop for OwnPostgres {
    fn drop(&mut self) {
        let _ = self.script("stop");
    }
}

#[tokio::test]
async fn postgres_stopped_and_started_under_a_session_pauses_it_and_it_steps_on_after() {
    // The shared test database says whether this machine runs PostgreSQL.
    if fresh_database().is_none() {
        return;
    }
    let pg = OwnPostgres { dir: std::env::temp_dir().join(format!("himap-pg-{}", Uuid::new_v4().simple())) };
    let url = pg.script("start");
    let s = ChildServer::start(serve(&[
        ("HIMAP_SESSIONS__STORE", &url),
        ("HIMAP_SESSIONS__LEASE_SECONDS", "2"),
        ("HIMAP_SESSIONS__STORE_BUFFER_STEPS", "5"),
        ("HIMAP_LOG__FORMAT", "json"),
    ]));
    let r = client().post(s.url("/sessions")).json(&fleet(16, 20, 0.05)).send().await.unwrap();
    assert_eq!(r.status(), 201);
    let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
    let mut stream = follow(&s, &id, 0).await;
    let mut seen = Vec::new();
    read_until(&mut stream, 20, &mut seen).await;

    pg.script("halt");
    // Past the buffer and past the lease: the session pauses, and nothing
    // it did after the last commit is published.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let r = client().post(s.url("/sessions")).json(&fleet(16, 20, 0.05)).send().await.unwrap();
    assert_eq!(r.status(), 503, "no new session while the store is down");
    let ready: Value = client().get(s.url("/readyz")).send().await.unwrap().json().await.unwrap();
    assert_eq!(ready["session_store"]["available"], false, "{ready}");

    assert_eq!(pg.script("start"), url, "the same server again");
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    while let Ok(Some(e)) = tokio::time::timeout_at(deadline, stream.next()).await {
        let resumed = e.event == "resumed";
        seen.push(e);
        if resumed {
            break;
        }
    }
    let ids: Vec<u64> = seen.iter().map(|e| e.id.parse().unwrap()).collect();
    assert_eq!(ids, (1..=ids.len() as u64).collect::<Vec<_>>(), "every event once, in order");
    let paused = seen.iter().find(|e| e.event == "paused").expect("the session paused");
    assert_eq!(data(paused)["reason"], "store_unavailable");
    assert_eq!(data(seen.last().unwrap())["reason"], "store_available", "it resumed once the store was back");
    // Its lease ran out while the store was down, but nobody took the
    // session: this replica holds it still and steps it on.
    let t = data(seen.last().unwrap())["t"].as_u64().unwrap();
    read_until(&mut stream, ids.last().unwrap() + 30, &mut seen).await;
    let steps = seen.iter().filter(|e| e.event == "step").map(|e| data(e)["t"].as_u64().unwrap());
    assert!(steps.clone().any(|s| s > t + 5), "it steps on after the store came back");
    let r = client().post(s.url("/sessions")).json(&fleet(16, 20, 0.05)).send().await.unwrap();
    assert_eq!(r.status(), 201, "new sessions again");
}

#[tokio::test]
async fn a_sessions_grpc_calls_through_another_replica_reach_its_holder() {
    use himap::service::grpc::pb::{self, planner_client::PlannerClient, session_command, session_reply};
    let Some((a, b, id)) = two_replicas_and_a_session("2").await else { return };
    let grpc_b = format!("http://{}", b.grpc_addr.as_deref().expect("B's gRPC listener"));
    let mut via_b = PlannerClient::connect(grpc_b).await.unwrap();

    let state =
        via_b.get_session(pb::GetSessionRequest { session_id: id.clone() }).await.expect("B answers").into_inner();
    assert_eq!(state.id, id);
    // Attached through B: A's state and events, and a command that reaches A.
    let command = |c| pb::SessionCommand { command: Some(c), idempotency_key: None };
    let attach =
        command(session_command::Command::Attach(pb::AttachSession { session_id: id.clone(), after: Some(0) }));
    let pause = command(session_command::Command::Pause(()));
    let mut replies =
        via_b.open_session(futures_util::stream::iter([attach, pause])).await.expect("attached via B").into_inner();
    let first = replies.message().await.unwrap().unwrap();
    assert!(matches!(first.reply, Some(session_reply::Reply::State(_))), "{first:?}");
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    let mut events = 0;
    loop {
        let reply = tokio::time::timeout_at(deadline, replies.message()).await.expect("replies come").unwrap().unwrap();
        match reply.reply {
            Some(session_reply::Reply::Event(_)) => events += 1,
            Some(session_reply::Reply::Error(e)) => panic!("the pause was refused: {e:?}"),
            // The pause's answer (command 1).
            Some(_) if reply.command == Some(1) => break,
            _ => {}
        }
    }
    assert!(events > 0, "A's events came through B");
    let on_a: Value = client().get(a.url(&format!("/sessions/{id}"))).send().await.unwrap().json().await.unwrap();
    assert_eq!(on_a["status"], "paused", "the command through B was applied on A");
    drop(replies);

    // Once A is gone, B takes the session and answers it itself.
    drop(a);
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        match via_b.get_session(pb::GetSessionRequest { session_id: id.clone() }).await {
            Ok(s) if s.get_ref().id == id => break,
            other => assert!(Instant::now() < deadline, "B never answered for the session: {other:?}"),
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[tokio::test]
async fn a_holder_that_stalls_past_its_lease_is_fenced_and_stops_the_session_its_successor_steps() {
    let Some((a, b, id)) = two_replicas_and_a_session("2").await else { return };
    let mut on_a = follow(&a, &id, 0).await;
    let mut seen = Vec::new();
    read_until(&mut on_a, 10, &mut seen).await;

    // A freezes (SIGSTOP) past its lease: B takes the session over.
    let signal = |sig: &str| {
        let status = std::process::Command::new("kill").args([sig, &a.pid().to_string()]).status().unwrap();
        assert!(status.success());
    };
    signal("-STOP");
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let r = state_via(&b, &id).await;
        if r.status() == 200 && b.metrics().await.contains("himap_session_takeovers_total 1") {
            break;
        }
        assert!(Instant::now() < deadline, "B never took the session over");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // A wakes and steps on: its first commit finds the lease gone, its
    // writes refused, and it stops the session; its stream ends there.
    signal("-CONT");
    read_until(&mut on_a, u64::MAX, &mut seen).await;
    let last_on_a: u64 = seen.last().unwrap().id.parse().unwrap();
    // What A published, B has: the same events under the same numbers.
    let mut on_b = follow(&b, &id, 0).await;
    let mut from_b = Vec::new();
    read_until(&mut on_b, last_on_a + 20, &mut from_b).await;
    let on_b: std::collections::HashMap<&str, (&str, &str)> =
        from_b.iter().map(|e| (e.id.as_str(), (e.event.as_str(), e.data.as_str()))).collect();
    assert!(on_b.contains_key(seen.last().unwrap().id.as_str()), "B has A's last event");
    for e in seen.iter().filter(|e| e.event != "snapshot") {
        if let Some(&b_event) = on_b.get(e.id.as_str()) {
            assert_eq!(b_event, (e.event.as_str(), e.data.as_str()), "event {} as A sent it", e.id);
        }
    }
    a.wait_for_metric("himap_session_leases", Duration::from_secs(10), |n| n == 0.0).await;
    // A answers for the session again, as B's.
    let through_a: Value = state_via(&a, &id).await.json().await.unwrap();
    assert!(through_a["last_event_id"].as_u64().unwrap() >= last_on_a, "{through_a}");
}

#[tokio::test]
async fn a_paused_session_flooded_with_commands_that_change_nothing_keeps_its_lease() {
    // Commands that change nothing write nothing, yet wait their turn in
    // the store's writer: they must not hold the lease's renewal back.
    let Some((a, b, id)) = two_replicas_and_a_session("2").await else { return };
    let pause = || client().post(a.url(&format!("/sessions/{id}/pause"))).json(&json!({})).send();
    assert!(pause().await.unwrap().status().is_success());
    let flood_until = Instant::now() + Duration::from_secs(5);
    while Instant::now() < flood_until {
        assert!(pause().await.unwrap().status().is_success());
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(!b.metrics().await.contains("himap_session_takeovers_total 1"), "B took a session A held");
    a.wait_for_metric("himap_session_leases", Duration::from_secs(5), |n| n == 1.0).await;
}
