//! The error contract as gRPC statuses: an [`ApiError`]'s HTTP status picks
//! the code, and its `{code, field}` travel in the status details, so a gRPC
//! client branches on the same codes a JSON client does.
//!
//! | HTTP | gRPC |
//! |---|---|
//! | 400, 413, 415, 422 | `INVALID_ARGUMENT` |
//! | 401 | `UNAUTHENTICATED` |
//! | 404 | `NOT_FOUND` |
//! | 409 (`session_ended`) | `FAILED_PRECONDITION` |
//! | 503 `overloaded` | `RESOURCE_EXHAUSTED`, with RetryInfo |
//! | 503 otherwise (`shutting_down`, `planner_unavailable`) | `UNAVAILABLE`, with RetryInfo when HTTP sends Retry-After |
//! | 504 (`deadline_exceeded`) | `DEADLINE_EXCEEDED` |
//! | anything else | `INTERNAL` |
//!
//! Details: a `google.rpc.ErrorInfo` (reason = the contract's `code`,
//! domain `himap`, metadata `field` when there is one), a
//! `google.rpc.BadRequest` naming the field for `INVALID_ARGUMENT`, and a
//! `google.rpc.RetryInfo` where HTTP would send `Retry-After`.

use crate::service::error::ApiError;
use axum::http::StatusCode;
use std::collections::HashMap;
use std::time::Duration;
use tonic::{Code, Status};
use tonic_types::{ErrorDetails, StatusExt};

/// The `domain` of every ErrorInfo this server sends.
pub const DOMAIN: &str = "himap";

pub fn code_for(error: &ApiError) -> Code {
    match error.status {
        StatusCode::BAD_REQUEST
        | StatusCode::PAYLOAD_TOO_LARGE
        | StatusCode::UNSUPPORTED_MEDIA_TYPE
        | StatusCode::UNPROCESSABLE_ENTITY => Code::InvalidArgument,
        StatusCode::UNAUTHORIZED => Code::Unauthenticated,
        StatusCode::NOT_FOUND => Code::NotFound,
        StatusCode::CONFLICT => Code::FailedPrecondition,
        StatusCode::SERVICE_UNAVAILABLE if error.body.code == "overloaded" => Code::ResourceExhausted,
        StatusCode::SERVICE_UNAVAILABLE => Code::Unavailable,
        StatusCode::GATEWAY_TIMEOUT => Code::DeadlineExceeded,
        _ => Code::Internal,
    }
}

/// The status for an error of the contract.
pub fn to_status(error: &ApiError) -> Status {
    let code = code_for(error);
    let body = &error.body;
    let mut metadata = HashMap::new();
    if let Some(field) = &body.field {
        metadata.insert("field".to_owned(), field.clone());
    }
    let mut details = ErrorDetails::with_error_info(body.code.clone(), DOMAIN, metadata);
    if let (Code::InvalidArgument, Some(field)) = (code, &body.field) {
        details.add_bad_request_violation(field.clone(), body.message.clone());
    }
    if let Some(secs) = error.retry_after {
        details.set_retry_info(Some(Duration::from_secs(secs)));
    }
    Status::with_error_details(code, body.message.clone(), details)
}

/// A status's contract `code` and `field`, read back from its details (for
/// clients and tests).
pub fn contract_of(status: &Status) -> Option<(String, Option<String>)> {
    let info = status.get_details_error_info()?;
    Some((info.reason, info.metadata.get("field").cloned()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::error::ErrorBody;

    #[test]
    fn each_class_maps_to_its_code_with_the_contract_in_the_details() {
        let invalid = ApiError::unprocessable("invalid_goal", "agents[2].goal", "a wall");
        let status = to_status(&invalid);
        assert_eq!(status.code(), Code::InvalidArgument);
        assert_eq!(contract_of(&status), Some(("invalid_goal".into(), Some("agents[2].goal".into()))));
        let bad = status.get_details_bad_request().expect("a BadRequest");
        assert_eq!(bad.field_violations[0].field, "agents[2].goal");

        let overloaded = to_status(&ApiError::overloaded(3));
        assert_eq!(overloaded.code(), Code::ResourceExhausted);
        assert_eq!(overloaded.get_details_retry_info().and_then(|r| r.retry_delay), Some(Duration::from_secs(3)));
        assert_eq!(to_status(&ApiError::shutting_down()).code(), Code::Unavailable);
        assert_eq!(to_status(&ApiError::unauthorized()).code(), Code::Unauthenticated);
        assert_eq!(to_status(&ApiError::not_found("no plan")).code(), Code::NotFound);
        let late = crate::service::error::ended_early(
            ErrorBody { code: "deadline_exceeded".into(), message: "late".into(), field: None },
            1,
        );
        assert_eq!(to_status(&late).code(), Code::DeadlineExceeded);
    }
}
