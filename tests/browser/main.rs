//! The viewer in a real browser: headless Chromium (Debian's `chromium`;
//! `scripts/setup.sh` installs it) against a real server on a loopback port.
//! Each test drives the page as a person would (fill the start page's form,
//! press the button), waits until the page has drawn the plan's last step,
//! then checks from the page's own state (`window.__viewer`) that every
//! robot is drawn where the server's last step put it, and from a
//! screenshot that those pixels have the robot's colour.
//!
//! Without Chromium the tests fail under CI (`CI` set) and skip with a
//! message elsewhere. Run alone: `cargo test --release --test browser`.
//! `--ignored` runs the screenshots for the README and the frame-rate
//! measurement (both need ../shared/benchmarks).

mod cdp;
#[path = "../common/mod.rs"]
#[allow(dead_code)]
mod common;
#[path = "../api/helpers.rs"]
#[allow(dead_code)]
mod helpers;
mod page;

use cdp::{find_chromium, Browser};
use helpers::{finish_spawn, spawn_app, test_settings, GreedySource, TestApp};
use himap::service::{Application, Settings};
use page::{check_drawn, submit, AgentsChoice, Form, MapChoice};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// The browser window: room for a 170x84 warehouse at 7 px a cell.
pub const WINDOW: (u32, u32) = (1280, 800);

/// Chromium, or None (with a message) outside CI when it is not installed.
fn browser() -> Option<Browser> {
    browser_sized(WINDOW)
}

fn browser_sized((width, height): (u32, u32)) -> Option<Browser> {
    let Some(chromium) = find_chromium() else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI is set but Chromium is missing: run scripts/setup.sh (apt-get install chromium) or set HIMAP_CHROMIUM"
        );
        eprintln!("chromium not found (PATH or HIMAP_CHROMIUM): browser test skipped; scripts/setup.sh installs it");
        return None;
    };
    Some(Browser::launch(&chromium, width, height).expect("headless Chromium starts"))
}

pub fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// The real engine with the shipped model, on loopback port 0.
pub async fn spawn_real(configure: impl FnOnce(&mut Settings)) -> TestApp {
    let mut s = test_settings();
    s.model.path = repo("models/himap-default.safetensors");
    configure(&mut s);
    let token = (!s.server.auth_token.is_empty()).then(|| s.server.auth_token.expose().to_string());
    let app = Application::build(s).await.expect("the app builds with the shipped model");
    finish_spawn(app, token)
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().expect("runtime")
}

#[test]
fn a_plan_submitted_from_the_start_page_is_drawn_where_the_stream_left_it() {
    let Some(browser) = browser() else { return };
    let rt = runtime();
    let app = rt.block_on(spawn_real(|_| {}));
    let page = browser.new_page().expect("a tab");
    page.navigate(&app.url("/")).expect("the start page loads");
    page.wait_for("window.__start && window.__start.ready", Duration::from_secs(20)).expect("start page ready");
    let form = Form { map: MapChoice::Example, agents: AgentsChoice::Scenario, mode: "pibt", step_limit: None };
    let plan_id = submit(&page, &form).expect("the plan runs to its end in the page");
    assert_eq!(page.eval("window.__viewer.source").expect("eval"), "stream");
    assert_eq!(page.eval("location.pathname").expect("eval"), format!("/plans/{plan_id}/view"));
    let doc = check_drawn(&rt, &app, &page, &plan_id, "demo").expect("drawn where the stream left it");
    assert_eq!(doc["summary"]["all_agents_success"], true);
    // The summary panel shows the plan's figures.
    let summary = page.eval("document.getElementById('summary-list').textContent").expect("eval");
    let makespan = doc["summary"]["makespan"].to_string();
    assert!(summary.as_str().is_some_and(|s| s.contains("solved") && s.contains(&makespan)), "{summary}");
}

