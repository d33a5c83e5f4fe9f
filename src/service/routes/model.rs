//! `GET /v1/models`: every model the server holds, and which is the default;
//! `GET /v1/model`: the default alone (the endpoint from before there were
//! several, kept as it was).

use crate::service::models::ModelList;
use crate::service::source::ModelInfo;
use crate::service::state::AppState;
use axum::extract::State;
use axum::Json;
use std::sync::Arc;

pub async fn get_model(State(state): State<Arc<AppState>>) -> Json<ModelInfo> {
    Json(state.source.models().default_model().clone())
}

pub async fn list_models(State(state): State<Arc<AppState>>) -> Json<ModelList> {
    Json(state.source.models().listing())
}
