//! One session's event log: the events of the last `event_window_steps`
//! steps (what `Last-Event-ID` can resume from), the latest snapshot (what a
//! client further behind, or new, starts from), and when a client last
//! asked for anything (for the idle timeout).
//!
//! The stepping thread writes; HTTP handlers and streams read. Events and
//! the snapshot are replaced under one lock, so a snapshot's `seq` is always
//! exactly the last event it includes.

use crate::service::lock;
use crate::service::session::session_events::{Logged, Snapshot, Status};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::sync::watch;

pub struct EventLog {
    inner: Mutex<Inner>,
    /// The last event's seq; streams wait on its changes.
    latest: watch::Sender<u64>,
    touched: Mutex<Instant>,
    window_steps: usize,
    window_bytes: usize,
}

struct Inner {
    window: VecDeque<Arc<Logged>>,
    /// Bytes of the events' data in the window.
    bytes: usize,
    snapshot: Arc<Snapshot>,
    next_seq: u64,
    ended_at: Option<Instant>,
    /// The session was left to the store for the next process: its streams
    /// end without an `ended` event.
    suspended: bool,
}

/// What a client resuming after an event gets.
pub enum Since {
    /// The events after it (none when it is up to date).
    Events(Vec<Arc<Logged>>),
    /// It is older than the window: start from the snapshot.
    TooOld,
    /// It names an event the session has not published (a client that
    /// followed another session, or another process's): start from the
    /// snapshot too, rather than wait for an event that may never come.
    Ahead,
}

impl EventLog {
    /// A log keeping the events of the last `window_steps` steps, and of
    /// those at most `window_bytes` of data (the newest event stays whatever
    /// its size).
    pub fn new(snapshot: Snapshot, window_steps: usize, window_bytes: usize) -> EventLog {
        EventLog::after(0, snapshot, window_steps, window_bytes)
    }

    /// A log whose first event will be `seq + 1` (a session taken up again:
    /// its events go on under the numbers they would have had).
    pub fn after(seq: u64, mut snapshot: Snapshot, window_steps: usize, window_bytes: usize) -> EventLog {
        snapshot.seq = seq;
        EventLog {
            inner: Mutex::new(Inner {
                window: VecDeque::new(),
                bytes: 0,
                snapshot: Arc::new(snapshot),
                next_seq: seq + 1,
                ended_at: None,
                suspended: false,
            }),
            latest: watch::channel(seq).0,
            touched: Mutex::new(Instant::now()),
            window_steps: window_steps.max(1),
            window_bytes,
        }
    }

