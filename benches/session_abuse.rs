//! A large realtime fleet session in `himap serve` (the release binary, a
//! child process on loopback) while controllers run it and a hostile client
//! abuses the same server (issue 39's soak):
//!
//! - controllers post the LoRR problem's tasks as tasks finish, each post
//!   with an `Idempotency-Key` and a share of them sent twice (a retry);
//!   every 20 steps they give a few robots goals and report a few robots'
//!   positions;
//! - a follower rebuilds the fleet from the step deltas (and the position
//!   reports' `reported` moves) and checks every step with the core validator;
//! - a hostile client, in rounds: a task of far too many errands, a reused
//!   key with another body, a cross-site form pause, malformed JSON, an
//!   unknown robot, an over-large plan, a bad session id, a `Last-Event-ID`
//!   from nowhere (must get a snapshot), a burst of commands past the queue;
//!   every answer must be the contract's 4xx/5xx.
//!
//! It prints, and exits non-zero unless all hold: RSS at the end within 5 %
//! of RSS at step 300, every step valid, 0 overruns, every hostile answer in
//! the contract, each controller post applied exactly once.
//!
//! ```text
//! cargo bench --bench session_abuse -- [--problem P.json] [--steps 3000] [--step-seconds 1.0]
//! ```
//!
//! Traffic goes to 127.0.0.1 only; every loop is bounded by the step count
//! and a wall-clock limit.

#[path = "common/args.rs"]
mod args;
#[path = "common/server.rs"]
mod server;

use eventsource_stream::Eventsource;
use futures_util::StreamExt;
use himap::core::formats::lorr::LorrProblem;
use himap::core::validator::StepChecker;
use himap::core::{Cell, Grid};
use himap::service::plan::plan_view::MapRows;
use serde_json::{json, Value};
use server::Server;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

struct Opts {
    problem: PathBuf,
    steps: usize,
    step_seconds: f64,
}

fn parse_args() -> Opts {
    let mut o = Opts { problem: args::lorr_problem("warehouse_large_5000"), steps: 3000, step_seconds: 1.0 };
    args::each(|flag, value| {
        match flag {
            "--problem" => o.problem = PathBuf::from(value),
            "--steps" => o.steps = args::number(flag, value),
            "--step-seconds" => o.step_seconds = args::number(flag, value),
            _ => return 1,
        }
        2
    });
    o
}

fn xy(grid: &Grid, cell: Cell) -> Value {
    let c = grid.coord(cell);
    json!({"x": c.x, "y": c.y})
}

fn task_json(grid: &Grid, errands: &[Cell]) -> Value {
    json!({"errands": errands.iter().map(|&c| xy(grid, c)).collect::<Vec<_>>()})
}

/// `POST /plan` announcing a 2 MiB body (over the default 1 MiB limit)
/// and sending none of it: the answer must be a 413 in the contract.
async fn too_large_announced(addr: &str) -> Result<(), String> {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut tcp = tokio::net::TcpStream::connect(addr).await.map_err(|e| e.to_string())?;
    let head = format!(
        "POST /plan HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n",
        2 << 20
    );
    tcp.write_all(head.as_bytes()).await.map_err(|e| e.to_string())?;
    let mut answer = vec![0u8; 4096];
    let n = tokio::time::timeout(Duration::from_secs(10), tcp.read(&mut answer))
        .await
        .map_err(|_| "no answer in 10 s".to_string())?
        .map_err(|e| e.to_string())?;
    let text = String::from_utf8_lossy(&answer[..n]);
    match text.starts_with("HTTP/1.1 413") && text.contains("\"code\":\"body_too_large\"") {
        true => Ok(()),
        false => Err(text.lines().next().unwrap_or("").to_owned()),
    }
}

/// The session's goal tables, held and cached, in MiB (its state says).
fn table_mib(state: &Value) -> f64 {
    state["goal_tables"]["bytes"].as_f64().unwrap_or(f64::NAN) / (1 << 20) as f64
}

