//! One session's event log: the events of the last `event_window_steps`
//! steps (what `Last-Event-ID` can resume from), the latest snapshot (what a
//! client further behind, or new, starts from), the number of stream clients
//! and when a client last asked for anything (for the idle timeout).
//!
//! The stepping thread writes; HTTP handlers and streams read. Events and
//! the snapshot are replaced under one lock, so a snapshot's `seq` is always
//! exactly the last event it includes.

use crate::service::lock;
use crate::service::session::events::{Logged, Snapshot, Status};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::sync::watch;

pub struct EventLog {
    inner: Mutex<Inner>,
    /// The last event's seq; streams wait on its changes.
    latest: watch::Sender<u64>,
    watchers: AtomicUsize,
    touched: Mutex<Instant>,
    window_steps: usize,
}

struct Inner {
    window: VecDeque<Arc<Logged>>,
    snapshot: Arc<Snapshot>,
    next_seq: u64,
    ended_at: Option<Instant>,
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
    pub fn new(snapshot: Snapshot, window_steps: usize) -> EventLog {
        EventLog {
            inner: Mutex::new(Inner {
                window: VecDeque::new(),
                snapshot: Arc::new(snapshot),
                next_seq: 1,
                ended_at: None,
            }),
            latest: watch::channel(0).0,
            watchers: AtomicUsize::new(0),
            touched: Mutex::new(Instant::now()),
            window_steps: window_steps.max(1),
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
                inner.window.push_back(Arc::new(Logged { seq, t, name, data }));
            }
            let oldest_kept = snapshot.t.saturating_sub(self.window_steps);
            while inner.window.front().is_some_and(|e| e.t < oldest_kept) {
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

    /// Seconds since a client last asked for anything, 0 while a stream follows.
    pub fn idle_seconds(&self) -> f64 {
        if self.watchers.load(Ordering::SeqCst) > 0 {
            return 0.0;
        }
        lock(&self.touched).elapsed().as_secs_f64()
    }

    /// Counts a stream client for as long as the guard lives.
    pub fn watch(self: &Arc<Self>) -> WatchGuard {
        self.watchers.fetch_add(1, Ordering::SeqCst);
        WatchGuard(self.clone())
    }
}

pub struct WatchGuard(Arc<EventLog>);

impl Drop for WatchGuard {
    fn drop(&mut self) {
        self.0.touch();
        self.0.watchers.fetch_sub(1, Ordering::SeqCst);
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
        let log = EventLog::new(snapshot(0), 2);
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
}
