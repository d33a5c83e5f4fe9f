//! API fuzz test: thousands of hostile requests against ONE real server (the
//! greedy test source, so a request that does get planned costs
//! microseconds). Bodies are valid requests mutated at random paths (wrong
//! types, arrays for objects, edge numbers as raw JSON text, control
//! characters, repeated and missing keys, deep nesting), or random bytes;
//! content types, methods, paths and `Last-Event-ID` vary too. Every reply
//! must be a 2xx or the error contract (`helpers::contract_error`), and the
//! server must still answer `/healthz` and plan a good request afterwards.
//!
//! Each case runs from a seed of its own, printed with its failure and kept
//! in `fuzz.seeds` beside this file, which every run replays first; a request
//! that goes unanswered is a failing case like any other (with its seed),
//! not a panic that ends the run. `HIMAP_FUZZ_SEED=0x… cargo test --release
//! --test api -- fuzz::` replays one seed alone.

use crate::helpers::*;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};
use serde_json::{json, Value};
use std::time::Duration;

/// Cases per run: enough to hit every mutation on every part of the body
/// many times, and about ten seconds in release on two cores.
const CASES: u32 = 3000;

/// A JSON tree the test can write as text, including what `serde_json::Value`
/// cannot hold: repeated keys and raw number tokens (`1e400`, `-0`, 2^64).
#[derive(Clone, Debug)]
enum J {
    Raw(String),
    Str(String),
    Arr(Vec<J>),
    Obj(Vec<(String, J)>),
}

impl J {
    fn from_value(v: &Value) -> J {
        match v {
            Value::Array(items) => J::Arr(items.iter().map(J::from_value).collect()),
            Value::Object(m) => J::Obj(m.iter().map(|(k, v)| (k.clone(), J::from_value(v))).collect()),
            Value::String(s) => J::Str(s.clone()),
            other => J::Raw(other.to_string()),
        }
    }

    fn write(&self, out: &mut String) {
        match self {
            J::Raw(t) => out.push_str(t),
            J::Str(s) => out.push_str(&Value::String(s.clone()).to_string()),
            J::Arr(items) => {
                out.push('[');
                for (i, item) in items.iter().enumerate() {
                    if i > 0 {
                        out.push(',');
                    }
                    item.write(out);
                }
                out.push(']');
            }
            J::Obj(members) => {
                out.push('{');
                for (i, (k, v)) in members.iter().enumerate() {
                    if i > 0 {
                        out.push(',');
                    }
                    out.push_str(&Value::String(k.clone()).to_string());
                    out.push(':');
                    v.write(out);
                }
                out.push('}');
            }
        }
    }

    /// Every node, depth first, so that a random index picks any part of the body.
    fn count(&self) -> usize {
        1 + match self {
            J::Arr(items) => items.iter().map(J::count).sum(),
            J::Obj(members) => members.iter().map(|(_, v)| v.count()).sum(),
            _ => 0,
        }
    }

    /// The `n`th node in the order of [`J::count`].
    fn nth(&mut self, n: usize) -> &mut J {
        if n == 0 {
            return self;
        }
        let mut n = n - 1;
        let children: Vec<&mut J> = match self {
            J::Arr(items) => items.iter_mut().collect(),
            J::Obj(members) => members.iter_mut().map(|(_, v)| v).collect(),
            _ => Vec::new(),
        };
        for child in children {
            let c = child.count();
            if n < c {
                return child.nth(n);
            }
            n -= c;
        }
        unreachable!("n is below count()")
    }
}

/// Values that break decoders: every JSON type, number edges as raw text,
/// hostile strings, deep nesting on both sides of serde_json's limit of 128.
fn hostile_value() -> impl Strategy<Value = J> {
    let raw = prop::sample::select(vec![
        "null",
        "true",
        "false",
        "0",
        "-0",
        "-1",
        "0.5",
        "1e-46",
        "1e-300",
        "1e300",
        "1e400",
        "-1e400",
        "2147483648",
        "-9223372036854775809",
        "9223372036854775808",
        "18446744073709551615",
        "18446744073709551616",
        "4294967296",
        "64",
        "65",
        "2048",
        "2049",
        "NaN",
        "Infinity",
        "[]",
        "{}",
        "[0, 0]",
        "[null]",
    ])
    .prop_map(|t| J::Raw(t.to_string()));
    let strings = prop_oneof![
        prop::sample::select(vec![
            "",
            "a\u{0}b",
            "line\nbreak",
            "\u{2028}",
            "\u{7f}",
            "shielded",
            "pibt",
            "himap",
            "oracle",
            "....",
            "@@@@",
            "type octile\nheight 4294967295\nwidth 4294967295\nmap\n",
        ])
        .prop_map(str::to_string),
        "\\PC{0,40}",
        "[\\x00-\\x1f]{1,4}",
        (1usize..300).prop_map(|n| "x".repeat(n)),
    ]
    .prop_map(J::Str);
    let deep = prop_oneof![Just(100usize), Just(127), Just(129), Just(1000)]
        .prop_map(|d| J::Raw(format!("{}{}", "[".repeat(d), "]".repeat(d))));
    prop_oneof![4 => raw, 3 => strings, 1 => deep]
}

