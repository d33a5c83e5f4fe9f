//! The real planner behind the service: a random-init model (hidden 32, view
//! 11) written with the planner's writer, loaded by `Application::build`; and
//! the binary's start-up and SIGTERM behaviour.

use crate::helpers::*;
use himap::core::{validate, Coord, Solution};
use himap::policy::{ModelFile, NetConfig};
use himap::service::Application;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::Duration;

/// A folder of this test process's own under the system temp dir.
pub fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("himap-service-tests-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("scratch dir");
        d
    })
}

/// The random-init model every engine test uses, and its id.
pub fn model() -> &'static (PathBuf, String) {
    static MODEL: OnceLock<(PathBuf, String)> = OnceLock::new();
    MODEL.get_or_init(|| {
        let file = ModelFile::random(NetConfig::paper(32, 11), 7, None).expect("random model");
        let path = scratch().join("random-h32.safetensors");
        file.save(&path).expect("save");
        (path, file.meta.model_id)
    })
}

pub async fn spawn_engine(configure: impl FnOnce(&mut himap::service::Settings)) -> TestApp {
    let mut s = test_settings();
    s.model.path = model().0.clone();
    s.workers.torch_threads = 1;
    // These tests exercise the model: the paper's mode unless a test says otherwise.
    s.defaults.mode = himap::planner::Mode::Himap;
    configure(&mut s);
    let token = None;
    let app = Application::build(s).await.expect("the app builds with the real engine");
    finish_spawn(app, token)
}

/// The real engine as a [`Subject`]: its live plan in the shielded mode, the
/// model's rows behind PIBT, which falls back to search when it stalls (here
/// LaCAM proves the corridor swap impossible at once: the long search of
/// these tests is a whole-plan one, `limits::a_stream_silent_…`).
pub async fn engine_subject(configure: impl FnOnce(&mut himap::service::Settings)) -> Subject {
    let mode = himap::planner::Mode::Shielded.as_str();
    let mut live_body = unsolvable_fleet_body();
    live_body["options"]["mode"] = mode.into();
    Subject { app: spawn_engine(configure).await, model_id: model().1.clone(), mode: mode.into(), live_body }
}

/// 64 robots (the test settings' most) on a 32 x 33 map: two trade the ends of
/// a corridor walled off from the rest, which no plan can do, and 62 cross
/// the open floor below. The plan runs to its step limit, every step a
/// forward pass over 64 observations and the resolution of their moves:
/// CPU-bound throughout, unlike the greedy source's sleeps.
pub fn unsolvable_fleet_body() -> serde_json::Value {
    const W: i32 = 32;
    let mut rows = vec![".".repeat(W as usize), "@".repeat(W as usize)];
    rows.extend((0..31).map(|_| ".".repeat(W as usize)));
    let mut agents = vec![
        serde_json::json!({"start": xy(0, 0), "goal": xy(W - 1, 0)}),
        serde_json::json!({"start": xy(W - 1, 0), "goal": xy(0, 0)}),
    ];
    agents.extend((0..62).map(|i| {
        let (column, row) = (i % 2, 2 + i / 2);
        serde_json::json!({"start": xy(column, row), "goal": xy(W - 1 - column, 34 - row)})
    }));
    serde_json::json!({"map": {"rows": rows}, "agents": agents, "options": {"step_limit": 2048, "seed": 1}})
}

