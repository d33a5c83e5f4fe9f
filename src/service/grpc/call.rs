//! What every gRPC call of the `Planner` service shares, whichever of its
//! methods (one-shot plans in `planner`, session streams in
//! `session_stream`): the call's request id and deadline, its refusals, the
//! ids it names.

use super::{deadline, status};
use crate::service::error::{ApiError, Refusal};
use crate::service::layers;
use crate::service::metrics::Transport;
use crate::service::state::AppState;
use std::time::Duration;
use tonic::{Request, Status};
use tower_http::request_id::RequestId;
use uuid::Uuid;

/// What every call carries: its request id (set by the request-id layer,
/// which also puts it in the answer's metadata) and the client's deadline.
pub(super) struct Call {
    pub request_id: String,
    pub deadline: Option<Duration>,
}

impl Call {
    pub(super) fn of<T>(request: &Request<T>) -> Call {
        let request_id = request.extensions().get::<RequestId>().map(layers::request_id_of).unwrap_or_default();
        Call { request_id, deadline: deadline::of(request.metadata()) }
    }

    /// A refusal as the call's status, counted as HTTP counts it.
    pub(super) fn refuse(&self, state: &AppState, (reason, error): Refusal) -> Status {
        state.metrics.reject(reason, Transport::Grpc);
        tracing::info!(request_id = %self.request_id, code = %error.body.code, field = ?error.body.field, "grpc request refused");
        status::to_status(&error)
    }
}

/// A uuid given in a request field (404 naming the field otherwise, as a
/// path that is not an id is over HTTP).
pub(super) fn parse_id(text: &str, what: &str, field: &str) -> Result<Uuid, ApiError> {
    Uuid::parse_str(text.trim())
        .map_err(|_| ApiError::not_found(format!("`{text}` is not a {what} id")).with_field(field))
}
