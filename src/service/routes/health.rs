//! `/healthz`: the process answers. `/readyz`: the model is loaded, the
//! inference workers are up, and the server is not shutting down; it also
//! says whether the session store is up (a server whose store is down still
//! serves plans, so it stays ready; it refuses sessions, 503 `store_unavailable`).

use crate::service::state::AppState;
use axum::extract::State;
use axum::http::StatusCode;
use axum::Json;
use serde_json::{json, Value};
use std::sync::Arc;

pub async fn healthz() -> Json<Value> {
    Json(json!({"status": "alive"}))
}

pub async fn readyz(State(state): State<Arc<AppState>>) -> (StatusCode, Json<Value>) {
    let model = state.source.ready();
    let draining = state.shutdown.is_begun();
    let ready = model && !draining;
    // Not opened, or refusing writes now.
    let store_refusal = state.sessions.store_refusal();
    let status = if ready { StatusCode::OK } else { StatusCode::SERVICE_UNAVAILABLE };
    let body = json!({
        "status": if ready { "ready" } else { "not_ready" },
        "model_loaded": model,
        "workers_up": model,
        "shutting_down": draining,
        "live_plans": state.metrics.live_plans.get(),
        "session_store": {
            "kind": state.settings.sessions.store,
            "available": store_refusal.is_none(),
            "error": store_refusal,
        },
    });
    (status, Json(body))
}
