//! A fleet session's bad input, against a real server: every bad create
//! and command is a contract error naming its field.

use crate::helpers::*;
use crate::sessions::{create, post, robot, task};
use serde_json::json;
use std::time::Duration;

#[tokio::test]
async fn each_bad_input_is_a_contract_error_naming_its_field() {
    let app = spawn_greedy(
        |s| {
            s.sessions.max_robots = 3;
            s.sessions.max_map_side = 12;
            s.sessions.max_open_tasks = 2;
        },
        Duration::ZERO,
    )
    .await;
    let map = json!({"rows": rows_10()});
    let two = json!([robot("a", 0, 0), robot("b", 1, 0)]);
    let cases = [
        (json!({"map": map, "robots": [robot("a", 0, 0), robot("a", 1, 0)]}), "duplicate_robot_id", "robots[1].id"),
        (json!({"map": map, "robots": [robot("a", 0, 0), robot("b", 0, 0)]}), "duplicate_start", "robots[1].at"),
        (json!({"map": map, "robots": [robot("a", 3, 5)]}), "on_obstacle", "robots[0].at"),
        (json!({"map": map, "robots": [robot("a", 10, 0)]}), "off_map", "robots[0].at"),
        (
            json!({"map": map, "robots": (0..4).map(|i| robot(&i.to_string(), i, 0)).collect::<Vec<_>>()}),
            "too_many_robots",
            "robots",
        ),
        (json!({"map": {"rows": vec![".".repeat(13); 2]}, "robots": [robot("a", 0, 0)]}), "map_too_large", "map.rows"),
        (
            json!({"map": map, "robots": two, "tasks": [task(&[(1, 1)]), task(&[(2, 2)]), task(&[(3, 3)])]}),
            "too_many_tasks",
            "tasks",
        ),
        (json!({"map": map, "robots": two, "tasks": [task(&[(1, 1), (4, 5)])]}), "on_obstacle", "tasks[0].errands[1]"),
        (json!({"map": map, "robots": two, "options": {"mode": "himap"}}), "unsupported_mode", "options.mode"),
        (
            json!({"map": map, "robots": two, "options": {"mode": "shielded", "model": "nope"}}),
            "unknown_model",
            "options.model",
        ),
        (
            json!({"map": map, "robots": two, "options": {"step_seconds": 0.001}}),
            "invalid_step_seconds",
            "options.step_seconds",
        ),
        (json!({"map": map, "robots": two, "options": {"guides": "lanes"}}), "invalid_guides", "options.guides"),
        (
            json!({"map": map, "robots": two, "options": {"action_model": "hex"}}),
            "invalid_action_model",
            "options.action_model",
        ),
        (
            json!({"map": map, "robots": two, "options": {"mode": "shielded", "action_model": "rotation"}}),
            "unsupported_action_model",
            "options.action_model",
        ),
    ];
    for (body, code, field) in cases {
        let (status, e) = contract_error(post(&app, "/sessions", &body).await).await.unwrap();
        assert_eq!((status, e["code"].as_str(), e["field"].as_str()), (422, Some(code), Some(field)), "{body}");
    }
    // What does not fit the schema is a 400, as for `POST /plan`.
    let (status, e) =
        contract_error(post(&app, "/sessions", &json!({"map": map, "robots": two, "colour": 1})).await).await.unwrap();
    assert_eq!((status, e["code"].as_str(), e["field"].as_str()), (400, Some("unknown_field"), Some("colour")));
    let r = app.send_raw("POST", "/sessions", &[("content-type", "text/plain")], "{}").await;
    assert_eq!(contract_error(r).await.unwrap().0, 415);

    let id = create(&app, &json!({"map": map, "robots": two, "options": {"step_seconds": 0.05}})).await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let path = |tail: &str| format!("/sessions/{id}{tail}");
    let commands = [
        ("/goals", json!({"goals": [{"robot": "z", "goal": xy(1, 1)}]}), "unknown_robot", "goals[0].robot"),
        ("/goals", json!({"goals": [{"robot": "a", "goal": xy(-1, 1)}]}), "off_map", "goals[0].goal"),
        ("/goals", json!({"goals": [{"robot": "a", "goal": xy(2, 5)}]}), "on_obstacle", "goals[0].goal"),
        ("/tasks", json!({"tasks": [task(&[(1, 1)]), task(&[(1, 1)]), task(&[(1, 1)])]}), "too_many_tasks", "tasks"),
        ("/tasks", json!({"tasks": [{"errands": []}]}), "no_errands", "tasks[0].errands"),
        ("/positions", json!({"positions": [{"robot": "a", "at": xy(1, 0)}]}), "collision", "positions[0].at"),
        ("/positions", json!({"positions": [{"robot": "b", "at": xy(1, 5)}]}), "on_obstacle", "positions[0].at"),
        ("/positions", json!({"positions": [{"robot": "b", "at": xy(3, 0)}]}), "jump", "positions[0].at"),
    ];
    for (route, body, code, field) in commands {
        let (status, e) = contract_error(post(&app, &path(route), &body).await).await.unwrap();
        assert_eq!((status, e["code"].as_str(), e["field"].as_str()), (422, Some(code), Some(field)), "{route} {body}");
    }
    // One task fits; the next two would make three open.
    assert_eq!(post(&app, &path("/tasks"), &json!({"tasks": [task(&[(1, 1)])]})).await.status(), 200);

    for unknown in ["/sessions/00000000-0000-0000-0000-000000000000", "/sessions/not-a-uuid"] {
        let (status, e) = contract_error(app.get(unknown).await).await.unwrap();
        assert_eq!(
            (status, e["code"].as_str(), e["field"].as_str()),
            (404, Some("not_found"), Some("id")),
            "{unknown}"
        );
    }
    let r = post(&app, "/sessions/00000000-0000-0000-0000-000000000000/tasks", &json!({"tasks": []})).await;
    assert_eq!(contract_error(r).await.unwrap().0, 404);
}
