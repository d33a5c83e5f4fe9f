//! Several models behind one server (the real engine): the default
//! (`[model] path`, the random-init test model) and one fine-tuned for the
//! 10x10 test map (`[models] dir`). A plan on that map runs on the fine-tuned
//! model, a plan elsewhere on the default, and `options.model` overrides
//! both; start-up refuses two models with one id or one map.

use crate::engine::{model, scratch, serve, spawn_engine};
use crate::helpers::*;
use himap::core::fingerprint::map_fingerprint;
use himap::core::Grid;
use himap::policy::{MapBinding, ModelFile};
use himap::service::Application;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const TUNED: &str = "test-tuned-rows-10";

/// The map of `plan_body`, as the server reads it.
fn rows_10_grid() -> Grid {
    let text = format!("type octile\nheight 10\nwidth 10\nmap\n{}\n", rows_10().join("\n"));
    himap::core::formats::map::parse_map(&text).expect("the test map parses")
}

/// The default test model's weights under another id, fine-tuned (so its
/// metadata says) for `grid`, saved at `path`.
fn save_tuned(path: &Path, model_id: &str, grid: &Grid) {
    let mut file = ModelFile::load(&model().0).expect("the test model loads");
    file.meta.model_id = model_id.into();
    file.meta.map = Some(MapBinding {
        fingerprint: map_fingerprint(grid),
        name: "rows-10.map".into(),
        width: grid.width(),
        height: grid.height(),
    });
    file.save(path).expect("save");
}

/// A models folder holding the model fine-tuned for the 10x10 test map.
fn models_dir() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch().join("models-dir");
        std::fs::create_dir_all(&dir).expect("models dir");
        save_tuned(&dir.join("tuned-rows-10.safetensors"), TUNED, &rows_10_grid());
        dir
    })
}

/// A 6x6 open map: not the one the fine-tuned model is for.
fn open_6_body() -> Value {
    json!({
        "map": {"rows": vec!["......"; 6]},
        "agents": [{"start": xy(0, 0), "goal": xy(5, 5)}, {"start": xy(5, 0), "goal": xy(0, 5)}],
        "options": {"step_limit": 30, "seed": 1}
    })
}

/// The model ids of a plan's `accepted` and `done` events.
async fn models_used(app: &TestApp, body: &Value) -> (String, String) {
    let (status, _, mut events) = app.post_sse(body).await;
    assert_eq!(status, 200);
    let events = collect_events(&mut events).await;
    let done = events.last().expect("events");
    assert_eq!(done.event, "done", "{}", done.data);
    let id = |e| data(e)["model_id"].as_str().expect("model_id").to_owned();
    (id(&events[0]), id(done))
}

#[tokio::test]
async fn a_plan_runs_on_the_model_for_its_map_else_the_default_or_the_one_it_names() {
    let default = model().1.as_str();
    let app = spawn_engine(|s| s.models.dir = models_dir().clone()).await;

    let list: Value = app.get("/v1/models").await.json().await.unwrap();
    assert_eq!(list["default"], default, "{list}");
    let models = list["models"].as_array().expect("models");
    assert_eq!(models.len(), 2, "{list}");
    assert_eq!((models[0]["model_id"].as_str(), models[0]["default"].as_bool()), (Some(default), Some(true)));
    assert_eq!(models[0]["map"], Value::Null);
    assert_eq!(models[0]["path"], model().0.to_str().unwrap());
    let tuned = &models[1];
    assert_eq!((tuned["model_id"].as_str(), tuned["default"].as_bool()), (Some(TUNED), Some(false)));
    assert_eq!(tuned["map"]["fingerprint"], map_fingerprint(&rows_10_grid()));
    assert_eq!((tuned["map"]["name"].as_str(), tuned["map"]["width"].as_u64()), (Some("rows-10.map"), Some(10)));
    assert_eq!((tuned["hidden"].as_u64(), tuned["view"].as_u64()), (Some(32), Some(11)));
    assert_eq!(tuned["observation"], "paper");
    assert_eq!(tuned["metadata"]["map"]["name"], "rows-10.map", "the metadata as written");
    assert!(tuned["path"].as_str().unwrap().ends_with("tuned-rows-10.safetensors"));
    // The endpoint from before keeps showing the default.
    let one: Value = app.get("/v1/model").await.json().await.unwrap();
    assert_eq!(one["model_id"], default);

    // On its map: the fine-tuned model, which really ran (its engine's passes, not the default's).
    assert_eq!(models_used(&app, &plan_body(4, 20)).await, (TUNED.into(), TUNED.into()));
    let text = app.metrics().await;
    assert!(metric_value(&text, &of_model("himap_inference_batch_size_count", TUNED)) > 0.0, "{text}");
    assert_eq!(metric_value(&text, &of_model("himap_inference_batch_size_count", default)), 0.0);

    // Elsewhere: the default.
    assert_eq!(models_used(&app, &open_6_body()).await, (default.into(), default.into()));
    assert!(app.metric(&of_model("himap_inference_batch_size_count", default)).await > 0.0);

    // Named: that one, on the fine-tuned model's own map too.
    let mut named = plan_body(4, 20);
    named["options"]["model"] = default.into();
    assert_eq!(models_used(&app, &named).await, (default.into(), default.into()));

    // A mode that runs no model still names the one the plan resolved to.
    let mut pibt = plan_body(4, 20);
    pibt["options"]["mode"] = "pibt".into();
    assert_eq!(models_used(&app, &pibt).await, (TUNED.into(), TUNED.into()));

    // Per-model plan counts: two on each.
    let text = app.metrics().await;
    let finished = |id: &str, mode: &str| {
        metric_or_zero(&text, &plans_series(id, mode, "solved"))
            + metric_or_zero(&text, &plans_series(id, mode, "step_limit"))
    };
    assert_eq!((finished(TUNED, "himap"), finished(TUNED, "pibt")), (1.0, 1.0), "{text}");
    assert_eq!(finished(default, "himap"), 2.0, "{text}");
    for id in [default, TUNED] {
        let info = format!("himap_build_info{{model_id=\"{id}\",version=\"{}\"}} 1", env!("CARGO_PKG_VERSION"));
        assert!(text.contains(&info), "{text}");
    }

    // An unknown id: refused before planning, naming none of the models.
    let mut unknown = plan_body(2, 20);
    unknown["options"]["model"] = "no-such-model".into();
    let (status, body) = contract_error(app.post_json(&unknown).await).await.unwrap();
    assert_eq!(
        (status, body["code"].as_str(), body["field"].as_str()),
        (422, Some("unknown_model"), Some("options.model"))
    );
    let message = body["message"].as_str().unwrap();
    assert!(message.contains("no-such-model") && message.contains("GET /v1/models"), "{message}");
    assert!(!message.contains(default) && !message.contains(TUNED), "{message}");
    assert!(!app.metrics().await.contains("no-such-model"), "no series is labelled with a refused id");
}

