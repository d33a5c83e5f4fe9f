//! `spawn_app`: a real server on an ephemeral loopback port, with a real HTTP
//! client and an SSE parser. Plans run on either the real engine (a random-init
//! model written by the planner's writer) or, for HTTP-level tests only, the
//! deterministic `GreedySource` below: test-only, never shipped, and its steps
//! still pass the server's validator check like any planner's.

use eventsource_stream::{Event, Eventsource};
use futures_util::{Stream, StreamExt};
use himap::core::grid::{Cell, Coord};
use himap::service::plan::plan_request::PlanRequest;
use himap::service::source::{BoxFuture, Finished, ModelInfo, ModelSet, PlanRun, PlanSource, SourceError};
use himap::service::{Application, Settings};
use serde_json::{json, Value};
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::oneshot;

/// Test-only planner: each agent steps down its distance table into a cell that
/// is free now and not yet claimed this step (so it never collides), else waits.
pub struct GreedySource {
    pub models: ModelSet,
    /// Sleep per step, to keep plans alive long enough to observe them.
    pub step_delay: Duration,
    /// Make agent 0 jump two cells at step 2 (to test the server's own check).
    pub faulty: bool,
}

/// The greedy source's one model id.
pub const GREEDY_MODEL: &str = "test-greedy";

/// A model entry for a test source that runs no network: the shape of a
/// random-init file's metadata under `model_id`, with no file.
pub fn test_model(model_id: &str) -> ModelInfo {
    let config = himap::policy::NetConfig::paper(32, 11);
    let meta = himap::policy::ModelFile::random(config, 0, Some(model_id.into())).expect("random model").meta;
    ModelInfo::from_meta(&meta, None, json!({"kind": "test-only source"}))
}

impl GreedySource {
    pub fn new(step_delay: Duration) -> GreedySource {
        GreedySource { models: ModelSet::single(test_model(GREEDY_MODEL)), step_delay, faulty: false }
    }
}

impl PlanSource for GreedySource {
    fn models(&self) -> &ModelSet {
        &self.models
    }

    fn ready(&self) -> bool {
        true
    }

    fn start(&self, request: &PlanRequest, _: &ModelInfo) -> Result<Box<dyn PlanRun>, SourceError> {
        Ok(Box::new(GreedyRun {
            instance: request.instance.clone(),
            current: request.instance.starts().to_vec(),
            delay: self.step_delay,
            faulty: self.faulty,
            t: 0,
            step_limit: request.options.step_limit,
        }))
    }
}

struct GreedyRun {
    instance: himap::core::Instance,
    current: Vec<Cell>,
    delay: Duration,
    faulty: bool,
    t: usize,
    step_limit: usize,
}

impl PlanRun for GreedyRun {
    fn step(&mut self) -> BoxFuture<'_, Result<Vec<Cell>, SourceError>> {
        Box::pin(async move {
            if !self.delay.is_zero() {
                tokio::time::sleep(self.delay).await;
            }
            self.t += 1;
            let grid = self.instance.grid();
            let d = self.instance.distances();
            let occupied: std::collections::HashSet<Cell> = self.current.iter().copied().collect();
            let mut claimed = std::collections::HashSet::new();
            let mut next = self.current.clone();
            for (a, &cur) in self.current.iter().enumerate() {
                let best = grid
                    .neighbors(cur)
                    .filter(|n| d.get(a, *n) < d.get(a, cur) && !occupied.contains(n) && !claimed.contains(n))
                    .min_by_key(|n| d.get(a, *n));
                next[a] = best.unwrap_or(cur);
                claimed.insert(next[a]);
            }
            if self.faulty && self.t == 2 {
                let from = grid.coord(self.current[0]);
                let far = grid.passable_cells().find(|c| !grid.coord(*c).is_move_or_wait(from));
                if let Some(c) = far {
                    next[0] = c;
                }
            }
            self.current = next.clone();
            Ok(next)
        })
    }

    fn finished(&self) -> Option<Finished> {
        Finished::of(&self.current, self.instance.goals(), self.t, self.step_limit)
    }
}

