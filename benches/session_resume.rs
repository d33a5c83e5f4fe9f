//! How long a fleet session takes to come back after its server is killed
//! (issue 41): `himap serve` (the release binary) on the sqlite store runs a
//! LoRR problem as a realtime session, is killed with SIGKILL after
//! `--steps` steps, and is started again on the same data directory. The
//! bench reports the time from the restart to the server listening (model
//! load and the session taken up), the server's own resume time
//! (`himap_session_resume_seconds`), the time to the first new step, how
//! many steps the restart gave back against the last state read before the
//! kill, and the store's size.
//!
//! With `--store postgres://…` and `--takeover`, a second replica runs on
//! the same database from the start, and the first is killed under it: the
//! bench reports the time from the kill to the session answered by the
//! second (its lease run out, a sweep, the journal replayed) and to its
//! first new step there.
//!
//! ```text
//! cargo bench --bench session_resume -- [--problem P.json] [--steps 150] [--step-seconds 1.0] [--snapshot-steps 300]
//!     [--store sqlite|postgres://…] [--takeover] [--lease-seconds 6]
//! ```
//!
//! Traffic goes to 127.0.0.1 only; every wait is bounded.

#[path = "common/args.rs"]
mod args;
#[path = "common/server.rs"]
mod server;
#[path = "common/store.rs"]
mod store;

use himap::core::formats::lorr::LorrProblem;
use himap::core::Grid;
use himap::service::plan::plan_view::MapRows;
use serde_json::{json, Value};
use server::Server;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

struct Opts {
    problem: PathBuf,
    steps: u64,
    step_seconds: f64,
    snapshot_steps: u64,
    store: String,
    takeover: bool,
    lease_seconds: f64,
}

