//! A server with the shipped configuration (config/default.toml, only the
//! listen port and the model file changed) on the shared MovingAI benchmark:
//! every instance is accepted, and a plan that names no step limit gets the
//! map's own, the rule `himap plan` applies (`planner::step_limit`).

use crate::common::{instance_body, shared_benchmark};
use crate::engine::model;
use crate::helpers::*;
use futures_util::StreamExt;
use himap::core::{validate, Solution};
use himap::service::{Application, Settings};
use serde_json::json;

async fn spawn_default() -> TestApp {
    let mut s = Settings::defaults();
    s.server.listen = "127.0.0.1:0".into();
    s.server.grpc_listen = "127.0.0.1:0".into();
    s.model.path = model().0.clone();
    s.workers.torch_threads = 1;
    s.sessions.data_dir = fresh_data_dir();
    finish_spawn(Application::build(s).await.expect("the default server builds"), None)
}

/// The largest robot count of each shared set, its first instance.
const LARGEST: [(&str, &str); 5] = [
    ("dcc-40x40-d0.3", "agents-064"),
    ("maze-32-32-4", "agents-0080"),
    ("room-64-64-8", "agents-0400"),
    ("warehouse-10-20-10-2-2", "agents-0800"),
    ("warehouse-20-40-10-2-1", "agents-0800"),
];

#[tokio::test]
async fn a_default_server_accepts_the_largest_instance_of_every_shared_set() {
    let app = spawn_default().await;
    for (set, folder) in LARGEST {
        let Some(dir) = shared_benchmark(set) else { return };
        let body = instance_body(&dir.join(folder), "000", json!({"mode": "pibt"}));
        let (status, _, mut events) = app.post_sse(&body).await;
        assert_eq!(status, 200, "{set}/{folder}");
        let first = events.next().await.expect("an event");
        assert_eq!(first.event, "accepted", "{set}/{folder}: {}", first.data);
        // Disconnecting cancels the plan: the next one gets a slot.
        drop(events);
        app.wait_for_metric("himap_live_plans", std::time::Duration::from_secs(10), |v| v == 0.0).await;
    }
}

/// Issue 23: the service gave this plan 256 steps (81.75 % home); `himap
/// plan` gives it 1 170 and gets every robot home in 387.
#[tokio::test]
async fn a_plan_without_a_step_limit_gets_the_maps_own_and_every_robot_home() {
    let Some(dir) = shared_benchmark("warehouse-20-40-10-2-1") else { return };
    let dir = dir.join("agents-0400");
    let app = spawn_default().await;
    let body = instance_body(&dir, "000", json!({"mode": "pibt", "seed": 0}));
    let (status, _, mut events) = app.post_sse(&body).await;
    assert_eq!(status, 200);
    let events = collect_events(&mut events).await;
    assert_eq!(data(&events[0])["step_limit"], 126 + 1044, "126 + ⌈3.25 · 321⌉");
    let done = events.last().expect("events");
    assert_eq!(done.event, "done", "{}", done.data);
    assert_eq!(data(done)["outcome"], "solved");
    let configs: Vec<_> = events.iter().filter(|e| e.event == "step").map(|e| coords(&data(e)["positions"])).collect();
    let instance = himap::core::formats::folder::load_instance(&dir.join("000.map"), &dir.join("000.scen"), None)
        .expect("the instance");
    let solution = Solution::from_configurations(&configs);
    validate(&instance, &solution).expect("a valid plan");
}