/// What the run found wrong, by kind.
#[derive(Default)]
struct Faults {
    invalid_steps: u64,
    out_of_contract: Vec<String>,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let o = parse_args();
    let problem = LorrProblem::load(&o.problem).expect("a LoRR problem");
    let grid = problem.grid.clone();
    let pool = problem.pool_size();
    println!(
        "session_abuse: {} ({} robots), {} steps at {} s (realtime), first {pool} tasks open",
        problem.name,
        problem.starts.len(),
        o.steps,
        o.step_seconds
    );
    let server = Server::start(&[]);
    let base = format!("http://{}", server.addr);
    // No overall timeout: it would cut the follower's stream too.
    let client = reqwest::Client::builder().no_proxy().build().expect("client");
    let robots: Vec<Value> =
        problem.starts.iter().enumerate().map(|(i, &c)| json!({"id": format!("r{i}"), "at": xy(&grid, c)})).collect();
    let first: Vec<Value> = problem.tasks[..pool].iter().map(|t| task_json(&grid, t)).collect();
    let body = json!({"map": {"rows": MapRows::of(&grid).rows}, "robots": robots, "tasks": first,
        "options": {"step_seconds": o.step_seconds, "horizon": o.steps, "seed": 0, "start_paused": true}});
    let r = client.post(format!("{base}/sessions")).json(&body).send().await.expect("create");
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap_or_default());
    let created: Value = r.json().await.expect("state");
    let id = created["id"].as_str().expect("id").to_owned();
    let session = format!("{base}/sessions/{id}");

    let faults = Arc::new(Mutex::new(Faults::default()));
    let posted_tasks = Arc::new(AtomicU64::new(pool as u64));
    let (posts, retries) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
    let ended = Arc::new(AtomicBool::new(false));
    // Per controller key, the task ids each of its tries was answered.
    let answers: Arc<Mutex<std::collections::HashMap<String, Vec<Value>>>> = Arc::default();
    // The server's own step times, as its step events say.
    let step_seconds: Arc<Mutex<Vec<f64>>> = Arc::default();

    // The follower and first controller: rebuilds the fleet, validates each
    // step, and posts the next tasks as tasks finish.
    let follower = {
        let r = client.get(format!("{session}/events")).header("accept", "text/event-stream").send().await.unwrap();
        let mut events = r.bytes_stream().eventsource();
        let (client, session, grid, faults) = (client.clone(), session.clone(), grid.clone(), faults.clone());
        let (tasks, posted_tasks, posts, retries) =
            (problem.tasks.clone(), posted_tasks.clone(), posts.clone(), retries.clone());
        let (answers, step_seconds) = (answers.clone(), step_seconds.clone());
        let by_id: std::collections::HashMap<String, usize> =
            (0..problem.starts.len()).map(|i| (format!("r{i}"), i)).collect();
        let grid_for_place = grid.clone();
        let mut positions = problem.starts.clone();
        // Puts the robots a step's or a report's `moved` columns list where they say.
        let place = move |positions: &mut Vec<Cell>, moved: &Value| {
            let column = |name: &str| moved[name].as_array().cloned().unwrap_or_default();
            for ((id, x), y) in column("robots").iter().zip(column("x")).zip(column("y")) {
                let at = himap::core::Coord::new(x.as_i64().unwrap() as i32, y.as_i64().unwrap() as i32);
                positions[by_id[id.as_str().unwrap()]] = grid_for_place.cell(at).expect("on the map");
            }
        };
        tokio::spawn(async move {
            let mut checker = StepChecker::new(&grid);
            let (mut steps, mut done_since, mut last_t) = (0u64, 0usize, 0usize);
            while let Some(Ok(e)) = events.next().await {
                let d: Value = serde_json::from_str(&e.data).expect("JSON");
                match e.event.as_str() {
                    "snapshot" => {
                        for (r, robot) in d["robots"].as_array().expect("robots").iter().enumerate() {
                            let at = himap::core::Coord::new(
                                robot["x"].as_i64().unwrap() as i32,
                                robot["y"].as_i64().unwrap() as i32,
                            );
                            positions[r] = grid.cell(at).expect("on the map");
                        }
                        last_t = d["t"].as_u64().unwrap_or(0) as usize;
                    }
                    // Robots carried by hand between steps: no move to check.
                    "reported" => place(&mut positions, &d["moved"]),
                    "step" => {
                        let before = positions.clone();
                        place(&mut positions, &d["moved"]);
                        let t = d["t"].as_u64().unwrap() as usize;
                        step_seconds.lock().unwrap().push(d["seconds"].as_f64().unwrap_or(f64::NAN));
                        if t == last_t + 1 && checker.check(&grid, t, &before, &positions).is_err() {
                            faults.lock().unwrap().invalid_steps += 1;
                        }
                        last_t = t;
                        steps += 1;
                        if done_since > 0 {
                            let from = posted_tasks.fetch_add(done_since as u64, Ordering::Relaxed) as usize;
                            let to = (from + done_since).min(tasks.len());
                            done_since = 0;
                            let batch: Vec<Value> =
                                tasks[from.min(to)..to].iter().map(|t| task_json(&grid, t)).collect();
                            if batch.is_empty() {
                                continue;
                            }
                            let key = format!("post-{from}");
                            let body = json!({"tasks": batch});
                            let tries = if from.is_multiple_of(5) { 2 } else { 1 };
                            for _ in 0..tries {
                                let (client, url, body, key) =
                                    (client.clone(), format!("{session}/tasks"), body.clone(), key.clone());
                                // A controller retries a busy answer (503) with the same key;
                                // each 200's task ids are kept by key.
                                let answers = answers.clone();
                                tokio::spawn(async move {
                                    for _ in 0..50 {
                                        let sent =
                                            client.post(&url).header("idempotency-key", &key).json(&body).send().await;
                                        let Ok(r) = sent else { break };
                                        if r.status() == 200 {
                                            let ids: Value = r.json().await.unwrap_or_default();
                                            answers
                                                .lock()
                                                .unwrap()
                                                .entry(key)
                                                .or_default()
                                                .push(ids["task_ids"].clone());
                                            break;
                                        }
                                        if r.status() != 503 {
                                            break;
                                        }
                                        tokio::time::sleep(Duration::from_millis(100)).await;
                                    }
                                });
                            }
                            posts.fetch_add(1, Ordering::Relaxed);
                            retries.fetch_add(tries - 1, Ordering::Relaxed);
                        }
                    }
                    "task_done" => done_since += 1,
                    "ended" => break,
                    _ => {}
                }
            }
            steps
        })
    };

    let resume =
        client.post(format!("{session}/resume")).header("content-type", "application/json").send().await.unwrap();
    assert_eq!(resume.status(), 200);
    let started = Instant::now();

    // Goals and position reports, every 20 steps.
    let controller = {
        let (client, session, grid, ended) = (client.clone(), session.clone(), grid.clone(), ended.clone());
        let free: Vec<Cell> = grid.passable_cells().collect();
        tokio::spawn(async move {
            let mut k = 0usize;
            while !ended.load(Ordering::Relaxed) {
                tokio::time::sleep(Duration::from_secs_f64(20.0 * o.step_seconds)).await;
                let state: Value = match client.get(&session).send().await {
                    Ok(r) => r.json().await.unwrap_or_default(),
                    Err(_) => continue,
                };
                let Some(robots) = state["robots"].as_array() else { continue };
                let goals: Vec<Value> = (0..5)
                    .map(|i| json!({"robot": format!("r{}", (k * 37 + i * 101) % robots.len()), "goal": xy(&grid, free[(k * 7919 + i * 104_729) % free.len()])}))
                    .collect();
                let reports: Vec<Value> = (0..10)
                    .map(|i| {
                        let r = &robots[(k * 13 + i * 211) % robots.len()];
                        json!({"robot": r["id"], "at": {"x": r["x"], "y": r["y"]}})
                    })
                    .collect();
                let _ = client
                    .post(format!("{session}/goals"))
                    .header("idempotency-key", format!("goals-{k}"))
                    .json(&json!({"goals": goals}))
                    .send()
                    .await;
                let _ = client
                    .post(format!("{session}/positions"))
                    .header("idempotency-key", format!("pos-{k}"))
                    .json(&json!({"positions": reports}))
                    .send()
                    .await;
                k += 1;
            }
        })
    };

    // The hostile client.
    let hostile = {
        let (client, base, session, faults, ended) =
            (client.clone(), base.clone(), session.clone(), faults.clone(), ended.clone());
        let far = xy(&grid, problem.tasks[0][0]);
        let addr = base.trim_start_matches("http://").to_owned();
        tokio::spawn(async move {
            let mut rounds = 0u64;
            while !ended.load(Ordering::Relaxed) {
                let huge = json!({"tasks": [{"errands": vec![far.clone(); 100_000]}]});
                let key_a = format!("hostile-{rounds}");
                let cases: Vec<(&str, reqwest::RequestBuilder, &[u16])> = vec![
                    ("huge task", client.post(format!("{session}/tasks")).json(&huge), &[422]),
                    (
                        "reused key 1",
                        client
                            .post(format!("{session}/tasks"))
                            .header("idempotency-key", &key_a)
                            .json(&json!({"tasks": []})),
                        &[200, 503],
                    ),
                    (
                        "reused key 2",
                        client
                            .post(format!("{session}/tasks"))
                            .header("idempotency-key", &key_a)
                            .json(&json!({"tasks": [{"errands": [far.clone()]}]})),
                        &[422, 200, 503],
                    ),
                    (
                        "form pause",
                        client
                            .post(format!("{session}/pause"))
                            .header("content-type", "application/x-www-form-urlencoded")
                            .body("x=1"),
                        &[415],
                    ),
                    (
                        "malformed",
                        client
                            .post(format!("{session}/goals"))
                            .header("content-type", "application/json")
                            .body("{\"goals\": ["),
                        &[400],
                    ),
                    (
                        "unknown robot",
                        client
                            .post(format!("{session}/goals"))
                            .json(&json!({"goals": [{"robot": "nobody", "goal": null}]})),
                        &[422],
                    ),
                    ("bad id", client.get(format!("{base}/sessions/not-a-uuid")), &[404]),
                ];
                for (what, request, expected) in cases {
                    let answer = async {
                        let r = request.send().await.map_err(|e| e.to_string())?;
                        let status = r.status().as_u16();
                        let body: Value = r.json().await.unwrap_or_default();
                        let in_contract = status < 300 || (body["code"].is_string() && body["message"].is_string());
                        // 409: the session reached its horizon while the round ran.
                        if (expected.contains(&status) || status == 409) && in_contract {
                            Ok(())
                        } else {
                            Err(format!("{status} {body}"))
                        }
                    };
                    if let Err(e) = answer.await {
                        faults.lock().unwrap().out_of_contract.push(format!("{what}: {e}"));
                    }
                }
                // A plan body announced past the limit: 413 before it is sent
                // (raw TCP: a client that writes the body first sees the
                // server close the connection before it reads the answer).
                if let Err(e) = too_large_announced(&addr).await {
                    faults.lock().unwrap().out_of_contract.push(format!("big plan: {e}"));
                }
                // A Last-Event-ID from nowhere: a snapshot, at once.
                let r = client
                    .get(format!("{session}/events"))
                    .header("accept", "text/event-stream")
                    .header("last-event-id", "999999999")
                    .send()
                    .await;
                let first = match r {
                    Ok(r) => tokio::time::timeout(Duration::from_secs(10), r.bytes_stream().eventsource().next())
                        .await
                        .ok()
                        .flatten(),
                    Err(_) => None,
                };
                if !matches!(&first, Some(Ok(e)) if e.event == "snapshot") {
                    faults.lock().unwrap().out_of_contract.push("Last-Event-ID ahead: no snapshot in 10 s".into());
                }
                // A burst past the command queue: each 200 or 503.
                let burst = (0..300)
                    .map(|_| client.post(format!("{session}/positions")).json(&json!({"positions": []})).send());
                for r in futures_util::future::join_all(burst).await {
                    match r.map(|r| r.status().as_u16()) {
                        Ok(200 | 503 | 409) | Err(_) => {}
                        Ok(other) => faults.lock().unwrap().out_of_contract.push(format!("burst: {other}")),
                    }
                }
                rounds += 1;
                tokio::time::sleep(Duration::from_secs(2)).await;
            }
            rounds
        })
    };

    let limit = Duration::from_secs_f64(o.steps as f64 * o.step_seconds * 2.0 + 300.0);
    let mut rss_at_300 = None;
    let state = loop {
        assert!(started.elapsed() < limit, "the session did not end in time");
        let s: Value = client.get(&session).send().await.expect("state").json().await.expect("JSON");
        let t = s["t"].as_u64().unwrap_or(0);
        if rss_at_300.is_none() && t >= 300 {
            rss_at_300 = Some((t, server.rss_mib(), table_mib(&s)));
        }
        if s["status"] == "ended" {
            break s;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    };
    let rss_end = server.rss_mib();
    ended.store(true, Ordering::Relaxed);
    let steps_seen = follower.await.expect("the follower");
    let rounds = hostile.await.expect("the hostile client");
    controller.await.expect("the controller");
    tokio::time::sleep(Duration::from_secs(1)).await;

    let faults = faults.lock().unwrap();
    let known = state["tasks"]["known"].as_u64().unwrap_or(0);
    let answers = answers.lock().unwrap();
    // Each key's tries answered alike, and the tasks the answers name.
    let alike = answers.values().filter(|tries| tries.iter().all(|a| *a == tries[0])).count();
    let applied: u64 = answers.values().map(|tries| tries[0].as_array().map_or(0, Vec::len) as u64).sum();
    let mut steps = step_seconds.lock().unwrap().clone();
    steps.sort_by(f64::total_cmp);
    let at = |q: f64| steps.get(((steps.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(f64::NAN);
    let (t300, rss300, tables300) = rss_at_300.unwrap_or((0, f64::NAN, f64::NAN));
    let growth = rss_end / rss300 - 1.0;
    println!(
        "ended `{}` at step {} after {:.0} s; tasks done {}; overruns {}",
        state["ended_reason"].as_str().unwrap_or("?"),
        state["t"],
        started.elapsed().as_secs_f64(),
        state["tasks"]["done"],
        state["overruns"]
    );
    println!(
        "follower: {steps_seen} steps seen and checked by the validator (the rest behind a snapshot), {} failed",
        faults.invalid_steps
    );
    println!("server step seconds: p50 {:.3}, p99 {:.3}, max {:.3}", at(0.5), at(0.99), at(1.0));
    println!(
        "controllers: {} task posts ({} sent twice), {} answered, {alike} alike across tries; tasks known {known} = {pool} at creation + {applied} in answered posts (+ at most one a hostile round)",
        posts.load(Ordering::Relaxed),
        retries.load(Ordering::Relaxed),
        answers.len()
    );
    println!("hostile client: {rounds} rounds, {} answers out of contract", faults.out_of_contract.len());
    for f in faults.out_of_contract.iter().take(10) {
        println!("  {f}");
    }
    println!("server RSS: {rss300:.0} MiB at step {t300}, {rss_end:.0} MiB at the end ({:+.1} %)", growth * 100.0);
    println!(
        "goal tables (held and cached, within sessions.table_cache_mb): {tables300:.0} MiB at step {t300}, {:.0} MiB at the end",
        table_mib(&state)
    );
    // The hostile client's accepted posts ("reused key 1" posts none;
    // "reused key 2" is refused or, once the key is forgotten, adds one).
    let base = pool as u64 + applied;
    let exactly_once = alike == answers.len() && known >= base && known <= base + rounds;
    let ok = growth.abs() <= 0.05
        && faults.invalid_steps == 0
        && state["overruns"] == 0
        && faults.out_of_contract.is_empty()
        && exactly_once;
    println!("{}", if ok { "PASS" } else { "FAIL" });
    if !ok {
        std::process::exit(1);
    }
}
