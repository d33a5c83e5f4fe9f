//! The viewer's routes: its page at `/` (the start view), at
//! `/plans/{id}/view` and at `/sessions/{id}/view`, and its files at `/viewer/{file}`. They are served
//! without the bearer token, since a browser cannot attach one to a page
//! load and they carry no plan data: the page fetches every plan, list and
//! instance from the API routes with the token the user gives it.

use crate::service::error::ApiError;
use crate::service::viewer;
use axum::extract::rejection::PathRejection;
use axum::extract::Path;
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};

pub async fn start_page() -> Response {
    page()
}

/// The page for one plan; the id is checked here (a 404 for what cannot be a
/// plan id), the plan itself by the page's own API call.
pub async fn view_page(id: Result<Path<String>, PathRejection>) -> Response {
    match super::plan_id(id) {
        Ok(_) => page(),
        Err(e) => e.into_response(),
    }
}

/// The page for one session, as [`view_page`] for a plan.
pub async fn session_page(id: Result<Path<String>, PathRejection>) -> Response {
    match super::path_id(id, "session") {
        Ok(_) => page(),
        Err(e) => e.into_response(),
    }
}

pub async fn asset(file: Result<Path<String>, PathRejection>) -> Response {
    let found = file.ok().and_then(|Path(name)| viewer::asset(&name));
    match found {
        Some((content_type, body)) => with_headers(body, content_type),
        None => ApiError::not_found("no such viewer file").into_response(),
    }
}

fn page() -> Response {
    with_headers(viewer::PAGE, "text/html; charset=utf-8")
}

fn with_headers(body: &'static str, content_type: &'static str) -> Response {
    let mut r = body.into_response();
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    h.insert(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(viewer::CONTENT_SECURITY_POLICY));
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    // The files change only with the binary; revalidating each load keeps
    // a browser from running a page against a newer server's API.
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    r
}
