//! The store's one writer thread: takes every session's writes in the order
//! they come, commits whatever has gathered in one transaction (a batch:
//! SQLite has one writer at a time, and a commit costs about the same for
//! one entry as for a hundred), and then runs each write's follow-up (the
//! events' publication, the command's answer) in order.
//!
//! A commit that fails is kept, with everything queued after it, and tried
//! again (every [`RETRY`]) until the store takes it: nothing is published
//! that is not durable. Meanwhile [`StoreWriter::is_down`] says so; the
//! sessions step on for `sessions.store_buffer_steps` and then pause
//! (`actor`), so what waits here stays bounded. The queue is bounded too: a
//! store slower than the sessions' writes holds their threads back.

use super::{SessionStore, Write};
use crate::service::metrics::Metrics;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What runs once a write is committed.
pub type Then = Box<dyn FnOnce() + Send>;

/// Writes queued at most before a session's thread waits.
const QUEUE: usize = 4096;

/// Bytes gathered at most into one transaction (while the store is up).
const BATCH_BYTES: usize = 32 << 20;

/// How long a failed commit waits before it is tried again.
const RETRY: Duration = Duration::from_millis(200);

struct Job {
    writes: Vec<Write>,
    then: Then,
}

pub struct StoreWriter {
    jobs: SyncSender<Job>,
    store: Arc<dyn SessionStore>,
    /// The last commit failed: writes wait for the store.
    down: Arc<AtomicBool>,
}

impl StoreWriter {
    /// Starts the writer thread; it ends once every handle on it is dropped.
    pub fn start(store: Arc<dyn SessionStore>, metrics: Arc<Metrics>) -> std::io::Result<StoreWriter> {
        let (jobs, queue) = mpsc::sync_channel(QUEUE);
        let (writing, down) = (store.clone(), Arc::new(AtomicBool::new(false)));
        let flag = down.clone();
        std::thread::Builder::new()
            .name("store-writer".into())
            .spawn(move || run(&*writing, &metrics, queue, &flag))?;
        Ok(StoreWriter { jobs, store, down })
    }

    /// Whether the store is refusing writes now (they wait, unpublished).
    pub fn is_down(&self) -> bool {
        self.down.load(Ordering::Acquire)
    }

    pub fn store(&self) -> &Arc<dyn SessionStore> {
        &self.store
    }

    /// Queues `writes`; `then` runs once they are committed.
    pub fn submit(&self, writes: Vec<Write>, then: Then) {
        if let Err(mpsc::SendError(job)) = self.jobs.send(Job { writes, then }) {
            // The thread is gone (it panicked): nothing is written any more.
            tracing::error!("the session store's writer has stopped; a write was not made");
            (job.then)();
        }
    }

    /// Waits until everything queued before this call is committed, for
    /// `within` at most (the store may be down); whether it was.
    pub fn flush(&self, within: Duration) -> bool {
        let (done, wait) = mpsc::channel();
        self.submit(
            Vec::new(),
            Box::new(move || {
                let _ = done.send(());
            }),
        );
        wait.recv_timeout(within).is_ok()
    }
}

fn run(store: &dyn SessionStore, metrics: &Metrics, queue: Receiver<Job>, down: &AtomicBool) {
    // What waits for the store: writes in order, and their follow-ups.
    let mut writes: Vec<Write> = Vec::new();
    let mut then: Vec<Then> = Vec::new();
    let mut closed = false;
    // When the store last refused, the next try.
    let mut retry_at: Option<Instant> = None;
    loop {
        // Waits for work; while writes wait for the store, only until the
        // next try.
        let next = if then.is_empty() {
            queue.recv().ok()
        } else {
            let wait = retry_at.map_or(Duration::ZERO, |at| at.saturating_duration_since(Instant::now()));
            match queue.recv_timeout(wait) {
                Ok(job) => Some(job),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => {
                    closed = true;
                    None
                }
            }
        };
        match next {
            Some(job) => {
                writes.extend(job.writes);
                then.push(job.then);
            }
            None if then.is_empty() => return,
            None => {}
        }
        let mut bytes: usize = writes.iter().map(Write::bytes).sum();
        while bytes < BATCH_BYTES {
            let Ok(job) = queue.try_recv() else { break };
            bytes += job.writes.iter().map(Write::bytes).sum::<usize>();
            writes.extend(job.writes);
            then.push(job.then);
        }
        if retry_at.is_some_and(|at| Instant::now() < at) && !closed {
            continue;
        }
        if !writes.is_empty() {
            let started = Instant::now();
            if let Err(e) = store.write(&writes) {
                metrics.store_errors.inc();
                if !down.swap(true, Ordering::AcqRel) {
                    tracing::error!(error = %e, "the session store refuses writes; they wait (sessions pause after sessions.store_buffer_steps)");
                }
                if closed {
                    tracing::error!(writes = writes.len(), "the server is stopping with writes the store never took");
                    return;
                }
                retry_at = Some(Instant::now() + RETRY);
                continue;
            }
            retry_at = None;
            metrics.store_write_seconds.observe(started.elapsed().as_secs_f64());
            metrics.store_bytes_written.inc_by(bytes as u64);
            writes.clear();
        }
        if down.swap(false, Ordering::AcqRel) {
            tracing::info!("the session store takes writes again");
        }
        for follow_up in then.drain(..) {
            follow_up();
        }
        if closed {
            return;
        }
    }
}
