//! Sessions and plans under abuse, against a real server: a full command
//! queue, retried commands, panics in a session's thread or a plan's task,
//! a `Last-Event-ID` from nowhere, floods of errands, cross-site posts,
//! followers that never leave, a gRPC stream that never speaks, a server
//! at its limits refusing before it parses. Each test fails on the code
//! before issue 39.

use crate::grpc::{client, command, request};
use crate::helpers::*;
use futures_util::StreamExt;
use himap::core::grid::Cell;
use himap::policy::observation::{ObservationBatch, ObservationSpec};
use himap::policy::{BatchPolicy, PolicyError};
use himap::service::grpc::pb::session_command;
use himap::service::plan::plan_request::PlanRequest;
use himap::service::source::{BoxFuture, ModelInfo, ModelSet, PlanRun, PlanSource, SessionPolicy, SourceError};
use serde_json::{json, Value};
use std::sync::Arc;
use std::time::Duration;

async fn post(app: &TestApp, path: &str, body: &Value, key: Option<&str>) -> reqwest::Response {
    let mut headers = vec![("content-type", "application/json")];
    if let Some(key) = key {
        headers.push(("idempotency-key", key));
    }
    app.send_raw("POST", path, &headers, body.to_string()).await
}

async fn create(app: &TestApp, body: &Value) -> String {
    let r = post(app, "/sessions", body, None).await;
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap_or_default());
    let state: Value = r.json().await.expect("JSON");
    state["id"].as_str().expect("an id").to_owned()
}

async fn state(app: &TestApp, id: &str) -> Value {
    app.get(&format!("/sessions/{id}")).await.json().await.expect("JSON")
}

/// A paused session of two robots on the 10 × 10 map.
fn paused_session() -> Value {
    json!({"map": {"rows": rows_10()}, "robots": [{"id": "a", "at": xy(0, 0)}, {"id": "b", "at": xy(9, 0)}],
        "options": {"start_paused": true}})
}

/// Why the followed session ended: its `ended` event's reason, or that of
/// its snapshot when it ended before the stream connected. 60 s at most.
async fn ended_reason(events: &mut Events) -> String {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        let e = tokio::time::timeout_at(deadline, events.next()).await.expect("the session ends").expect("open");
        let reason = match e.event.as_str() {
            "ended" => &data(&e)["reason"],
            "snapshot" if data(&e)["status"] == "ended" => &data(&e)["ended_reason"],
            _ => continue,
        };
        return reason.as_str().expect("a reason").to_owned();
    }
}

fn tasks_body(n: usize, errands: usize) -> Value {
    let task = json!({"errands": vec![xy(3, 9); errands]});
    json!({"tasks": vec![task; n]})
}

#[tokio::test]
async fn a_retried_command_is_applied_once_and_answered_as_the_first() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let id = create(&app, &paused_session()).await;
    let path = format!("/sessions/{id}/tasks");
    let first: Value = post(&app, &path, &tasks_body(2, 1), Some("k-1")).await.json().await.unwrap();
    let again: Value = post(&app, &path, &tasks_body(2, 1), Some("k-1")).await.json().await.unwrap();
    assert_eq!(first, json!({"task_ids": [0, 1]}));
    assert_eq!(again, first, "the retry gets the first answer");
    assert_eq!(state(&app, &id).await["tasks"]["known"], 2, "and is not applied again");

    // The same key with another command is refused, naming the header.
    let other = post(&app, &path, &tasks_body(1, 1), Some("k-1")).await;
    let (status, body) = contract_error(other).await.unwrap();
    assert_eq!(
        (status, body["code"].as_str(), body["field"].as_str()),
        (422, Some("idempotency_key_reused"), Some("Idempotency-Key"))
    );

    // Eight tries of one key at once: one is applied, all get its answer.
    let tries = (0..8).map(|_| async {
        post(&app, &path, &tasks_body(1, 1), Some("k-2")).await.json::<Value>().await.expect("JSON")
    });
    let answers = futures_util::future::join_all(tries).await;
    assert!(answers.iter().all(|a| *a == json!({"task_ids": [2]})), "{answers:?}");
    assert_eq!(state(&app, &id).await["tasks"]["known"], 3, "eight tries of one key applied once");

    // A first try whose client gives up at once, then its retry: applied
    // once whichever of the two reached the session.
    let impatient = reqwest::Client::builder().no_proxy().timeout(Duration::from_millis(1)).build().unwrap();
    let _ = impatient
        .post(app.url(&path))
        .header("content-type", "application/json")
        .header("idempotency-key", "k-3")
        .body(tasks_body(1, 1).to_string())
        .send()
        .await;
    let retried: Value = post(&app, &path, &tasks_body(1, 1), Some("k-3")).await.json().await.unwrap();
    assert_eq!(retried, json!({"task_ids": [3]}));
    assert_eq!(state(&app, &id).await["tasks"]["known"], 4);

    let bad = post(&app, &path, &tasks_body(1, 1), Some("has space")).await;
    let (status, body) = contract_error(bad).await.unwrap();
    assert_eq!((status, body["code"].as_str()), (400, Some("invalid_idempotency_key")));
}

