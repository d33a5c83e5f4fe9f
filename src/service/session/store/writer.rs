//! The store's one writer thread: takes every session's writes in the order
//! they come, commits whatever has gathered in one transaction (a batch:
//! SQLite has one writer at a time, and a commit costs about the same for
//! one entry as for a hundred), and then runs each write's follow-up (the
//! events' publication, the command's answer) in order.
//!
//! A commit that fails is logged and counted (`himap_store_errors_total`)
//! and its follow-ups still run: the session goes on, and what that batch
//! held is not durable (a crash then loses it). The queue is bounded: a
//! store slower than the sessions' writes holds their threads back.

use super::{SessionStore, Write};
use crate::service::metrics::Metrics;
use std::sync::mpsc::{self, Receiver, SyncSender};
use std::sync::Arc;
use std::time::Instant;

/// What runs once a write is committed.
pub type Then = Box<dyn FnOnce() + Send>;

/// Writes queued at most before a session's thread waits.
const QUEUE: usize = 4096;

/// Bytes gathered at most into one transaction.
const BATCH_BYTES: usize = 32 << 20;

struct Job {
    writes: Vec<Write>,
    then: Then,
}

pub struct StoreWriter {
    jobs: SyncSender<Job>,
    store: Arc<dyn SessionStore>,
}

impl StoreWriter {
    /// Starts the writer thread; it ends once every handle on it is dropped.
    pub fn start(store: Arc<dyn SessionStore>, metrics: Arc<Metrics>) -> std::io::Result<StoreWriter> {
        let (jobs, queue) = mpsc::sync_channel(QUEUE);
        let writing = store.clone();
        std::thread::Builder::new().name("store-writer".into()).spawn(move || run(&*writing, &metrics, queue))?;
        Ok(StoreWriter { jobs, store })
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

    /// Waits until everything queued before this call is committed.
    pub fn flush(&self) {
        let (done, wait) = mpsc::channel();
        self.submit(
            Vec::new(),
            Box::new(move || {
                let _ = done.send(());
            }),
        );
        let _ = wait.recv();
    }
}

fn run(store: &dyn SessionStore, metrics: &Metrics, queue: Receiver<Job>) {
    while let Ok(first) = queue.recv() {
        let mut batch = vec![first];
        let mut bytes: usize = batch[0].writes.iter().map(Write::bytes).sum();
        while bytes < BATCH_BYTES {
            let Ok(job) = queue.try_recv() else { break };
            bytes += job.writes.iter().map(Write::bytes).sum::<usize>();
            batch.push(job);
        }
        let writes: Vec<Write> = batch.iter_mut().flat_map(|j| std::mem::take(&mut j.writes)).collect();
        if !writes.is_empty() {
            let started = Instant::now();
            match store.write(&writes) {
                Ok(()) => {
                    metrics.store_write_seconds.observe(started.elapsed().as_secs_f64());
                    metrics.store_bytes_written.inc_by(bytes as u64);
                }
                Err(e) => {
                    metrics.store_errors.inc();
                    tracing::error!(error = %e, writes = writes.len(), "a session store commit failed; its sessions go on, not durable");
                }
            }
        }
        for job in batch {
            (job.then)();
        }
    }
}
