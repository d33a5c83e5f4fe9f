//! `GET /plans/{id}/instance`: the map and each agent's id, start and goal of
//! a plan the server holds: what the viewer draws under the plan's steps.

use crate::service::error::ApiError;
use crate::service::state::AppState;
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use axum::response::{IntoResponse, Response};
use axum::Json;
use std::sync::Arc;

pub async fn get_instance(State(state): State<Arc<AppState>>, id: Result<Path<String>, PathRejection>) -> Response {
    let id = match super::plan_id(id) {
        Ok(id) => id,
        Err(e) => return e.into_response(),
    };
    match state.store.get(&id) {
        Some(entry) => Json(entry.instance.document(id)).into_response(),
        None => ApiError::not_found(format!("no plan {id} (unknown, or past its retention time)")).into_response(),
    }
}
