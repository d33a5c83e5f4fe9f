//! The viewer's routes over HTTP: the page and its compiled-in files (served
//! without the token, loading nothing from elsewhere), and the two JSON
//! routes it reads, `GET /plans` and `GET /plans/{id}/instance` (behind the
//! token like the rest of the API). The page itself runs in
//! `tests/browser`.

use crate::helpers::*;
use serde_json::{json, Value};
use std::time::Duration;

/// Every file the page loads, by the name it is served under.
const FILES: [&str; 10] = [
    "style.css",
    "app.js",
    "api.js",
    "sse.js",
    "scenario.js",
    "start.js",
    "player.js",
    "draw.js",
    "view.js",
    "examples.json",
];

#[tokio::test]
async fn the_page_and_its_files_are_served_from_the_binary_and_load_nothing_from_elsewhere() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    for path in ["/", "/plans/5b0c3a8e-64c1-4b7e-9a59-6f4f7c1f2d11/view"] {
        let r = app.get(path).await;
        assert_eq!(r.status(), 200, "{path}");
        assert_eq!(r.headers()["content-type"], "text/html; charset=utf-8");
        let csp = r.headers()["content-security-policy"].to_str().unwrap().to_owned();
        assert!(csp.starts_with("default-src 'none'; script-src 'self'"), "{csp}");
        let html = r.text().await.unwrap();
        assert!(html.contains(r#"<script type="module" src="/viewer/app.js">"#));
        assert!(!html.contains("http:") && !html.contains("https:"), "the page names no other origin");
    }
    for file in FILES {
        let r = app.get(&format!("/viewer/{file}")).await;
        assert_eq!(r.status(), 200, "{file}");
        let ct = r.headers()["content-type"].to_str().unwrap().to_owned();
        let want = match file.rsplit('.').next() {
            Some("js") => "text/javascript",
            Some("css") => "text/css",
            _ => "application/json",
        };
        assert!(ct.starts_with(want), "{file}: {ct}");
        let body = r.text().await.unwrap();
        assert!(!body.is_empty(), "{file}");
        // JS imports and fetches are same-origin paths; the CSS has no url().
        assert!(!body.contains("http://") && !body.contains("https://"), "{file} names another origin");
        assert!(!body.contains("url("), "{file} loads a resource");
    }
    // The page's example is the shipped one (the binary holds a copy under src/service/viewer/assets).
    let examples: Value = app.get("/viewer/examples.json").await.json().await.unwrap();
    assert_eq!(examples["examples"][0]["map"], std::fs::read_to_string(repo("examples/demo.map")).unwrap());
    assert_eq!(examples["examples"][0]["scen"], std::fs::read_to_string(repo("examples/demo.scen")).unwrap());
    let missing = app.get("/viewer/secret.txt").await;
    assert_eq!(missing.status(), 404);
    assert_eq!(missing.json::<Value>().await.unwrap()["code"], "not_found");
    let bad = app.get("/plans/not-a-plan/view").await;
    assert_eq!(bad.status(), 404);
    assert_eq!(bad.json::<Value>().await.unwrap()["field"], "id");
}

fn repo(path: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

#[tokio::test]
async fn with_a_token_the_page_loads_without_it_but_its_data_needs_it() {
    let mut app =
        spawn_greedy(|s| s.server.auth_token = himap::service::config::Secret::new("t0ken"), Duration::ZERO).await;
    let doc: Value = app.post_json(&plan_body(2, 64)).await.json().await.unwrap();
    let id = doc["plan_id"].as_str().unwrap().to_owned();
    let token = app.token.take();
    for path in ["/".to_owned(), format!("/plans/{id}/view"), "/viewer/app.js".to_owned()] {
        assert_eq!(app.get(&path).await.status(), 200, "{path} without the token");
    }
    for path in ["/plans".to_owned(), format!("/plans/{id}/instance")] {
        let r = app.get(&path).await;
        assert_eq!(r.status(), 401, "{path} without the token");
        assert_eq!(r.headers()["www-authenticate"], "Bearer");
    }
    app.token = token;
    assert_eq!(app.get("/plans").await.status(), 200);
    assert_eq!(app.get(&format!("/plans/{id}/instance")).await.status(), 200);
}

#[tokio::test]
async fn the_instance_is_the_map_and_agents_the_plan_was_asked_for() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let body = json!({
        "map": {"movingai": "type octile\nheight 3\nwidth 4\nmap\n....\n.@T.\n....\n"},
        "agents": [
            {"id": "left", "start": xy(0, 0), "goal": xy(3, 2)},
            {"start": xy(3, 0), "goal": xy(0, 2)}
        ],
        "options": {"step_limit": 32}
    });
    let doc: Value = app.post_json(&body).await.json().await.unwrap();
    let id = doc["plan_id"].as_str().unwrap();
    let r = app.get(&format!("/plans/{id}/instance")).await;
    assert_eq!(r.status(), 200);
    let instance: Value = r.json().await.unwrap();
    assert_eq!(
        instance,
        json!({
            "plan_id": id,
            "map": {"width": 4, "height": 3, "rows": ["....", ".@@.", "...."]},
            "agents": [
                {"id": "left", "start": xy(0, 0), "goal": xy(3, 2)},
                {"id": "1", "start": xy(3, 0), "goal": xy(0, 2)}
            ]
        })
    );
    let unknown = app.get("/plans/5b0c3a8e-64c1-4b7e-9a59-6f4f7c1f2d11/instance").await;
    assert_eq!(unknown.status(), 404);
    assert_eq!(app.get("/plans/nope/instance").await.json::<Value>().await.unwrap()["field"], "id");
}

#[tokio::test]
async fn the_list_holds_running_and_finished_plans_newest_first() {
    let app = spawn_greedy(|_| {}, Duration::from_millis(20)).await;
    assert_eq!(app.get("/plans").await.json::<Value>().await.unwrap(), json!({"plans": []}));
    let finished: Value = app.post_json(&plan_body(3, 64)).await.json().await.unwrap();
    // A plan that runs until its step limit of 2000 (40 s at this pace), kept alive by this stream.
    let (_, _, mut events) = app.post_sse(&never_finishing_body()).await;
    let accepted = data(&futures_util::StreamExt::next(&mut events).await.unwrap());
    let list: Value = app.get("/plans").await.json().await.unwrap();
    let plans = list["plans"].as_array().unwrap();
    assert_eq!(plans.len(), 2, "{list}");
    let (running, done) = (&plans[0], &plans[1]);
    assert_eq!(running["plan_id"], accepted["plan_id"]);
    assert_eq!(running["state"], "running");
    assert_eq!(running["agents"], 2);
    assert_eq!(done["plan_id"], finished["plan_id"]);
    assert_eq!(done["state"], "done");
    assert_eq!(done["mode"], himap::planner::DEFAULT_MODE.as_str());
    assert_eq!(done["agents"], 3);
    assert_eq!(done["steps"], finished["summary"]["steps"]);
    assert!(done["age_seconds"].as_f64().unwrap() >= running["age_seconds"].as_f64().unwrap());
    drop(events);
}