    /// Appends events `(t, name, data)` in order and replaces the snapshot
    /// (its `seq` set to the last of them); drops events older than the window.
    pub fn publish(&self, events: Vec<(usize, &'static str, Arc<str>)>, mut snapshot: Snapshot) {
        let last = {
            let mut inner = lock(&self.inner);
            for (t, name, data) in events {
                let seq = inner.next_seq;
                inner.next_seq += 1;
                inner.bytes += data.len();
                inner.window.push_back(Arc::new(Logged { seq, t, name, data }));
            }
            let oldest_kept = snapshot.t.saturating_sub(self.window_steps);
            while let Some(oldest) = inner.window.front() {
                let over = inner.bytes > self.window_bytes && inner.window.len() > 1;
                if oldest.t >= oldest_kept && !over {
                    break;
                }
                inner.bytes -= oldest.data.len();
                inner.window.pop_front();
            }
            snapshot.seq = inner.next_seq - 1;
            if matches!(snapshot.status, Status::Ended(_)) && inner.ended_at.is_none() {
                inner.ended_at = Some(Instant::now());
            }
            inner.snapshot = Arc::new(snapshot);
            inner.next_seq - 1
        };
        self.latest.send_replace(last);
    }

    /// Ends the streams without an `ended` event: the session goes on in
    /// the next process (the store has it), where they reconnect.
    pub fn suspend(&self) {
        lock(&self.inner).suspended = true;
        self.latest.send_modify(|_| {});
    }

    pub fn is_suspended(&self) -> bool {
        lock(&self.inner).suspended
    }

    /// Bytes of event data the window holds.
    pub fn window_bytes(&self) -> usize {
        lock(&self.inner).bytes
    }

    pub fn snapshot(&self) -> Arc<Snapshot> {
        lock(&self.inner).snapshot.clone()
    }

    /// The events after `after`; [`Since::TooOld`] when some of them have
    /// left the window, [`Since::Ahead`] when `after` is past the last event.
    pub fn since(&self, after: u64) -> Since {
        let inner = lock(&self.inner);
        if after >= inner.next_seq {
            return Since::Ahead;
        }
        let first_kept = inner.window.front().map_or(inner.next_seq, |e| e.seq);
        if after + 1 < first_kept {
            return Since::TooOld;
        }
        Since::Events(inner.window.iter().filter(|e| e.seq > after).cloned().collect())
    }

    pub fn subscribe(&self) -> watch::Receiver<u64> {
        self.latest.subscribe()
    }

    /// When the session ended, if it has.
    pub fn ended_at(&self) -> Option<Instant> {
        lock(&self.inner).ended_at
    }

    /// A client asked for something: the session is not idle.
    pub fn touch(&self) {
        *lock(&self.touched) = Instant::now();
    }

    /// Seconds since a client last asked for anything (a command, a read,
    /// a stream's connect). A stream that only follows does not count: a
    /// dashboard left open must not keep a session's thread, memory and
    /// cores for ever; a client that wants the session kept asks for
    /// something within the idle timeout.
    pub fn idle_seconds(&self) -> f64 {
        lock(&self.touched).elapsed().as_secs_f64()
    }

    /// A stream client's connect and disconnect each count as a request
    /// (the guard touches the log when it goes).
    pub fn watch(self: &Arc<Self>) -> WatchGuard {
        self.touch();
        WatchGuard(self.clone())
    }
}

pub struct WatchGuard(Arc<EventLog>);

impl Drop for WatchGuard {
    fn drop(&mut self) {
        self.0.touch();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snapshot(t: usize) -> Snapshot {
        Snapshot {
            seq: 0,
            t,
            status: Status::Running,
            positions: vec![],
            headings: None,
            work: vec![],
            tasks_known: 0,
            tasks_open: 0,
            tasks_done: 0,
            goals_reached: 0,
            overruns: 0,
            tables: Default::default(),
        }
    }

    #[test]
    fn the_window_keeps_recent_steps_and_sends_older_clients_to_the_snapshot() {
        let log = EventLog::new(snapshot(0), 2, 1 << 20);
        for t in 1..=5 {
            log.publish(vec![(t, "step", Arc::from("{}")), (t, "task_done", Arc::from("{}"))], snapshot(t));
        }
        assert_eq!(log.snapshot().seq, 10, "the snapshot includes the last event");
        let Since::Events(recent) = log.since(6) else { panic!("seq 6 (step 3) is in the window") };
        assert_eq!(recent.iter().map(|e| e.seq).collect::<Vec<_>>(), [7, 8, 9, 10]);
        assert!(matches!(log.since(2), Since::TooOld), "step 1's events have left the window");
        assert!(matches!(log.since(10), Since::Events(e) if e.is_empty()));
        assert!(matches!(log.since(11), Since::Ahead), "no event 11 has been published");
    }

    #[test]
    fn events_at_one_step_are_bounded_in_bytes() {
        // Pause and resume at one step, over and over: the step window alone
        // would keep every event.
        let log = EventLog::new(snapshot(0), 120, 100);
        for _ in 0..1000 {
            log.publish(
                vec![(0, "paused", Arc::from("{\"t\":0}")), (0, "resumed", Arc::from("{\"t\":0}"))],
                snapshot(0),
            );
        }
        assert!(log.window_bytes() <= 100, "{} bytes kept", log.window_bytes());
        assert_eq!(log.snapshot().seq, 2000);
        assert!(matches!(log.since(1999), Since::Events(e) if e.len() == 1), "the newest events stay");
        assert!(matches!(log.since(10), Since::TooOld), "a client that far behind starts from the snapshot");
    }
}