#[derive(Clone, Debug)]
enum Mutation {
    Replace(usize, J),
    /// An object becomes the array of its values (serde's derive took that for a struct).
    ObjectToArray(usize),
    WrapInArray(usize),
    DeleteKey(usize, usize),
    RepeatKey(usize, usize),
    AddKey(usize, String, J),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let at = any::<usize>();
    prop_oneof![
        4 => (at, hostile_value()).prop_map(|(n, v)| Mutation::Replace(n, v)),
        1 => at.prop_map(Mutation::ObjectToArray),
        1 => at.prop_map(Mutation::WrapInArray),
        2 => (at, any::<usize>()).prop_map(|(n, k)| Mutation::DeleteKey(n, k)),
        2 => (at, any::<usize>()).prop_map(|(n, k)| Mutation::RepeatKey(n, k)),
        1 => (at, prop::sample::select(vec!["colour", "", "map", "x", "\u{0}"]), hostile_value())
            .prop_map(|(n, k, v)| Mutation::AddKey(n, k.to_string(), v)),
    ]
}

fn apply(body: &mut J, m: &Mutation) {
    let total = body.count();
    let node = |n: &usize| n % total;
    match m {
        Mutation::Replace(n, v) => *body.nth(node(n)) = v.clone(),
        Mutation::ObjectToArray(n) => {
            let target = body.nth(node(n));
            if let J::Obj(members) = target {
                *target = J::Arr(members.iter().map(|(_, v)| v.clone()).collect());
            }
        }
        Mutation::WrapInArray(n) => {
            let target = body.nth(node(n));
            *target = J::Arr(vec![target.clone()]);
        }
        Mutation::DeleteKey(n, k) => {
            if let J::Obj(members) = body.nth(node(n)) {
                if !members.is_empty() {
                    members.remove(k % members.len());
                }
            }
        }
        Mutation::RepeatKey(n, k) => {
            if let J::Obj(members) = body.nth(node(n)) {
                if !members.is_empty() {
                    let member = members[k % members.len()].clone();
                    members.push(member);
                }
            }
        }
        Mutation::AddKey(n, key, v) => {
            if let J::Obj(members) = body.nth(node(n)) {
                members.push((key.clone(), v.clone()));
            }
        }
    }
}

/// A small valid request; options present so that mutations reach them.
fn base_body() -> Value {
    json!({
        "map": {"rows": ["......", "..@@..", "......", "......"]},
        "agents": [
            {"id": "a", "start": {"x": 0, "y": 0}, "goal": {"x": 5, "y": 3}},
            {"id": "b", "start": {"x": 5, "y": 0}, "goal": {"x": 0, "y": 3}}
        ],
        "options": {"step_limit": 24, "tau": 1.5, "history": 4, "seed": 9, "prevent_revisit": true,
                    "finished_as_obstacles": false, "mode": "pibt"}
    })
}

#[derive(Clone, Debug)]
enum Body {
    Mutated(Vec<Mutation>),
    Bytes(Vec<u8>),
}

#[derive(Clone, Debug)]
struct Case {
    method: &'static str,
    path: String,
    /// The valid body the mutations start from.
    base: Value,
    content_type: Option<&'static str>,
    accept: Option<&'static str>,
    last_event_id: Option<String>,
    body: Body,
}

fn body() -> impl Strategy<Value = Body> {
    prop_oneof![
        8 => prop::collection::vec(mutation(), 0..4).prop_map(Body::Mutated),
        1 => prop::collection::vec(any::<u8>(), 0..200).prop_map(Body::Bytes),
    ]
}

