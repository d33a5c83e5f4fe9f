//! A fleet session in `himap serve` (the release binary, as a child process,
//! on loopback), followed by several stream clients: the server's step time,
//! the bytes each client receives per step, the time between step events at
//! the clients, and the server's RSS over the run.
//!
//! ```text
//! cargo bench --bench session_stream -- [--problem P.json] [--steps 600] [--clients 4] [--step-seconds 1.0] [--clock realtime] [--store memory|sqlite|postgres://…]
//! ```
//!
//! `--store sqlite` runs the server on the embedded session store (in a
//! fresh directory under the target's scratch space) and reports what it
//! wrote: bytes per step, commit times, the file's size at the end.
//!
//! The session is a LoRR 2024 problem (default: `warehouse_large_10000`):
//! its map, its robots, and its tasks as LoRR reveals them: the first
//! `pool_size` posted at creation, then one more for each task done (the
//! first client posts them as it sees `task_done` events), so the open pool
//! stays the kit's size. Traffic goes to 127.0.0.1 only; every loop is
//! bounded by the step count and a wall-clock limit.

#[path = "common/args.rs"]
mod args;
#[path = "common/server.rs"]
mod server;
#[path = "common/store.rs"]
mod store;

use eventsource_stream::Eventsource;
use futures_util::StreamExt;
use himap::core::formats::lorr::LorrProblem;
use himap::core::Grid;
use himap::planner::eval::quantile;
use himap::service::plan::plan_view::MapRows;
use serde_json::{json, Value};
use server::Server;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

struct Opts {
    problem: PathBuf,
    steps: usize,
    clients: usize,
    step_seconds: f64,
    clock: String,
    store: String,
}

fn parse_args() -> Opts {
    let mut o = Opts {
        problem: args::lorr_problem("warehouse_large_10000"),
        steps: 600,
        clients: 4,
        step_seconds: 1.0,
        clock: "realtime".into(),
        store: "memory".into(),
    };
    args::each(|flag, value| {
        match flag {
            "--problem" => o.problem = PathBuf::from(value),
            "--steps" => o.steps = args::number(flag, value),
            "--clients" => o.clients = args::number(flag, value),
            "--step-seconds" => o.step_seconds = args::number(flag, value),
            "--clock" => o.clock = value.to_owned(),
            "--store" => o.store = value.to_owned(),
            _ => return 1,
        }
        2
    });
    o
}

fn xy(grid: &Grid, cell: himap::core::Cell) -> Value {
    let c = grid.coord(cell);
    json!({"x": c.x, "y": c.y})
}

fn task_json(grid: &Grid, errands: &[himap::core::Cell]) -> Value {
    json!({"errands": errands.iter().map(|&c| xy(grid, c)).collect::<Vec<_>>()})
}

