//! Plans by id: each plan's events so far, live followers, cancellation, and
//! retention of finished plans for `plans.retention_seconds` (at most
//! `plans.max_retained` of them and `plans.max_retained_mb` of their
//! records, oldest dropped first).
//!
//! A plan is cancelled when its last watcher goes away while it runs (the
//! client that posted it, or any client following it): that is how a
//! disconnect stops a plan within one step.
//!
//! A finished plan's events are packed ([`PlanEntry::pack`]): its JSON
//! document, gzip-compressed, a few kilobytes where its events held tens
//! (each step's positions, each event its own allocations), so a thousand
//! retained plans cost what their documents compress to. Reading one back
//! (`GET /plans/{id}`, a stream resumed after it ended) unpacks it.

use crate::service::lock;
use crate::service::plan::plan_events::{PlanDocument, PlanEvent};
use crate::service::plan::plan_view::{PlanInstance, PlanListing};
use std::collections::{HashMap, VecDeque};
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{watch, Notify};
use uuid::Uuid;

/// One plan's record, shared by its runner and its watchers.
pub struct PlanEntry {
    pub id: Uuid,
    /// The map, starts and goals, for the viewer (the events carry positions only).
    pub instance: PlanInstance,
    created: Instant,
    events: Mutex<Record>,
    /// What the instance and the events hold on the heap, roughly.
    bytes: AtomicUsize,
    /// The number of events so far; followers wait on it.
    count: watch::Sender<usize>,
    watchers: AtomicUsize,
    cancelled: AtomicBool,
    cancel: Notify,
    finished_at: Mutex<Option<Instant>>,
}

impl PlanEntry {
    fn new(id: Uuid, instance: PlanInstance) -> PlanEntry {
        PlanEntry {
            id,
            created: Instant::now(),
            events: Mutex::new(Record::Live(Vec::new())),
            bytes: AtomicUsize::new(instance.heap_bytes()),
            instance,
            count: watch::channel(0).0,
            watchers: AtomicUsize::new(0),
            cancelled: AtomicBool::new(false),
            cancel: Notify::new(),
            finished_at: Mutex::new(None),
        }
    }

    /// Appends an event (the runner only). A final event finishes the plan.
    pub fn push(&self, event: PlanEvent) {
        let is_final = event.is_final();
        let size = std::mem::size_of::<PlanEvent>() + event.heap_bytes();
        self.bytes.fetch_add(size, Ordering::Relaxed);
        let n = {
            let mut record = lock(&self.events);
            let Record::Live(events) = &mut *record else {
                // Packed once finished: nothing comes after the final event.
                return;
            };
            events.push(Arc::new(event));
            events.len()
        };
        if is_final {
            *lock(&self.finished_at) = Some(Instant::now());
        }
        self.count.send_replace(n);
    }

    /// What the plan's record holds, roughly, in bytes.
    pub fn bytes(&self) -> usize {
        self.bytes.load(Ordering::Relaxed)
    }

    pub fn is_finished(&self) -> bool {
        lock(&self.finished_at).is_some()
    }

    pub fn events_from(&self, index: usize) -> Vec<Arc<PlanEvent>> {
        let packed = match &*lock(&self.events) {
            Record::Live(events) => return events.get(index..).map(|s| s.to_vec()).unwrap_or_default(),
            Record::Packed(packed) => packed.gzip.clone(),
        };
        let events = unpack(&packed).map(events_of).unwrap_or_default();
        events.get(index..).map(|s| s.to_vec()).unwrap_or_default()
    }

    /// Packs a finished plan's events (nothing once it runs, or twice):
    /// its document compressed, off the async runtime (a large plan takes
    /// a while). Its record's size is then what the pack holds.
    pub fn pack(&self) {
        let events = match &*lock(&self.events) {
            Record::Live(events) if events.last().is_some_and(|e| e.is_final()) => events.clone(),
            _ => return,
        };
        let Some(document) = document_of(self.id, &events) else { return };
        let listing = listing_of(&events, self.instance.num_agents());
        let json = match serde_json::to_vec(&document) {
            Ok(json) => json,
            Err(e) => return tracing::error!(plan_id = %self.id, error = %e, "a finished plan could not be packed"),
        };
        // The fastest level: a retained plan is written once and read rarely.
        let mut gz = flate2::write::GzEncoder::new(Vec::with_capacity(json.len() / 8), flate2::Compression::fast());
        let Ok(gzip) = gz.write_all(&json).and_then(|()| gz.finish()) else { return };
        let packed = Packed { gzip: Arc::from(gzip), listing };
        let bytes = self.instance.heap_bytes() + std::mem::size_of::<Packed>() + packed.heap_bytes();
        *lock(&self.events) = Record::Packed(packed);
        self.bytes.store(bytes, Ordering::Relaxed);
    }

