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
    Replica { id: format!("{name}-{}", Uuid::new_v4().simple()), address: format!("http://{name}.invalid"), lease }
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
    let Some(url) = fresh_database() else { return };
    // A long lease: the hand-over must not wait for it.
    let mut a = start(&url, "30");
    let b = start(&url, "30");
    let r = client().post(a.url("/sessions")).json(&fleet(16, 20, 0.05)).send().await.unwrap();
    assert_eq!(r.status(), 201);
    let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
    let r = client().post(b.url(&format!("/sessions/{id}/pause"))).json(&json!({})).send().await.unwrap();
    assert!(r.status().is_success(), "a command through B reaches A: {}", r.status());
    let paused: Value = client().get(a.url(&format!("/sessions/{id}"))).send().await.unwrap().json().await.unwrap();
    assert_eq!(paused["status"], "paused");
    let stopping = Instant::now();
    a.terminate();
    assert!(a.wait_exit(Duration::from_secs(30)).expect("A stops").success());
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