fn case() -> impl Strategy<Value = Case> {
    let plan_route = (
        prop_oneof![8 => Just("POST"), 1 => prop::sample::select(vec!["GET", "PUT", "DELETE", "PATCH", "OPTIONS", "HEAD"])],
        prop_oneof![
            10 => Just(Some("application/json")),
            1 => Just(Some("application/json; charset=utf-8")),
            1 => Just(None),
            2 => prop::sample::select(vec![
                Some("text/plain"), Some("application/x-www-form-urlencoded"), Some("application/json; charset=latin1"),
                Some("multipart/form-data; boundary=x"), Some("APPLICATION/JSON"), Some("application/jsonx"),
            ]),
        ],
        prop::sample::select(vec![None, Some("application/json"), Some("text/event-stream"), Some("*/*")]),
        body(),
    )
        .prop_map(|(method, content_type, accept, body)| Case {
            method,
            path: "/plan".into(),
            base: base_body(),
            content_type,
            accept,
            last_event_id: None,
            body,
        });
    let other_route = (
        prop::sample::select(vec!["GET", "POST", "PUT", "DELETE", "HEAD", "OPTIONS"]),
        prop_oneof![
            prop::sample::select(vec![
                "/plans/00000000-0000-0000-0000-000000000000".to_string(),
                "/plans/not-a-uuid".into(),
                "/plans/%FF%00".into(),
                "/plans/".into(),
                "/plans".into(),
                "/v1/model".into(),
                "/healthz".into(),
                "/readyz".into(),
                "/metrics".into(),
                "/nope".into(),
                "/plan/extra".into(),
                "//plan".into(),
            ]),
            "/plans/[a-zA-Z0-9%._~-]{0,40}",
        ],
        prop::option::of(prop_oneof![
            Just("5".to_string()),
            "\\PC{0,12}",
            Just("-1".into()),
            Just("99999999999".into())
        ]),
        prop::sample::select(vec![None, Some("text/event-stream")]),
    )
        .prop_map(|(method, path, last_event_id, accept)| Case {
            method,
            path,
            base: Value::Null,
            content_type: None,
            accept,
            last_event_id,
            body: Body::Bytes(Vec::new()),
        });
    prop_oneof![6 => plan_route, 1 => other_route]
}

fn body_bytes(base: &Value, body: &Body) -> Vec<u8> {
    match body {
        Body::Bytes(b) => b.clone(),
        Body::Mutated(mutations) => {
            let mut tree = J::from_value(base);
            for m in mutations {
                apply(&mut tree, m);
            }
            let mut out = String::new();
            tree.write(&mut out);
            out.into_bytes()
        }
    }
}

/// Sends one case and checks the reply (a 2xx stream is read to its end);
/// returns its status.
async fn check(app: &TestApp, case: &Case) -> Result<u16, String> {
    let mut headers: Vec<(&str, &str)> = Vec::new();
    if let Some(ct) = case.content_type {
        headers.push(("content-type", ct));
    }
    if let Some(a) = case.accept {
        headers.push(("accept", a));
    }
    if let Some(id) = &case.last_event_id {
        // A value reqwest cannot send as a header is not a case.
        if reqwest::header::HeaderValue::from_str(id).is_ok() {
            headers.push(("last-event-id", id.as_str()));
        }
    }
    let reply = app
        .try_send_raw(case.method, &case.path, &headers, body_bytes(&case.base, &case.body))
        .await
        .map_err(|e| format!("no answer: {e}"))?;
    let status = reply.status().as_u16();
    if status == 201 && case.path == "/sessions" {
        // A session that got through: end it, so the next ones find room.
        let created: Value = reply.json().await.map_err(|e| format!("201 without a JSON state: {e}"))?;
        let id = created["id"].as_str().ok_or(format!("201 without an id: {created}"))?;
        let ended = app
            .try_send_raw("DELETE", &format!("/sessions/{id}"), &[], "")
            .await
            .map_err(|e| format!("ending a fuzzed session: no answer: {e}"))?
            .status()
            .as_u16();
        return (ended == 200).then_some(status).ok_or(format!("ending a fuzzed session: {ended}"));
    }
    if reply.status().is_success() {
        let read = tokio::time::timeout(Duration::from_secs(20), reply.bytes()).await;
        return match read {
            Ok(Ok(_)) => Ok(status),
            Ok(Err(e)) => Err(format!("2xx body broke off: {e}")),
            Err(_) => Err("2xx body did not end within 20 s".into()),
        };
    }
    if case.method == "HEAD" {
        // No body to check on HEAD; the status must still be documented.
        return DOCUMENTED_ERROR_STATUSES.contains(&status).then_some(status).ok_or(format!("HEAD: status {status}"));
    }
    contract_error(reply).await.map(|(status, _)| status)
}

/// Where the seeds of failed cases are kept: `NAME 0xSEED` a line.
const KEPT_SEEDS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/api/fuzz.seeds");

/// Failing cases reported (and kept) before a run stops.
const MOST_FAILURES: usize = 5;