#[tokio::test]
async fn the_real_engine_streams_a_validator_clean_plan() {
    let app = spawn_engine(|_| {}).await;
    let info: serde_json::Value = app.get("/v1/model").await.json().await.unwrap();
    assert_eq!(info["model_id"], model().1.as_str());
    assert_eq!(info["metadata"]["hidden"], 32);
    let (status, _, mut events) = app.post_sse(&plan_body(8, 40)).await;
    assert_eq!(status, 200);
    let events = collect_events(&mut events).await;
    let done = events.last().unwrap();
    assert_eq!(done.event, "done", "{}", done.data);
    let configs: Vec<Vec<Coord>> =
        events.iter().filter(|e| e.event == "step").map(|e| coords(&data(e)["positions"])).collect();
    let summary = data(done);
    assert_eq!(summary["model_id"], model().1.as_str());
    assert_eq!(summary["steps"], (configs.len() - 1) as u64);
    // Rebuild the instance from the request and check the plan independently.
    let body = plan_body(8, 40);
    let text = format!("type octile\nheight 10\nwidth 10\nmap\n{}\n", rows_10().join("\n"));
    let grid = std::sync::Arc::new(himap::core::formats::map::parse_map(&text).unwrap());
    let pairs: Vec<(Coord, Coord)> =
        body["agents"].as_array().unwrap().iter().map(|a| (coord(&a["start"]), coord(&a["goal"]))).collect();
    let inst = himap::core::Instance::new(grid, &pairs).unwrap();
    let solution = Solution::from_configurations(&configs);
    validate(&inst, &solution).expect("valid plan from the real engine");
    let m = himap::core::PlanMetrics::compute(&inst, &solution, Some(40));
    assert_eq!(summary["sum_of_costs"], m.sum_of_costs);
    assert_eq!(summary["success_rate"], m.success_rate());
    let text = app.metrics().await;
    let batch = |name| metric_value(&text, &of_model(name, &model().1));
    assert!(batch("himap_inference_batch_size_count") >= (configs.len() - 1) as f64);
    assert!(batch("himap_inference_batch_size_sum") > 0.0);
}

#[tokio::test]
async fn concurrent_plans_share_the_engine_and_the_same_seed_gives_the_same_plan() {
    let app = spawn_engine(|s| s.limits.max_live_plans = 8).await;
    let mut handles = Vec::new();
    for _ in 0..4 {
        let (client, url) = (app.client.clone(), app.url("/plan"));
        handles.push(tokio::spawn(async move {
            let r = client.post(url).json(&plan_body(6, 30)).send().await.unwrap();
            assert_eq!(r.status(), 200);
            r.json::<serde_json::Value>().await.unwrap()
        }));
    }
    let mut docs = Vec::new();
    for h in handles {
        docs.push(h.await.unwrap());
    }
    for d in &docs[1..] {
        assert_eq!(d["steps"], docs[0]["steps"], "seed 3 each time: the same plan");
    }
    let text = app.metrics().await;
    assert_eq!(
        metric_or_zero(&text, &plans_series(&model().1, "himap", "solved"))
            + metric_or_zero(&text, &plans_series(&model().1, "himap", "step_limit")),
        4.0,
        "{text}"
    );
}

pub fn serve(env: &[(&str, &str)]) -> std::process::Child {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_himap"));
    cmd.arg("serve")
        .env("HIMAP_SERVER__LISTEN", "127.0.0.1:0")
        .env("HIMAP_SERVER__GRPC_LISTEN", "127.0.0.1:0")
        .env("HIMAP_WORKERS__TORCH_THREADS", "1")
        .env("HIMAP_SESSIONS__DATA_DIR", crate::helpers::fresh_data_dir());
    cmd.env_remove("RUST_LOG");
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().expect("himap serve starts")
}