/// What one client saw.
#[derive(Default)]
struct Seen {
    steps: usize,
    bytes: u64,
    /// Data bytes of the snapshot events (sent on connect), left out of the per-step figure.
    snapshot_bytes: u64,
    /// Seconds between consecutive step events.
    gaps: Vec<f64>,
    /// The server's own step times (the events' `seconds`).
    step_seconds: Vec<f64>,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let o = parse_args();
    let problem = LorrProblem::load(&o.problem).expect("a LoRR problem");
    let grid = problem.grid.clone();
    let pool = problem.pool_size();
    println!(
        "session_stream: {} ({} robots, {}x{}), {} steps at {} s ({}), {} clients, first {} of {} tasks open",
        problem.name,
        problem.starts.len(),
        grid.width(),
        grid.height(),
        o.steps,
        o.step_seconds,
        o.clock,
        o.clients,
        pool,
        problem.tasks.len()
    );
    let data_dir =
        std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("session-stream-{}", std::process::id()));
    let server = Server::start(&[
        ("HIMAP_SESSIONS__STORE", o.store.clone()),
        ("HIMAP_SESSIONS__DATA_DIR", data_dir.display().to_string()),
    ]);
    println!("session store: {}", o.store);
    let client = reqwest::Client::builder().no_proxy().build().expect("client");
    let robots: Vec<Value> =
        problem.starts.iter().enumerate().map(|(i, &c)| json!({"id": format!("r{i}"), "at": xy(&grid, c)})).collect();
    let first: Vec<Value> = problem.tasks[..pool].iter().map(|t| task_json(&grid, t)).collect();
    let body = json!({"map": {"rows": MapRows::of(&grid).rows}, "robots": robots, "tasks": first,
        "options": {"clock": o.clock, "step_seconds": o.step_seconds, "horizon": o.steps, "seed": 0, "start_paused": true}});
    let created = Instant::now();
    let r = client.post(format!("http://{}/sessions", server.addr)).json(&body).send().await.expect("create");
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap_or_default());
    let id = r.json::<Value>().await.expect("state")["id"].as_str().expect("id").to_owned();
    println!("created in {:.2} s (the first goal tables included)", created.elapsed().as_secs_f64());

    let posted = Arc::new(AtomicU64::new(pool as u64));
    let mut followers = Vec::new();
    for k in 0..o.clients {
        let r = client
            .get(format!("http://{}/sessions/{id}/events", server.addr))
            .header("accept", "text/event-stream")
            .send()
            .await
            .expect("events");
        let bytes = Arc::new(AtomicU64::new(0));
        let counted = bytes.clone();
        let mut events = r
            .bytes_stream()
            .inspect(move |chunk| {
                if let Ok(c) = chunk {
                    counted.fetch_add(c.len() as u64, Ordering::Relaxed);
                }
            })
            .eventsource();
        let (client, addr, id) = (client.clone(), server.addr.clone(), id.clone());
        let (tasks, grid, posted) = (problem.tasks.clone(), grid.clone(), posted.clone());
        followers.push(tokio::spawn(async move {
            let mut seen = Seen::default();
            let mut last = None::<Instant>;
            let mut done_since = 0usize;
            while let Some(Ok(e)) = events.next().await {
                match e.event.as_str() {
                    "step" => {
                        let now = Instant::now();
                        if let Some(then) = last {
                            seen.gaps.push((now - then).as_secs_f64());
                        }
                        last = Some(now);
                        seen.steps += 1;
                        let d: Value = serde_json::from_str(&e.data).expect("JSON");
                        seen.step_seconds.push(d["seconds"].as_f64().unwrap_or(f64::NAN));
                        // The first client reveals a task per task done, as LoRR does.
                        if k == 0 && done_since > 0 {
                            let from = posted.fetch_add(done_since as u64, Ordering::Relaxed) as usize;
                            let to = (from + done_since).min(tasks.len());
                            let batch: Vec<Value> =
                                tasks[from.min(to)..to].iter().map(|t| task_json(&grid, t)).collect();
                            done_since = 0;
                            if !batch.is_empty() {
                                let _ = client
                                    .post(format!("http://{addr}/sessions/{id}/tasks"))
                                    .json(&json!({"tasks": batch}))
                                    .send()
                                    .await;
                            }
                        }
                    }
                    "task_done" => done_since += 1,
                    "snapshot" => seen.snapshot_bytes += e.data.len() as u64,
                    "ended" => break,
                    _ => {}
                }
            }
            seen.bytes = bytes.load(Ordering::Relaxed);
            seen
        }));
    }
    // Every client is connected (each got its snapshot): start the clock.
    tokio::time::sleep(Duration::from_millis(500)).await;
    // A JSON body, as the route asks (no cross-site form can resume a session).
    let resume = client.post(format!("http://{}/sessions/{id}/resume", server.addr)).json(&json!({}));
    let r = resume.send().await.expect("resume");
    assert_eq!(r.status(), 200);
    let started = Instant::now();
    let limit = Duration::from_secs_f64(o.steps as f64 * o.step_seconds * 2.0 + 120.0);
    let mut rss = Vec::new();
    let mut next_sample = 0;
    let state = loop {
        assert!(started.elapsed() < limit, "the session did not end in time");
        let s: Value = client
            .get(format!("http://{}/sessions/{id}", server.addr))
            .send()
            .await
            .expect("state")
            .json()
            .await
            .expect("JSON");
        let t = s["t"].as_u64().unwrap_or(0) as usize;
        if t >= next_sample {
            let tables = s["goal_tables"]["bytes"].as_f64().unwrap_or(f64::NAN) / (1 << 20) as f64;
            rss.push((t, server.rss_mib(), tables));
            next_sample = t + 100;
        }
        if s["status"] == "ended" {
            break s;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    };
    let wall = started.elapsed().as_secs_f64();
    let tables = state["goal_tables"]["bytes"].as_f64().unwrap_or(f64::NAN) / (1 << 20) as f64;
    rss.push((state["t"].as_u64().unwrap_or(0) as usize, server.rss_mib(), tables));
    let mut seen = Vec::new();
    for f in followers {
        seen.push(f.await.expect("a follower"));
    }
    let steps = state["t"].as_u64().unwrap_or(0);
    println!(
        "ended `{}` at step {steps} after {wall:.1} s; tasks done {}; overruns {}",
        state["ended_reason"].as_str().unwrap_or("?"),
        state["tasks"]["done"],
        state["overruns"]
    );
    let mut server_steps = seen[0].step_seconds.clone();
    server_steps.sort_by(f64::total_cmp);
    println!(
        "server step seconds: p50 {:.4}, p99 {:.4}, max {:.4}",
        quantile(&server_steps, 0.5),
        quantile(&server_steps, 0.99),
        quantile(&server_steps, 1.0)
    );
    for (k, s) in seen.iter_mut().enumerate() {
        s.gaps.sort_by(f64::total_cmp);
        println!(
            "client {k}: {} steps, {:.1} KiB per step (after a {:.0} KiB snapshot), gap between steps p50 {:.3} s, p99 {:.3} s, max {:.3} s",
            s.steps,
            s.bytes.saturating_sub(s.snapshot_bytes) as f64 / s.steps.max(1) as f64 / 1024.0,
            s.snapshot_bytes as f64 / 1024.0,
            quantile(&s.gaps, 0.5),
            quantile(&s.gaps, 0.99),
            quantile(&s.gaps, 1.0)
        );
    }
    let samples: Vec<String> = rss.iter().map(|(t, m, g)| format!("{t}:{m:.0}/{g:.0}")).collect();
    println!("server RSS / goal-table cache MiB by step: {}", samples.join(" "));
    if o.store != "memory" {
        let metrics = client.get(format!("http://{}/metrics", server.addr)).send().await.expect("metrics");
        let text = metrics.text().await.unwrap_or_default();
        let value = |series: &str| store::metric(&text, series);
        let written = value("himap_store_written_bytes_total");
        let commits = value("himap_store_write_seconds_count");
        let commit_seconds = value("himap_store_write_seconds_sum");
        let file = store::store_bytes(&o.store, &data_dir);
        println!(
            "store: {:.1} KiB written per step ({:.1} MiB an hour at this step rate), {commits} commits of mean {:.2} ms, store size {:.1} MiB at the end",
            written / steps.max(1) as f64 / 1024.0,
            written / steps.max(1) as f64 * 3600.0 / o.step_seconds / (1 << 20) as f64,
            commit_seconds / commits * 1e3,
            file as f64 / (1 << 20) as f64
        );
    }
    let _ = std::fs::remove_dir_all(&data_dir);
}