    pub fn is_cancelled(&self) -> bool {
        self.cancelled.load(Ordering::SeqCst)
    }

    /// Resolves once the plan is cancelled.
    pub async fn cancelled(&self) {
        loop {
            let notified = self.cancel.notified();
            if self.is_cancelled() {
                return;
            }
            notified.await;
        }
    }

    pub fn cancel(&self) {
        self.cancelled.store(true, Ordering::SeqCst);
        self.cancel.notify_waiters();
    }

    /// Registers a watcher; the plan is cancelled when the last one is dropped
    /// before it finishes.
    pub fn watch(self: &Arc<Self>) -> Watcher {
        self.watchers.fetch_add(1, Ordering::SeqCst);
        Watcher { entry: self.clone(), count: self.count.subscribe() }
    }

    /// The plan in one line: from its first and last events only, so listing
    /// many long plans stays cheap.
    pub fn listing(&self) -> PlanListing {
        let Listed { mode, agents, steps, state } = match &*lock(&self.events) {
            Record::Live(events) => listing_of(events, self.instance.num_agents()),
            Record::Packed(packed) => packed.listing.clone(),
        };
        PlanListing { plan_id: self.id, state, mode, agents, steps, age_seconds: self.created.elapsed().as_secs_f64() }
    }

    /// The plan so far, as one document.
    pub fn document(&self) -> Option<PlanDocument> {
        let packed = match &*lock(&self.events) {
            Record::Live(events) => return document_of(self.id, events),
            Record::Packed(packed) => packed.gzip.clone(),
        };
        unpack(&packed)
    }
}

/// A plan's events: as they come while it runs, packed once it has ended.
enum Record {
    Live(Vec<Arc<PlanEvent>>),
    Packed(Packed),
}

/// A finished plan: its document as gzip-compressed JSON, and what its
/// listing shows.
struct Packed {
    gzip: Arc<[u8]>,
    listing: Listed,
}

impl Packed {
    fn heap_bytes(&self) -> usize {
        self.gzip.len() + self.listing.mode.len()
    }
}

/// A plan's one line in `GET /plans`, but for what changes with time.
#[derive(Clone)]
struct Listed {
    mode: String,
    agents: usize,
    /// The last step recorded.
    steps: u32,
    state: &'static str,
}

/// From the first and last events only, so listing many long plans stays cheap.
fn listing_of(events: &[Arc<PlanEvent>], agents: usize) -> Listed {
    let (mode, agents) = match events.first().map(|e| e.as_ref()) {
        Some(PlanEvent::Accepted(a)) => (a.mode.clone(), a.agent_ids.len()),
        _ => (String::new(), agents),
    };
    let steps = events
        .iter()
        .rev()
        .take(2)
        .find_map(|e| match e.as_ref() {
            PlanEvent::Step(s) => Some(s.step),
            _ => None,
        })
        .unwrap_or(0);
    let state = match events.last().map(|e| e.as_ref()) {
        Some(PlanEvent::Done(_)) => "done",
        Some(PlanEvent::Error(_)) => "error",
        _ => "running",
    };
    Listed { mode, agents, steps, state }
}

/// The events as one document (None before the first event).
fn document_of(plan_id: Uuid, events: &[Arc<PlanEvent>]) -> Option<PlanDocument> {
    let mut accepted = None;
    let mut steps = Vec::new();
    let (mut summary, mut error) = (None, None);
    for e in events {
        match e.as_ref() {
            PlanEvent::Accepted(a) => accepted = Some(a.clone()),
            PlanEvent::Step(s) => steps.push(s.clone()),
            PlanEvent::Done(d) => summary = Some(d.clone()),
            PlanEvent::Error(b) => error = Some(b.clone()),
        }
    }
    let state = match (&summary, &error) {
        (Some(_), _) => "done",
        (None, Some(_)) => "error",
        _ => "running",
    };
    Some(PlanDocument { plan_id, state: state.into(), accepted: accepted?, steps, summary, error })
}