fn failed_start(model_path: &Path) -> String {
    let child = serve(&[("HIMAP_MODEL__PATH", model_path.to_str().unwrap())]);
    let out = child.wait_with_output().unwrap();
    assert!(!out.status.success(), "start-up must fail for {}", model_path.display());
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `himap serve` as a child process, started with JSON logs, its address read
/// from its `listening` line; killed when dropped.
pub struct ChildServer {
    child: std::process::Child,
    pub addr: String,
    /// The gRPC listener's address, when it has one.
    pub grpc_addr: Option<String>,
    lines: std::sync::mpsc::Receiver<String>,
    client: reqwest::Client,
}

impl ChildServer {
    pub fn start(mut child: std::process::Child) -> ChildServer {
        use std::io::{BufRead, BufReader};
        let stderr = child.stderr.take().expect("stderr piped");
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        let (addr, grpc_addr) = loop {
            if std::time::Instant::now() >= deadline {
                // Not left running (no ChildServer owns it yet to kill it).
                let _ = child.kill();
                let _ = child.wait();
                panic!("the server did not log its address");
            }
            let Ok(line) = lines.recv_timeout(Duration::from_secs(1)) else { continue };
            let v: serde_json::Value = serde_json::from_str(&line).unwrap_or_default();
            if v["fields"]["message"] == "listening" {
                let grpc = v["fields"]["grpc_addr"].as_str().filter(|a| !a.is_empty()).map(str::to_owned);
                break (v["fields"]["addr"].as_str().expect("addr").to_string(), grpc);
            }
        };
        let client = reqwest::Client::builder().no_proxy().build().unwrap();
        ChildServer { child, addr, grpc_addr, lines, client }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    /// The log lines so far.
    pub fn log(&self) -> Vec<String> {
        self.lines.try_iter().collect()
    }

    /// CPU time (user + system) the server has used, from /proc/PID/stat.
    pub fn cpu_seconds(&self) -> f64 {
        let stat = std::fs::read_to_string(format!("/proc/{}/stat", self.pid())).expect("/proc/PID/stat");
        // Fields after the parenthesised command name; utime and stime are the 12th and 13th.
        let rest = &stat[stat.rfind(')').expect("comm") + 2..];
        let f: Vec<&str> = rest.split_whitespace().collect();
        let ticks: f64 = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
        // SAFETY: sysconf has no preconditions.
        ticks / unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64
    }

    /// Resident memory in bytes, from /proc/PID/statm.
    pub fn rss_bytes(&self) -> u64 {
        let statm = std::fs::read_to_string(format!("/proc/{}/statm", self.pid())).expect("/proc/PID/statm");
        let pages: u64 = statm.split_whitespace().nth(1).unwrap().parse().unwrap();
        // SAFETY: sysconf has no preconditions.
        pages * unsafe { libc::sysconf(libc::_SC_PAGESIZE) } as u64
    }

    pub async fn post_sse(&self, body: &serde_json::Value) -> Events {
        let r = self
            .client
            .post(self.url("/plan"))
            .header("accept", "text/event-stream")
            .json(body)
            .send()
            .await
            .expect("the server answers");
        assert_eq!(r.status(), 200);
        events(r)
    }

    pub async fn metrics(&self) -> String {
        self.client.get(self.url("/metrics")).send().await.unwrap().text().await.unwrap()
    }

    pub async fn wait_for_metric(&self, series: &str, within: Duration, pred: impl Fn(f64) -> bool) -> f64 {
        poll_until(series, within, pred, || self.metrics()).await
    }

    pub fn terminate(&self) {
        let status = Command::new("kill").args(["-TERM", &self.pid().to_string()]).status().unwrap();
        assert!(status.success());
    }

    /// Waits for the process to exit; None if it is still running after `within`.
    pub fn wait_exit(&mut self, within: Duration) -> Option<std::process::ExitStatus> {
        let deadline = std::time::Instant::now() + within;
        loop {
            if let Some(code) = self.child.try_wait().unwrap() {
                return Some(code);
            }
            if std::time::Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for ChildServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn a_missing_truncated_or_mismatched_model_ends_start_up() {
    let missing = scratch().join("no-such-model.safetensors");
    let err = failed_start(&missing);
    assert!(err.contains("loading the model") && err.contains("no-such-model"), "{err}");

    let bytes = std::fs::read(&model().0).unwrap();
    let truncated = scratch().join("truncated.safetensors");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let err = failed_start(&truncated);
    assert!(err.contains("truncated.safetensors") && err.contains("not a safetensors file"), "{err}");

    let foreign = scratch().join("foreign.safetensors");
    std::fs::write(&foreign, b"this is not a model at all").unwrap();
    let err = failed_start(&foreign);
    assert!(err.contains("foreign.safetensors"), "{err}");

    // A himap model whose metadata does not match its tensors.
    let mut file = ModelFile::random(NetConfig::paper(32, 11), 1, None).unwrap();
    file.meta.hidden = 64;
    let mismatched = scratch().join("mismatched.safetensors");
    file.save(&mismatched).unwrap();
    let err = failed_start(&mismatched);
    assert!(err.contains("mismatched.safetensors"), "{err}");
}

#[test]
fn sigterm_drains_and_exits_zero() {
    let mut server =
        ChildServer::start(serve(&[("HIMAP_MODEL__PATH", model().0.to_str().unwrap()), ("HIMAP_LOG__FORMAT", "json")]));
    let addr = server.addr.clone();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    let plan_id = rt.block_on(async {
        let client = reqwest::Client::builder().no_proxy().build().unwrap();
        let r = client.get(format!("http://{addr}/readyz")).send().await.unwrap();
        assert_eq!(r.status(), 200);
        let r = client.post(format!("http://{addr}/plan")).json(&plan_body(4, 10)).send().await.unwrap();
        assert_eq!(r.status(), 200);
        let doc: serde_json::Value = r.json().await.unwrap();
        doc["plan_id"].as_str().unwrap().to_string()
    });
    server.terminate();
    let code = server.wait_exit(Duration::from_secs(20)).expect("the server exits after SIGTERM");
    assert!(code.success(), "exit status {code}");
    let lines = server.log();
    assert!(lines.iter().any(|l| l.contains("shutting down")), "{lines:?}");
    // Structured logs: every line of that plan carries its plan id (and the request id).
    let plan_lines: Vec<serde_json::Value> = lines
        .iter()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["span"]["name"] == "plan")
        .collect();
    assert!(plan_lines.len() >= 2, "plan accepted and plan finished: {lines:?}");
    for v in &plan_lines {
        assert_eq!(v["span"]["plan_id"], plan_id.as_str(), "{v}");
        assert!(uuid::Uuid::parse_str(v["span"]["request_id"].as_str().unwrap()).is_ok(), "{v}");
    }
}

/// One request id per request, whichever transport: the client's (a uuid)
/// in the HTTP answer's header, in the gRPC answer's metadata (an error's
/// too), and on the server's log lines of the plan it started.
#[test]
fn request_ids_reach_the_answer_and_the_log_over_both_transports() {
    use himap::service::grpc::pb;
    let mut server =
        ChildServer::start(serve(&[("HIMAP_MODEL__PATH", model().0.to_str().unwrap()), ("HIMAP_LOG__FORMAT", "json")]));
    let (addr, grpc_addr) = (server.addr.clone(), server.grpc_addr.clone().expect("a gRPC listener"));
    let (http_id, grpc_id, error_id) = (
        "11111111-2222-4333-8444-555555555555",
        "66666666-7777-4888-9999-aaaaaaaaaaaa",
        "bbbbbbbb-cccc-4ddd-8eee-ffffffffffff",
    );
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    let (http_plan, grpc_plan) = rt.block_on(async {
        let client = reqwest::Client::builder().no_proxy().build().unwrap();
        let r = client
            .post(format!("http://{addr}/plan"))
            .header("x-request-id", http_id)
            .json(&plan_body(4, 10))
            .send()
            .await
            .unwrap();
        assert_eq!((r.status().as_u16(), r.headers()["x-request-id"].to_str().unwrap()), (200, http_id));
        let doc: serde_json::Value = r.json().await.unwrap();

        let mut grpc = pb::planner_client::PlannerClient::connect(format!("http://{grpc_addr}")).await.unwrap();
        let pool = prost_reflect::DescriptorPool::decode(pb::FILE_DESCRIPTOR_SET).unwrap();
        let descriptor = pool.get_message_by_name("himap.v1.PlanRequest").unwrap();
        let request: pb::PlanRequest =
            prost_reflect::DynamicMessage::deserialize(descriptor, plan_body(4, 10)).unwrap().transcode_to().unwrap();
        let mut call = tonic::Request::new(request);
        call.metadata_mut().insert("x-request-id", grpc_id.parse().unwrap());
        let response = grpc.plan(call).await.expect("accepted");
        assert_eq!(response.metadata().get("x-request-id").unwrap(), grpc_id);
        let grpc_plan = response.metadata().get("x-plan-id").unwrap().to_str().unwrap().to_owned();
        let mut stream = response.into_inner();
        while stream.message().await.expect("the stream").is_some() {}

        let mut call = tonic::Request::new(pb::GetPlanRequest { plan_id: "nope".into() });
        call.metadata_mut().insert("x-request-id", error_id.parse().unwrap());
        let status = grpc.get_plan(call).await.expect_err("not a plan id");
        assert_eq!(status.metadata().get("x-request-id").unwrap(), error_id);
        (doc["plan_id"].as_str().unwrap().to_owned(), grpc_plan)
    });
    // The gRPC connection stays open and its runtime idle (it answers no
    // HTTP/2 ping): the server still exits, after its close grace.
    server.terminate();
    server.wait_exit(Duration::from_secs(20)).expect("the server exits after SIGTERM");
    drop(rt);
    let lines: Vec<serde_json::Value> =
        server.log().iter().filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok()).collect();
    for (plan, id) in [(&http_plan, http_id), (&grpc_plan, grpc_id)] {
        let of_plan: Vec<&serde_json::Value> =
            lines.iter().filter(|v| v["span"]["name"] == "plan" && v["span"]["plan_id"] == plan.as_str()).collect();
        assert!(of_plan.len() >= 2, "plan accepted and finished for {plan}: {lines:?}");
        for v in of_plan {
            assert_eq!(v["span"]["request_id"], id, "{v}");
        }
    }
}

/// Every mode the server offers streams a plan the validator accepts; the
/// search-backed modes bring every agent home on this easy instance.
#[tokio::test]
async fn every_mode_streams_a_validator_clean_plan() {
    let app = spawn_engine(|_| {}).await;
    let text = format!("type octile\nheight 10\nwidth 10\nmap\n{}\n", rows_10().join("\n"));
    let grid = std::sync::Arc::new(himap::core::formats::map::parse_map(&text).unwrap());
    for mode in ["shielded", "himap", "pibt", "lacam", "eecbs"] {
        let mut body = plan_body(8, 100);
        body["options"]["mode"] = mode.into();
        let (status, _, mut events) = app.post_sse(&body).await;
        assert_eq!(status, 200, "{mode}");
        let events = collect_events(&mut events).await;
        assert_eq!(data(&events[0])["mode"], mode);
        let done = events.last().unwrap();
        assert_eq!(done.event, "done", "{mode}: {}", done.data);
        let configs: Vec<Vec<Coord>> =
            events.iter().filter(|e| e.event == "step").map(|e| coords(&data(e)["positions"])).collect();
        let pairs: Vec<(Coord, Coord)> =
            body["agents"].as_array().unwrap().iter().map(|a| (coord(&a["start"]), coord(&a["goal"]))).collect();
        let inst = himap::core::Instance::new(grid.clone(), &pairs).unwrap();
        validate(&inst, &Solution::from_configurations(&configs)).unwrap_or_else(|v| panic!("{mode}: {v}"));
        if mode != "himap" {
            assert_eq!(data(done)["all_agents_success"], true, "{mode}: {}", done.data);
        }
    }
}

#[tokio::test]
async fn the_configured_default_mode_applies_when_a_request_names_none() {
    let app = spawn_engine(|s| s.defaults.mode = himap::planner::Mode::Pibt).await;
    let (status, _, mut events) = app.post_sse(&plan_body(4, 60)).await;
    assert_eq!(status, 200);
    let events = collect_events(&mut events).await;
    assert_eq!(data(&events[0])["mode"], "pibt");
    assert_eq!(events.last().unwrap().event, "done");
}
