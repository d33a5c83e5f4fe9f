//! Bounded soak of `himap serve` (the release binary, as a child process, on
//! loopback), with the RSS curve and the searches' cancellation latency.
//!
//! ```text
//! cargo bench --bench service_soak -- [--plans 2000] [--concurrency 8] [--max-seconds 1500] [--grpc]
//! ```
//!
//! The workload mixes every mode (shielded, himap, pibt, lacam, eecbs) over
//! generated 40x40 instances of 8 to 64 agents, in SSE and JSON mode. Every
//! 25th plan is a search that hits its budget (a whole `eecbs` plan of
//! dcc-40x40 agents-064/002, on which EECBS runs out of 60 s), and every
//! 10th SSE client leaves after its fifth step. The server keeps at most
//! `--retained` finished plans. RSS is read from /proc/PID/statm every 100
//! plans; the retained documents' size is the JSON size of the retained plans
//! at the end. Then, per mode, a plan on the hard instance is abandoned by its
//! client once its search (or its stepping) is under way, and the time until
//! the server reports no live plan and no running search is the cancellation
//! latency. Traffic goes to 127.0.0.1 only; every loop is bounded. The run
//! fails (after printing everything) when the RSS once the clients'
//! connections closed is over 1.5 x the start's plus the retained documents.
//!
//! With `--grpc`, half the plans go over gRPC instead (the same body, as its
//! proto message, streamed to its end or cancelled after five steps as the
//! SSE clients that leave are), a quarter over SSE and a quarter in JSON
//! mode (the documents are sampled from these), on a pool of channels: `--concurrency 400` keeps about 200 gRPC
//! plans live beside about 200 HTTP ones.

#[path = "common/args.rs"]
mod args;
#[path = "common/server.rs"]
mod server;

use eventsource_stream::Eventsource;
use futures_util::StreamExt;
use himap::core::formats::map::write_map;
use himap::core::generator::{generate_agents, generate_map, map_rng, scenario_rng, MapStyle};
use himap::service::grpc::pb;
use serde_json::{json, Value};
use server::Server;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const MODES: [&str; 5] = ["shielded", "himap", "pibt", "lacam", "eecbs"];

struct Opts {
    plans: usize,
    concurrency: usize,
    retained: usize,
    max_seconds: f64,
    grpc: bool,
}

fn parse_args() -> Opts {
    let mut o = Opts { plans: 2000, concurrency: 8, retained: 1000, max_seconds: 1500.0, grpc: false };
    args::each(|flag, value| {
        match flag {
            "--plans" => o.plans = args::number(flag, value),
            "--concurrency" => o.concurrency = args::number(flag, value),
            "--retained" => o.retained = args::number(flag, value),
            "--max-seconds" => o.max_seconds = args::number(flag, value),
            "--grpc" => {
                o.grpc = true;
                return 1;
            }
            _ => return 1,
        }
        2
    });
    o
}

fn generated_body(i: u64, mode: &str) -> Value {
    let agents = [8, 16, 32, 64][(i % 4) as usize];
    let grid = generate_map(40, 0.3, MapStyle::Connected, &mut map_rng(7, i)).expect("map");
    let pairs = generate_agents(&grid, agents, &mut scenario_rng(7, i, agents as u64)).expect("agents");
    let agents: Vec<Value> =
        pairs.iter().map(|(s, g)| json!({"start": {"x": s.x, "y": s.y}, "goal": {"x": g.x, "y": g.y}})).collect();
    json!({"map": {"movingai": write_map(&grid)}, "agents": agents, "options": {"mode": mode, "seed": i, "step_limit": 256}})
}

#[path = "../tests/common/mod.rs"]
mod common;
use common::{dcc64_body, hard_search_body};

async fn metric(client: &reqwest::Client, addr: &str, series: &str) -> f64 {
    let text = client.get(format!("http://{addr}/metrics")).send().await.unwrap().text().await.unwrap();
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| l.strip_prefix(series).and_then(|r| r.strip_prefix(' ')).and_then(|v| v.trim().parse().ok()))
        .unwrap_or(0.0)
}

/// How one plan of the soak is asked for.
#[derive(Clone, Copy, PartialEq)]
enum Client {
    Sse,
    Json,
    Grpc,
}

/// One plan of the soak: its body, its client, and whether that client leaves early.
fn job(i: usize, grpc: bool) -> (Value, Client, bool) {
    let mode = MODES[i % MODES.len()];
    let body = if i % 25 == 24 { hard_search_body() } else { generated_body(i as u64, mode) };
    let client = match (i % 4, grpc) {
        (0, _) | (2, false) => Client::Sse,
        (1, _) | (3, false) => Client::Json,
        _ => Client::Grpc,
    };
    (body, client, client != Client::Json && i % 10 == 4)
}