#[test]
fn with_a_token_the_page_asks_for_it_then_plans_a_pasted_map_with_random_agents() {
    let Some(browser) = browser() else { return };
    let rt = runtime();
    let app = rt.block_on(spawn_real(|s| s.server.auth_token = himap::service::config::Secret::new("viewer-secret")));
    let page = browser.new_page().expect("a tab");
    page.navigate(&app.url("/")).expect("the page loads without the token");
    page.wait_for("window.__start && window.__start.ready", Duration::from_secs(20)).expect("start page ready");
    let listed = page.eval("window.__start.listError").expect("eval");
    assert!(listed.as_str().is_some_and(|m| m.contains("bearer token")), "the list says it needs the token: {listed}");

    let map = page::generated_map(24, 0.2, 5);
    let form = Form { map: MapChoice::Paste(map), agents: AgentsChoice::Random(30, 7), mode: "pibt", step_limit: None };
    let refused = submit(&page, &form).expect_err("no token: refused");
    assert!(refused.contains("bearer token"), "{refused}");

    page.eval("(() => { const t = document.getElementById('token'); t.value = 'viewer-secret'; t.dispatchEvent(new Event('change')); })()")
        .expect("typing the token");
    let plan_id = submit(&page, &form).expect("with the token the plan runs");
    let doc = check_drawn(&rt, &app, &page, &plan_id, "random-agents").expect("drawn where the stream left it");
    assert_eq!(doc["accepted"]["agent_ids"].as_array().map(Vec::len), Some(30));
}

#[test]
fn the_view_page_of_a_running_plan_loads_its_steps_then_resumes_the_stream_after_them() {
    let Some(browser) = browser() else { return };
    let rt = runtime();
    // The test-only planner, slowed down: two robots that never give way
    // (each waits for the other's cell) keep the plan running to its step
    // limit of 40, about 4 s, on a 10x10 map with room around them.
    let app = rt.block_on(spawn_app(test_settings(), Arc::new(GreedySource::new(Duration::from_millis(100)))));
    let body = serde_json::json!({
        "map": {"rows": helpers::rows_10()},
        "agents": [
            {"id": "a", "start": helpers::xy(0, 0), "goal": helpers::xy(2, 0)},
            {"id": "b", "start": helpers::xy(1, 0), "goal": helpers::xy(0, 0)}
        ],
        "options": {"step_limit": 40}
    });
    // This client's stream keeps the plan alive while the page joins it.
    let (status, _, mut events) = rt.block_on(app.post_sse(&body));
    assert_eq!(status, 200);
    let accepted = rt.block_on(futures_util::StreamExt::next(&mut events)).expect("accepted");
    let plan_id = helpers::data(&accepted)["plan_id"].as_str().expect("plan id").to_owned();

    let page = browser.new_page().expect("a tab");
    page.navigate(&app.url(&format!("/plans/{plan_id}/view"))).expect("the view page loads");
    let first = page
        .wait_for("window.__viewer && window.__viewer.lastStep >= 0 && window.__viewer.state", Duration::from_secs(10));
    assert_eq!(first.expect("the page loaded the plan"), "running", "the page joined while the plan ran");
    page.wait_for("window.__viewer.atEnd()", Duration::from_secs(30)).expect("the page saw the end");
    assert_eq!(page.eval("window.__viewer.source").expect("eval"), "document");
    let resumed = page.eval("window.__viewer.resumedAfter").expect("eval");
    let after = resumed[0].as_u64().expect("the stream was opened with a Last-Event-ID");
    assert!(after < 40, "resumed after step {after}, before the end");
    check_drawn(&rt, &app, &page, &plan_id, "resumed").expect("drawn where the stream left it");
    drop(events);
}

/// The session view follows a live session: it joins paused (the first
/// snapshot), follows the steps once resumed, and at the end draws every
/// robot where the server's final state has it, in its colour.
#[test]
fn the_session_view_follows_a_live_session_to_its_end() {
    follow_a_session_to_its_end("grid");
}

/// The same in the rotation model: each robot is drawn facing the way the
/// server's final state has it, a dark notch on that side of its disc.
#[test]
fn the_session_view_draws_which_way_each_robot_faces() {
    follow_a_session_to_its_end("rotation");
}

