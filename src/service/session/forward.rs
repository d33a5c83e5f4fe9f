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
use crate::service::session::store::{Holder, SessionStore};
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
pub const FORWARDED: HeaderName = HeaderName::from_static(FORWARDED_NAME);
pub const FORWARDED_NAME: &str = "x-himap-forwarded";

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

/// Where a session is, for a request this replica cannot answer itself.
pub enum Located {
    /// This replica holds it (it was being taken up here), or kept it
    /// readable after it ended here: the route answers.
    Here,
    /// The store has no such session: the route answers (404).
    Unknown,
    /// Another replica holds it (or keeps it readable, ended).
    At(Holder),
}

/// Why a request for a session could not be sent anywhere.
pub enum Unlocated {
    /// It is still changing hands after the wait (or this server is stopping).
    Moving,
    /// The store cannot say who holds it.
    StoreDown(String),
}

impl Unlocated {
    pub fn error(&self, id: Uuid) -> ApiError {
        match self {
            Unlocated::Moving => {
                let message = format!("session {id} is changing replicas; retry");
                let mut e = ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "session_moving", message);
                e.retry_after = Some(1);
                e
            }
            Unlocated::StoreDown(why) => {
                let message = format!("the session store cannot say which replica holds the session: {why}");
                ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "store_unavailable", message)
            }
        }
    }
}

/// How long a request waits for a session to change hands: a lease, two
/// sweeps and a second.
pub fn patience(state: &AppState, store: &dyn SessionStore) -> Option<Duration> {
    let sweep = super::api::sweep_every(store)?;
    let lease = Duration::from_secs_f64(state.settings.sessions.lease_seconds);
    Some(lease + 2 * sweep + Duration::from_secs(1))
}

/// Where session `id` is, waiting (until `give_up`) while it changes hands:
/// its lease ran out and no replica has taken it yet, it is being taken up
/// here, or its holder's address is this replica's (a restarted pod).
pub async fn locate(
    state: &AppState,
    store: &Arc<dyn SessionStore>,
    id: Uuid,
    give_up: Instant,
) -> Result<Located, Unlocated> {
    loop {
        let asking = store.clone();
        let holder = match tokio::task::spawn_blocking(move || asking.holder(id)).await {
            Ok(Ok(holder)) => holder,
            Ok(Err(e)) => return Err(Unlocated::StoreDown(e.to_string())),
            Err(e) => return Err(Unlocated::StoreDown(e.to_string())),
        };
        match holder {
            None => return Ok(Located::Unknown),
            Some(h) if h.mine && (h.ended || state.sessions.get(&id).is_some()) => return Ok(Located::Here),
            Some(h) if !h.mine && !h.at_this_address && (h.live || h.ended) => return Ok(Located::At(h)),
            Some(_) => {}
        }
        if Instant::now() >= give_up || state.shutdown.is_begun() {
            return Err(Unlocated::Moving);
        }
        tokio::time::sleep(LOOK_EVERY).await;
    }
}

