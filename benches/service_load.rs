//! Bounded load benchmark of `himap serve` on loopback, in one process: the
//! server (the real engine, a random-init model written with the planner's
//! writer) and a client that keeps `--concurrency` SSE plans of 64 agents on
//! 40x40 maps (density 0.3) in flight until `--plans` have finished or
//! `--max-seconds` have passed. Run twice, cross-plan batching on and off, on
//! the same plans, and the ratio reported. Traffic goes to 127.0.0.1 only.
//!
//! ```text
//! cargo bench --bench service_load -- [--plans 24] [--concurrency 8] [--agents 64]
//!     [--size 40] [--step-limit 64] [--hidden 128] [--view 11] [--torch-threads 2]
//!     [--max-seconds 120] [--precision f32]
//! ```
//!
//! A random-init model solves almost nothing: plans run to their step limit,
//! so a plan is about agents x step-limit agent-steps of work. Agent-steps/s
//! is the server's `himap_agent_steps_total` over the run's wall time (plans
//! cut by the time limit count for the steps they made); plans/s counts
//! finished plans only.

#[path = "common/args.rs"]
mod args;

use eventsource_stream::Eventsource;
use futures_util::StreamExt;
use himap::core::formats::map::write_map;
use himap::core::generator::{generate_agents, generate_map, map_rng, scenario_rng, MapStyle};
use himap::planner::eval::quantile;
use himap::policy::{ModelFile, NetConfig};
use himap::service::{Application, Settings};
use serde_json::{json, Value};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Clone, Debug)]
struct Opts {
    plans: usize,
    concurrency: usize,
    agents: usize,
    size: u32,
    step_limit: usize,
    hidden: usize,
    view: usize,
    torch_threads: usize,
    max_seconds: f64,
    precision: String,
}

fn parse_args() -> Opts {
    let mut o = Opts {
        plans: 24,
        concurrency: 8,
        agents: 64,
        size: 40,
        step_limit: 64,
        hidden: 128,
        view: 11,
        torch_threads: 2,
        max_seconds: 120.0,
        precision: "f32".into(),
    };
    args::each(|flag, value| {
        match flag {
            "--plans" => o.plans = args::number(flag, value),
            "--concurrency" => o.concurrency = args::number(flag, value),
            "--agents" => o.agents = args::number(flag, value),
            "--size" => o.size = args::number(flag, value),
            "--step-limit" => o.step_limit = args::number(flag, value),
            "--hidden" => o.hidden = args::number(flag, value),
            "--view" => o.view = args::number(flag, value),
            "--torch-threads" => o.torch_threads = args::number(flag, value),
            "--max-seconds" => o.max_seconds = args::number(flag, value),
            "--precision" => o.precision = value.to_owned(),
            _ => return 1,
        }
        2
    });
    o
}

/// The plan requests, the same for both runs.
fn workload(o: &Opts) -> Vec<Value> {
    (0..o.plans as u64)
        .map(|i| {
            let grid = generate_map(o.size, 0.3, MapStyle::Connected, &mut map_rng(42, i)).expect("map");
            let agents = generate_agents(&grid, o.agents, &mut scenario_rng(42, i, o.agents as u64)).expect("agents");
            let agents: Vec<Value> = agents
                .iter()
                .map(|(s, g)| json!({"start": {"x": s.x, "y": s.y}, "goal": {"x": g.x, "y": g.y}}))
                .collect();
            json!({"map": {"movingai": write_map(&grid)}, "agents": agents, "options": {"step_limit": o.step_limit, "seed": i}})
        })
        .collect()
}

#[derive(Debug, Default)]
struct RunResult {
    plans: usize,
    agent_steps: u64,
    wall: f64,
    ttfs: Vec<f64>,
    peak_rss_mib: f64,
    mean_batch: f64,
    refused: usize,
}

/// Peak resident set (VmHWM) of this process, in MiB.
fn peak_rss_mib() -> f64 {
    himap::service::metrics::peak_resident_bytes().map_or(f64::NAN, |b| b as f64 / (1 << 20) as f64)
}

/// Resets VmHWM to the current RSS, so each run reports its own peak.
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

