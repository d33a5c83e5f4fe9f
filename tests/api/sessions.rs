//! Fleet sessions over HTTP against a real server: every streamed step
//! rebuilt from the deltas and checked by the core validator, goals, tasks,
//! position reports, pause/resume/end, `Last-Event-ID` resume inside and
//! beyond the window, each bad input's contract error, overload, idleness,
//! shutdown and auth.

use crate::helpers::*;
use futures_util::StreamExt;
use himap::core::grid::{Cell, Coord, Grid};
use himap::core::validator::StepChecker;
use serde_json::{json, Value};
use std::collections::HashMap;
use std::time::Duration;

pub(crate) async fn post(app: &TestApp, path: &str, body: &Value) -> reqwest::Response {
    app.send_raw("POST", path, &[("content-type", "application/json")], body.to_string()).await
}

pub(crate) async fn create(app: &TestApp, body: &Value) -> Value {
    let r = post(app, "/sessions", body).await;
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap_or_default());
    r.json().await.expect("the state is JSON")
}

async fn state(app: &TestApp, id: &str) -> Value {
    let r = app.get(&format!("/sessions/{id}")).await;
    assert_eq!(r.status(), 200);
    r.json().await.expect("JSON")
}

/// Polls the session's state until `pred` holds (60 s at most).
async fn wait_state(app: &TestApp, id: &str, pred: impl Fn(&Value) -> bool) -> Value {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        let s = state(app, id).await;
        if pred(&s) {
            return s;
        }
        assert!(tokio::time::Instant::now() < deadline, "the session never got there: {}", s["status"]);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Events until (and including) `ended`, or until `until` says stop; 60 s at most.
async fn read_events(
    events: &mut Events,
    until: impl Fn(&eventsource_stream::Event) -> bool,
) -> Vec<eventsource_stream::Event> {
    let mut out = Vec::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    while let Ok(Some(e)) = tokio::time::timeout_at(deadline, events.next()).await {
        let last = e.event == "ended" || until(&e);
        out.push(e);
        if last {
            break;
        }
    }
    out
}

pub(crate) fn robot(id: &str, x: i32, y: i32) -> Value {
    json!({"id": id, "at": xy(x, y)})
}

pub(crate) fn task(errands: &[(i32, i32)]) -> Value {
    json!({"errands": errands.iter().map(|&(x, y)| xy(x, y)).collect::<Vec<_>>()})
}

/// The free cells of `rows_10()` in reading order, skipping the wall row.
fn free_cells() -> Vec<(i32, i32)> {
    (0..10).filter(|&y| y != 5).flat_map(|y| (0..10).map(move |x| (x, y))).collect()
}

fn grid_10() -> Grid {
    let rows = rows_10();
    let passable = rows.iter().flat_map(|r| r.chars().map(|c| c == '.')).collect();
    Grid::new(10, 10, passable).expect("grid")
}

/// The fleet as a client rebuilds it: positions by robot id.
struct Fleet {
    grid: Grid,
    ids: Vec<String>,
    at: Vec<Cell>,
}

impl Fleet {
    fn from_state(grid: Grid, state: &Value) -> Fleet {
        let robots = state["robots"].as_array().expect("robots");
        let ids = robots.iter().map(|r| r["id"].as_str().expect("id").to_owned()).collect();
        let at = robots.iter().map(|r| grid.cell(coord(r)).expect("on the map")).collect();
        Fleet { grid, ids, at }
    }

    /// Applies a step's deltas and returns the new positions.
    fn apply(&mut self, step: &Value) -> Vec<Cell> {
        let index: HashMap<&str, usize> = self.ids.iter().enumerate().map(|(i, id)| (id.as_str(), i)).collect();
        let moved = &step["moved"];
        let robots = moved["robots"].as_array().expect("moved.robots");
        for (k, id) in robots.iter().enumerate() {
            let c = Coord::new(moved["x"][k].as_i64().unwrap() as i32, moved["y"][k].as_i64().unwrap() as i32);
            self.at[index[id.as_str().unwrap()]] = self.grid.cell(c).expect("on the map");
        }
        self.at.clone()
    }
}

/// A whole run as a client streams it from its first event.
struct Streamed {
    steps: usize,
    /// `reported` events: robots a position report carried between steps.
    reported: usize,
    tasks_done: u64,
    ended: Value,
    fleet: Fleet,
    last_id: u64,
}

/// Streams session `id` from its first event to `ended` (the window must
/// hold the whole run), rebuilding every step from its deltas and checking
/// it with the core validator; a position report's moves (`reported`) are
/// placed unchecked.
async fn stream_whole_run(app: &TestApp, id: &str, created: &Value) -> Streamed {
    let mut fleet = Fleet::from_state(grid_10(), created);
    let mut events = app.get_sse(&format!("/sessions/{id}/events"), Some("0")).await;
    let events = read_events(&mut events, |_| false).await;
    let mut checker = StepChecker::new(&fleet.grid);
    let (mut steps, mut reported, mut tasks_done, mut last_id) = (0, 0, 0, 0u64);
    for e in &events {
        let seq: u64 = e.id.parse().expect("every event has a numeric id");
        assert_eq!(seq, last_id + 1, "ids count up by one");
        last_id = seq;
        let d = data(e);
        match e.event.as_str() {
            "step" => {
                steps += 1;
                let before = fleet.at.clone();
                let after = fleet.apply(&d);
                checker.check(&fleet.grid, steps, &before, &after).unwrap_or_else(|v| panic!("step {steps}: {v}"));
                assert_eq!(d["t"].as_u64(), Some(steps as u64));
            }
            "reported" => {
                reported += 1;
                fleet.apply(&d);
            }
            "task_done" => tasks_done += 1,
            // A step past its budget says so (a loaded machine: the suite
            // runs servers side by side); not what these tests check.
            "task_assigned" | "ended" | "overrun" => {}
            other => panic!("unexpected event {other}"),
        }
    }
    let ended = data(events.last().expect("events"));
    assert_eq!(ended["reason"], "horizon", "{ended}");
    Streamed { steps, reported, tasks_done, ended, fleet, last_id }
}

/// Six robots and thirty tasks of two errands each, spread over both halves
/// of the map, for 300 fast steps.
fn six_robots_thirty_tasks(mode: &str) -> Value {
    let cells = free_cells();
    let robots: Vec<Value> = (0..6).map(|i| robot(&format!("r{i}"), i, 0)).collect();
    let tasks: Vec<Value> = (0..30).map(|k| task(&[cells[(k * 37 + 11) % 90], cells[(k * 53 + 70) % 90]])).collect();
    json!({"map": {"rows": rows_10()}, "robots": robots, "tasks": tasks,
        "options": {"mode": mode, "clock": "fast", "horizon": 300, "seed": 1}})
}

#[tokio::test]
async fn a_fast_session_does_its_tasks_and_every_streamed_step_is_valid() {
    let app = spawn_greedy(|s| s.sessions.event_window_steps = 1000, Duration::ZERO).await;
    let created = create(&app, &six_robots_thirty_tasks("pibt")).await;
    assert_eq!((created["status"].as_str(), created["t"].as_u64()), (Some("running"), Some(0)));
    assert_eq!((created["mode"].as_str(), &created["model"]), (Some("pibt"), &Value::Null));
    assert_eq!(created["guides"], "flow", "flow guides by default");
    let id = created["id"].as_str().unwrap().to_owned();
    let run = stream_whole_run(&app, &id, &created).await;
    assert_eq!((run.steps, run.ended["tasks_done"].as_u64()), (300, Some(run.tasks_done)));
    assert_eq!(run.tasks_done, 30, "six robots finish thirty tasks in 300 steps on a 10x10 map");

    let last = state(&app, &id).await;
    assert_eq!((last["status"].as_str(), last["ended_reason"].as_str()), (Some("ended"), Some("horizon")));
    assert_eq!((last["t"].as_u64(), last["tasks"]["done"].as_u64()), (Some(300), Some(30)));
    assert_eq!(last["last_event_id"].as_u64(), Some(run.last_id));
    let at_end = Fleet::from_state(grid_10(), &last);
    assert_eq!(at_end.at, run.fleet.at, "the deltas add up to the final state");
    assert!(app.metric("himap_session_tasks_done_total").await >= 30.0);
    app.wait_for_metric("himap_sessions_ended_total{reason=\"horizon\"}", Duration::from_secs(30), |v| v == 1.0).await;
    assert_eq!(app.metric("himap_live_sessions").await, 0.0);
}

/// Robots going by distance alone (`guides: off`) do the tasks too, every
/// step valid.
#[tokio::test]
async fn a_session_without_guides_does_its_tasks() {
    let app = spawn_greedy(|s| s.sessions.event_window_steps = 1000, Duration::ZERO).await;
    let mut body = six_robots_thirty_tasks("pibt");
    body["options"]["guides"] = "off".into();
    let created = create(&app, &body).await;
    assert_eq!(created["guides"], "off");
    let id = created["id"].as_str().unwrap().to_owned();
    let run = stream_whole_run(&app, &id, &created).await;
    assert_eq!((run.steps, run.tasks_done), (300, 30));
}

/// Robots that turn (`action_model: rotation`): every streamed step, rebuilt
/// from the deltas with headings, is one forward move, quarter turn or wait
/// per robot and passes the core validator; the tasks get done.
#[tokio::test]
async fn a_rotation_session_streams_headings_and_every_step_is_one_action() {
    use himap::core::motion::{Heading, Pose};
    let app = spawn_greedy(|s| s.sessions.event_window_steps = 1000, Duration::ZERO).await;
    let mut body = six_robots_thirty_tasks("pibt");
    body["options"]["action_model"] = "rotation".into();
    let created = create(&app, &body).await;
    assert_eq!(created["action_model"], "rotation");
    let id = created["id"].as_str().unwrap().to_owned();
    let grid = grid_10();
    let robots = created["robots"].as_array().expect("robots");
    let index: HashMap<String, usize> =
        robots.iter().enumerate().map(|(i, r)| (r["id"].as_str().unwrap().to_owned(), i)).collect();
    let heading = |v: &Value| Heading::from_letter(v.as_str().expect("a heading letter")).expect("E, S, W or N");
    let mut poses: Vec<Pose> =
        robots.iter().map(|r| Pose::new(grid.cell(coord(r)).unwrap(), heading(&r["heading"]))).collect();
    assert!(poses.iter().all(|p| p.heading == Heading::East), "robots start facing east, as in LoRR");
    let mut events = app.get_sse(&format!("/sessions/{id}/events"), Some("0")).await;
    let events = read_events(&mut events, |_| false).await;
    let mut checker = StepChecker::new(&grid);
    let (mut steps, mut tasks_done, mut turns) = (0, 0, 0);
    for e in &events {
        let d = data(e);
        match e.event.as_str() {
            "step" => {
                steps += 1;
                let before = poses.clone();
                let moved = &d["moved"];
                for (k, rid) in moved["robots"].as_array().unwrap().iter().enumerate() {
                    let c = Coord::new(moved["x"][k].as_i64().unwrap() as i32, moved["y"][k].as_i64().unwrap() as i32);
                    poses[index[rid.as_str().unwrap()]] =
                        Pose::new(grid.cell(c).unwrap(), heading(&moved["heading"][k]));
                }
                let cells = |ps: &[Pose]| ps.iter().map(|p| p.cell).collect::<Vec<_>>();
                checker
                    .check(&grid, steps, &cells(&before), &cells(&poses))
                    .unwrap_or_else(|v| panic!("step {steps}: {v}"));
                for (r, (from, to)) in before.iter().zip(&poses).enumerate() {
                    assert!(
                        from.turn_to(&grid, *to).is_some(),
                        "step {steps}, robot {r}: {from:?} -> {to:?} is not one action"
                    );
                    turns += usize::from(from.heading != to.heading);
                }
            }
            "task_done" => tasks_done += 1,
            _ => {}
        }
    }
    assert_eq!(steps, 300);
    assert!(turns > 0, "robots turned");
    assert!(tasks_done >= 10, "six turning robots finish at least ten of thirty tasks in 300 steps: {tasks_done}");
    let last = state(&app, &id).await;
    let at_end: Vec<Pose> = last["robots"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| Pose::new(grid.cell(coord(r)).unwrap(), heading(&r["heading"])))
        .collect();
    assert_eq!(at_end, poses, "the deltas add up to the final state, headings included");
}

/// The learned policy under the shield plans a session on the server's
/// engine (the shipped model): every step valid, the tasks done.
#[tokio::test]
async fn a_shielded_session_runs_the_model_on_the_engine() {
    let app = crate::engine::spawn_engine(|s| s.sessions.event_window_steps = 1000).await;
    let created = create(&app, &six_robots_thirty_tasks("shielded")).await;
    assert_eq!(created["mode"], "shielded");
    assert!(created["model"].is_string(), "the model chosen is named: {}", created["model"]);
    let id = created["id"].as_str().unwrap().to_owned();
    let run = stream_whole_run(&app, &id, &created).await;
    assert_eq!((run.steps, run.ended["tasks_done"].as_u64()), (300, Some(run.tasks_done)));
    assert_eq!(run.tasks_done, 30, "the shielded session finishes the thirty tasks too");
    // The policy's rows went through the engine's forward passes.
    let text = app.metrics().await;
    let model = created["model"].as_str().unwrap();
    assert!(metric_value(&text, &of_model("himap_inference_batch_size_sum", model)) > 0.0, "{text}");
}

#[tokio::test]
async fn goals_reports_pause_resume_and_end_drive_a_realtime_session() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let body = json!({"map": {"rows": rows_10()}, "robots": [robot("a", 0, 0), robot("b", 9, 0), robot("c", 0, 9)],
        "options": {"clock": "realtime", "step_seconds": 0.02}});
    let id = create(&app, &body).await["id"].as_str().unwrap().to_owned();
    let path = |tail: &str| format!("/sessions/{id}{tail}");
    let mut events = app.get_sse(&path("/events"), None).await;

    let r = post(&app, &path("/goals"), &json!({"goals": [{"robot": "a", "goal": xy(9, 9)}]})).await;
    assert_eq!(r.status(), 200);
    assert_eq!(r.json::<Value>().await.unwrap()["released_tasks"], json!([]));
    let seen = read_events(&mut events, |e| e.event == "goal_reached").await;
    assert_eq!(seen[0].event, "snapshot", "a new client starts from the snapshot");
    let reached = data(seen.last().unwrap());
    assert_eq!((reached["robot"].as_str(), coord(&reached["at"])), (Some("a"), Coord::new(9, 9)));

    // A report further than one move must say the robot was moved by hand.
    let jump = json!({"positions": [{"robot": "b", "at": xy(5, 9)}]});
    let (status, e) = contract_error(post(&app, &path("/positions"), &jump).await).await.unwrap();
    assert_eq!((status, e["code"].as_str(), e["field"].as_str()), (422, Some("jump"), Some("positions[0].at")));
    let by_hand = json!({"positions": [{"robot": "b", "at": xy(5, 9), "moved_by_hand": true}]});
    assert_eq!(post(&app, &path("/positions"), &by_hand).await.status(), 200);
    let robots = state(&app, &id).await["robots"].clone();
    assert_eq!(coord(&robots[1]), Coord::new(5, 9), "the session plans on from the report");
    let a_at = robots[0].clone();

    // Two robots in one cell: refused, naming both, nothing moved.
    let onto_a = json!({"positions": [{"robot": "c", "at": {"x": a_at["x"], "y": a_at["y"]}, "moved_by_hand": true}]});
    let (status, e) = contract_error(post(&app, &path("/positions"), &onto_a).await).await.unwrap();
    assert_eq!((status, e["code"].as_str(), e["field"].as_str()), (422, Some("collision"), Some("positions[0].at")));
    let message = e["message"].as_str().unwrap();
    assert!(message.contains("`a`") && message.contains("`c`"), "{message}");
    assert_eq!(coord(&state(&app, &id).await["robots"][2]), Coord::new(0, 9));

    // Paused, the clock stops; resumed, it runs again.
    let paused = post(&app, &path("/pause"), &json!({})).await.json::<Value>().await.unwrap();
    assert_eq!(paused["status"], "paused");
    let t = paused["t"].as_u64().unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(state(&app, &id).await["t"].as_u64(), Some(t), "no step while paused");
    assert_eq!(post(&app, &path("/resume"), &json!({})).await.json::<Value>().await.unwrap()["status"], "running");
    wait_state(&app, &id, |s| s["t"].as_u64() > Some(t)).await;

    let r = app.send_raw("DELETE", &path(""), &[], "").await;
    assert_eq!(r.status(), 200);
    let last = r.json::<Value>().await.unwrap();
    assert_eq!((last["status"].as_str(), last["ended_reason"].as_str()), (Some("ended"), Some("ended")));
    let tail = read_events(&mut events, |_| false).await;
    let names: Vec<&str> = tail.iter().map(|e| e.event.as_str()).collect();
    assert!(names.contains(&"paused") && names.contains(&"resumed"), "{names:?}");
    assert_eq!(names.last(), Some(&"ended"));

    // Ended: readable, no longer commandable; ending again is fine.
    for (route, body) in
        [("/goals", json!({"goals": []})), ("/tasks", json!({"tasks": [task(&[(1, 1)])]})), ("/pause", json!({}))]
    {
        let (status, e) = contract_error(post(&app, &path(route), &body).await).await.unwrap();
        assert_eq!((status, e["code"].as_str()), (409, Some("session_ended")), "{route}");
    }
    assert_eq!(app.send_raw("DELETE", &path(""), &[], "").await.status(), 200);
    assert_eq!(state(&app, &id).await["status"], "ended");
}