/// A 64-bit seed spread over the 32 bytes ChaCha takes (splitmix64).
fn rng_of(seed: u64) -> TestRng {
    let mut state = seed;
    let mut bytes = Vec::with_capacity(32);
    for _ in 0..4 {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d4_049b_b133_111b);
        bytes.extend_from_slice(&(z ^ (z >> 31)).to_le_bytes());
    }
    TestRng::from_seed(RngAlgorithm::ChaCha, &bytes)
}

fn parse_seed(text: &str) -> Option<u64> {
    u64::from_str_radix(text.trim().trim_start_matches("0x"), 16).ok()
}

/// The seeds `name` runs: `HIMAP_FUZZ_SEED` alone when set; else the kept
/// seeds of `name`, then `cases` fresh ones from a base seed printed here.
fn seeds(name: &str, cases: u32) -> Vec<u64> {
    if let Some(seed) = std::env::var("HIMAP_FUZZ_SEED").ok().and_then(|s| parse_seed(&s)) {
        return vec![seed];
    }
    let kept = std::fs::read_to_string(KEPT_SEEDS).unwrap_or_default();
    let mut seeds: Vec<u64> = kept
        .lines()
        .filter_map(|l| l.split_once(' ').filter(|(n, _)| *n == name).and_then(|(_, seed)| parse_seed(seed)))
        .collect();
    let clock = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
    let base = clock ^ ((std::process::id() as u64) << 32);
    eprintln!("{name}: {} kept seeds, then {cases} cases from base seed {base:#018x}", seeds.len());
    seeds.extend((0..cases as u64).map(|i| base.wrapping_add(i.wrapping_mul(0x9e37_79b9_7f4a_7c15))));
    seeds
}

/// Runs one case of `strategy` per seed of `name` through `test` (each
/// shrunk on failure); returns the statuses seen, or panics naming every
/// failing case's seed after keeping the new ones in [`KEPT_SEEDS`].
fn run_seeded<S: Strategy>(
    name: &str,
    cases: u32,
    strategy: &S,
    test: impl Fn(S::Value) -> Result<u16, String>,
) -> std::collections::BTreeMap<u16, usize> {
    // Shrinking re-sends requests; one that hangs costs a client timeout each time.
    let config = Config { cases: 1, failure_persistence: None, max_shrink_time: 120_000, ..Config::default() };
    let seen = std::cell::RefCell::new(std::collections::BTreeMap::<u16, usize>::new());
    let mut failures = Vec::new();
    for seed in seeds(name, cases) {
        let mut runner = TestRunner::new_with_rng(config.clone(), rng_of(seed));
        let result = runner.run(strategy, |case| {
            let status = test(case).map_err(TestCaseError::fail)?;
            *seen.borrow_mut().entry(status).or_default() += 1;
            Ok(())
        });
        if let Err(e) = result {
            eprintln!("{name}: case seed {seed:#018x} failed: {e}");
            failures.push((seed, e.to_string()));
            if failures.len() == MOST_FAILURES {
                break;
            }
        }
    }
    if failures.is_empty() {
        return seen.into_inner();
    }
    let kept = std::fs::read_to_string(KEPT_SEEDS).unwrap_or_default();
    let new: String = failures
        .iter()
        .map(|(seed, _)| format!("{name} {seed:#018x}\n"))
        .filter(|line| !kept.lines().any(|k| format!("{k}\n") == *line))
        .collect();
    if !new.is_empty() {
        use std::io::Write;
        let file = std::fs::OpenOptions::new().append(true).create(true).open(KEPT_SEEDS);
        if let Err(e) = file.and_then(|mut f| f.write_all(new.as_bytes())) {
            eprintln!("could not keep the seeds in {KEPT_SEEDS}: {e}");
        }
    }
    let report: Vec<String> =
        failures.iter().map(|(seed, e)| format!("seed {seed:#018x} (HIMAP_FUZZ_SEED={seed:#x}): {e}")).collect();
    panic!("{name}: {} failing cases, seeds kept in {KEPT_SEEDS}:\n{}", failures.len(), report.join("\n"));
}