#[tokio::test]
async fn a_retry_after_the_session_ended_gets_the_first_answer() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let id = create(&app, &paused_session()).await;
    let path = format!("/sessions/{id}/tasks");
    let first: Value = post(&app, &path, &tasks_body(1, 1), Some("k-end")).await.json().await.unwrap();
    assert_eq!(first, json!({"task_ids": [0]}));
    assert_eq!(app.send_raw("DELETE", &format!("/sessions/{id}"), &[], "").await.status(), 200);
    // Its answer was lost on the way: the retry comes after the end.
    let retried = post(&app, &path, &tasks_body(1, 1), Some("k-end")).await;
    assert_eq!(retried.status(), 200);
    assert_eq!(retried.json::<Value>().await.unwrap(), first);
    // A new command, keyed or not, is refused.
    for key in [Some("k-new"), None] {
        let (status, body) = contract_error(post(&app, &path, &tasks_body(1, 1), key).await).await.unwrap();
        assert_eq!((status, body["code"].as_str()), (409, Some("session_ended")), "key {key:?}");
    }
}

/// A fast session of 40 robots (its thread mostly mid-step), 64 task posts
/// of `tasks` tasks of `errands` errands each sent to it at once: how many
/// were accepted and how many found the queue full (503 `overloaded`, the
/// only other answer allowed), and the tasks it knows after.
async fn flood_the_queue(app: &TestApp, tasks: usize, errands: usize) -> (u64, u64, Value) {
    let robots: Vec<Value> = (0..40).map(|i| json!({"id": format!("r{i}"), "at": xy(i % 10, i / 10)})).collect();
    let id = create(app, &json!({"map": {"rows": rows_10()}, "robots": robots, "options": {"clock": "fast"}})).await;
    let path = format!("/sessions/{id}/tasks");
    let tries = (0..64).map(|i| {
        let path = path.clone();
        async move { post(app, &path, &tasks_body(tasks, errands), Some(&format!("q-{i}"))).await }
    });
    let (mut accepted, mut busy) = (0, 0);
    for r in futures_util::future::join_all(tries).await {
        if r.status() == 200 {
            accepted += 1;
            continue;
        }
        let (status, body) = contract_error(r).await.unwrap();
        assert_eq!((status, body["code"].as_str()), (503, Some("overloaded")), "{body}");
        busy += 1;
    }
    (accepted, busy, state(app, &id).await["tasks"]["known"].clone())
}

#[tokio::test]
async fn queued_commands_are_bounded_in_bytes() {
    // Room for hundreds of commands by number, for one post of ten
    // 60-errand tasks (2.6 KB parsed) by bytes.
    let app = spawn_greedy(
        |s| {
            s.sessions.command_queue = 256;
            s.sessions.command_queue_kb = 1;
        },
        Duration::ZERO,
    )
    .await;
    let (accepted, busy, known) = flood_the_queue(&app, 10, 60).await;
    assert!(accepted > 0 && busy > 0, "{accepted} accepted, {busy} busy: one post fits the bytes at a time");
    assert_eq!(known, 10 * accepted, "exactly the accepted posts were applied");
}