/// A robot carried by hand goes out as `reported`, apart from the steps, so
/// a follower that checks each step's moves never sees a jump.
#[tokio::test]
async fn a_followed_session_reports_hand_carried_robots_apart_from_its_steps() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let body = json!({"map": {"rows": rows_10()}, "robots": [robot("a", 0, 0), robot("b", 9, 0), robot("c", 0, 9)],
        "tasks": [task(&[(9, 9), (0, 0)]), task(&[(0, 4), (9, 4)])],
        "options": {"clock": "realtime", "step_seconds": 0.02, "horizon": 100}});
    let created = create(&app, &body).await;
    let id = created["id"].as_str().unwrap().to_owned();
    // Carry `c` back and forth along the bottom row, three cells a time.
    let mut carried = 0;
    for k in 0..6 {
        let to = if k % 2 == 0 { xy(3, 9) } else { xy(0, 9) };
        let report = json!({"positions": [{"robot": "c", "at": to, "moved_by_hand": true}]});
        let r = post(&app, &format!("/sessions/{id}/positions"), &report).await;
        match r.status().as_u16() {
            200 => carried += 1,
            // Another robot stood there, or the run reached its horizon.
            409 | 422 => {}
            other => panic!("a report answered {other}"),
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(carried > 0, "no report was applied");
    wait_state(&app, &id, |s| s["status"] == "ended").await;
    let run = stream_whole_run(&app, &id, &created).await;
    assert_eq!(run.steps, 100);
    assert!(run.reported > 0, "{carried} reports applied, none streamed");
}

#[tokio::test]
async fn a_goal_takes_a_robot_off_its_task_and_posted_tasks_are_taken_by_free_robots() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let body = json!({"map": {"rows": rows_10()}, "robots": [robot("a", 0, 0)],
        "tasks": [task(&[(9, 9)])], "options": {"clock": "realtime", "step_seconds": 0.05}});
    let created = create(&app, &body).await;
    let id = created["id"].as_str().unwrap().to_owned();
    assert_eq!(created["robots"][0]["work"], json!({"kind": "task", "task": 0, "errand": xy(9, 9)}));
    let r = post(&app, &format!("/sessions/{id}/goals"), &json!({"goals": [{"robot": "a", "goal": xy(0, 1)}]})).await;
    assert_eq!(r.json::<Value>().await.unwrap()["released_tasks"], json!([0]), "the task goes back to the pool");
    let s = state(&app, &id).await;
    assert_eq!((s["robots"][0]["work"]["kind"].as_str(), s["tasks"]["open"].as_u64()), (Some("goal"), Some(1)));
    // Once it reaches its goal it is free, and takes the open tasks again.
    let r = post(&app, &format!("/sessions/{id}/tasks"), &json!({"tasks": [task(&[(1, 1), (2, 2)])]})).await;
    assert_eq!(r.json::<Value>().await.unwrap()["task_ids"], json!([1]));
    let s = wait_state(&app, &id, |s| s["robots"][0]["work"]["kind"] == "task").await;
    assert_eq!(s["tasks"]["known"].as_u64(), Some(2));
    wait_state(&app, &id, |s| s["tasks"]["done"].as_u64() == Some(2)).await;
}

