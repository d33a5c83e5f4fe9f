//! A session store that stops taking writes mid-session (issue 41): the
//! session steps on for `sessions.store_buffer_steps` steps with nothing
//! published (nothing is durable), then pauses; new sessions are refused
//! 503 `store_unavailable` and `/readyz` says so; when the store takes
//! writes again everything that waited goes out in order (the steps, the
//! `paused` event with its reason, then `resumed`), the session steps on,
//! and what the store holds takes it up after a kill.

use crate::helpers::*;
use futures_util::StreamExt;
use himap::service::session::store::sqlite::{SqliteStore, FILE_NAME};
use himap::service::session::store::{SessionStore, StoreError, Stored, Write};
use himap::service::source::PlanSource;
use himap::service::Application;
use serde_json::{json, Value};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The sqlite store, refusing every write while `down` is set.
struct Flaky {
    inner: SqliteStore,
    down: AtomicBool,
}

impl SessionStore for Flaky {
    fn is_durable(&self) -> bool {
        true
    }

    fn write(&self, writes: &[Write]) -> Result<Vec<uuid::Uuid>, StoreError> {
        match self.down.load(Ordering::SeqCst) {
            true => Err(StoreError::Io("the disk is full (injected)".into())),
            false => self.inner.write(writes),
        }
    }

    fn take_up(&self, most: usize) -> Result<Vec<Stored>, StoreError> {
        self.inner.take_up(most)
    }
}

async fn spawn_on(store: Arc<Flaky>) -> TestApp {
    let mut s = test_settings();
    s.sessions.store_buffer_steps = 5;
    let source: Arc<dyn PlanSource> = Arc::new(GreedySource::new(Duration::ZERO));
    let store: Arc<dyn SessionStore> = store;
    finish_spawn(Application::build_with_store(s, source, Ok(store)).await.expect("the app builds"), None)
}

fn fleet() -> Value {
    let robots: Vec<Value> = (0..4).map(|i| json!({"id": format!("r{i}"), "at": xy(i, 0)})).collect();
    let tasks: Vec<Value> =
        (0..20).map(|k| json!({"errands": [xy(k % 10, 9 - k % 4), xy(9 - k % 10, k % 4)]})).collect();
    json!({"map": {"rows": rows_10()}, "robots": robots, "tasks": tasks,
        "options": {"mode": "pibt", "step_seconds": 0.02, "seed": 3}})
}

async fn post(app: &TestApp, path: &str, body: &Value) -> reqwest::Response {
    app.client.post(format!("http://{}{path}", app.addr)).json(body).send().await.expect("the server answers")
}

async fn t_of(app: &TestApp, id: &str) -> u64 {
    let r = app.get(&format!("/sessions/{id}")).await;
    assert_eq!(r.status(), 200);
    r.json::<Value>().await.unwrap()["t"].as_u64().unwrap()
}

#[tokio::test]
async fn a_store_that_stops_taking_writes_pauses_the_session_and_nothing_undurable_goes_out() {
    let dir = fresh_data_dir();
    let store =
        Arc::new(Flaky { inner: SqliteStore::open(&dir.join(FILE_NAME)).unwrap(), down: AtomicBool::new(false) });
    let app = spawn_on(store.clone()).await;
    let r = post(&app, "/sessions", &fleet()).await;
    assert_eq!(r.status(), 201);
    let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
    let mut events = app.get_sse(&format!("/sessions/{id}/events"), Some("0")).await;
    while t_of(&app, &id).await < 10 {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }

    store.down.store(true, Ordering::SeqCst);
    // Let the session reach its buffer and pause; nothing it did is published.
    tokio::time::sleep(Duration::from_millis(800)).await;
    let frozen = t_of(&app, &id).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(t_of(&app, &id).await, frozen, "no step is published while the store refuses it");
    let r = post(&app, "/sessions", &fleet()).await;
    assert_eq!(r.status(), 503, "no new session while the store refuses writes");
    assert_eq!(r.json::<Value>().await.unwrap()["code"], "store_unavailable");
    let ready: Value = app.get("/readyz").await.json().await.unwrap();
    assert_eq!(ready["session_store"]["available"], false, "{ready}");

    store.down.store(false, Ordering::SeqCst);
    let mut seen = Vec::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    while let Ok(Some(e)) = tokio::time::timeout_at(deadline, events.next()).await {
        let stop = e.event == "resumed";
        seen.push(e);
        if stop {
            break;
        }
    }
    let ids: Vec<u64> = seen.iter().map(|e| e.id.parse().unwrap()).collect();
    assert_eq!(ids, (1..=ids.len() as u64).collect::<Vec<_>>(), "every event once, in order");
    let paused = seen.iter().position(|e| e.event == "paused").expect("the session paused");
    assert_eq!(data(&seen[paused])["reason"], "store_unavailable");
    let resumed = seen.last().unwrap();
    assert_eq!((resumed.event.as_str(), data(resumed)["reason"].as_str()), ("resumed", Some("store_available")));
    let t_paused = data(&seen[paused])["t"].as_u64().unwrap();
    // Its buffer of 5, and the few steps the writer had in hand before its
    // first refused commit.
    assert!(t_paused > frozen && t_paused <= frozen + 8, "it stepped on about its buffer: {frozen} -> {t_paused}");
    let t_after = t_of(&app, &id).await;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    while t_of(&app, &id).await <= t_after {
        assert!(tokio::time::Instant::now() < deadline, "it steps on once the store is back");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }

    // What the store holds is the whole session: it is taken up again.
    let stored = store.take_up(usize::MAX).unwrap();
    assert_eq!(stored.len(), 1);
    assert_eq!(stored[0].id.to_string(), id);
}
