//! The one error body of the API, `{code, message, field}`, and its HTTP status.
//! Every handler answers errors through [`ApiError`]; nothing else builds an
//! error response.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Serialize;

/// The JSON body of every error response and of the SSE `error` event.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct ErrorBody {
    /// A stable, machine-readable code (snake_case).
    pub code: String,
    /// What went wrong, for a person.
    pub message: String,
    /// The request field at fault (a JSON path like `agents[2].goal`), if any.
    pub field: Option<String>,
}

/// A refused request: the reason it counts under in `himap_rejected_total`
/// (`invalid`, `overloaded`, ...) and the answer.
pub type Refusal = (&'static str, ApiError);

#[derive(Clone, Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub body: ErrorBody,
    /// Seconds for a Retry-After header (503 answers).
    pub retry_after: Option<u64>,
    /// Send `WWW-Authenticate: Bearer` (401 answers).
    pub challenge: bool,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &str, message: impl Into<String>) -> ApiError {
        ApiError {
            status,
            body: ErrorBody { code: code.into(), message: message.into(), field: None },
            retry_after: None,
            challenge: false,
        }
    }

    pub fn with_field(mut self, field: impl Into<String>) -> ApiError {
        self.body.field = Some(field.into());
        self
    }

    pub fn bad_request(code: &str, message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::BAD_REQUEST, code, message)
    }

    /// Well-formed JSON whose content cannot be planned.
    pub fn unprocessable(code: &str, field: impl Into<String>, message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, code, message).with_field(field)
    }

    pub fn overloaded(retry_after: u64) -> ApiError {
        let mut e = ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "overloaded",
            "the server is running as many plans as it is configured for; retry later",
        );
        e.retry_after = Some(retry_after);
        e
    }

    pub fn shutting_down() -> ApiError {
        let mut e = ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "shutting_down", "the server is shutting down");
        e.retry_after = Some(1);
        e
    }

    pub fn unauthorized() -> ApiError {
        let mut e = ApiError::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "this endpoint needs an `Authorization: Bearer <token>` header with the configured token",
        );
        e.challenge = true;
        e
    }

    /// 413: a body (or a gRPC message) over the server's `limit`.
    pub fn body_too_large(limit: usize) -> ApiError {
        ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "body_too_large",
            format!("the request body is over this server's limit of {limit} bytes"),
        )
    }

    pub fn not_found(what: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::NOT_FOUND, "not_found", what)
    }

    /// A `POST /plan` body that is not declared as JSON. The field names the
    /// header, as `Last-Event-ID` below does: the fault is in the request, not its body.
    pub fn unsupported_media_type(found: Option<&str>) -> ApiError {
        let found = match found {
            Some(v) => format!("`{v}`"),
            None => "no Content-Type".into(),
        };
        ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported_media_type",
            format!("the body must be sent as `Content-Type: application/json` (UTF-8); the request has {found}"),
        )
        .with_field("Content-Type")
    }

    /// `found` says what the header held, for a person.
    pub fn invalid_last_event_id(found: &str) -> ApiError {
        ApiError::bad_request(
            "invalid_last_event_id",
            format!("`Last-Event-ID` must be an SSE id this server sent (a plan's step number, a session's event number); found {found}"),
        )
        .with_field("Last-Event-ID")
    }

    /// The contract body for a response that axum (or a layer) produced
    /// without one: the status stays, the code is the status's documented
    /// code (see [`code_for_status`]).
    pub fn from_status(status: StatusCode, message: impl Into<String>) -> ApiError {
        ApiError::new(status, code_for_status(status), message)
    }
}

/// The code of an error answered by the framework rather than a handler:
/// a route with the wrong method, a rejected path, an unreadable request.
pub fn code_for_status(status: StatusCode) -> &'static str {
    match status {
        StatusCode::BAD_REQUEST => "bad_request",
        StatusCode::UNAUTHORIZED => "unauthorized",
        StatusCode::NOT_FOUND => "not_found",
        StatusCode::METHOD_NOT_ALLOWED => "method_not_allowed",
        StatusCode::PAYLOAD_TOO_LARGE => "body_too_large",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => "unsupported_media_type",
        StatusCode::UNPROCESSABLE_ENTITY => "invalid_body",
        StatusCode::SERVICE_UNAVAILABLE => "unavailable",
        StatusCode::GATEWAY_TIMEOUT => "deadline_exceeded",
        s if s.is_client_error() => "bad_request",
        _ => "internal",
    }
}

/// The JSON-mode answer for a plan that ended with an `error` event (its code
/// is the event's): the statuses the README's table names.
pub fn ended_early(body: ErrorBody, retry_after: u64) -> ApiError {
    let status = match body.code.as_str() {
        "deadline_exceeded" => StatusCode::GATEWAY_TIMEOUT,
        "no_plan" => StatusCode::UNPROCESSABLE_ENTITY,
        "shutting_down" => StatusCode::SERVICE_UNAVAILABLE,
        _ => StatusCode::INTERNAL_SERVER_ERROR,
    };
    let mut error = ApiError::new(status, &body.code, body.message);
    error.body.field = body.field;
    if status == StatusCode::SERVICE_UNAVAILABLE {
        error.retry_after = Some(retry_after);
    }
    error
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut response = (self.status, Json(self.body)).into_response();
        let headers = response.headers_mut();
        if let Some(secs) = self.retry_after {
            headers.insert(header::RETRY_AFTER, HeaderValue::from(secs));
        }
        if self.challenge {
            headers.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        response
    }
}