fn follow_a_session_to_its_end(action_model: &str) {
    let Some(browser) = browser() else { return };
    let rt = runtime();
    let app = rt.block_on(spawn_app(test_settings(), Arc::new(GreedySource::new(Duration::ZERO))));
    let robots: Vec<serde_json::Value> =
        (0..6).map(|i| serde_json::json!({"id": format!("r{i}"), "at": helpers::xy(i, 0)})).collect();
    let tasks: Vec<serde_json::Value> =
        (0..12).map(|k| serde_json::json!({"errands": [helpers::xy(k % 10, 9), helpers::xy(9 - k % 10, 1)]})).collect();
    let body = serde_json::json!({"map": {"rows": helpers::rows_10()}, "robots": robots, "tasks": tasks,
        "options": {"step_seconds": 0.05, "horizon": 60, "start_paused": true, "action_model": action_model}});
    let created: serde_json::Value = rt.block_on(async {
        let r = app.client.post(app.url("/sessions")).json(&body).send().await.expect("create");
        assert_eq!(r.status(), 201);
        r.json().await.expect("state")
    });
    let id = created["id"].as_str().expect("id").to_owned();
    let page = browser.new_page().expect("a tab");
    page.navigate(&app.url(&format!("/sessions/{id}/view"))).expect("the session page loads");
    let joined = page.wait_for(
        "window.__session && window.__session.snapshots > 0 && window.__session.state",
        Duration::from_secs(10),
    );
    assert_eq!(joined.expect("the page got the snapshot"), "paused");
    rt.block_on(async {
        let resume = app.client.post(app.url(&format!("/sessions/{id}/resume")));
        let r = resume.header("content-type", "application/json").send().await.expect("resume");
        assert_eq!(r.status(), 200);
    });
    page.wait_for("window.__session.state === 'ended' && window.__session.drawnT === 60", Duration::from_secs(30))
        .expect("the page followed the session to its end");
    assert_eq!(page.eval("window.__session.steps").expect("eval"), 60, "every step arrived as a step event");
    let last: serde_json::Value =
        rt.block_on(async { app.get(&format!("/sessions/{id}")).await.json().await.expect("state") });
    let drawn = page.eval("window.__session.drawn()").expect("eval");
    let layout = page.eval("window.__session.layout()").expect("eval");
    let shot = page::Screenshot::decode(&page.screenshot().expect("a screenshot")).expect("a PNG");
    let cell = layout["cell"].as_f64().expect("cell");
    // Ids are written across a robot's middle when cells are large; sample above them then.
    let dy = if cell >= 14.0 { -0.28 } else { 0.0 };
    let pixel = |x: f64, y: f64| {
        let px = layout["left"].as_f64().unwrap() + (x + 0.5) * cell;
        let py = layout["top"].as_f64().unwrap() + (y + 0.5) * cell;
        (px as u32, py as u32)
    };
    for (i, robot) in last["robots"].as_array().expect("robots").iter().enumerate() {
        let (x, y) = (robot["x"].as_f64().expect("x"), robot["y"].as_f64().expect("y"));
        let at = (drawn[i][0].as_str(), drawn[i][1].as_f64(), drawn[i][2].as_f64(), drawn[i][3].as_str());
        let want = (robot["id"].as_str(), Some(x), Some(y), robot["heading"].as_str());
        assert_eq!(at, want, "robot {i} is drawn where, and facing the way, the session has it");
        let colour = himap::render::palette::agent(i);
        match robot["heading"].as_str() {
            None => {
                let (px, py) = pixel(x, y + dy);
                shot.expect(px, py, colour, &format!("robot {i}")).expect("its colour");
            }
            Some(letter) => {
                // The notch towards the heading; the disc's colour to its side.
                let (hx, hy) = match letter {
                    "E" => (1.0, 0.0),
                    "S" => (0.0, 1.0),
                    "W" => (-1.0, 0.0),
                    _ => (0.0, -1.0),
                };
                let (px, py) = pixel(x + 0.28 * hx, y + 0.28 * hy);
                shot.expect(px, py, himap::render::palette::Rgb(20, 20, 20), &format!("robot {i}'s notch ({letter})"))
                    .expect("dark");
                let (px, py) = pixel(x - 0.28 * hy, y + 0.28 * hx);
                shot.expect(px, py, colour, &format!("robot {i}")).expect("its colour");
            }
        }
    }
}

/// The 800-robot warehouse case 000 (map text, scenario text), when the shared benchmarks are there.
fn warehouse_800() -> Option<(String, String)> {
    let dir = common::shared_benchmark("warehouse-10-20-10-2-2")?.join("agents-0800");
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).expect("the warehouse instance");
    Some((read("000.map"), read("000.scen")))
}

/// A server that takes the warehouse: 800 agents on 170x84, step limit 700.
fn spawn_for_warehouse(rt: &tokio::runtime::Runtime) -> TestApp {
    rt.block_on(spawn_real(|s| {
        s.limits.max_agents = 1000;
        s.limits.max_map_side = 256;
        s.server.body_limit_bytes = 1 << 20;
        s.limits.max_step_limit = 2048;
    }))
}

fn warehouse_form(map: &str, scen: &str, mode: &'static str) -> Form {
    Form {
        map: MapChoice::Paste(map.to_owned()),
        agents: AgentsChoice::Paste(scen.to_owned(), None),
        mode,
        step_limit: Some(700),
    }
}

