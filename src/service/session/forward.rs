//! Any replica answers for any session (a store replicas share): a request
//! for a session this replica does not hold is passed, as it came, to the
//! replica that does (the store names it and where it answers), and its
//! answer streamed back, events included. So no affinity is needed, and a
//! client that reconnects to another pod with `Last-Event-ID` gets exactly
//! the events it missed: they come from the one log the holder keeps.
//!
//! While a session changes hands (its holder died and its lease has not run
//! out, or another replica is taking it up) the request waits, up to a
//! lease and a sweep, for the next holder; a holder that cannot be reached
//! is tried again only when the request never reached it (a refused
//! connection), so a command is never sent twice by this layer.

use crate::service::error::ApiError;
use crate::service::state::AppState;
use axum::body::{Body, Bytes};
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, HeaderName, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use futures_util::StreamExt;
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};
use uuid::Uuid;

/// Marks a request one replica passed to another: it is answered where it
/// lands, never passed on again (no loops between replicas that disagree).
pub const FORWARDED: HeaderName = HeaderName::from_static("x-himap-forwarded");

/// How often a request waiting for a session's next holder looks again.
const LOOK_EVERY: Duration = Duration::from_millis(200);

/// Headers that belong to one connection, not to the request or answer.
const HOP_BY_HOP: &[HeaderName] = &[
    header::CONNECTION,
    header::HOST,
    header::CONTENT_LENGTH,
    header::TRANSFER_ENCODING,
    header::TE,
    header::TRAILER,
    header::UPGRADE,
    header::PROXY_AUTHORIZATION,
];

fn client() -> &'static reqwest::Client {
    static CLIENT: OnceLock<reqwest::Client> = OnceLock::new();
    CLIENT.get_or_init(|| {
        reqwest::Client::builder()
            .connect_timeout(Duration::from_secs(2))
            // Replicas pass on what they are given: a redirect is the client's to follow.
            .redirect(reqwest::redirect::Policy::none())
            .build()
            .unwrap_or_default()
    })
}

/// The session a `/sessions/{id}…` path names.
fn session_of(path: &str) -> Option<Uuid> {
    let rest = path.strip_prefix("/sessions/")?;
    Uuid::parse_str(rest.split('/').next()?).ok()
}

/// The middleware on the session routes that name a session.
pub async fn to_holder(State(state): State<Arc<AppState>>, request: Request, next: Next) -> Response {
    let Some(writer) = state.sessions.writer() else { return next.run(request).await };
    let store = writer.store().clone();
    let Some(renew) = store.renew_every() else { return next.run(request).await };
    let sweep = renew.min(super::api::SWEEP_EVERY);
    let Some(id) = session_of(request.uri().path()) else { return next.run(request).await };
    if state.sessions.get(&id).is_some() {
        return next.run(request).await;
    }
    if request.headers().contains_key(&FORWARDED) {
        // Passed here by a replica that read the store before the session
        // moved (or to a new process at a dead holder's address): the
        // sender retries once the next holder has it.
        return moving(id);
    }
    let (parts, body) = request.into_parts();
    // The body limit wraps this layer: what is read here is within it.
    let body = match axum::body::to_bytes(body, usize::MAX).await {
        Ok(body) => body,
        Err(_) => return ApiError::body_too_large(state.settings.sessions.body_limit_bytes).into_response(),
    };
    let lease = Duration::from_secs_f64(state.settings.sessions.lease_seconds);
    let give_up = Instant::now() + lease + 2 * sweep + Duration::from_secs(1);
    loop {
        let asking = store.clone();
        let holder = match tokio::task::spawn_blocking(move || asking.holder(id)).await {
            Ok(Ok(holder)) => holder,
            Ok(Err(e)) => return store_unavailable(&e.to_string()),
            Err(e) => return store_unavailable(&e.to_string()),
        };
        match holder {
            // Unknown to the store: the route's own answer (404).
            None => return next.run(Request::from_parts(parts, Body::from(body))).await,
            // This replica holds it (it is being taken up here), or kept it
            // readable after it ended here.
            Some(h) if h.mine && (h.ended || state.sessions.get(&id).is_some()) => {
                return next.run(Request::from_parts(parts, Body::from(body))).await
            }
            Some(h) if !h.mine && !h.at_this_address && (h.live || h.ended) => {
                match pass_on(&state, &h.address, &parts, &body).await {
                    Ok(answer) => return answer,
                    // Never reached it: the holder is gone, a takeover is due.
                    Err(e) if e.is_connect() => {
                        if h.ended {
                            return next.run(Request::from_parts(parts, Body::from(body))).await;
                        }
                        tracing::debug!(session = %id, holder = %h.address, error = %e, "the session's holder is unreachable; waiting for the next");
                    }
                    Err(e) => {
                        let message = format!("the replica holding session {id} did not answer: {e}");
                        return ApiError::new(StatusCode::BAD_GATEWAY, "holder_unreachable", message).into_response();
                    }
                }
            }
            // Its lease ran out, or it is being taken up here: the next holder is due.
            Some(_) => {}
        }
        if Instant::now() >= give_up || state.shutdown.is_begun() {
            return moving(id);
        }
        tokio::time::sleep(LOOK_EVERY).await;
    }
}

/// Sends the request to `address` and streams its answer back; the stream
/// ends when this server shuts down (its clients reconnect elsewhere).
async fn pass_on(
    state: &Arc<AppState>,
    address: &str,
    parts: &axum::http::request::Parts,
    body: &Bytes,
) -> Result<Response, reqwest::Error> {
    let path = parts.uri.path_and_query().map_or(parts.uri.path(), |p| p.as_str());
    let mut headers = without_hop_by_hop(&parts.headers);
    headers.insert(FORWARDED, header::HeaderValue::from_static("1"));
    let answer = client()
        .request(parts.method.clone(), format!("{address}{path}"))
        .headers(headers)
        .body(body.clone())
        .send()
        .await?;
    let mut response = Response::builder().status(answer.status());
    if let Some(h) = response.headers_mut() {
        *h = without_hop_by_hop(answer.headers());
    }
    let shutdown = state.shutdown.clone();
    let stream = answer.bytes_stream().take_until(Box::pin(async move { shutdown.begun().await }));
    Ok(response.body(Body::from_stream(stream)).unwrap_or_else(|e| {
        ApiError::new(StatusCode::BAD_GATEWAY, "holder_unreachable", e.to_string()).into_response()
    }))
}

fn without_hop_by_hop(headers: &HeaderMap) -> HeaderMap {
    let mut kept = headers.clone();
    for name in HOP_BY_HOP {
        kept.remove(name);
    }
    kept
}

/// 503 to retry: the session is changing replicas.
fn moving(id: Uuid) -> Response {
    let mut e = ApiError::new(
        StatusCode::SERVICE_UNAVAILABLE,
        "session_moving",
        format!("session {id} is changing replicas; retry"),
    );
    e.retry_after = Some(1);
    e.into_response()
}

fn store_unavailable(why: &str) -> Response {
    let message = format!("the session store cannot say which replica holds the session: {why}");
    ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "store_unavailable", message).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_session_path_names_its_session() {
        let id = Uuid::new_v4();
        assert_eq!(session_of(&format!("/sessions/{id}")), Some(id));
        assert_eq!(session_of(&format!("/sessions/{id}/events")), Some(id));
        assert_eq!(session_of("/sessions"), None);
        assert_eq!(session_of("/sessions/not-an-id/tasks"), None);
        assert_eq!(session_of("/plans/x"), None);
    }
}