#[tokio::test]
async fn a_full_command_queue_answers_503_and_what_it_accepted_is_applied() {
    let app = spawn_greedy(|s| s.sessions.command_queue = 1, Duration::ZERO).await;
    let (accepted, busy, known) = flood_the_queue(&app, 1, 1).await;
    assert!(busy > 0, "64 posts at once into a queue of one: some must find it full");
    assert_eq!(known, accepted, "exactly the accepted posts were applied");
}

#[tokio::test]
async fn errands_are_bounded_per_task_and_per_session() {
    let app = spawn_greedy(
        |s| {
            s.sessions.max_task_errands = 3;
            s.sessions.max_errands = 5;
        },
        Duration::ZERO,
    )
    .await;
    let id = create(&app, &paused_session()).await;
    let path = format!("/sessions/{id}/tasks");
    let (status, body) = contract_error(post(&app, &path, &tasks_body(1, 4), None).await).await.unwrap();
    assert_eq!(
        (status, body["code"].as_str(), body["field"].as_str()),
        (422, Some("too_many_errands"), Some("tasks[0].errands"))
    );
    assert_eq!(post(&app, &path, &tasks_body(2, 2), None).await.status(), 200);
    // 4 held, 2 more would make 6: refused by the session, nothing added.
    let (status, body) = contract_error(post(&app, &path, &tasks_body(1, 2), None).await).await.unwrap();
    assert_eq!((status, body["code"].as_str(), body["field"].as_str()), (422, Some("too_many_errands"), Some("tasks")));
    assert_eq!(state(&app, &id).await["tasks"]["known"], 2);
}

#[tokio::test]
async fn a_last_event_id_ahead_of_the_log_gets_a_snapshot() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let id = create(&app, &paused_session()).await;
    let mut events = app.get_sse(&format!("/sessions/{id}/events"), Some("999999")).await;
    let first = tokio::time::timeout(Duration::from_secs(30), events.next()).await.expect("an event").expect("open");
    assert_eq!(first.event, "snapshot");

    // gRPC's attach.after too.
    let attach = command(session_command::Command::Attach(himap::service::grpc::pb::AttachSession {
        session_id: id.clone(),
        after: Some(999_999),
    }));
    let mut replies = client(&app)
        .await
        .open_session(request(&app, futures_util::stream::iter([attach])))
        .await
        .unwrap()
        .into_inner();
    let _state = replies.message().await.unwrap().unwrap();
    let next =
        tokio::time::timeout(Duration::from_secs(30), replies.message()).await.expect("a reply").unwrap().unwrap();
    let Some(himap::service::grpc::pb::session_reply::Reply::Event(e)) = next.reply else { panic!("an event") };
    assert!(matches!(e.event, Some(himap::service::grpc::pb::session_event::Event::Snapshot(_))));
}

#[tokio::test]
async fn a_grpc_stream_that_never_speaks_is_cut_at_the_request_timeout() {
    let app = spawn_greedy(|s| s.server.request_timeout_seconds = 0.5, Duration::ZERO).await;
    let (_keep_open, silent) = tokio::sync::mpsc::channel::<himap::service::grpc::pb::SessionCommand>(1);
    let outgoing = futures_util::stream::poll_fn({
        let mut silent = silent;
        move |cx| silent.poll_recv(cx)
    });
    let opened =
        tokio::time::timeout(Duration::from_secs(30), client(&app).await.open_session(request(&app, outgoing)))
            .await
            .expect("answered within the test's patience");
    let status = opened.unwrap_err();
    assert_eq!(status.code(), tonic::Code::DeadlineExceeded, "{status:?}");
}

