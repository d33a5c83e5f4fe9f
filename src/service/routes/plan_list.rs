//! `GET /plans`: every plan the server holds (running, or finished within
//! `plans.retention_seconds`), newest first, one line each; the start page's list.

use crate::service::plan::plan_view::PlanList;
use crate::service::state::AppState;
use axum::extract::State;
use axum::Json;
use std::sync::Arc;

pub async fn list_plans(State(state): State<Arc<AppState>>) -> Json<PlanList> {
    Json(PlanList { plans: state.store.list().iter().map(|e| e.listing()).collect() })
}