fn parse_args() -> Opts {
    let mut o = Opts {
        problem: args::lorr_problem("warehouse_large_10000"),
        steps: 150,
        step_seconds: 1.0,
        snapshot_steps: 300,
        store: "sqlite".into(),
        takeover: false,
        lease_seconds: 6.0,
    };
    args::each(|flag, value| {
        match flag {
            "--takeover" => {
                o.takeover = true;
                return 1;
            }
            "--store" => o.store = value.to_owned(),
            "--lease-seconds" => o.lease_seconds = args::number(flag, value),
            "--problem" => o.problem = PathBuf::from(value),
            "--steps" => o.steps = args::number(flag, value),
            "--step-seconds" => o.step_seconds = args::number(flag, value),
            "--snapshot-steps" => o.snapshot_steps = args::number(flag, value),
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

fn start(dir: &Path, o: &Opts) -> (Server, f64) {
    let started = Instant::now();
    let server = Server::start(&[
        ("HIMAP_SESSIONS__STORE", o.store.clone()),
        ("HIMAP_SESSIONS__DATA_DIR", dir.display().to_string()),
        ("HIMAP_SESSIONS__SNAPSHOT_STEPS", o.snapshot_steps.to_string()),
        ("HIMAP_SESSIONS__LEASE_SECONDS", o.lease_seconds.to_string()),
    ]);
    (server, started.elapsed().as_secs_f64())
}

/// The session's state; a 503 while it changes replicas is waited out.
async fn state(client: &reqwest::Client, server: &Server, id: &str) -> Value {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let r = client.get(format!("http://{}/sessions/{id}", server.addr)).send().await.expect("state");
        if r.status() == 200 {
            return r.json().await.expect("JSON");
        }
        assert!(r.status() == 503 && Instant::now() < deadline, "{}", r.status());
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The store's size in MiB.
fn store_mib(o: &Opts, dir: &Path) -> f64 {
    store::store_bytes(&o.store, dir) as f64 / (1 << 20) as f64
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let o = parse_args();
    let problem = LorrProblem::load(&o.problem).expect("a LoRR problem");
    let grid = problem.grid.clone();
    let pool = problem.pool_size();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("session-resume-{}", std::process::id()));
    println!(
        "session_resume: {} ({} robots), killed after {} steps at {} s, a state every {} steps",
        problem.name,
        problem.starts.len(),
        o.steps,
        o.step_seconds,
        o.snapshot_steps
    );
    let client = reqwest::Client::builder().no_proxy().build().expect("client");
    let (first, cold) = start(&dir, &o);
    println!("first start: listening after {cold:.2} s");
    let robots: Vec<Value> =
        problem.starts.iter().enumerate().map(|(i, &c)| json!({"id": format!("r{i}"), "at": xy(&grid, c)})).collect();
    let tasks: Vec<Value> = problem.tasks[..pool]
        .iter()
        .map(|t| json!({"errands": t.iter().map(|&c| xy(&grid, c)).collect::<Vec<_>>()}))
        .collect();
    let body = json!({"map": {"rows": MapRows::of(&grid).rows}, "robots": robots, "tasks": tasks,
        "options": {"clock": "realtime", "step_seconds": o.step_seconds, "seed": 0}});
    let r = client.post(format!("http://{}/sessions", first.addr)).json(&body).send().await.expect("create");
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap_or_default());
    let id = r.json::<Value>().await.expect("state")["id"].as_str().expect("id").to_owned();
    let deadline = Instant::now() + Duration::from_secs_f64(o.steps as f64 * o.step_seconds * 3.0 + 120.0);
    let seen = loop {
        let s = state(&client, &first, &id).await;
        if s["t"].as_u64() >= Some(o.steps) {
            break s;
        }
        assert!(Instant::now() < deadline, "the session did not reach step {}", o.steps);
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let t_seen = seen["t"].as_u64().unwrap();
    let size = store_mib(&o, &dir);
    if o.takeover {
        return take_over(&o, &dir, &client, first, &id, t_seen, size).await;
    }
    drop(first); // SIGKILL
    println!("killed at step {t_seen} or later (the last state read); store {size:.1} MiB");

    let (second, listening) = start(&dir, &o);
    let taken_up = state(&client, &second, &id).await;
    let t_up = taken_up["t"].as_u64().unwrap();
    let metrics = client.get(format!("http://{}/metrics", second.addr)).send().await.expect("metrics");
    let metrics = metrics.text().await.unwrap_or_default();
    let resume = store::metric(&metrics, "himap_session_resume_seconds_sum");
    let restarted = Instant::now();
    let next = loop {
        let s = state(&client, &second, &id).await;
        if s["t"].as_u64() > Some(t_up) {
            break restarted.elapsed().as_secs_f64();
        }
        assert!(restarted.elapsed() < Duration::from_secs(60), "no step after the restart");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(t_up >= t_seen, "the restart took back step {t_seen} that a client had seen (it is at {t_up})");
    println!(
        "restart: listening after {listening:.2} s (first start: {cold:.2} s), the session taken up in {resume:.3} s at step {t_up} ({} steps past the last read; {} steps replayed after its last state), first new step {next:.2} s after",
        t_up - t_seen,
        t_up % o.snapshot_steps
    );
    drop(second);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A standby replica on the same database takes the session over from the
/// first, killed under it.
async fn take_over(o: &Opts, dir: &Path, client: &reqwest::Client, first: Server, id: &str, t_seen: u64, size: f64) {
    let (standby, listening) = start(dir, o);
    println!("standby replica listening after {listening:.2} s");
    drop(first); // SIGKILL
    let killed = Instant::now();
    println!("killed at step {t_seen} or later (the last state read); database {size:.1} MiB");
    let taken_up = state(client, &standby, id).await;
    let answered = killed.elapsed().as_secs_f64();
    let t_up = taken_up["t"].as_u64().unwrap();
    let next = loop {
        let s = state(client, &standby, id).await;
        if s["t"].as_u64() > Some(t_up) {
            break killed.elapsed().as_secs_f64();
        }
        assert!(killed.elapsed() < Duration::from_secs(120), "no step after the takeover");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let metrics = client.get(format!("http://{}/metrics", standby.addr)).send().await.expect("metrics");
    let metrics = metrics.text().await.unwrap_or_default();
    let resume = store::metric(&metrics, "himap_session_resume_seconds_sum");
    assert!(t_up >= t_seen, "the takeover took back step {t_seen} that a client had seen (it is at {t_up})");
    println!(
        "takeover (lease {} s): the standby answered {answered:.2} s after the kill at step {t_up} ({} steps past the last read), taken up in {resume:.3} s, first new step {next:.2} s after the kill",
        o.lease_seconds,
        t_up - t_seen
    );
    drop(standby);
}