#[tokio::test]
async fn pause_and_resume_must_be_declared_json() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let id = create(&app, &paused_session()).await;
    let resume = format!("/sessions/{id}/resume");
    for headers in [vec![], vec![("content-type", "application/x-www-form-urlencoded")]] {
        let (status, body) = contract_error(app.send_raw("POST", &resume, &headers, "").await).await.unwrap();
        assert_eq!((status, body["code"].as_str()), (415, Some("unsupported_media_type")), "{headers:?}");
    }
    assert_eq!(state(&app, &id).await["status"], "paused", "a form post changed nothing");
    let r = app.send_raw("POST", &resume, &[("content-type", "application/json")], "").await;
    assert_eq!(r.status(), 200);
    assert_eq!(r.json::<Value>().await.unwrap()["status"], "running");
}

#[tokio::test]
async fn a_follower_alone_does_not_keep_a_session_from_going_idle() {
    let app = spawn_greedy(|s| s.sessions.idle_timeout_seconds = 1.0, Duration::ZERO).await;
    let id = create(&app, &paused_session()).await;
    let mut events = app.get_sse(&format!("/sessions/{id}/events"), None).await;
    assert_eq!(ended_reason(&mut events).await, "idle");
}

#[tokio::test]
async fn ended_sessions_kept_readable_are_capped_in_number() {
    let app = spawn_greedy(|s| s.sessions.max_retained = 1, Duration::ZERO).await;
    let mut ids = Vec::new();
    for _ in 0..3 {
        let id = create(&app, &paused_session()).await;
        assert_eq!(app.send_raw("DELETE", &format!("/sessions/{id}"), &[], "").await.status(), 200);
        ids.push(id);
    }
    // The next creation sweeps; only the last ended is kept.
    let _live = create(&app, &paused_session()).await;
    assert_eq!(app.get(&format!("/sessions/{}", ids[0])).await.status(), 404);
    assert_eq!(app.get(&format!("/sessions/{}", ids[1])).await.status(), 404);
    assert_eq!(state(&app, &ids[2]).await["status"], "ended");
}

#[tokio::test]
async fn a_server_at_its_limits_refuses_before_it_parses() {
    let app = spawn_greedy(
        |s| {
            s.sessions.max_live = 1;
            s.limits.max_live_plans = 1;
        },
        Duration::from_millis(50),
    )
    .await;
    let _id = create(&app, &paused_session()).await;
    let (status, body) =
        contract_error(post(&app, "/sessions", &json!({"not": "a session"}), None).await).await.unwrap();
    assert_eq!(
        (status, body["code"].as_str()),
        (503, Some("overloaded")),
        "the permit is taken before the body is read"
    );
    let (_, _, _live_plan) = app.post_sse(&never_finishing_body()).await;
    let (status, body) =
        contract_error(app.post_typed(&json!({"not": "a plan"}), Some("application/json")).await).await.unwrap();
    assert_eq!((status, body["code"].as_str()), (503, Some("overloaded")));
}

#[tokio::test]
async fn a_fast_session_steps_at_a_lower_priority_than_the_server() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    // The nice value of the thread of session `id` (this process's threads
    // include other tests' sessions).
    let nice_of = |id: &str| -> Option<i64> {
        let name = format!("session-{}", &id.replace('-', "")[..7]);
        std::fs::read_dir("/proc/self/task").expect("procfs").find_map(|t| {
            let dir = t.ok()?.path();
            if std::fs::read_to_string(dir.join("comm")).ok()?.trim_end() != name {
                return None;
            }
            let stat = std::fs::read_to_string(dir.join("stat")).ok()?;
            // After `pid (comm) `: state is field 3, nice field 19.
            stat[stat.rfind(')')? + 2..].split(' ').nth(16)?.parse().ok()
        })
    };
    // This process's own nice (the test may run under `nice`).
    let own: i64 = {
        let stat = std::fs::read_to_string("/proc/self/stat").expect("procfs");
        stat[stat.rfind(')').unwrap() + 2..].split(' ').nth(16).unwrap().parse().unwrap()
    };
    let realtime = create(&app, &paused_session()).await;
    assert_eq!(nice_of(&realtime), Some(own), "a realtime session keeps the server's priority");
    let mut fast = paused_session();
    fast["options"] = json!({"clock": "fast"});
    let fast = create(&app, &fast).await;
    // The thread lowers its priority as it starts running.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    let nice = loop {
        match nice_of(&fast) {
            // Under nice 19 there is no nicer to be: nothing to wait for.
            Some(n) if n != own || own == 19 => break n,
            seen => assert!(tokio::time::Instant::now() < deadline, "a fast session's nice stayed {seen:?}"),
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let fast_nice = himap::service::session::actor::FAST_NICE as i64;
    assert_eq!(nice, (own + fast_nice).min(19));
    assert!(own == 19 || nice > own, "nicer than the server");
}