/// The middleware on the session routes that name a session.
pub async fn to_holder(State(state): State<Arc<AppState>>, request: Request, next: Next) -> Response {
    let Some(writer) = state.sessions.writer() else { return next.run(request).await };
    let store = writer.store().clone();
    let Some(patience) = patience(&state, &*store) else { return next.run(request).await };
    let Some(id) = session_of(request.uri().path()) else { return next.run(request).await };
    if state.sessions.get(&id).is_some() {
        return next.run(request).await;
    }
    if request.headers().contains_key(&FORWARDED) {
        // Passed here by a replica that read the store before the session
        // moved (or to a new process at a dead holder's address): the
        // sender retries once the next holder has it.
        return Unlocated::Moving.error(id).into_response();
    }
    let (parts, body) = request.into_parts();
    // The body limit wraps this layer: what is read here is within it.
    let body = match axum::body::to_bytes(body, usize::MAX).await {
        Ok(body) => body,
        Err(_) => return ApiError::body_too_large(state.settings.sessions.body_limit_bytes).into_response(),
    };
    let give_up = Instant::now() + patience;
    loop {
        let holder = match locate(&state, &store, id, give_up).await {
            Ok(Located::At(holder)) => holder,
            Ok(Located::Here | Located::Unknown) => {
                return next.run(Request::from_parts(parts, Body::from(body))).await;
            }
            Err(why) => return why.error(id).into_response(),
        };
        match pass_on(&state, &holder.address, &parts, &body, patience).await {
            Ok(answer) => return answer,
            // Never reached it: the holder is gone, a takeover is due.
            Err(Failed::Unreached(e)) if !holder.ended && Instant::now() < give_up => {
                tracing::debug!(session = %id, holder = %holder.address, error = %e, "the session's holder is unreachable; waiting for the next");
                tokio::time::sleep(LOOK_EVERY).await;
            }
            // An ended session's keeper is gone: so is what it kept.
            Err(Failed::Unreached(_)) if holder.ended => {
                return next.run(Request::from_parts(parts, Body::from(body))).await;
            }
            // A holder that hangs (it stalled: its lease runs out): a read is
            // asked again of the next; a command may have reached it, and is
            // the client's to retry, with its key.
            Err(Failed::Silent) if parts.method == axum::http::Method::GET && Instant::now() < give_up => {}
            Err(why) => {
                let message = format!(
                    "the replica holding session {id} did not answer: {why}; retry (with the same Idempotency-Key)"
                );
                let mut e = ApiError::new(StatusCode::BAD_GATEWAY, "holder_unreachable", message);
                e.retry_after = Some(1);
                return e.into_response();
            }
        }
    }
}

/// Why a request passed on got no answer.
#[derive(Debug, thiserror::Error)]
enum Failed {
    /// The connection was refused or never made: the request did not reach it.
    #[error("{0}")]
    Unreached(reqwest::Error),
    /// No answer within the wait for a session to change hands.
    #[error("no answer in time")]
    Silent,
    #[error("{0}")]
    Broken(reqwest::Error),
}

/// Sends the request to `address` and streams its answer back; the stream
/// ends when this server shuts down, or when the holder sends nothing for
/// two keep-alive periods (it stalled), so that its clients reconnect.
async fn pass_on(
    state: &Arc<AppState>,
    address: &str,
    parts: &axum::http::request::Parts,
    body: &Bytes,
    patience: Duration,
) -> Result<Response, Failed> {
    let path = parts.uri.path_and_query().map_or(parts.uri.path(), |p| p.as_str());
    let mut headers = without_hop_by_hop(&parts.headers);
    headers.insert(FORWARDED, header::HeaderValue::from_static("1"));
    let sending =
        client().request(parts.method.clone(), format!("{address}{path}")).headers(headers).body(body.clone());
    let answer = match tokio::time::timeout(patience, sending.send()).await {
        Err(_) => return Err(Failed::Silent),
        Ok(Err(e)) if e.is_connect() => return Err(Failed::Unreached(e)),
        Ok(Err(e)) => return Err(Failed::Broken(e)),
        Ok(Ok(answer)) => answer,
    };
    let mut response = Response::builder().status(answer.status());
    if let Some(h) = response.headers_mut() {
        *h = without_hop_by_hop(answer.headers());
    }
    let idle = 2 * state.settings.keepalive() + Duration::from_secs(1);
    let chunks = answer.bytes_stream().boxed();
    let stream =
        futures_util::stream::unfold((chunks, state.shutdown.clone()), move |(mut chunks, shutdown)| async move {
            tokio::select! {
                _ = shutdown.begun() => None,
                next = tokio::time::timeout(idle, chunks.next()) => match next {
                    Ok(Some(chunk)) => Some((chunk, (chunks, shutdown))),
                    Ok(None) | Err(_) => None,
                },
            }
        });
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
