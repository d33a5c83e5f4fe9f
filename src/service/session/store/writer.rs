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
//!
//! With a store replicas share, every commit renews this replica's leases,
//! and the thread commits an empty batch when nothing has been written for
//! a third of a lease. A session whose lease another replica took over is
//! lost here: its writes are refused, their follow-ups never run (nothing
//! of it is published that the new holder does not have), and its thread
//! stops it ([`StoreWriter::lost`]).

use super::{SessionStore, Write};
use crate::service::lock;
use crate::service::metrics::Metrics;
use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use uuid::Uuid;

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

impl Job {
    /// The session the job writes for (a flush writes for none).
    fn session(&self) -> Option<Uuid> {
        self.writes.first().map(Write::session)
    }
}

/// What the writer thread shares with the handles.
#[derive(Default)]
struct Shared {
    /// The last commit failed: writes wait for the store.
    down: AtomicBool,
    /// Sessions another replica has taken over, until their threads see it.
    lost: Mutex<HashSet<Uuid>>,
}

pub struct StoreWriter {
    jobs: SyncSender<Job>,
    store: Arc<dyn SessionStore>,
    shared: Arc<Shared>,
}

impl StoreWriter {
    /// Starts the writer thread; it ends once every handle on it is dropped.
    pub fn start(store: Arc<dyn SessionStore>, metrics: Arc<Metrics>) -> std::io::Result<StoreWriter> {
        let (jobs, queue) = mpsc::sync_channel(QUEUE);
        let (writing, shared) = (store.clone(), Arc::new(Shared::default()));
        let thread_shared = shared.clone();
        std::thread::Builder::new()
            .name("store-writer".into())
            .spawn(move || run(&*writing, &metrics, queue, &thread_shared))?;
        Ok(StoreWriter { jobs, store, shared })
    }

    /// Whether the store is refusing writes now (they wait, unpublished).
    pub fn is_down(&self) -> bool {
        self.shared.down.load(Ordering::Acquire)
    }

    /// Whether another replica has taken `id` over (said once: the
    /// session's thread stops it on hearing it).
    pub fn lost(&self, id: Uuid) -> bool {
        lock(&self.shared.lost).remove(&id)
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

fn run(store: &dyn SessionStore, metrics: &Metrics, queue: Receiver<Job>, shared: &Shared) {
    let down = &shared.down;
    // What waits for the store: writes in order, and their follow-ups (with
    // the session each is for).
    let mut writes: Vec<Write> = Vec::new();
    let mut then: Vec<(Option<Uuid>, Then)> = Vec::new();
    let mut closed = false;
    // When the store last refused, the next try.
    let mut retry_at: Option<Instant> = None;
    // Leases (a store replicas share) are renewed by every commit, and by
    // an empty one when none has been made for `renew_every`.
    let renew_every = store.renew_every();
    let mut renewed_at = Instant::now();
    loop {
        // Waits for work; while writes wait for the store, only until the
        // next try; with leases to renew, only until they are due.
        let next = if then.is_empty() {
            match renew_every {
                None => queue.recv().ok(),
                Some(every) => match queue.recv_timeout(every.saturating_sub(renewed_at.elapsed())) {
                    Ok(job) => Some(job),
                    Err(RecvTimeoutError::Timeout) => {
                        renew(store, metrics, shared);
                        renewed_at = Instant::now();
                        continue;
                    }
                    Err(RecvTimeoutError::Disconnected) => None,
                },
            }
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
                then.push((job.session(), job.then));
                writes.extend(job.writes);
            }
            None if then.is_empty() => return,
            None => {}
        }
        let mut bytes: usize = writes.iter().map(Write::bytes).sum();
        while bytes < BATCH_BYTES {
            let Ok(job) = queue.try_recv() else { break };
            bytes += job.writes.iter().map(Write::bytes).sum::<usize>();
            then.push((job.session(), job.then));
            writes.extend(job.writes);
        }
        if retry_at.is_some_and(|at| Instant::now() < at) && !closed {
            continue;
        }
        let mut fenced = Vec::new();
        // Jobs with nothing to write (answers that wait their turn) come
        // without a commit: they must not hold the renewal back.
        if writes.is_empty() && renew_every.is_some_and(|every| renewed_at.elapsed() >= every) {
            renew(store, metrics, shared);
            renewed_at = Instant::now();
        }
        if !writes.is_empty() {
            let started = Instant::now();
            match store.write(&writes) {
                Ok(refused) => fenced = refused,
                Err(e) => {
                    metrics.store_errors.inc();
                    if !down.swap(true, Ordering::AcqRel) {
                        tracing::error!(error = %e, "the session store refuses writes; they wait (sessions pause after sessions.store_buffer_steps)");
                    }
                    if closed {
                        tracing::error!(
                            writes = writes.len(),
                            "the server is stopping with writes the store never took"
                        );
                        return;
                    }
                    retry_at = Some(Instant::now() + RETRY);
                    continue;
                }
            }
            retry_at = None;
            renewed_at = Instant::now();
            metrics.store_write_seconds.observe(started.elapsed().as_secs_f64());
            metrics.store_bytes_written.inc_by(bytes as u64);
            writes.clear();
            // Only a commit says the store is back (a batch of answers alone
            // proves nothing).
            if down.swap(false, Ordering::AcqRel) {
                tracing::info!("the session store takes writes again");
            }
        }
        lose(&fenced, shared);
        for (session, follow_up) in then.drain(..) {
            // A lost session's writes were not made: nothing of them is published.
            if session.is_none_or(|id| !fenced.contains(&id)) {
                follow_up();
            }
        }
        if closed {
            return;
        }
    }
}

/// Renews this replica's leases with an empty batch (nothing written for a
/// while); a failure counts as the store's, and the next write tries again.
fn renew(store: &dyn SessionStore, metrics: &Metrics, shared: &Shared) {
    match store.write(&[]) {
        Ok(fenced) => {
            lose(&fenced, shared);
            if shared.down.swap(false, Ordering::AcqRel) {
                tracing::info!("the session store takes writes again");
            }
        }
        Err(e) => {
            metrics.store_errors.inc();
            if !shared.down.swap(true, Ordering::AcqRel) {
                tracing::error!(error = %e, "the session store refuses this replica's lease renewals");
            }
        }
    }
}

/// Tells the sessions in `fenced` (their threads) that they are lost.
fn lose(fenced: &[Uuid], shared: &Shared) {
    if fenced.is_empty() {
        return;
    }
    tracing::warn!(sessions = fenced.len(), "sessions taken over by another replica: their writes here are refused");
    lock(&shared.lost).extend(fenced.iter().copied());
}