/// A document's events, in the order they came: accepted, the steps, and
/// the summary or the error.
fn events_of(document: PlanDocument) -> Vec<Arc<PlanEvent>> {
    let PlanDocument { accepted, steps, summary, error, .. } = document;
    let last = summary.map(PlanEvent::Done).or(error.map(PlanEvent::Error));
    let all = std::iter::once(PlanEvent::Accepted(accepted)).chain(steps.into_iter().map(PlanEvent::Step)).chain(last);
    all.map(Arc::new).collect()
}

/// A packed document read back (None, logged, if it does not read: a bug).
fn unpack(gzip: &[u8]) -> Option<PlanDocument> {
    let mut json = Vec::new();
    let read = flate2::read::GzDecoder::new(gzip).read_to_end(&mut json).map_err(|e| e.to_string());
    match read.and_then(|_| serde_json::from_slice(&json).map_err(|e| e.to_string())) {
        Ok(document) => Some(document),
        Err(e) => {
            tracing::error!(error = %e, "a packed plan did not read back");
            None
        }
    }
}

/// A client following a plan: reads events and keeps the plan alive.
pub struct Watcher {
    pub entry: Arc<PlanEntry>,
    count: watch::Receiver<usize>,
}

impl Watcher {
    /// Waits until there are more than `seen` events (or the plan record is gone).
    pub async fn wait_beyond(&mut self, seen: usize) {
        let _ = self.count.wait_for(|&n| n > seen).await;
    }
}

impl Drop for Watcher {
    fn drop(&mut self) {
        if self.entry.watchers.fetch_sub(1, Ordering::SeqCst) == 1 && !self.entry.is_finished() {
            self.entry.cancel();
        }
    }
}

pub struct PlanStore {
    plans: Mutex<HashMap<Uuid, Arc<PlanEntry>>>,
    /// Finished plans in the order they were noticed finished, for eviction.
    finished: Mutex<Retained>,
    retention: Duration,
    max_retained: usize,
    max_retained_bytes: usize,
}

impl PlanStore {
    /// Keeps finished plans for `retention`, at most `max_retained` of them
    /// and `max_retained_bytes` of their records (the oldest go first).
    pub fn new(retention: Duration, max_retained: usize, max_retained_bytes: usize) -> PlanStore {
        PlanStore {
            plans: Mutex::new(HashMap::new()),
            finished: Mutex::new(Retained::default()),
            retention,
            max_retained,
            max_retained_bytes,
        }
    }

    /// Bytes the finished plans' records hold.
    pub fn retained_bytes(&self) -> usize {
        lock(&self.finished).bytes
    }

    /// A new plan record.
    pub fn create(&self, instance: PlanInstance) -> Arc<PlanEntry> {
        self.sweep();
        let entry = Arc::new(PlanEntry::new(Uuid::new_v4(), instance));
        lock(&self.plans).insert(entry.id, entry.clone());
        entry
    }

    /// Called by the runner when a plan has its final event.
    pub fn finished(&self, id: Uuid) {
        // A finished plan's record no longer grows: its size is taken once.
        let bytes = lock(&self.plans).get(&id).map_or(0, |e| e.bytes());
        let mut retained = lock(&self.finished);
        retained.plans.push_back((id, bytes));
        retained.bytes += bytes;
        drop(retained);
        self.sweep();
    }

    pub fn get(&self, id: &Uuid) -> Option<Arc<PlanEntry>> {
        self.sweep();
        lock(&self.plans).get(id).cloned()
    }

    /// Every plan still held (running, or finished within retention), newest first.
    pub fn list(&self) -> Vec<Arc<PlanEntry>> {
        self.sweep();
        let mut all: Vec<Arc<PlanEntry>> = lock(&self.plans).values().cloned().collect();
        all.sort_by_key(|e| std::cmp::Reverse(e.created));
        all
    }

    /// Drops finished plans past their retention, and the oldest beyond
    /// the count and byte caps.
    fn sweep(&self) {
        let mut retained = lock(&self.finished);
        let mut plans = lock(&self.plans);
        while let Some(&(id, bytes)) = retained.plans.front() {
            let finished_at = plans.get(&id).and_then(|e| *lock(&e.finished_at));
            let expired = finished_at.is_none_or(|at| at.elapsed() >= self.retention);
            if expired || retained.plans.len() > self.max_retained || retained.bytes > self.max_retained_bytes {
                retained.plans.pop_front();
                retained.bytes -= bytes;
                plans.remove(&id);
            } else {
                break;
            }
        }
    }
}

