//! Where an SSE event is built: a plan's events (the follower's stream
//! [`events`], which gRPC's `Plan` relays too) as a `text/event-stream`,
//! from the start or resumed after a `Last-Event-ID` (a step number), with
//! keep-alive comments. The stream holds a [`Watcher`], so a client that goes
//! away (the stream is dropped) lets the plan be cancelled.

use crate::service::plan::plan_events::PlanEvent;
use crate::service::plan::store::Watcher;
use axum::response::sse::{Event, KeepAlive, Sse};
use futures_util::stream::{self, Stream, StreamExt};
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

/// Where a stream starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Resume {
    /// Every event, `accepted` first.
    FromStart,
    /// The steps after this one, then the final event.
    AfterStep(u32),
}

/// A `Last-Event-ID` that is not an id this server sends.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not an event id")]
pub struct BadLastEventId(pub String);

/// Longest header value echoed back in a message.
const ECHO_LIMIT: usize = 100;

impl BadLastEventId {
    /// The 400 in the contract, echoing (the start of) what was sent.
    pub fn into_api_error(self) -> crate::service::error::ApiError {
        let shown: String = self.0.chars().take(ECHO_LIMIT).collect();
        crate::service::error::ApiError::invalid_last_event_id(&format!("`{shown}`"))
    }
}

impl Resume {
    /// From a `Last-Event-ID` header value ([`event_number`]): none or an
    /// empty one starts over; a step number resumes after it.
    pub fn from_last_event_id(value: Option<&str>) -> Result<Resume, BadLastEventId> {
        match event_number(value.unwrap_or_default())? {
            None => Ok(Resume::FromStart),
            Some(n) => u32::try_from(n).map(Resume::AfterStep).map_err(|_| BadLastEventId(n.to_string())),
        }
    }

    fn wants(self, event: &PlanEvent) -> bool {
        match (self, event) {
            (Resume::FromStart, _) => true,
            (Resume::AfterStep(_), PlanEvent::Accepted(_)) => false,
            (Resume::AfterStep(n), PlanEvent::Step(s)) => s.step > n,
            (Resume::AfterStep(_), _) => true,
        }
    }
}

/// The number in a `Last-Event-ID` value (an id this server sends: digits
/// only); None for an empty one (the SSE spec's "no id yet"). Anything else
/// is an error rather than a silent full replay, which a client that garbled
/// its id would otherwise take for a resumed stream.
pub fn event_number(value: &str) -> Result<Option<u64>, BadLastEventId> {
    let text = value.trim();
    if text.is_empty() {
        return Ok(None);
    }
    // Digits only: the integer parser would also take a leading `+`, which no id we send has.
    if !text.bytes().all(|b| b.is_ascii_digit()) {
        return Err(BadLastEventId(text.to_owned()));
    }
    text.parse().map(Some).map_err(|_| BadLastEventId(text.to_owned()))
}

/// One SSE event: the event name, the step number as id for steps, JSON data.
pub fn to_sse(event: &PlanEvent) -> Event {
    let e = Event::default().event(event.name()).data(event.to_json().to_string());
    match event {
        PlanEvent::Step(s) => e.id(s.step.to_string()),
        _ => e,
    }
}

/// The plan's events as SSE events, for one client.
pub fn stream(watcher: Watcher, resume: Resume) -> impl Stream<Item = Result<Event, Infallible>> {
    events(watcher, resume).map(|e| Ok(to_sse(&e)))
}

/// The plan's events for one follower, whatever the transport (SSE here,
/// gRPC's `Plan`): from `resume` on, ending after the final event. The
/// stream holds the watcher, so dropping it lets the plan be cancelled.
pub fn events(watcher: Watcher, resume: Resume) -> impl Stream<Item = Arc<PlanEvent>> {
    struct State {
        watcher: Watcher,
        next: usize,
        pending: std::collections::VecDeque<Arc<PlanEvent>>,
        done: bool,
    }
    let init = State { watcher, next: 0, pending: Default::default(), done: false };
    stream::unfold(init, move |mut s| async move {
        loop {
            if let Some(e) = s.pending.pop_front() {
                return Some((e, s));
            }
            if s.done {
                return None;
            }
            s.watcher.wait_beyond(s.next).await;
            let events = s.watcher.entry.events_from(s.next);
            if events.is_empty() {
                // The record can no longer grow (it was dropped): end the stream.
                return None;
            }
            s.next += events.len();
            for ev in events {
                if ev.is_final() {
                    s.done = true;
                }
                if resume.wants(&ev) {
                    s.pending.push_back(ev);
                }
            }
        }
    })
}

pub fn response(
    watcher: Watcher,
    resume: Resume,
    keepalive: Duration,
) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    Sse::new(stream(watcher, resume)).keep_alive(KeepAlive::new().interval(keepalive).text("keep-alive"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn last_event_id_is_a_step_number_or_absent() {
        assert_eq!(Resume::from_last_event_id(None), Ok(Resume::FromStart));
        assert_eq!(Resume::from_last_event_id(Some(" ")), Ok(Resume::FromStart));
        assert_eq!(Resume::from_last_event_id(Some("7")), Ok(Resume::AfterStep(7)));
        assert_eq!(Resume::from_last_event_id(Some(" 12 ")), Ok(Resume::AfterStep(12)));
        for bad in ["abc", "-1", "+3", "1.5", "4294967296", "7 8"] {
            assert!(Resume::from_last_event_id(Some(bad)).is_err(), "{bad}");
        }
    }
}