pub struct TestApp {
    pub addr: SocketAddr,
    pub ops_addr: Option<SocketAddr>,
    pub grpc_addr: Option<SocketAddr>,
    pub client: reqwest::Client,
    pub token: Option<String>,
    stop: Option<oneshot::Sender<()>>,
    pub server: Option<tokio::task::JoinHandle<Result<(), himap::service::StartupError>>>,
}

/// Settings for tests: loopback port 0, small limits, quick keep-alives.
pub fn test_settings() -> Settings {
    let mut s = Settings::defaults();
    s.server.listen = "127.0.0.1:0".into();
    s.server.grpc_listen = "127.0.0.1:0".into();
    s.server.keepalive_seconds = 0.5;
    s.limits.max_live_plans = 4;
    s.limits.max_agents = 64;
    s.limits.max_map_side = 64;
    s.server.body_limit_bytes = 64 * 1024;
    s.shutdown.drain_seconds = 5.0;
    // The default store, in a directory of this server's own: a test's
    // sessions are written as a deployed server's are, and no other test's
    // server takes them up.
    s.sessions.data_dir = fresh_data_dir();
    s
}

/// A new, empty directory under the target's scratch space.
pub fn fresh_data_dir() -> std::path::PathBuf {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("sessions").join(uuid::Uuid::new_v4().to_string());
    std::fs::create_dir_all(&dir).expect("a scratch directory");
    dir
}

pub async fn spawn_app(settings: Settings, source: Arc<dyn PlanSource>) -> TestApp {
    let token = (!settings.server.auth_token.is_empty()).then(|| settings.server.auth_token.expose().to_string());
    let app = Application::build_with_source(settings, source).await.expect("the app builds");
    finish_spawn(app, token)
}

/// Runs a built application until the test stops it.
pub fn finish_spawn(app: Application, token: Option<String>) -> TestApp {
    let (addr, ops_addr, grpc_addr) = (app.address(), app.ops_address(), app.grpc_address());
    let (tx, rx) = oneshot::channel::<()>();
    let server = tokio::spawn(app.run_until_stopped(async move {
        let _ = rx.await;
    }));
    let client = reqwest::Client::builder().no_proxy().timeout(Duration::from_secs(60)).build().expect("client");
    TestApp { addr, ops_addr, grpc_addr, client, token, stop: Some(tx), server: Some(server) }
}

pub async fn spawn_greedy(configure: impl FnOnce(&mut Settings), delay: Duration) -> TestApp {
    let mut s = test_settings();
    configure(&mut s);
    spawn_app(s, Arc::new(GreedySource::new(delay))).await
}

/// The server a lifecycle test (drain, deadline, keep-alive, cancellation)
/// runs on: the greedy source, whose steps only sleep, or the real engine
/// (`engine::engine_subject`), whose steps compute: observations, a forward
/// pass, conflict resolution, and stall fallbacks on the search pool.
pub struct Subject {
    pub app: TestApp,
    /// The model and mode its plans are counted under.
    pub model_id: String,
    pub mode: String,
    /// A plan that never gets every agent home, so that it is still live
    /// when the test acts on it.
    pub live_body: Value,
}

impl Subject {
    /// Its `himap_plans_total` series for `outcome`, over HTTP.
    pub fn plans_total(&self, outcome: &str) -> String {
        plans_series(&self.model_id, &self.mode, outcome)
    }

    /// Its `himap_agent_steps_total` series.
    pub fn agent_steps(&self) -> String {
        of_model("himap_agent_steps_total", &self.model_id)
    }
}

/// The greedy source as a [`Subject`].
pub async fn greedy_subject(configure: impl FnOnce(&mut Settings), delay: Duration) -> Subject {
    Subject {
        app: spawn_greedy(configure, delay).await,
        model_id: GREEDY_MODEL.into(),
        mode: himap::planner::DEFAULT_MODE.as_str().into(),
        live_body: never_finishing_body(),
    }
}

