//! gRPC against SSE for the same plans, side by side in one run: `himap
//! serve` (the release binary, a child process on loopback) plans the same
//! request, with the same seed, once per transport per round, the rounds
//! alternating which goes first. Each client reaches the server through a
//! counting TCP proxy, so the bytes are what crossed the wire (headers and
//! framing included); a client decodes every step as a controller would
//! (SSE: the event, then its JSON; gRPC: the protobuf message).
//!
//! ```text
//! cargo bench --bench grpc_vs_sse -- [--rounds 3] [--mode pibt]
//! ```
//!
//! Plans: 64 agents on room-64-64-8 and 1 000 robots on
//! warehouse-20-40-10-2-1 (321 x 123), starts and goals drawn from the free
//! cells with a fixed seed. Per plan and transport: bytes per step, the mean
//! and p99 time between step messages at the client, and the whole stream's
//! time from the request to its last message.

#[path = "common/server.rs"]
mod server;

use eventsource_stream::Eventsource;
use futures_util::StreamExt;
use himap::core::formats::map::parse_map;
use himap::planner::eval::quantile;
use himap::service::grpc::pb;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde_json::{json, Value};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

struct Opts {
    rounds: usize,
    mode: String,
}

fn parse_args() -> Opts {
    let mut o = Opts { rounds: 3, mode: "pibt".into() };
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let mut i = 0;
    while i < args.len() {
        let value = || args.get(i + 1).cloned().unwrap_or_else(|| panic!("{} needs a value", args[i]));
        match args[i].as_str() {
            "--rounds" => o.rounds = value().parse().expect("--rounds is a count"),
            "--mode" => o.mode = value(),
            other => panic!("unknown option {other}"),
        }
        i += 2;
    }
    o
}

/// A plan request: `agents` random start/goal pairs on the benchmark map `map`.
fn plan_body(map: &str, agents: usize, mode: &str) -> Value {
    let path = format!("{}/../shared/benchmarks/{map}/agents-0200/000.map", env!("CARGO_MANIFEST_DIR"));
    let path = if std::path::Path::new(&path).exists() {
        path
    } else {
        format!("{}/../shared/benchmarks/{map}/agents-0100/000.map", env!("CARGO_MANIFEST_DIR"))
    };
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let grid = parse_map(&text).expect("a MovingAI map");
    let mut free: Vec<_> = grid.passable_cells().map(|c| grid.coord(c)).collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(26);
    free.shuffle(&mut rng);
    let goals: Vec<_> = free[agents..2 * agents].to_vec();
    let agents: Vec<Value> = free[..agents]
        .iter()
        .zip(&goals)
        .map(|(s, g)| json!({"start": {"x": s.x, "y": s.y}, "goal": {"x": g.x, "y": g.y}}))
        .collect();
    json!({"map": {"movingai": text}, "agents": agents, "options": {"mode": mode, "seed": 1}})
}

/// A loopback proxy to `target` that counts the bytes the server sends.
async fn counting_proxy(target: String) -> (String, Arc<AtomicU64>) {
    let listener = TcpListener::bind("127.0.0.1:0").await.expect("a loopback port");
    let addr = listener.local_addr().expect("bound").to_string();
    let down = Arc::new(AtomicU64::new(0));
    let counted = down.clone();
    tokio::spawn(async move {
        while let Ok((client, _)) = listener.accept().await {
            let Ok(server) = TcpStream::connect(&target).await else { continue };
            let (mut client_read, mut client_write) = client.into_split();
            let (mut server_read, mut server_write) = server.into_split();
            tokio::spawn(async move { tokio::io::copy(&mut client_read, &mut server_write).await });
            let counted = counted.clone();
            tokio::spawn(async move {
                let mut buf = vec![0u8; 64 * 1024];
                while let Ok(n) = server_read.read(&mut buf).await {
                    if n == 0 || client_write.write_all(&buf[..n]).await.is_err() {
                        break;
                    }
                    counted.fetch_add(n as u64, Ordering::Relaxed);
                }
            });
        }
    });
    (addr, down)
}

/// One stream as a client saw it.
struct Seen {
    steps: usize,
    bytes: u64,
    /// Arrival of each step message, from the request.
    arrivals: Vec<Duration>,
    total: Duration,
}

async fn over_sse(addr: &str, body: &Value) -> Seen {
    let (proxy, bytes) = counting_proxy(addr.to_owned()).await;
    let client = reqwest::Client::builder().no_proxy().build().expect("client");
    let started = Instant::now();
    let response = client
        .post(format!("http://{proxy}/plan"))
        .header("accept", "text/event-stream")
        .json(body)
        .send()
        .await
        .expect("the SSE request");
    assert!(response.status().is_success(), "SSE: {}", response.status());
    let mut events = response.bytes_stream().eventsource();
    let mut arrivals = Vec::new();
    while let Some(event) = events.next().await {
        let event = event.expect("an SSE event");
        // Decoded as a controller would: the step's JSON into values.
        let data: Value = serde_json::from_str(&event.data).expect("JSON data");
        match event.event.as_str() {
            "step" => {
                assert!(data["positions"].is_array());
                arrivals.push(started.elapsed());
            }
            "done" | "error" => break,
            _ => {}
        }
    }
    let total = started.elapsed();
    tokio::time::sleep(Duration::from_millis(50)).await;
    Seen { steps: arrivals.len(), bytes: bytes.load(Ordering::Relaxed), arrivals, total }
}

