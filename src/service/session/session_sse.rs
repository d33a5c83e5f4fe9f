//! A session's event stream for one client. A new client, or one whose
//! `Last-Event-ID` has left the event window or names an event not yet
//! published, first gets a `snapshot` event
//! (the whole fleet; its id is the last event it includes); a client within
//! the window gets exactly the events it missed. The stream ends after the
//! `ended` event, or once the session is left to the next process (a server
//! shutting down with a durable store; the client reconnects there). Its
//! connect and disconnect count as requests for the idle timeout, its
//! following does not (`log::EventLog::idle_seconds`).
//! [`events`] is that stream whatever the transport (gRPC's `OpenSession`
//! relays it too); [`response`] writes it as SSE.

use crate::service::session::log::{Since, WatchGuard};
use crate::service::session::SessionHandle;
use axum::response::sse::{Event, KeepAlive, Sse};
use futures_util::stream::{self, Stream, StreamExt};
use std::collections::VecDeque;
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

pub fn response(
    handle: Arc<SessionHandle>,
    resume_after: Option<u64>,
    keepalive: Duration,
) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    let sse = events(handle, resume_after)
        .map(|e| Ok::<_, Infallible>(Event::default().id(e.seq.to_string()).event(e.name).data(&*e.data)));
    Sse::new(sse).keep_alive(KeepAlive::new().interval(keepalive).text("keep-alive"))
}

/// One event for a follower: its number in the session (the SSE id), its
/// name (`snapshot`, `step`, ...) and its JSON data.
#[derive(Clone, Debug)]
pub struct Followed {
    pub seq: u64,
    pub name: &'static str,
    pub data: Arc<str>,
}

struct Follow {
    handle: Arc<SessionHandle>,
    _guard: WatchGuard,
    latest: tokio::sync::watch::Receiver<u64>,
    /// The last event sent (or included in the snapshot sent).
    after: u64,
    pending: VecDeque<Followed>,
    done: bool,
}

/// The session's events for one follower, after event `resume_after` when it
/// is still in the window, else from a snapshot.
pub fn events(handle: Arc<SessionHandle>, resume_after: Option<u64>) -> impl Stream<Item = Followed> {
    let guard = handle.log.watch();
    let latest = handle.log.subscribe();
    let mut follow = Follow { handle, _guard: guard, latest, after: 0, pending: VecDeque::new(), done: false };
    match resume_after {
        Some(after) if matches!(follow.handle.log.since(after), Since::Events(_)) => follow.after = after,
        _ => follow.send_snapshot(),
    }
    stream::unfold(follow, |mut f| async move {
        loop {
            if let Some(e) = f.pending.pop_front() {
                return Some((e, f));
            }
            if f.done {
                return None;
            }
            match f.handle.log.since(f.after) {
                Since::TooOld | Since::Ahead => f.send_snapshot(),
                // Left to the next process: the client reconnects there.
                Since::Events(events) if events.is_empty() && f.handle.log.is_suspended() => return None,
                Since::Events(events) if events.is_empty() => {
                    // Wait for the next publish; a closed channel cannot happen
                    // while the handle (which owns the log) is held.
                    if f.latest.changed().await.is_err() {
                        return None;
                    }
                }
                Since::Events(events) => {
                    for e in events {
                        f.after = e.seq;
                        f.done |= e.name == "ended";
                        f.pending.push_back(Followed { seq: e.seq, name: e.name, data: e.data.clone() });
                    }
                }
            }
        }
    })
}

impl Follow {
    fn send_snapshot(&mut self) {
        let snapshot = self.handle.log.snapshot();
        let data: Arc<str> = snapshot.to_json(&self.handle.grid, &self.handle.robots).to_string().into();
        self.after = snapshot.seq;
        // An ended session's snapshot includes its `ended` event: nothing follows.
        self.done = matches!(snapshot.status, crate::service::session::session_events::Status::Ended(_));
        self.pending.push_back(Followed { seq: snapshot.seq, name: "snapshot", data });
    }
}