/// Polls `GET /readyz` until it fails (the drain has begun); panics after 30 s.
pub async fn wait_until_draining(app: &TestApp) {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    while app.get("/readyz").await.status() != 503 {
        assert!(tokio::time::Instant::now() < deadline, "/readyz still ready 30 s after the stop");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

pub type Events = Pin<Box<dyn Stream<Item = Event> + Send>>;

impl TestApp {
    pub fn url(&self, path: &str) -> String {
        format!("http://{}{}", self.addr, path)
    }

    pub fn ops_url(&self, path: &str) -> String {
        format!("http://{}{}", self.ops_addr.unwrap_or(self.addr), path)
    }

    fn authed(&self, rb: reqwest::RequestBuilder) -> reqwest::RequestBuilder {
        match &self.token {
            Some(t) => rb.bearer_auth(t),
            None => rb,
        }
    }

    pub async fn post_json(&self, body: &Value) -> reqwest::Response {
        self.authed(self.client.post(self.url("/plan")).header("accept", "application/json").json(body))
            .send()
            .await
            .expect("request")
    }

    pub async fn post_raw(&self, body: impl Into<reqwest::Body>) -> reqwest::Response {
        self.authed(
            self.client
                .post(self.url("/plan"))
                .header("content-type", "application/json")
                .header("accept", "application/json")
                .body(body),
        )
        .send()
        .await
        .expect("request")
    }

    /// Posts a plan asking for SSE; returns the response (headers) and its events.
    pub async fn post_sse(&self, body: &Value) -> (reqwest::StatusCode, reqwest::header::HeaderMap, Events) {
        let r = self
            .authed(self.client.post(self.url("/plan")).header("accept", "text/event-stream").json(body))
            .send()
            .await
            .expect("request");
        let (status, headers) = (r.status(), r.headers().clone());
        (status, headers, events(r))
    }

    pub async fn get_sse(&self, path: &str, last_event_id: Option<&str>) -> Events {
        let mut rb = self.authed(self.client.get(self.url(path)).header("accept", "text/event-stream"));
        if let Some(id) = last_event_id {
            rb = rb.header("last-event-id", id);
        }
        events(rb.send().await.expect("request"))
    }

    /// Any method, path, headers and body, with nothing added but the bearer
    /// token (no Content-Type unless given): for the contract tests.
    pub async fn send_raw(
        &self,
        method: &str,
        path: &str,
        headers: &[(&str, &str)],
        body: impl Into<reqwest::Body>,
    ) -> reqwest::Response {
        self.try_send_raw(method, path, headers, body).await.expect("request")
    }

    /// [`TestApp::send_raw`], with a request that gets no answer (the
    /// client's 60 s timeout, a dropped connection) as an error.
    pub async fn try_send_raw(
        &self,
        method: &str,
        path: &str,
        headers: &[(&str, &str)],
        body: impl Into<reqwest::Body>,
    ) -> Result<reqwest::Response, reqwest::Error> {
        let method = reqwest::Method::from_bytes(method.as_bytes()).expect("a method token");
        let mut rb = self.authed(self.client.request(method, self.url(path)));
        for (name, value) in headers {
            rb = rb.header(*name, *value);
        }
        rb.body(body).send().await
    }

    /// `POST /plan` with this Content-Type (or none) and a JSON reply asked for.
    pub async fn post_typed(&self, body: &Value, content_type: Option<&str>) -> reqwest::Response {
        let mut headers = vec![("accept", "application/json")];
        if let Some(ct) = content_type {
            headers.push(("content-type", ct));
        }
        self.send_raw("POST", "/plan", &headers, body.to_string()).await
    }

    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.authed(self.client.get(self.url(path))).send().await.expect("request")
    }

    pub async fn metrics(&self) -> String {
        self.client.get(self.ops_url("/metrics")).send().await.expect("metrics").text().await.expect("text")
    }

    /// The value of one series in /metrics; panics when it is absent.
    pub async fn metric(&self, series: &str) -> f64 {
        metric_value(&self.metrics().await, series)
    }

    /// Polls until `series` is exported and satisfies `pred` (or panics after
    /// `within`): a labelled counter appears only once first counted.
    pub async fn wait_for_metric(&self, series: &str, within: Duration, pred: impl Fn(f64) -> bool) -> f64 {
        poll_until(series, within, pred, || self.metrics()).await
    }

    /// Triggers the shutdown path, as SIGTERM does.
    pub fn trigger_stop(&mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
    }
}

/// The value of one series in a /metrics text, None when it is absent.
pub fn metric_series(text: &str, series: &str) -> Option<f64> {
    text.lines().filter(|l| !l.starts_with('#')).find_map(|l| {
        l.strip_prefix(series).and_then(|rest| rest.strip_prefix(' ')).map(|v| v.trim().parse().unwrap_or(f64::NAN))
    })
}

/// The value of one series in a /metrics text. An absent series panics,
/// naming it: read as 0 it would let every `== 0` check pass once a metric
/// or a label is renamed.
pub fn metric_value(text: &str, series: &str) -> f64 {
    metric_series(text, series).unwrap_or_else(|| panic!("no series `{series}` in the metrics:\n{text}"))
}

/// One series of a sum of outcomes, 0 when it was never counted. Only for a
/// sum the test asserts above zero: a renamed metric then reads as 0 and fails.
pub fn metric_or_zero(text: &str, series: &str) -> f64 {
    metric_series(text, series).unwrap_or(0.0)
}

pub fn events(r: reqwest::Response) -> Events {
    Box::pin(r.bytes_stream().eventsource().filter_map(|e| async move { e.ok() }))
}

/// Reads events until (and including) the final `done` or `error`, bounded in time.
pub async fn collect_events(events: &mut Events) -> Vec<Event> {
    let mut out = Vec::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    while let Ok(Some(e)) = tokio::time::timeout_at(deadline, events.next()).await {
        let last = e.event == "done" || e.event == "error";
        out.push(e);
        if last {
            break;
        }
    }
    out
}

pub fn data(e: &Event) -> Value {
    serde_json::from_str(&e.data).expect("event data is JSON")
}

/// A 10x10 map with a wall in the middle (open at both ends).
pub fn rows_10() -> Vec<String> {
    let mut rows = vec![".........."; 10].into_iter().map(String::from).collect::<Vec<_>>();
    rows[5] = ".@@@@@@@@.".into();
    rows
}

pub fn xy(x: i32, y: i32) -> Value {
    json!({"x": x, "y": y})
}

/// A `{"x": …, "y": …}` position.
pub fn coord(c: &Value) -> Coord {
    Coord::new(c["x"].as_i64().expect("x") as i32, c["y"].as_i64().expect("y") as i32)
}

/// The positions of a `step` event's `positions` array.
pub fn coords(v: &Value) -> Vec<Coord> {
    v.as_array().expect("positions are an array").iter().map(coord).collect()
}

/// Two agents on a 3x2 map, each heading for the other's side: under the greedy
/// source neither ever gives way, so the plan runs until its (long) step limit,
/// which lets tests cancel or shut down a plan that is still live.
pub fn never_finishing_body() -> Value {
    json!({
        "map": {"rows": ["...", "..."]},
        "agents": [
            {"start": {"x": 0, "y": 0}, "goal": {"x": 2, "y": 0}},
            {"start": {"x": 1, "y": 0}, "goal": {"x": 0, "y": 0}}
        ],
        "options": {"step_limit": 2000}
    })
}

/// A plan request: up to 9 agents, each from the left column straight to the
/// right column of its row (rows 0-4 and 6-9; row 5 is the wall).
pub fn plan_body(agents: usize, step_limit: u32) -> Value {
    const ROWS: [i32; 9] = [0, 1, 2, 3, 4, 6, 7, 8, 9];
    assert!(agents <= ROWS.len());
    let agents: Vec<Value> = ROWS[..agents]
        .iter()
        .enumerate()
        .map(|(i, &r)| json!({"id": format!("robot-{i}"), "start": xy(0, r), "goal": xy(9, r)}))
        .collect();
    json!({"map": {"rows": rows_10()}, "agents": agents, "options": {"step_limit": step_limit, "seed": 3}})
}

/// Every status the README documents for an error answer.
pub const DOCUMENTED_ERROR_STATUSES: [u16; 11] = [400, 401, 404, 405, 409, 413, 415, 422, 500, 503, 504];

/// Checks a non-2xx reply against the error contract: a documented status,
/// a JSON body of exactly `{code, message, field}` (code and message
/// non-empty strings, field a string or null), Retry-After on a 503.
/// Returns the status and body, or what is wrong (for proptest to report).
pub async fn contract_error(r: reqwest::Response) -> Result<(u16, Value), String> {
    let status = r.status().as_u16();
    let headers = r.headers().clone();
    let bytes = r.bytes().await.map_err(|e| format!("{status}: body unreadable: {e}"))?;
    let text = String::from_utf8_lossy(&bytes);
    if !DOCUMENTED_ERROR_STATUSES.contains(&status) {
        return Err(format!("undocumented status {status}: {text}"));
    }
    let ct = headers.get("content-type").and_then(|v| v.to_str().ok()).unwrap_or("");
    if !ct.starts_with("application/json") {
        return Err(format!("{status} with content-type `{ct}`: {text}"));
    }
    let body: Value = serde_json::from_slice(&bytes).map_err(|e| format!("{status}: not JSON ({e}): {text}"))?;
    let ok = body.as_object().is_some_and(|o| {
        o.len() == 3
            && o.get("code").and_then(Value::as_str).is_some_and(|c| !c.is_empty())
            && o.get("message").and_then(Value::as_str).is_some_and(|m| !m.is_empty())
            && o.get("field").is_some_and(|f| f.is_null() || f.is_string())
    });
    if !ok {
        return Err(format!("{status}: not exactly {{code, message, field}}: {body}"));
    }
    if status == 503 && !headers.contains_key("retry-after") {
        return Err(format!("503 without Retry-After: {body}"));
    }
    Ok((status, body))
}

/// Reads the metrics text with `read` every 20 ms until `series` is in it
/// and its value satisfies `pred`, and returns that value; panics after
/// `within`, with the last text read.
pub async fn poll_until<F: std::future::Future<Output = String>>(
    series: &str,
    within: Duration,
    pred: impl Fn(f64) -> bool,
    mut read: impl FnMut() -> F,
) -> f64 {
    let deadline = tokio::time::Instant::now() + within;
    loop {
        let text = read().await;
        let value = metric_series(&text, series);
        if let Some(v) = value.filter(|v| pred(*v)) {
            return v;
        }
        assert!(tokio::time::Instant::now() < deadline, "{series} stayed at {value:?} for {within:?}:\n{text}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// One `himap_plans_total` series of a plan asked for over HTTP, its labels
/// in the exposition's order (by name).
pub fn plans_series(model_id: &str, mode: &str, outcome: &str) -> String {
    plans_series_over(model_id, mode, outcome, "http")
}

pub fn plans_series_over(model_id: &str, mode: &str, outcome: &str, transport: &str) -> String {
    format!(
        "himap_plans_total{{mode=\"{mode}\",model_id=\"{model_id}\",outcome=\"{outcome}\",transport=\"{transport}\"}}"
    )
}

/// The `himap_plans_total` series of the greedy source's model, the server's
/// default mode (a request without `options.mode`) and `outcome`, over HTTP.
pub fn plans_total(outcome: &str) -> String {
    plans_series(GREEDY_MODEL, himap::planner::DEFAULT_MODE.as_str(), outcome)
}

/// The same over gRPC.
pub fn grpc_plans_total(outcome: &str) -> String {
    plans_series_over(GREEDY_MODEL, himap::planner::DEFAULT_MODE.as_str(), outcome, "grpc")
}

/// The `himap_plans_rejected_total` series of `reason` over `transport`.
pub fn rejected(reason: &str, transport: &str) -> String {
    format!("himap_plans_rejected_total{{reason=\"{reason}\",transport=\"{transport}\"}}")
}

/// A series of one model: `name{model_id="…"}`.
pub fn of_model(name: &str, model_id: &str) -> String {
    format!("{name}{{model_id=\"{model_id}\"}}")
}