#[tokio::test]
async fn last_event_id_resumes_inside_the_window_and_gets_a_snapshot_beyond_it() {
    let app = spawn_greedy(|s| s.sessions.event_window_steps = 5, Duration::ZERO).await;
    let body = json!({"map": {"rows": rows_10()}, "robots": [robot("a", 0, 0), robot("b", 9, 9)],
        "tasks": [task(&[(9, 0)]), task(&[(0, 9)])], "options": {"clock": "fast", "horizon": 100}});
    let id = create(&app, &body).await["id"].as_str().unwrap().to_owned();
    let last = wait_state(&app, &id, |s| s["status"] == "ended").await;
    let last_id = last["last_event_id"].as_u64().unwrap();
    let path = format!("/sessions/{id}/events");

    let after = (last_id - 3).to_string();
    let resumed = read_events(&mut app.get_sse(&path, Some(&after)).await, |_| false).await;
    let ids: Vec<u64> = resumed.iter().map(|e| e.id.parse().unwrap()).collect();
    assert_eq!(ids, [last_id - 2, last_id - 1, last_id], "exactly the missed events");
    assert_eq!(resumed.last().unwrap().event, "ended");

    let old = read_events(&mut app.get_sse(&path, Some("1")).await, |_| false).await;
    assert_eq!(old.len(), 1, "one snapshot, and an ended session's stream closes");
    assert_eq!((old[0].event.as_str(), old[0].id.parse::<u64>().ok()), ("snapshot", Some(last_id)));
    assert_eq!(data(&old[0])["status"], "ended");

    let r = app.send_raw("GET", &path, &[("accept", "text/event-stream"), ("last-event-id", "seven")], "").await;
    let (status, e) = contract_error(r).await.unwrap();
    assert_eq!(
        (status, e["code"].as_str(), e["field"].as_str()),
        (400, Some("invalid_last_event_id"), Some("Last-Event-ID"))
    );
}