/// Finished plans, oldest first, with their records' sizes, and the sum.
#[derive(Default)]
struct Retained {
    plans: VecDeque<(Uuid, usize)>,
    bytes: usize,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::error::ErrorBody;
    use crate::service::plan::plan_events::Step;
    use crate::service::plan::plan_request::PlanRequest;
    use crate::service::Settings;

    fn instance() -> PlanInstance {
        let settings = Settings::defaults();
        let body = br#"{"map": {"rows": ["....", "....", "....", "...."]}, "agents": [{"start": {"x": 0, "y": 0}, "goal": {"x": 3, "y": 3}}]}"#;
        let request = PlanRequest::parse(body, &settings.limits, &settings.defaults, 1).expect("a valid plan");
        PlanInstance::of(&request)
    }

    fn finish(store: &PlanStore, steps: usize) -> Uuid {
        let entry = store.create(instance());
        for t in 0..steps {
            let positions = vec![crate::core::grid::Coord::new(0, 0); 100];
            entry.push(PlanEvent::Step(Step { step: t as u32, positions, at_goal: vec![false; 100] }));
        }
        let error = ErrorBody { code: "cancelled".into(), message: String::new(), field: None };
        entry.push(PlanEvent::Error(error));
        store.finished(entry.id);
        entry.id
    }

    #[test]
    fn finished_plans_are_bounded_in_bytes_oldest_first() {
        let one = {
            let probe = PlanStore::new(Duration::from_secs(600), 1000, usize::MAX);
            finish(&probe, 50);
            probe.retained_bytes()
        };
        assert!(one > 50 * 100 * 8, "a plan of 50 steps of 100 agents holds {one} bytes");
        let store = PlanStore::new(Duration::from_secs(600), 1000, 3 * one);
        let ids: Vec<Uuid> = (0..10).map(|_| finish(&store, 50)).collect();
        assert!(store.retained_bytes() <= 3 * one, "{} bytes kept, bound {}", store.retained_bytes(), 3 * one);
        assert!(store.get(&ids[9]).is_some(), "the newest plan is kept");
        assert!(store.get(&ids[0]).is_none(), "the oldest went first");
    }

    #[test]
    fn a_packed_plan_reads_back_as_it_was_and_holds_a_fraction() {
        let store = PlanStore::new(Duration::from_secs(600), 1000, usize::MAX);
        let entry = store.create(instance());
        let accepted = crate::service::plan::plan_events::Accepted {
            plan_id: entry.id,
            model_id: "m".into(),
            seed: 1,
            step_limit: 60,
            agent_ids: (0..100).map(|i| format!("a{i}")).collect(),
            mode: "pibt".into(),
        };
        entry.push(PlanEvent::Accepted(accepted));
        for t in 0..50u32 {
            let positions = (0..100).map(|a| crate::core::grid::Coord::new((a + t as i32) % 7, a % 5)).collect();
            entry.push(PlanEvent::Step(Step { step: t, positions, at_goal: vec![t % 3 == 0; 100] }));
        }
        entry.push(PlanEvent::Error(ErrorBody { code: "cancelled".into(), message: "gone".into(), field: None }));
        let (events, document, listing, live_bytes) =
            (entry.events_from(0), entry.document(), entry.listing(), entry.bytes());
        entry.pack();
        let json = |e: &[Arc<PlanEvent>]| e.iter().map(|e| (e.name(), e.to_json())).collect::<Vec<_>>();
        assert_eq!(json(&entry.events_from(0)), json(&events), "every event as it was");
        assert_eq!(json(&entry.events_from(49)), json(&events[49..]), "from any event on");
        let as_json = |d: Option<PlanDocument>| serde_json::to_value(d).unwrap();
        assert_eq!(as_json(entry.document()), as_json(document));
        let l = entry.listing();
        assert_eq!((l.state, l.mode, l.agents, l.steps), (listing.state, listing.mode, listing.agents, listing.steps));
        assert!(entry.bytes() * 2 < live_bytes, "packed {} bytes against {live_bytes}", entry.bytes());
    }
}