async fn run(o: &Opts, model: &std::path::Path, batching: bool, bodies: Arc<Vec<Value>>) -> RunResult {
    let mut s = Settings::defaults();
    s.server.listen = "127.0.0.1:0".into();
    s.server.grpc_listen = String::new();
    s.sessions.store = "memory".into();
    s.model.path = model.to_owned();
    s.model.precision = match o.precision.as_str() {
        "bf16" => himap::policy::PrecisionChoice::Bf16,
        "auto" => himap::policy::PrecisionChoice::Auto,
        _ => himap::policy::PrecisionChoice::F32,
    };
    s.workers.inference_threads = 1;
    s.workers.torch_threads = o.torch_threads;
    s.workers.cross_plan_batching = batching;
    s.limits.max_live_plans = o.concurrency;
    s.log.level = "warn".into();
    // Plans still running when the run's time is up are cut at once.
    s.shutdown.drain_seconds = 0.0;
    let app = Application::build(s).await.expect("server starts");
    let addr = app.address();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(app.run_until_stopped(async move {
        let _ = stop_rx.await;
    }));
    let client = reqwest::Client::builder().no_proxy().build().expect("client");
    reset_peak_rss();
    let next = Arc::new(AtomicUsize::new(0));
    let deadline = Instant::now() + Duration::from_secs_f64(o.max_seconds);
    let started = Instant::now();
    let mut tasks = Vec::new();
    for _ in 0..o.concurrency {
        let (client, next, bodies) = (client.clone(), next.clone(), bodies.clone());
        let url = format!("http://{addr}/plan");
        tasks.push(tokio::spawn(async move {
            let mut out = (0usize, 0u64, Vec::new(), 0usize);
            loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= bodies.len() || Instant::now() >= deadline {
                    return out;
                }
                let sent = Instant::now();
                let r = client.post(&url).header("accept", "text/event-stream").json(&bodies[i]).send().await;
                let Ok(r) = r else { continue };
                if r.status() != 200 {
                    out.3 += 1;
                    continue;
                }
                let mut events = r.bytes_stream().eventsource();
                let mut first = None;
                while let Ok(Some(Ok(e))) = tokio::time::timeout_at(deadline.into(), events.next()).await {
                    if e.event == "step" && e.id == "1" && first.is_none() {
                        first = Some(sent.elapsed().as_secs_f64());
                        out.2.push(sent.elapsed().as_secs_f64());
                    }
                    if e.event == "done" {
                        let d: Value = serde_json::from_str(&e.data).unwrap_or_default();
                        let steps = d["steps"].as_u64().unwrap_or(0);
                        let agents = d["agents"].as_array().map_or(0, |a| a.len()) as u64;
                        out.0 += 1;
                        out.1 += steps * agents;
                        break;
                    }
                    if e.event == "error" {
                        break;
                    }
                }
            }
        }));
    }
    let mut result = RunResult::default();
    for t in tasks {
        let (plans, steps, ttfs, refused) = t.await.expect("client task");
        result.plans += plans;
        let _ = steps;
        result.ttfs.extend(ttfs);
        result.refused += refused;
    }
    result.wall = started.elapsed().as_secs_f64();
    result.peak_rss_mib = peak_rss_mib();
    let metrics =
        client.get(format!("http://{addr}/metrics")).send().await.expect("metrics").text().await.unwrap_or_default();
    // Summed over the models' series (`name{model_id="…"} value`): one server may hold several.
    let value = |name: &str| -> f64 {
        metrics
            .lines()
            .filter_map(|l| {
                let rest = l.strip_prefix(name)?;
                let rest = if rest.starts_with('{') { &rest[rest.find('}')? + 1..] } else { rest };
                rest.starts_with(' ').then(|| rest.trim().parse::<f64>().ok()).flatten()
            })
            .sum()
    };
    result.mean_batch = value("himap_inference_batch_size_sum") / value("himap_inference_batch_size_count").max(1.0);
    // Every agent-step the server computed, finished plans or not.
    result.agent_steps = value("himap_agent_steps_total") as u64;
    let _ = stop_tx.send(());
    let _ = server.await;
    result.ttfs.sort_by(|a, b| a.total_cmp(b));
    result
}

fn main() {
    let o = parse_args();
    let dir = std::env::temp_dir().join(format!("himap-service-load-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let model = dir.join("model.safetensors");
    let file = ModelFile::random(NetConfig::paper(o.hidden, o.view), 1, None).expect("model");
    file.save(&model).expect("save model");
    let bodies = Arc::new(workload(&o));
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build().expect("runtime");
    println!(
        "service load: {} plans x {} agents on {}x{} (density 0.3), step limit {}, concurrency {}, model hidden {} view {} {} ({}), torch threads {}, limit {} s per run",
        o.plans, o.agents, o.size, o.size, o.step_limit, o.concurrency, o.hidden, o.view, o.precision, file.meta.model_id, o.torch_threads, o.max_seconds
    );
    let mut results = Vec::new();
    for batching in [true, false] {
        let r = rt.block_on(run(&o, &model, batching, bodies.clone()));
        results.push((batching, r));
    }
    println!();
    println!("| cross-plan batching | plans done | wall s | plans/s | agent-steps/s | TTFS p50 ms | TTFS p99 ms | mean batch | peak RSS MiB | refused |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (batching, r) in &results {
        println!(
            "| {} | {} | {:.1} | {:.2} | {:.0} | {:.0} | {:.0} | {:.1} | {:.0} | {} |",
            if *batching { "on" } else { "off" },
            r.plans,
            r.wall,
            r.plans as f64 / r.wall,
            r.agent_steps as f64 / r.wall,
            quantile(&r.ttfs, 0.5) * 1e3,
            quantile(&r.ttfs, 0.99) * 1e3,
            r.mean_batch,
            r.peak_rss_mib,
            r.refused
        );
    }
    let rate = |r: &RunResult| r.agent_steps as f64 / r.wall;
    println!();
    println!("agent-steps/s ratio, batching on / off: {:.2}", rate(&results[0].1) / rate(&results[1].1));
    let _ = std::fs::remove_dir_all(&dir);
}