/// A map in two parts that no path joins: columns 0-1 and 3-4.
fn split_map() -> Value {
    json!({"rows": ["..@..", "..@..", "..@.."]})
}

#[tokio::test]
async fn nothing_is_asked_across_parts_of_the_map_that_no_path_joins() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let robots = json!([robot("a", 0, 0), robot("b", 4, 0)]);
    let split = json!({"map": split_map(), "robots": robots, "tasks": [task(&[(0, 2)]), task(&[(1, 1), (3, 1)])]});
    let (status, e) = contract_error(post(&app, "/sessions", &split).await).await.unwrap();
    assert_eq!(
        (status, e["code"].as_str(), e["field"].as_str()),
        (422, Some("unreachable_errand"), Some("tasks[1].errands"))
    );

    // Each robot takes the task on its own side, although the other is nearer by Manhattan distance.
    let body = json!({"map": split_map(), "robots": robots, "tasks": [task(&[(3, 0)]), task(&[(1, 2)])],
        "options": {"step_seconds": 0.05, "start_paused": true}});
    let created = create(&app, &body).await;
    assert_eq!(created["robots"][0]["work"]["task"], 1);
    assert_eq!(created["robots"][1]["work"]["task"], 0);
    let id = created["id"].as_str().unwrap().to_owned();
    let goal = json!({"goals": [{"robot": "a", "goal": xy(1, 1)}, {"robot": "b", "goal": xy(1, 1)}]});
    let (status, e) = contract_error(post(&app, &format!("/sessions/{id}/goals"), &goal).await).await.unwrap();
    assert_eq!(
        (status, e["code"].as_str(), e["field"].as_str()),
        (422, Some("unreachable_goal"), Some("goals[1].goal"))
    );
    // Carried to the other side by hand, a robot drops the task it can no longer reach.
    let carried = json!({"positions": [{"robot": "a", "at": xy(3, 2), "moved_by_hand": true}]});
    let r = post(&app, &format!("/sessions/{id}/positions"), &carried).await;
    assert_eq!(r.status(), 200);
    assert_eq!(r.json::<Value>().await.unwrap(), json!({"accepted": 1, "dropped_work": ["a"]}));
    let s = state(&app, &id).await;
    assert_eq!((s["robots"][0]["work"]["kind"].as_str(), s["tasks"]["open"].as_u64()), (Some("idle"), Some(1)));
}

