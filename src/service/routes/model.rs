//! `GET /v1/models`: every model the server holds, and which is the default;
//! `GET /v1/model`: the default alone (the endpoint from before there were
//! several, kept as it was).

use crate::service::source::ModelInfo;
use crate::service::state::AppState;
use axum::extract::State;
use axum::Json;
use serde::Serialize;
use std::sync::Arc;

pub async fn get_model(State(state): State<Arc<AppState>>) -> Json<ModelInfo> {
    Json(state.source.models().default_model().clone())
}

#[derive(Serialize)]
pub struct ModelList {
    /// The default model's id.
    default: String,
    /// Every model, the default first, then the extras as configured.
    models: Vec<ModelInfo>,
}

pub async fn list_models(State(state): State<Arc<AppState>>) -> Json<ModelList> {
    let models = state.source.models();
    Json(ModelList { default: models.default_model().model_id.clone(), models: models.all().to_vec() })
}