#[test]
fn hostile_requests_get_a_2xx_or_the_error_contract() {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().expect("runtime");
    let app = rt.block_on(spawn_greedy(
        |s| {
            // Cheap plans: whatever a mutation lets through ends within a few hundred steps.
            s.limits.max_step_limit = 256;
            s.limits.max_live_plans = 8;
        },
        Duration::ZERO,
    ));
    let started = std::time::Instant::now();
    let seen = run_seeded("hostile_requests", CASES, &case(), |case| rt.block_on(check(&app, &case)));
    eprintln!("{CASES} fuzz cases in {:.1} s, by status: {seen:?}", started.elapsed().as_secs_f64());
    // The generator reaches every class of answer, so a passing run means something
    // (a single replayed seed cannot, and is not held to it).
    let replaying_one = std::env::var_os("HIMAP_FUZZ_SEED").is_some();
    for status in [200, 400, 404, 405, 415, 422].into_iter().filter(|_| !replaying_one) {
        assert!(seen.contains_key(&status), "no case answered {status}: {seen:?}");
    }

    // Still serving: alive, and a good plan is planned to the end.
    rt.block_on(async {
        assert_eq!(app.get("/healthz").await.status(), 200);
        let r = app.post_json(&plan_body(4, 30)).await;
        assert_eq!(r.status(), 200);
        let doc: Value = r.json().await.expect("a plan document");
        assert_eq!(doc["summary"]["outcome"], "solved", "{doc}");
    });
}

/// Valid session bodies to mutate: a create, and a command of each kind for
/// the live session `id`.
fn session_bases(id: &str) -> Vec<(String, Value)> {
    let map = json!({"rows": ["......", "..@@..", "......", "......"]});
    vec![
        (
            "/sessions".into(),
            json!({
                "map": map,
                "robots": [{"id": "a", "at": {"x": 0, "y": 0}}, {"id": "b", "at": {"x": 5, "y": 0}}],
                "tasks": [{"errands": [{"x": 5, "y": 3}, {"x": 0, "y": 3}]}],
                "options": {"mode": "pibt", "step_seconds": 0.05, "clock": "fast", "horizon": 50, "seed": 1, "start_paused": false}
            }),
        ),
        (
            format!("/sessions/{id}/goals"),
            json!({"goals": [{"robot": "a", "goal": {"x": 5, "y": 3}}, {"robot": "b", "goal": null}]}),
        ),
        (
            format!("/sessions/{id}/tasks"),
            json!({"tasks": [{"errands": [{"x": 1, "y": 2}]}, {"errands": [{"x": 4, "y": 0}, {"x": 0, "y": 2}]}]}),
        ),
        (
            format!("/sessions/{id}/positions"),
            json!({"positions": [{"robot": "a", "at": {"x": 0, "y": 1}, "moved_by_hand": true}]}),
        ),
    ]
}

/// The session routes under the same fire: mutated creates and commands to
/// one live session. Every reply is a 2xx or the contract, and afterwards the
/// live session still runs and takes a good command.
#[test]
fn hostile_session_requests_get_a_2xx_or_the_error_contract() {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().expect("runtime");
    let app = rt.block_on(spawn_greedy(|s| s.sessions.idle_timeout_seconds = 0.0, Duration::ZERO));
    let live = json!({"map": {"rows": ["......", "..@@..", "......", "......"]},
        "robots": [{"id": "a", "at": {"x": 0, "y": 0}}, {"id": "b", "at": {"x": 5, "y": 0}}],
        "options": {"step_seconds": 0.02}});
    let id = rt.block_on(async {
        let r = app.send_raw("POST", "/sessions", &[("content-type", "application/json")], live.to_string()).await;
        assert_eq!(r.status(), 201);
        r.json::<Value>().await.expect("state")["id"].as_str().expect("id").to_owned()
    });
    let bases = session_bases(&id);
    let cases = (prop::sample::select(bases), body()).prop_map(|((path, base), body)| Case {
        method: "POST",
        path,
        base,
        content_type: Some("application/json"),
        accept: None,
        last_event_id: None,
        body,
    });
    let seen = run_seeded("hostile_session_requests", CASES / 2, &cases, |case| rt.block_on(check(&app, &case)));
    eprintln!("session fuzz cases by status: {seen:?}");
    let replaying_one = std::env::var_os("HIMAP_FUZZ_SEED").is_some();
    for status in [200, 201, 400, 422].into_iter().filter(|_| !replaying_one) {
        assert!(seen.contains_key(&status), "no case answered {status}: {seen:?}");
    }
    rt.block_on(async {
        let state: Value = app.get(&format!("/sessions/{id}")).await.json().await.expect("state");
        assert_eq!(state["status"], "running", "{state}");
        let goal = json!({"goals": [{"robot": "a", "goal": null}]});
        let r = app
            .send_raw(
                "POST",
                &format!("/sessions/{id}/goals"),
                &[("content-type", "application/json")],
                goal.to_string(),
            )
            .await;
        assert_eq!(r.status(), 200);
    });
}