#[tokio::test]
async fn sessions_beyond_the_limit_are_overloaded_and_an_idle_one_ends() {
    let app = spawn_greedy(
        |s| {
            s.sessions.max_live = 1;
            s.sessions.idle_timeout_seconds = 1.0;
        },
        Duration::ZERO,
    )
    .await;
    let body = json!({"map": {"rows": rows_10()}, "robots": [robot("a", 0, 0)], "options": {"step_seconds": 0.05}});
    let id = create(&app, &body).await["id"].as_str().unwrap().to_owned();
    // A client asking every 100 ms keeps it from idling while the limit is
    // checked, however long that takes on a loaded machine (a follower
    // would not: following alone does not count).
    let asking = {
        let (client, url) = (app.client.clone(), app.url(&format!("/sessions/{id}")));
        tokio::spawn(async move {
            loop {
                let _ = client.get(&url).send().await;
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        })
    };
    let (status, e) = contract_error(post(&app, "/sessions", &body).await).await.unwrap();
    assert_eq!((status, e["code"].as_str()), (503, Some("overloaded")));
    assert_eq!(state(&app, &id).await["status"], "running");
    // Nobody asks: it ends by itself, and frees its place.
    asking.abort();
    app.wait_for_metric("himap_sessions_ended_total{reason=\"idle\"}", Duration::from_secs(30), |v| v == 1.0).await;
    let ended = wait_state(&app, &id, |s| s["status"] == "ended").await;
    assert_eq!(ended["ended_reason"], "idle");
    create(&app, &body).await;
}

#[tokio::test]
async fn shutdown_ends_a_session_and_its_stream_says_why_when_no_store_keeps_it() {
    let mut app = spawn_greedy(|s| s.sessions.store = "memory".into(), Duration::ZERO).await;
    let body = json!({"map": {"rows": rows_10()}, "robots": [robot("a", 0, 0)], "options": {"step_seconds": 0.05}});
    let id = create(&app, &body).await["id"].as_str().unwrap().to_owned();
    let mut events = app.get_sse(&format!("/sessions/{id}/events"), None).await;
    assert_eq!(read_events(&mut events, |e| e.event == "snapshot").await[0].event, "snapshot");
    app.trigger_stop();
    let tail = read_events(&mut events, |_| false).await;
    let ended = tail.last().expect("the stream ends with an event");
    assert_eq!((ended.event.as_str(), data(ended)["reason"].as_str()), ("ended", Some("shutting_down")));
}

#[tokio::test]
async fn session_routes_need_the_token() {
    let app =
        spawn_greedy(|s| s.server.auth_token = himap::service::config::Secret::new("s3cret"), Duration::ZERO).await;
    let body = json!({"map": {"rows": rows_10()}, "robots": [robot("a", 0, 0)]});
    let r = app.client.post(app.url("/sessions")).json(&body).send().await.unwrap();
    let (status, e) = contract_error(r).await.unwrap();
    assert_eq!((status, e["code"].as_str()), (401, Some("unauthorized")));
    let r = app.client.get(app.url("/sessions/00000000-0000-0000-0000-000000000000/events")).send().await.unwrap();
    assert_eq!(r.status(), 401);
    assert_eq!(post(&app, "/sessions", &body).await.status(), 201, "with the token");
}