/// `Application::build`'s error, which must exist.
async fn build_error(configure: impl FnOnce(&mut himap::service::Settings)) -> String {
    let mut s = test_settings();
    s.model.path = model().0.clone();
    s.workers.torch_threads = 1;
    configure(&mut s);
    match Application::build(s).await {
        Ok(_) => panic!("start-up must fail"),
        Err(e) => e.to_string(),
    }
}

#[tokio::test]
async fn two_models_with_one_id_or_for_one_map_end_start_up_naming_both_files() {
    let dir = scratch().join("conflicting-models");
    std::fs::create_dir_all(&dir).unwrap();

    // The default's weights again, under another file name: the same id.
    let copy = dir.join("copy-of-default.safetensors");
    std::fs::copy(&model().0, &copy).unwrap();
    let err = build_error(|s| s.models.paths = vec![copy.clone()]).await;
    assert!(err.contains("loading the model") && err.contains("two models have the id"), "{err}");
    assert!(err.contains(&model().1), "{err}");
    assert!(err.contains(model().0.to_str().unwrap()) && err.contains(copy.to_str().unwrap()), "{err}");

    // Two ids fine-tuned for one map: a request on it could go to either.
    let (a, b) = (dir.join("tuned-a.safetensors"), dir.join("tuned-b.safetensors"));
    save_tuned(&a, "tuned-a", &rows_10_grid());
    save_tuned(&b, "tuned-b", &rows_10_grid());
    let err = build_error(|s| s.models.paths = vec![a.clone(), b.clone()]).await;
    assert!(err.contains("same map") && err.contains(&map_fingerprint(&rows_10_grid())), "{err}");
    assert!(err.contains(a.to_str().unwrap()) && err.contains(b.to_str().unwrap()), "{err}");

    // The same file named twice is one model, not a conflict.
    let mut s = test_settings();
    s.model.path = model().0.clone();
    s.models.paths = vec![model().0.clone()];
    assert_eq!(s.model_files().unwrap().len(), 1);
}

#[test]
fn an_invalid_extra_model_from_the_environment_ends_start_up_with_its_reason() {
    let bad = scratch().join("not-a-model.safetensors");
    std::fs::write(&bad, b"these are not weights").unwrap();
    let paths = format!("{},{}", models_dir().join("tuned-rows-10.safetensors").display(), bad.display());
    let child = serve(&[("HIMAP_MODEL__PATH", model().0.to_str().unwrap()), ("HIMAP_MODELS__PATHS", &paths)]);
    let out = child.wait_with_output().unwrap();
    assert!(!out.status.success(), "start-up must fail");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not-a-model.safetensors") && err.contains("not a safetensors file"), "{err}");
}