/// A gRPC plan streamed to its end (or left after five steps): its id.
async fn run_grpc(channel: tonic::transport::Channel, body: &Value, leave: bool) -> Option<String> {
    let descriptor = grpc_pool().get_message_by_name("himap.v1.PlanRequest").expect("PlanRequest");
    let request: pb::PlanRequest = prost_reflect::DynamicMessage::deserialize(descriptor, body.clone())
        .expect("the body fits the proto")
        .transcode_to()
        .expect("a PlanRequest");
    let mut client = pb::planner_client::PlannerClient::new(channel).max_decoding_message_size(64 << 20);
    let response = client.plan(request).await.ok()?;
    let id = response.metadata().get("x-plan-id").and_then(|v| v.to_str().ok()).map(str::to_owned);
    let mut stream = response.into_inner();
    let mut steps = 0;
    while let Ok(Ok(Some(message))) = tokio::time::timeout(Duration::from_secs(120), stream.message()).await {
        match message.event {
            Some(pb::plan_event::Event::Step(_)) => steps += 1,
            Some(pb::plan_event::Event::Done(_) | pb::plan_event::Event::Error(_)) => break,
            _ => {}
        }
        if leave && steps == 5 {
            break;
        }
    }
    id
}

fn grpc_pool() -> &'static prost_reflect::DescriptorPool {
    static POOL: std::sync::OnceLock<prost_reflect::DescriptorPool> = std::sync::OnceLock::new();
    POOL.get_or_init(|| prost_reflect::DescriptorPool::decode(pb::FILE_DESCRIPTOR_SET).expect("descriptors"))
}

async fn run_one(
    client: &reqwest::Client,
    url: &str,
    channel: &tonic::transport::Channel,
    (body, kind, leave): (Value, Client, bool),
) -> Option<String> {
    if kind == Client::Grpc {
        return run_grpc(channel.clone(), &body, leave).await;
    }
    let sse = kind == Client::Sse;
    let mut req = client.post(url).json(&body);
    if sse {
        req = req.header("accept", "text/event-stream");
    }
    let r = req.send().await.ok()?;
    if !sse {
        let doc: Value = r.json().await.ok()?;
        return doc["plan_id"].as_str().map(String::from);
    }
    let id = r.headers().get("x-plan-id").and_then(|v| v.to_str().ok()).map(str::to_owned);
    let mut events = r.bytes_stream().eventsource();
    let mut steps = 0;
    while let Ok(Some(Ok(e))) = tokio::time::timeout(Duration::from_secs(120), events.next()).await {
        steps += (e.event == "step") as usize;
        if (leave && steps == 5) || e.event == "done" || e.event == "error" {
            break;
        }
    }
    id
}

