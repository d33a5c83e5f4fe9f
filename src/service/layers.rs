//! The tower layers both transports run, in one place: the request id
//! (tower-http's set and propagate layers, a uuid, the client's own only when
//! it is one), the `request` span carrying it (tower-http's `TraceLayer`),
//! and the bearer check ([`RequireBearer`], ours: the library's
//! `ValidateRequestHeader` compares tokens with `==`, which leaks by timing).
//! Each transport stacks them with its own (`routes::finish` for HTTP:
//! compression, body limits, timeouts, the error contract, request metrics;
//! `grpc::serve`), and each has tower-http's panic catcher answering in its
//! own error form.

use crate::service::auth;
use axum::http::{header, HeaderName, HeaderValue, Request, Response};
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use tower::{Layer, Service};
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, RequestId, SetRequestIdLayer};
use tower_http::trace::{DefaultOnBodyChunk, DefaultOnEos, DefaultOnFailure, DefaultOnResponse, TraceLayer};
use uuid::Uuid;

pub const REQUEST_ID: HeaderName = HeaderName::from_static("x-request-id");

/// A request's id, as [`SetRequestIdLayer`] left it in its extensions.
pub fn request_id_of(id: &RequestId) -> String {
    id.header_value().to_str().unwrap_or_default().to_owned()
}

/// A client's `x-request-id` is kept only when it is a uuid, and then in
/// its plain hyphenated form: anything else (a log-injection attempt, a
/// 10 kB header) is dropped here, and [`SetRequestIdLayer`] makes one.
pub fn keep_only_uuid_ids<B>(mut request: Request<B>) -> Request<B> {
    let Some(given) = request.headers().get(&REQUEST_ID) else { return request };
    let uuid = given.to_str().ok().and_then(|s| Uuid::parse_str(s.trim()).ok());
    match uuid.and_then(|u| HeaderValue::from_str(&u.to_string()).ok()) {
        Some(plain) => request.headers_mut().insert(REQUEST_ID, plain),
        None => request.headers_mut().remove(&REQUEST_ID),
    };
    request
}

pub fn set_request_id() -> SetRequestIdLayer<MakeRequestUuid> {
    SetRequestIdLayer::new(REQUEST_ID, MakeRequestUuid)
}

pub fn propagate_request_id() -> PropagateRequestIdLayer {
    PropagateRequestIdLayer::new(REQUEST_ID)
}

/// The span every request runs in: its id, method and route (the matched
/// route over HTTP, the method's path over gRPC).
pub fn request_span<B>(request: &Request<B>) -> tracing::Span {
    let id = request.extensions().get::<RequestId>().map(request_id_of).unwrap_or_default();
    let route = request
        .extensions()
        .get::<axum::extract::MatchedPath>()
        .map(|p| p.as_str().to_owned())
        .unwrap_or_else(|| request.uri().path().to_owned());
    tracing::info_span!("request", request_id = %id, method = %request.method(), route = %route)
}

/// `trace` (tower-http's `TraceLayer` for HTTP or for gRPC) with the
/// service's span and levels: no line per request at `info` (a plan logs
/// its own), the answer and failures at `debug`.
pub fn traced<M, B>(
    trace: TraceLayer<M>,
) -> TraceLayer<
    M,
    fn(&Request<B>) -> tracing::Span,
    (),
    DefaultOnResponse,
    DefaultOnBodyChunk,
    DefaultOnEos,
    DefaultOnFailure,
> {
    trace
        .make_span_with(request_span::<B> as fn(&Request<B>) -> tracing::Span)
        .on_request(())
        .on_response(DefaultOnResponse::new().level(tracing::Level::DEBUG))
        .on_failure(DefaultOnFailure::new().level(tracing::Level::DEBUG))
}

/// A caught panic's message, for its log line.
pub fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_default()
}

/// The answer to a request without the configured token, in its transport's
/// error form (the contract's 401 body, or an `UNAUTHENTICATED` status).
pub type Refuse<B> = Arc<dyn Fn() -> Response<B> + Send + Sync>;

/// Lets a request through only with `Authorization: Bearer <token>` when a
/// token is configured ([`auth::bearer_accepted`]); answers [`Refuse`]
/// otherwise, without calling the service.
pub struct RequireBearer<B> {
    token: Arc<str>,
    refuse: Refuse<B>,
}

impl<B> RequireBearer<B> {
    pub fn new(token: &str, refuse: Refuse<B>) -> RequireBearer<B> {
        RequireBearer { token: token.into(), refuse }
    }
}

impl<B> Clone for RequireBearer<B> {
    fn clone(&self) -> Self {
        RequireBearer { token: self.token.clone(), refuse: self.refuse.clone() }
    }
}

impl<S, B> Layer<S> for RequireBearer<B> {
    type Service = Bearer<S, B>;

    fn layer(&self, inner: S) -> Bearer<S, B> {
        Bearer { inner, rule: self.clone() }
    }
}

pub struct Bearer<S, B> {
    inner: S,
    rule: RequireBearer<B>,
}

impl<S: Clone, B> Clone for Bearer<S, B> {
    fn clone(&self) -> Self {
        Bearer { inner: self.inner.clone(), rule: self.rule.clone() }
    }
}

impl<S, ReqBody, B> Service<Request<ReqBody>> for Bearer<S, B>
where
    S: Service<Request<ReqBody>, Response = Response<B>>,
    S::Future: Send + 'static,
    S::Error: Send + 'static,
    B: Send + 'static,
{
    type Response = Response<B>;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Response<B>, S::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), S::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, request: Request<ReqBody>) -> Self::Future {
        let given = request.headers().get(header::AUTHORIZATION).and_then(|v| v.to_str().ok());
        if auth::bearer_accepted(&self.rule.token, given) {
            return Box::pin(self.inner.call(request));
        }
        let refused = (self.rule.refuse)();
        Box::pin(std::future::ready(Ok(refused)))
    }
}
