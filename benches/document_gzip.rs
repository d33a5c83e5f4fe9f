//! The bytes of a finished plan document, plain and gzip-encoded, as a client
//! receives `GET /plans/{id}` from `himap serve` (the release binary, a
//! child process on loopback): the warehouse-10-20-10-2-2 instance
//! `agents-0800/000` (800 robots), planned once in the default mode.
//!
//! ```text
//! cargo bench --bench document_gzip -- [--mode shielded] [--case 000]
//! ```
//!
//! Bytes are the body as it crossed the wire (reqwest without its gzip
//! feature does not decode it); the gzip body is decoded and compared with
//! the plain one, and each fetch is timed (median of 5).

#[path = "common/server.rs"]
mod server;

#[path = "../tests/common/mod.rs"]
#[allow(dead_code)]
mod common;

use serde_json::{json, Value};
use std::io::Read;
use std::time::Instant;

fn arg(name: &str, default: &str) -> String {
    let args: Vec<String> = std::env::args().collect();
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1).cloned()).unwrap_or_else(|| default.to_owned())
}

async fn fetch(client: &reqwest::Client, url: &str, gzip: bool) -> (Vec<u8>, f64) {
    let mut times = Vec::new();
    let mut body = Vec::new();
    for _ in 0..5 {
        let mut request = client.get(url);
        if gzip {
            request = request.header("accept-encoding", "gzip");
        }
        let started = Instant::now();
        let response = request.send().await.expect("the document");
        assert_eq!(response.status(), 200);
        assert_eq!(response.headers().get("content-encoding").is_some(), gzip, "encoded only when asked");
        body = response.bytes().await.expect("its body").to_vec();
        times.push(started.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    (body, times[2])
}

#[tokio::main(flavor = "current_thread")]
async fn main() {
    let mode = arg("--mode", "shielded");
    let case = arg("--case", "000");
    let dir = common::shared_benchmark("warehouse-10-20-10-2-2").expect("the shared benchmark").join("agents-0800");
    let body = common::instance_body(&dir, &case, json!({"mode": mode, "seed": 1}));
    let server = server::Server::start(&[]);
    let client = reqwest::Client::builder().no_proxy().build().expect("client");
    let planned = Instant::now();
    let response = client
        .post(format!("http://{}/plan", server.addr))
        .header("accept", "application/json")
        .json(&body)
        .send()
        .await
        .expect("the plan");
    assert_eq!(response.status(), 200, "{}", response.text().await.unwrap_or_default());
    let doc: Value = response.json().await.expect("the plan document");
    let planned = planned.elapsed().as_secs_f64();
    let url = format!("http://{}/plans/{}", server.addr, doc["plan_id"].as_str().expect("plan_id"));
    let (plain, plain_ms) = fetch(&client, &url, false).await;
    let (zipped, zipped_ms) = fetch(&client, &url, true).await;
    let mut unzipped = Vec::new();
    flate2::read::GzDecoder::new(&zipped[..]).read_to_end(&mut unzipped).expect("gzip");
    assert_eq!(unzipped, plain, "the same document");
    println!(
        "warehouse-10-20-10-2-2 agents-0800/{case}, mode {mode}: {} steps, planned in {planned:.1} s",
        doc["steps"].as_array().map_or(0, Vec::len)
    );
    println!("| encoding | bytes | fetch ms (median of 5) |\n|---|---|---|");
    println!("| identity | {} | {plain_ms:.1} |", plain.len());
    println!("| gzip | {} | {zipped_ms:.1} |", zipped.len());
    println!("gzip / plain: {:.3}", zipped.len() as f64 / plain.len() as f64);
}