/// Abandons a plan of `mode` on the hard instance once it is under way;
/// returns seconds until no plan is live and no search runs.
async fn cancellation_latency(client: &reqwest::Client, addr: &str, mode: &str) -> f64 {
    let r = client
        .post(format!("http://{addr}/plan"))
        .header("accept", "text/event-stream")
        .json(&dcc64_body("002", mode))
        .send()
        .await
        .expect("answered");
    let mut events = r.bytes_stream().eventsource();
    let _accepted = events.next().await;
    let searching = !matches!(mode, "himap" | "shielded");
    // Whole-plan modes: wait for the search to start; stepped: for a few steps.
    if mode == "lacam" || mode == "eecbs" {
        // Bounded: EECBS may solve the instance before the first poll.
        let waited = Instant::now();
        while metric(client, addr, "himap_searches_running").await < 1.0 && waited.elapsed() < Duration::from_secs(2) {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
    } else {
        for _ in 0..if searching { 30 } else { 10 } {
            let _ = events.next().await;
        }
    }
    drop(events);
    let left = Instant::now();
    while metric(client, addr, "himap_live_plans").await > 0.0
        || metric(client, addr, "himap_searches_running").await > 0.0
    {
        assert!(left.elapsed() < Duration::from_secs(30), "{mode}: the plan outlived its client");
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    left.elapsed().as_secs_f64()
}

#[tokio::main(flavor = "current_thread")]
async fn main() {
    let o = parse_args();
    let server = Server::start(&[
        ("HIMAP_PLANS__MAX_RETAINED", o.retained.to_string()),
        ("HIMAP_LIMITS__MAX_LIVE_PLANS", (o.concurrency + 2).to_string()),
        ("HIMAP_LIMITS__SEARCH_SECONDS", "3".to_string()),
    ]);
    let addr = server.addr.clone();
    let client = reqwest::Client::builder().no_proxy().build().expect("client");
    // HTTP/2 caps the streams of one connection: a pool of channels, each
    // far below hyper's default of 200 streams.
    let grpc_addr = server.grpc_addr.clone().expect("the server's gRPC address");
    let mut channels = Vec::new();
    for _ in 0..(o.concurrency / 50 + 1) {
        let endpoint = tonic::transport::Endpoint::from_shared(format!("http://{grpc_addr}")).expect("an address");
        channels.push(endpoint.connect().await.expect("the gRPC channel connects"));
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let start_rss = server.rss_mib();
    println!(
        "soak: {} plans, concurrency {}, max_retained {}, {}",
        o.plans,
        o.concurrency,
        o.retained,
        if o.grpc { "half the plans over gRPC" } else { "HTTP only" }
    );
    println!("plans_done\tseconds\trss_mib\tsearches_running");
    println!("0\t0.0\t{start_rss:.1}\t0");
    let next = Arc::new(AtomicUsize::new(0));
    let done = Arc::new(AtomicUsize::new(0));
    let ids = Arc::new(std::sync::Mutex::new(Vec::new()));
    let started = Instant::now();
    let deadline = started + Duration::from_secs_f64(o.max_seconds);
    let mut tasks = Vec::new();
    for worker in 0..o.concurrency {
        let (client, next, done, ids) = (client.clone(), next.clone(), done.clone(), ids.clone());
        let channel = channels[worker % channels.len()].clone();
        let grpc = o.grpc;
        let url = format!("http://{addr}/plan");
        tasks.push(tokio::spawn(async move {
            loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= o.plans || Instant::now() >= deadline {
                    return;
                }
                if let Some(id) = run_one(&client, &url, &channel, job(i, grpc)).await {
                    ids.lock().unwrap().push(id);
                }
                done.fetch_add(1, Ordering::SeqCst);
            }
        }));
    }
    let mut peak = start_rss;
    let mut reported = 0;
    while tasks.iter().any(|t| !t.is_finished()) {
        tokio::time::sleep(Duration::from_millis(200)).await;
        let n = done.load(Ordering::SeqCst);
        let rss = server.rss_mib();
        peak = peak.max(rss);
        if n >= reported + 100 {
            reported = n - n % 100;
            let searching = metric(&client, &addr, "himap_searches_running").await;
            println!("{n}\t{:.1}\t{rss:.1}\t{searching}", started.elapsed().as_secs_f64());
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let finished = done.load(Ordering::SeqCst);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let end_rss = server.rss_mib();
    // The clients' idle keep-alive connections hold the server's buffers for
    // each of them: closed, what stays is what the plans left.
    drop((channels, client));
    let client = reqwest::Client::builder().no_proxy().build().expect("client");
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let closed_rss = server.rss_mib();
    // The retained documents: the plans still retrievable (at most max_retained,
    // newest last), of every client kind, as their JSON documents.
    let ids = ids.lock().unwrap().clone();
    let mut retained_bytes = 0usize;
    let mut retained = 0usize;
    for id in ids.iter().rev().take(o.retained) {
        let r = client.get(format!("http://{addr}/plans/{id}")).send().await.unwrap();
        if r.status() == 200 {
            retained += 1;
            retained_bytes += r.bytes().await.unwrap().len();
        }
    }
    // Every plan is retained: scale the sample to the cap.
    let per_doc = retained_bytes as f64 / retained.max(1) as f64;
    let docs_mib = per_doc * o.retained.min(finished) as f64 / (1 << 20) as f64;
    let bound = 1.5 * start_rss + docs_mib;
    println!(
        "\n{finished} plans in {wall:.0} s; RSS start {start_rss:.1} MiB, end {end_rss:.1} MiB \
         ({closed_rss:.1} MiB once the clients' connections closed), peak {peak:.1} MiB; \
         retained documents ~{docs_mib:.1} MiB ({per_doc:.0} bytes per JSON document over {retained} sampled); \
         bound 1.5 x start + documents = {bound:.1} MiB"
    );
    for (series, label) in [
        ("himap_searches_total{kind=\"whole\",result=\"timeout\"}", "whole searches at their time budget"),
        ("himap_searches_total{kind=\"whole\",result=\"memory\"}", "whole searches at their memory budget"),
        ("himap_searches_total{kind=\"whole\",result=\"found\"}", "whole searches that found a plan"),
        ("himap_searches_total{kind=\"fallback\",result=\"found\"}", "fallbacks that found a plan"),
        ("himap_searches_total{kind=\"fallback\",result=\"timeout\"}", "fallbacks at their time budget"),
        ("himap_searches_total{kind=\"fallback\",result=\"postponed\"}", "fallbacks postponed (pool full)"),
    ] {
        println!("{label}: {}", metric(&client, &addr, series).await);
    }
    println!("\nmode\tcancellation latency (s): client gone -> no live plan and no running search");
    for mode in MODES {
        let s = cancellation_latency(&client, &addr, mode).await;
        println!("{mode}\t{s:.3}");
    }
    // The bound is on what the plans leave: the RSS once the clients'
    // connections (whose buffers are the clients', not the plans') closed.
    // Checked last, so that a run that misses it still prints every figure.
    assert!(
        closed_rss <= bound,
        "RSS {closed_rss:.1} MiB once the connections closed, over the bound 1.5 x start + documents = {bound:.1} MiB"
    );
}
