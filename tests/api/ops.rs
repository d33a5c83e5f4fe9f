//! Metrics after a plan, health and model endpoints, request ids, bearer
//! authentication and the separate ops listener.

use crate::helpers::*;
use serde_json::Value;
use std::time::Duration;

#[tokio::test]
async fn metrics_after_a_plan() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let doc: Value = app.post_json(&plan_body(4, 64)).await.json().await.unwrap();
    let steps = doc["summary"]["steps"].as_u64().unwrap();
    // The plan's task counts it, and frees its place, just after its last
    // event (which ended the answer): wait for that before reading the rest.
    let within = Duration::from_secs(30);
    app.wait_for_metric(&plans_total("solved"), within, |v| v == 1.0).await;
    app.wait_for_metric("himap_live_plans", within, |v| v == 0.0).await;
    let text = app.metrics().await;
    assert_eq!(metric_value(&text, &plans_total("solved")), 1.0);
    assert_eq!(metric_value(&text, &of_model("himap_agent_steps_total", GREEDY_MODEL)), (4 * steps) as f64);
    assert_eq!(metric_value(&text, "himap_live_plans"), 0.0);
    assert!(metric_value(&text, "process_resident_memory_bytes") > 1e6, "RSS is exported");
    assert_eq!(metric_value(&text, "himap_searches_running"), 0.0);
    assert_eq!(metric_value(&text, &of_model("himap_plan_duration_seconds_count", GREEDY_MODEL)), 1.0);
    assert_eq!(metric_value(&text, &of_model("himap_plan_time_to_first_step_seconds_count", GREEDY_MODEL)), 1.0);
    assert_eq!(metric_value(&text, &of_model("himap_step_duration_seconds_count", GREEDY_MODEL)), steps as f64);
    // The greedy test source does no inference: the histogram is there, empty.
    assert!(text.contains("# TYPE himap_inference_batch_size histogram"), "{text}");
    assert!(text.contains(&format!("{} 0", of_model("himap_inference_batch_size_count", GREEDY_MODEL))), "{text}");
    assert_eq!(metric_value(&text, &of_model("himap_plan_success_ratio_sum", GREEDY_MODEL)), 1.0);
    assert!(
        text.contains(&format!(
            "himap_build_info{{model_id=\"test-greedy\",version=\"{}\"}} 1",
            env!("CARGO_PKG_VERSION")
        )),
        "{text}"
    );
    assert!(text.contains("# TYPE himap_plan_duration_seconds histogram"));
}

#[tokio::test]
async fn health_readiness_model_and_request_ids() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let h = app.get("/healthz").await;
    assert_eq!(h.status(), 200);
    assert!(uuid::Uuid::parse_str(h.headers()["x-request-id"].to_str().unwrap()).is_ok());
    let ready: Value = app.get("/readyz").await.json().await.unwrap();
    assert_eq!(ready["status"], "ready");
    let model: Value = app.get("/v1/model").await.json().await.unwrap();
    assert_eq!(model["model_id"], "test-greedy");

    let id = "5b0c3a8e-64c1-4b7e-9a59-6f4f7c1f2d11";
    let r = app.client.post(app.url("/plan")).header("x-request-id", id).json(&plan_body(1, 20)).send().await.unwrap();
    assert_eq!(r.headers()["x-request-id"], id, "a given uuid is kept");
    let r = app.client.get(app.url("/healthz")).header("x-request-id", "not a uuid").send().await.unwrap();
    assert_ne!(r.headers()["x-request-id"], "not a uuid");
    let missing = app.get("/nope").await;
    assert_eq!(missing.status(), 404);
    assert_eq!(missing.json::<Value>().await.unwrap()["code"], "not_found");
}

#[tokio::test]
async fn bearer_authentication_guards_the_api_but_not_health_or_metrics() {
    let mut app =
        spawn_greedy(|s| s.server.auth_token = himap::service::config::Secret::new("t0ken"), Duration::ZERO).await;
    let plain = app.client.post(app.url("/plan")).json(&plan_body(1, 20)).send().await.unwrap();
    assert_eq!(plain.status(), 401);
    assert_eq!(plain.headers()["www-authenticate"], "Bearer");
    assert_eq!(plain.json::<Value>().await.unwrap()["code"], "unauthorized");
    let wrong = app.client.get(app.url("/v1/model")).bearer_auth("nope").send().await.unwrap();
    assert_eq!(wrong.status(), 401);
    assert_eq!(app.post_json(&plan_body(1, 20)).await.status(), 200, "with the token");
    let token = app.token.take();
    assert_eq!(app.get("/healthz").await.status(), 200);
    assert_eq!(app.get("/metrics").await.status(), 200);
    app.token = token;
    app.wait_for_metric(&rejected("unauthorized", "http"), Duration::from_secs(30), |v| v == 2.0).await;
}

#[tokio::test]
async fn metrics_and_health_can_have_their_own_port() {
    let app = spawn_greedy(|s| s.server.ops_listen = "127.0.0.1:0".into(), Duration::ZERO).await;
    let ops = app.ops_addr.expect("an ops listener");
    assert_ne!(ops, app.addr);
    let m = app.client.get(format!("http://{ops}/metrics")).send().await.unwrap();
    assert_eq!(m.status(), 200);
    assert_eq!(app.client.get(format!("http://{ops}/readyz")).send().await.unwrap().status(), 200);
    assert_eq!(app.get("/metrics").await.status(), 404, "not on the API port");
    assert_eq!(app.get("/healthz").await.status(), 200, "health stays on the API port too");
}

#[tokio::test]
async fn the_dashboard_only_uses_metrics_the_server_exports() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    assert_eq!(app.post_json(&plan_body(2, 20)).await.status(), 200);
    assert_eq!(app.post_raw("{").await.status(), 400);
    let text = app.metrics().await;
    let dashboard = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/deploy/grafana/himap.json")).unwrap();
    let dashboard: Value = serde_json::from_str(&dashboard).unwrap();
    let mut names = std::collections::BTreeSet::new();
    for panel in dashboard["panels"].as_array().unwrap() {
        for target in panel["targets"].as_array().unwrap() {
            let expr = target["expr"].as_str().unwrap();
            let mut rest = expr;
            while let Some(i) = rest.find("himap_") {
                let tail = &rest[i..];
                let end = tail.find(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).unwrap_or(tail.len());
                names.insert(tail[..end].to_string());
                rest = &tail[end..];
            }
        }
    }
    assert!(names.len() >= 10, "{names:?}");
    for name in names {
        let base =
            ["_bucket", "_sum", "_count"].iter().fold(name.clone(), |n, s| n.strip_suffix(s).unwrap_or(&n).to_string());
        assert!(
            text.contains(&format!("# TYPE {base} ")),
            "the dashboard uses {name}, the server does not export {base}"
        );
    }
}