/// A planner that panics: plans at their second step, sessions' policies at
/// their first forward pass.
struct Panicking(ModelSet);

struct PanickingRun(usize);

impl PlanRun for PanickingRun {
    fn step(&mut self) -> BoxFuture<'_, Result<Vec<Cell>, SourceError>> {
        Box::pin(async move {
            self.0 += 1;
            panic!("a planner bug, planted by the test");
        })
    }

    fn finished(&self) -> Option<himap::service::source::Finished> {
        None
    }
}

struct PanickingPolicy(ObservationSpec);

impl BatchPolicy for PanickingPolicy {
    fn spec(&self) -> ObservationSpec {
        self.0
    }

    fn logits(&mut self, _: &ObservationBatch, _: &mut Vec<f32>) -> Result<(), PolicyError> {
        panic!("a policy bug, planted by the test");
    }
}

impl PlanSource for Panicking {
    fn models(&self) -> &ModelSet {
        &self.0
    }

    fn ready(&self) -> bool {
        true
    }

    fn start(&self, _: &PlanRequest, _: &ModelInfo) -> Result<Box<dyn PlanRun>, SourceError> {
        Ok(Box::new(PanickingRun(0)))
    }

    fn session_policy(&self, model: &ModelInfo) -> Result<SessionPolicy, SourceError> {
        let spec = ObservationSpec::new(model.observation, model.view).expect("the test model's view");
        Ok(Box::new(PanickingPolicy(spec)))
    }
}

async fn spawn_panicking() -> TestApp {
    let mut s = test_settings();
    s.sessions.max_live = 1;
    s.limits.max_live_plans = 1;
    spawn_app(s, Arc::new(Panicking(ModelSet::single(test_model(GREEDY_MODEL))))).await
}

#[tokio::test]
async fn a_panicking_plan_ends_with_an_internal_error_and_frees_its_permit() {
    let app = spawn_panicking().await;
    for _ in 0..2 {
        let (status, _, mut events) = app.post_sse(&plan_body(2, 50)).await;
        assert_eq!(status, 200, "the permit of the plan before was given back");
        let events = collect_events(&mut events).await;
        let last = events.last().expect("events");
        assert_eq!((last.event.as_str(), data(last)["code"].as_str()), ("error", Some("internal")));
    }
    app.wait_for_metric("himap_panics_total{where=\"plan\"}", Duration::from_secs(30), |v| v == 2.0).await;
    app.wait_for_metric("himap_live_plans", Duration::from_secs(30), |v| v == 0.0).await;
}

#[tokio::test]
async fn a_panicking_session_ends_failed_and_shutdown_does_not_wait_for_it() {
    let mut app = spawn_panicking().await;
    let mut body = paused_session();
    // Robots with work: the policy orders only robots that have somewhere to go.
    body["tasks"] = json!([{"errands": [xy(5, 9)]}, {"errands": [xy(2, 8)]}]);
    body["options"] = json!({"mode": "shielded", "clock": "fast"});
    let id = create(&app, &body).await;
    let mut events = app.get_sse(&format!("/sessions/{id}/events"), None).await;
    assert_eq!(ended_reason(&mut events).await, "failed");
    assert_eq!(state(&app, &id).await["status"], "ended");
    app.wait_for_metric("himap_panics_total{where=\"session\"}", Duration::from_secs(30), |v| v == 1.0).await;
    app.wait_for_metric("himap_live_sessions", Duration::from_secs(30), |v| v == 0.0).await;
    app.wait_for_metric("himap_sessions_ended_total{reason=\"failed\"}", Duration::from_secs(30), |v| v == 1.0).await;
    // Its live permit was given back: max_live is 1.
    let _next = create(&app, &paused_session()).await;
    app.trigger_stop();
    let server = app.server.take().expect("running");
    tokio::time::timeout(Duration::from_secs(30), server).await.expect("shutdown finishes").unwrap().unwrap();
}

