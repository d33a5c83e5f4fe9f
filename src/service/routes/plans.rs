//! `GET /plans/{id}`: a plan, running or finished (for `plans.retention_seconds`).
//! JSON: the plan so far as one document. `Accept: text/event-stream`: its
//! events, resumed after the step in `Last-Event-ID` when one is given; the
//! stream follows a running plan live (and keeps it alive while connected).

use crate::service::error::ApiError;
use crate::service::plan::plan_sse::{self, Resume};
use crate::service::state::AppState;
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use axum::http::HeaderMap;
use axum::response::{IntoResponse, Response};
use axum::Json;
use std::sync::Arc;

pub async fn get_plan(
    State(state): State<Arc<AppState>>,
    id: Result<Path<String>, PathRejection>,
    headers: HeaderMap,
) -> Response {
    let id = match super::plan_id(id) {
        Ok(id) => id,
        Err(e) => return e.into_response(),
    };
    // The header is checked before the lookup: a bad request is a 400 whether or not the plan exists.
    let resume = match super::wants_sse(&headers).then(|| resume(&headers)).transpose() {
        Ok(resume) => resume,
        Err(e) => return e.into_response(),
    };
    let Some(entry) = state.store.get(&id) else {
        return ApiError::not_found(format!("no plan {id} (unknown, or past its retention time)")).into_response();
    };
    if let Some(resume) = resume {
        return plan_sse::response(entry.watch(), resume, state.settings.keepalive()).into_response();
    }
    match entry.document() {
        Some(doc) => Json(doc).into_response(),
        None => ApiError::not_found(format!("plan {id} has not started yet")).into_response(),
    }
}

/// Where an SSE client resumes, from its `Last-Event-ID` (400 if it is not one of ours).
fn resume(headers: &HeaderMap) -> Result<Resume, ApiError> {
    let text = super::last_event_id(headers)?;
    Resume::from_last_event_id(text).map_err(plan_sse::BadLastEventId::into_api_error)
}
