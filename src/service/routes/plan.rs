//! `POST /plan`: read the body (bounded), admit it ([`run::admit`]: a
//! live-plan permit, then the body validated, its model, the start), and answer
//! with its event stream or, for JSON clients, the whole plan when it ends.

use crate::service::error::{ApiError, Refusal};
use crate::service::layers;
use crate::service::metrics::Transport;
use crate::service::plan::plan_sse::{self, Resume};
use crate::service::plan::run;
use crate::service::state::AppState;
use axum::body::Body;
use axum::extract::{Extension, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use std::sync::Arc;
use tower_http::request_id::RequestId;

pub async fn post_plan(
    State(state): State<Arc<AppState>>,
    Extension(request_id): Extension<RequestId>,
    headers: HeaderMap,
    body: Body,
) -> Response {
    match admit(&state, &headers, body, layers::request_id_of(&request_id)).await {
        Ok(response) => response,
        Err((reason, e)) => {
            state.metrics.reject(reason, Transport::Http);
            tracing::info!(code = %e.body.code, field = ?e.body.field, "plan request refused");
            e.into_response()
        }
    }
}

async fn admit(
    state: &Arc<AppState>,
    headers: &HeaderMap,
    body: Body,
    request_id: String,
) -> Result<Response, Refusal> {
    run::refuse_if_draining(state)?;
    let bytes = read_body(headers, body, state.settings.server.body_limit_bytes).await?;
    let watcher = run::admit(state, bytes, Transport::Http, request_id).await?;
    let id = watcher.entry.id;

    let location = HeaderValue::from_str(&format!("/plans/{id}")).ok();
    let plan_id = HeaderValue::from_str(&id.to_string()).ok();
    let mut response = if super::wants_sse(headers) {
        plan_sse::response(watcher, Resume::FromStart, state.settings.keepalive()).into_response()
    } else {
        // JSON: the whole plan once it has ended. Dropping this future (the
        // client went away) drops the watcher, which cancels the plan.
        let mut watcher = watcher;
        let mut seen = 0;
        while !watcher.entry.is_finished() {
            watcher.wait_beyond(seen).await;
            seen = watcher.entry.events_from(0).len();
        }
        match watcher.entry.document() {
            Some(doc) => match &doc.error {
                None => Json(doc).into_response(),
                Some(err) => crate::service::error::ended_early(err.clone(), state.settings.limits.retry_after_seconds)
                    .into_response(),
            },
            None => {
                ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", "the plan left no record").into_response()
            }
        }
    };
    if let (Some(loc), Some(pid)) = (location, plan_id) {
        response.headers_mut().insert(header::LOCATION, loc);
        response.headers_mut().insert("x-plan-id", pid);
    }
    Ok(response)
}

/// The body, declared as JSON (415 otherwise, before anything is read) and at
/// most `limit` bytes: 413 past it, whether announced by Content-Length or
/// found while reading.
pub(super) async fn read_body(headers: &HeaderMap, body: Body, limit: usize) -> Result<axum::body::Bytes, Refusal> {
    check_content_type(headers).map_err(|e| ("invalid", e))?;
    // The route's body-limit layer refuses an announced length over the limit
    // before this runs, and ends a longer chunked body with a length-limit
    // error; `limit` here says the same for a body read by other means.
    let too_large = || ("too_large", ApiError::body_too_large(limit));
    axum::body::to_bytes(body, limit).await.map_err(|e| {
        // axum reports the limit as an error whose chain says "length limit exceeded".
        let mut is_limit = false;
        let mut cause: Option<&dyn std::error::Error> = Some(&e);
        while let Some(c) = cause {
            is_limit |= c.to_string().contains("length limit");
            cause = c.source();
        }
        if is_limit {
            too_large()
        } else {
            ("invalid", ApiError::bad_request("unreadable_body", format!("the request body could not be read: {e}")))
        }
    })
}

/// Longest Content-Type echoed back in a 415's message.
const ECHO_LIMIT: usize = 100;

/// Exactly one `Content-Type`, and it is JSON. A missing one is refused too:
/// every client the project ships sends it, and guessing would let a form post
/// (`curl -d`'s default) be read as JSON by accident.
pub(super) fn check_content_type(headers: &HeaderMap) -> Result<(), ApiError> {
    let mut values = headers.get_all(header::CONTENT_TYPE).iter();
    let (first, second) = (values.next(), values.next());
    let Some(value) = first else {
        return Err(ApiError::unsupported_media_type(None));
    };
    let text = value.to_str().ok();
    if second.is_none() && text.is_some_and(is_json_media_type) {
        return Ok(());
    }
    let shown: String = match (text, second) {
        (Some(_), Some(_)) => "more than one Content-Type".into(),
        (Some(t), None) => t.chars().take(ECHO_LIMIT).collect(),
        (None, _) => "a Content-Type that is not text".into(),
    };
    Err(ApiError::unsupported_media_type(Some(&shown)))
}

/// `application/json`, any case, with optional parameters; a `charset` must be
/// UTF-8 (RFC 8259: JSON between systems is UTF-8, and the body is decoded so).
fn is_json_media_type(value: &str) -> bool {
    let mut parts = value.split(';');
    let media = parts.next().unwrap_or_default().trim();
    if !media.eq_ignore_ascii_case("application/json") {
        return false;
    }
    parts.all(|param| match param.split_once('=') {
        Some((name, v)) if name.trim().eq_ignore_ascii_case("charset") => {
            v.trim().trim_matches('"').eq_ignore_ascii_case("utf-8")
        }
        Some(_) => true,
        None => param.trim().is_empty(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(values: &[&str]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for v in values {
            h.append(header::CONTENT_TYPE, HeaderValue::from_str(v).expect("header"));
        }
        h
    }

    #[test]
    fn json_with_or_without_a_utf8_charset_is_accepted() {
        for ok in [
            "application/json",
            "Application/JSON",
            "application/json; charset=utf-8",
            "application/json;charset=\"UTF-8\"",
        ] {
            assert!(check_content_type(&with(&[ok])).is_ok(), "{ok}");
        }
    }

    #[test]
    fn anything_else_is_415_naming_the_header() {
        let cases: &[&[&str]] = &[
            &[],
            &["text/plain"],
            &["application/x-www-form-urlencoded"],
            &["application/json; charset=latin-1"],
            &["application/jsonp"],
            &["application/json", "application/json"],
        ];
        for values in cases {
            let e = check_content_type(&with(values)).unwrap_err();
            assert_eq!(e.status, StatusCode::UNSUPPORTED_MEDIA_TYPE, "{values:?}");
            assert_eq!(e.body.code, "unsupported_media_type");
            assert_eq!(e.body.field.as_deref(), Some("Content-Type"));
        }
    }
}