async fn over_grpc(addr: &str, request: &pb::PlanRequest) -> Seen {
    let (proxy, bytes) = counting_proxy(addr.to_owned()).await;
    let mut client =
        pb::planner_client::PlannerClient::connect(format!("http://{proxy}")).await.expect("the gRPC client connects");
    // The TCP and HTTP/2 set-up count too, as the SSE client's do.
    let started = Instant::now();
    let mut stream = client.plan(request.clone()).await.expect("the gRPC plan").into_inner();
    let mut arrivals = Vec::new();
    while let Some(message) = stream.message().await.expect("the stream") {
        match message.event {
            Some(pb::plan_event::Event::Step(step)) => {
                assert!(!step.positions.is_empty());
                arrivals.push(started.elapsed());
            }
            Some(pb::plan_event::Event::Done(_) | pb::plan_event::Event::Error(_)) => break,
            _ => {}
        }
    }
    let total = started.elapsed();
    drop(stream);
    tokio::time::sleep(Duration::from_millis(50)).await;
    Seen { steps: arrivals.len(), bytes: bytes.load(Ordering::Relaxed), arrivals, total }
}

/// Times between consecutive step messages, in milliseconds.
fn gaps_ms(seen: &Seen) -> Vec<f64> {
    seen.arrivals.windows(2).map(|w| (w[1] - w[0]).as_secs_f64() * 1e3).collect()
}

fn proto_request(body: &Value) -> pb::PlanRequest {
    let pool = prost_reflect::DescriptorPool::decode(pb::FILE_DESCRIPTOR_SET).expect("descriptors");
    let descriptor = pool.get_message_by_name("himap.v1.PlanRequest").expect("PlanRequest");
    prost_reflect::DynamicMessage::deserialize(descriptor, body.clone())
        .expect("the body fits the proto")
        .transcode_to()
        .expect("a PlanRequest")
}

#[tokio::main]
async fn main() {
    let o = parse_args();
    let server = server::Server::start(&[
        ("HIMAP_SERVER__GRPC_LISTEN", "127.0.0.1:0".into()),
        ("HIMAP_LIMITS__MAX_AGENTS", "1024".into()),
        ("HIMAP_SERVER__BODY_LIMIT_BYTES", (8 << 20).to_string()),
    ]);
    let grpc_addr = server.grpc_addr.clone().expect("the server's gRPC address");
    let plans = [
        ("64 agents, room-64-64-8", plan_body("room-64-64-8", 64, &o.mode)),
        ("1 000 robots, warehouse-20-40-10-2-1", plan_body("warehouse-20-40-10-2-1", 1000, &o.mode)),
    ];
    println!(
        "| plan | transport | steps | bytes / step | ms between steps: mean | p99 | stream s | bytes gRPC / SSE | mean gap gRPC / SSE |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (name, body) in &plans {
        let request = proto_request(body);
        let (mut sse, mut grpc) = (Vec::new(), Vec::new());
        for round in 0..o.rounds {
            if round % 2 == 0 {
                sse.push(over_sse(&server.addr, body).await);
                grpc.push(over_grpc(&grpc_addr, &request).await);
            } else {
                grpc.push(over_grpc(&grpc_addr, &request).await);
                sse.push(over_sse(&server.addr, body).await);
            }
        }
        let summary = |runs: &[Seen]| {
            let steps = runs[0].steps;
            assert!(runs.iter().all(|r| r.steps == steps), "one seed, one plan: the same steps every run");
            let bytes = runs.iter().map(|r| r.bytes as f64 / r.steps as f64).sum::<f64>() / runs.len() as f64;
            let mut gaps: Vec<f64> = runs.iter().flat_map(gaps_ms).collect();
            gaps.sort_by(f64::total_cmp);
            let mean = gaps.iter().sum::<f64>() / gaps.len().max(1) as f64;
            let total = runs.iter().map(|r| r.total.as_secs_f64()).sum::<f64>() / runs.len() as f64;
            (steps, bytes, mean, quantile(&gaps, 0.99), total)
        };
        let (s_steps, s_bytes, s_mean, s_p99, s_total) = summary(&sse);
        let (g_steps, g_bytes, g_mean, g_p99, g_total) = summary(&grpc);
        assert_eq!(s_steps, g_steps, "the same plan over both transports");
        println!("| {name} | SSE | {s_steps} | {s_bytes:.0} | {s_mean:.2} | {s_p99:.2} | {s_total:.2} | | |");
        println!(
            "| {name} | gRPC | {g_steps} | {g_bytes:.0} | {g_mean:.2} | {g_p99:.2} | {g_total:.2} | {:.3} | {:.3} |",
            g_bytes / s_bytes,
            g_mean / s_mean
        );
    }
    println!("\nrounds: {}, mode: {}, server RSS at the end: {:.0} MiB", o.rounds, o.mode, server.rss_mib());
}
