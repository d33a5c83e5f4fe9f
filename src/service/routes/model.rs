//! `GET /v1/model`: the default model's id and metadata.

use crate::service::source::ModelInfo;
use crate::service::state::AppState;
use axum::extract::State;
use axum::Json;
use std::sync::Arc;

pub async fn get_model(State(state): State<Arc<AppState>>) -> Json<ModelInfo> {
    Json(state.source.models().default_model().clone())
}