/// Where the screenshots go: `HIMAP_SCREENSHOTS`, else `<CARGO_TARGET_TMPDIR>/screenshots`.
fn screenshot_dir() -> PathBuf {
    let dir = std::env::var_os("HIMAP_SCREENSHOTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("screenshots"));
    std::fs::create_dir_all(&dir).expect("screenshot dir");
    dir
}

/// The README's pictures: the finished 800-robot warehouse plan (pibt), a
/// running one (shielded: the policy's steps take long enough to catch it
/// running), and the start page listing both. Each is checked like the
/// tests above before it is saved.
#[test]
#[ignore = "writes the README's screenshots; needs ../shared/benchmarks"]
fn screenshots_of_the_start_page_a_running_plan_and_the_800_robot_warehouse() {
    let Some(browser) = browser() else { return };
    let Some((map, scen)) = warehouse_800() else { return };
    let rt = runtime();
    let app = spawn_for_warehouse(&rt);
    let dir = screenshot_dir();

    let done = browser.new_page().expect("a tab");
    done.navigate(&app.url("/")).expect("start page");
    done.wait_for("window.__start && window.__start.ready", Duration::from_secs(20)).expect("ready");
    let plan_id = submit(&done, &warehouse_form(&map, &scen, "pibt")).expect("the warehouse plan runs");
    let doc = check_drawn(&rt, &app, &done, &plan_id, "warehouse-800").expect("drawn where the stream left it");
    assert_eq!(doc["accepted"]["agent_ids"].as_array().map(Vec::len), Some(800));
    std::fs::write(dir.join("viewer-warehouse-800.png"), done.screenshot().expect("shot")).expect("saved");

    let running = browser.new_page().expect("a tab");
    running.navigate(&app.url("/")).expect("start page");
    running.wait_for("window.__start && window.__start.ready", Duration::from_secs(20)).expect("ready");
    let script = page::fill_script(&warehouse_form(&map, &scen, "shielded"));
    running.eval(&script).expect("submitted");
    running
        .wait_for(
            "window.__viewer && window.__viewer.state === 'running' && window.__viewer.drawnTime >= 25",
            Duration::from_secs(120),
        )
        .expect("the shielded plan is running and drawn");
    running.eval("window.__viewer.pause()").expect("paused for the picture");
    std::thread::sleep(Duration::from_millis(300));
    std::fs::write(dir.join("viewer-running.png"), running.screenshot().expect("shot")).expect("saved");

    let start = browser.new_page().expect("a tab");
    start.navigate(&app.url("/")).expect("start page");
    start
        .wait_for("window.__start.ready && window.__start.listed.length >= 2", Duration::from_secs(20))
        .expect("listed");
    std::fs::write(dir.join("viewer-start.png"), start.screenshot().expect("shot")).expect("saved");
    eprintln!("screenshots in {}", dir.display());
}

/// Frames per second while the finished 800-robot warehouse plan plays (20
/// steps/s, so every frame moves every robot), from requestAnimationFrame
/// timestamps in the page; printed as JSON for BENCHMARKS.md.
/// `HIMAP_WINDOW=WxH` sets the window (default 1280x800).
#[test]
#[ignore = "a measurement; needs ../shared/benchmarks"]
fn frame_rate_of_the_800_robot_warehouse() {
    let window = std::env::var("HIMAP_WINDOW")
        .ok()
        .and_then(|w| w.split_once('x').and_then(|(a, b)| Some((a.parse().ok()?, b.parse().ok()?))))
        .unwrap_or(WINDOW);
    let Some(browser) = browser_sized(window) else { return };
    let Some((map, scen)) = warehouse_800() else { return };
    let rt = runtime();
    let app = spawn_for_warehouse(&rt);
    let page = browser.new_page().expect("a tab");
    page.navigate(&app.url("/")).expect("start page");
    page.wait_for("window.__start && window.__start.ready", Duration::from_secs(20)).expect("ready");
    submit(&page, &warehouse_form(&map, &scen, "pibt")).expect("the warehouse plan runs");
    let seconds = std::env::var("HIMAP_FPS_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(8.0);
    let r = page.eval(&format!("window.__viewer.measure({seconds}, 20)")).expect("measured");
    let layout = page.eval("window.__viewer.layout()").expect("layout");
    println!("frame rate, 800 robots on 170x84 at {} px a cell: {r}", layout["cell"]);
    page.eval("window.__viewer.pause()").expect("paused");
    let cost = page.eval("window.__viewer.drawCost(200)").expect("draw cost");
    println!("one frame drawn and rasterised, back to back: {cost} ms");
    let fps = r["fps"].as_f64().expect("fps");
    assert!(fps >= 30.0, "{fps:.1} frames per second, under the 30 the issue asks for");
}