#[tokio::test]
async fn a_sessions_run_reads_as_the_lorr_layout_live_and_after_it_ends() {
    let app = spawn_greedy(|s| s.sessions.run_window_steps = 30, Duration::ZERO).await;
    let mut body = paused_session();
    body["tasks"] = json!([{"errands": [xy(5, 9), xy(2, 1)]}, {"errands": [xy(8, 8)]}, {"errands": [xy(1, 7)]}]);
    body["options"] = json!({"clock": "fast", "horizon": 50, "seed": 1});
    let id = create(&app, &body).await;
    let grid = {
        let rows = rows_10();
        let passable = rows.iter().flat_map(|r| r.chars().map(|c| c == '.')).collect();
        himap::core::Grid::new(10, 10, passable).expect("grid")
    };
    let live = app.get(&format!("/sessions/{id}/run")).await;
    assert_eq!(live.status(), 200, "a live session's run");
    let _ = live.bytes().await;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    let end = loop {
        let s = state(&app, &id).await;
        if s["status"] == "ended" {
            break s;
        }
        assert!(tokio::time::Instant::now() < deadline, "the session reaches its horizon");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let text = app.get(&format!("/sessions/{id}/run")).await.text().await.unwrap();
    let file: Value = serde_json::from_str(&text).expect("JSON");
    assert_eq!(file["version"], "2024 LoRR");
    for key in ["plannerPaths", "plannerSchedule", "errors", "scheduleErrors", "events", "tasks", "actualPaths"] {
        assert!(file.get(key).is_some(), "the kit's `{key}`");
    }
    let read = himap::core::formats::lorr_result::read(&text, &grid).expect("our reader reads it");
    assert_eq!(read.first_step, 20, "the window holds the last 30 of 50 steps");
    let positions = &read.run.positions;
    assert_eq!(positions.len(), 31);
    let mut checker = himap::core::validator::StepChecker::new(&grid);
    for t in 1..positions.len() {
        checker.check(&grid, t, &positions[t - 1], &positions[t]).expect("every recorded step is valid");
    }
    let last: Vec<himap::core::Coord> = end["robots"].as_array().unwrap().iter().map(coord).collect();
    assert_eq!(positions[30].iter().map(|&c| grid.coord(c)).collect::<Vec<_>>(), last, "it ends where the session did");
}

#[tokio::test]
async fn a_session_that_could_outgrow_the_server_is_refused_before_it_is_built() {
    let app = spawn_greedy(
        |s| {
            s.sessions.max_session_memory_mb = 8;
            s.sessions.table_cache_mb = 1;
        },
        Duration::ZERO,
    )
    .await;
    // Its event window alone (16 MiB by default) is past 8 MiB.
    let (status, body) = contract_error(post(&app, "/sessions", &paused_session(), None).await).await.unwrap();
    assert_eq!(
        (status, body["code"].as_str(), body["field"].as_str()),
        (422, Some("session_too_large"), Some("robots"))
    );
    // One goal table of an open 800 × 800 floor (1.2 MiB) is past the tables' 1 MiB.
    let rows = vec![".".repeat(800); 800];
    let big =
        json!({"map": {"rows": rows}, "robots": [{"id": "a", "at": xy(0, 0)}], "options": {"start_paused": true}});
    let (status, body) = contract_error(post(&app, "/sessions", &big, None).await).await.unwrap();
    assert_eq!((status, body["code"].as_str(), body["field"].as_str()), (422, Some("session_too_large"), Some("map")));
    app.wait_for_metric("himap_live_sessions", Duration::from_secs(5), |v| v == 0.0).await;
}
