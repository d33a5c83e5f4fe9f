//! The service's Prometheus metrics, all `himap_`-prefixed, in one registry
//! owned by the application (not the global one, so tests can run several
//! servers in one process).
//!
//! The series a plan records carry its `model_id`, and so does each model's
//! inference batch-size histogram. Model ids come from the configuration (a
//! request naming an unknown one is refused before it is planned), so the
//! label's values are bounded by the models loaded.

use crate::service::source::PlanSource;
use prometheus::core::{Collector, Desc};
use prometheus::proto;
use prometheus::{
    Encoder, Histogram, HistogramOpts, HistogramVec, IntCounter, IntCounterVec, IntGauge, IntGaugeVec, Opts, Registry,
    TextEncoder,
};
use std::sync::Arc;

/// How a request came, as the `transport` label of the series that count
/// requests (`himap_plans_total`, `himap_plans_rejected_total`): each
/// request is counted once, under its own transport, so gRPC adds label
/// values, not series of its own.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Transport {
    Http,
    Grpc,
}

impl Transport {
    pub fn label(self) -> &'static str {
        match self {
            Transport::Http => "http",
            Transport::Grpc => "grpc",
        }
    }
}

pub struct Metrics {
    registry: Registry,
    /// Finished plans by model, mode, outcome (solved, step_limit, no_plan,
    /// cancelled, deadline_exceeded, shutting_down, failed) and transport.
    pub plans: IntCounterVec,
    /// Searches by kind (`whole`, `fallback`) and result (`found`, `timeout`,
    /// `stopped`, `memory`, `unsolvable`, `failed`, `postponed`).
    pub searches: IntCounterVec,
    /// Wall time of searches by kind.
    pub search_duration: HistogramVec,
    /// Requests refused before planning, by reason: invalid (4xx on the body), too_large (413),
    /// overloaded (503, no free live-plan permit), shutting_down, unavailable (the planner
    /// refused to start the plan), unauthorized (401); and by transport. Counted with
    /// [`Metrics::reject`].
    rejected: IntCounterVec,
    pub live_plans: IntGauge,
    /// This and the next four: by model.
    pub plan_duration: HistogramVec,
    pub time_to_first_step: HistogramVec,
    pub step_duration: HistogramVec,
    pub agent_steps: IntCounterVec,
    /// Per finished plan, agents arrived / agents.
    pub success_ratio: HistogramVec,
    /// Always 1, one series per loaded model, labelled with the crate version and the model id.
    pub build_info: IntGaugeVec,
    pub http_requests: HistogramVec,
    /// Fleet sessions running now.
    pub live_sessions: IntGauge,
    /// Wall time of one session step (tables, PIBT, bookkeeping), all sessions.
    pub session_step_duration: Histogram,
    /// Session steps that took longer than their budget.
    pub session_overruns: IntCounter,
    pub session_tasks_done: IntCounter,
    pub session_goals_reached: IntCounter,
    /// Ended sessions by reason: ended, horizon, idle, shutting_down, failed.
    pub sessions_ended: IntCounterVec,
    /// Panics contained, by where they happened: `session` (a session's
    /// thread: the session ends `failed`) or `plan` (a plan's task: the plan
    /// ends with an `internal` error event).
    pub panics: IntCounterVec,
    /// The session store (issue 41): one commit of the writer's batch.
    pub store_write_seconds: Histogram,
    pub store_bytes_written: IntCounter,
    pub store_errors: IntCounter,
    /// Bytes of each session state written (a snapshot every `snapshot_steps`).
    pub store_state_bytes: Histogram,
    /// Sessions taken up again from the store at start-up, and how long each took.
    pub sessions_resumed: IntCounter,
    pub session_takeovers: IntCounter,
    pub session_leases: IntGauge,
    pub session_resume_seconds: Histogram,
}

fn exp_buckets(start: f64, factor: f64, n: usize) -> Vec<f64> {
    prometheus::exponential_buckets(start, factor, n).unwrap_or_else(|_| vec![start])
}

impl Metrics {
    /// One request refused before planning.
    pub fn reject(&self, reason: &str, transport: Transport) {
        self.rejected.with_label_values(&[reason, transport.label()]).inc();
    }

    /// `source` is read at every scrape for the inference batch sizes.
    pub fn new(source: Arc<dyn PlanSource>) -> Metrics {
        let model_ids: Vec<String> = source.models().all().iter().map(|m| m.model_id.clone()).collect();
        let registry = Registry::new();
        let plans = IntCounterVec::new(
            Opts::new("himap_plans_total", "Plans finished, by model, mode and outcome"),
            &["model_id", "mode", "outcome", "transport"],
        )
        .expect("metric");
        let searches = IntCounterVec::new(
            Opts::new("himap_searches_total", "Searches (whole-plan and stall fallbacks), by kind and result"),
            &["kind", "result"],
        )
        .expect("metric");
        let search_duration = HistogramVec::new(
            HistogramOpts::new("himap_search_duration_seconds", "Wall time of one search, by kind")
                .buckets(exp_buckets(0.001, 2.0, 16)),
            &["kind"],
        )
        .expect("metric");
        let rejected = IntCounterVec::new(
            Opts::new("himap_plans_rejected_total", "Plan requests refused without planning, by reason and transport"),
            &["reason", "transport"],
        )
        .expect("metric");
        let live_plans = IntGauge::new("himap_live_plans", "Plans running now").expect("metric");
        let by_model = |name: &str, help: &str, buckets: Vec<f64>| {
            HistogramVec::new(HistogramOpts::new(name, help).buckets(buckets), &["model_id"]).expect("metric")
        };
        let plan_duration = by_model(
            "himap_plan_duration_seconds",
            "Wall time of a plan, from acceptance to its last event, by model",
            exp_buckets(0.01, 2.0, 14),
        );
        let time_to_first_step = by_model(
            "himap_plan_time_to_first_step_seconds",
            "From acceptance to the first computed step, by model",
            exp_buckets(0.001, 2.0, 14),
        );
        let step_duration = by_model(
            "himap_step_duration_seconds",
            "Latency of one plan step (inference and resolution), by model",
            exp_buckets(0.0005, 2.0, 14),
        );
        let batch_size = BatchSizeCollector::new(source.clone());
        let gauges = ScrapeGauges::new(source);
        let agent_steps = IntCounterVec::new(
            Opts::new("himap_agent_steps_total", "Agent-steps planned (agents x steps sent), by model"),
            &["model_id"],
        )
        .expect("metric");
        let success_ratio = by_model(
            "himap_plan_success_ratio",
            "Per finished plan: agents arrived / agents, by model",
            vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99, 1.0],
        );
        let build_info = IntGaugeVec::new(
            Opts::new("himap_build_info", "Always 1; labels name the build and a loaded model (one series each)"),
            &["version", "model_id"],
        )
        .expect("metric");
        let http_requests = HistogramVec::new(
            HistogramOpts::new("himap_http_request_duration_seconds", "HTTP requests by route and status")
                .buckets(exp_buckets(0.001, 4.0, 10)),
            &["route", "status"],
        )
        .expect("metric");
        let live_sessions = IntGauge::new("himap_live_sessions", "Fleet sessions running now").expect("metric");
        let session_step_duration = Histogram::with_opts(
            HistogramOpts::new("himap_session_step_duration_seconds", "Wall time of one fleet-session step")
                .buckets(exp_buckets(0.0005, 2.0, 14)),
        )
        .expect("metric");
        let counter = |name: &str, help: &str| IntCounter::new(name, help).expect("metric");
        let session_overruns =
            counter("himap_session_overruns_total", "Fleet-session steps that took longer than their budget");
        let session_tasks_done = counter("himap_session_tasks_done_total", "Tasks finished in fleet sessions");
        let session_goals_reached =
            counter("himap_session_goals_reached_total", "Controller goals reached in fleet sessions");
        let sessions_ended =
            IntCounterVec::new(Opts::new("himap_sessions_ended_total", "Fleet sessions ended, by reason"), &["reason"])
                .expect("metric");
        let panics = IntCounterVec::new(
            Opts::new("himap_panics_total", "Panics contained in a session thread or a plan task, by where"),
            &["where"],
        )
        .expect("metric");
        for label in ["session", "plan"] {
            panics.with_label_values(&[label]);
        }
        let histogram = |name: &str, help: &str, buckets| {
            Histogram::with_opts(HistogramOpts::new(name, help).buckets(buckets)).expect("metric")
        };
        let store_write_seconds = histogram(
            "himap_store_write_seconds",
            "Wall time of one session-store commit (a batch of sessions' writes)",
            exp_buckets(0.0001, 2.0, 16),
        );
        let store_bytes_written = counter(
            "himap_store_written_bytes_total",
            "Bytes of journal entries and states committed to the session store",
        );
        let store_errors = counter("himap_store_errors_total", "Session-store commits that failed");
        let store_state_bytes = histogram(
            "himap_store_state_bytes",
            "Bytes of one session state written to the store",
            exp_buckets(1024.0, 4.0, 10),
        );
        let sessions_resumed = counter("himap_sessions_resumed_total", "Sessions taken up again from the store");
        let session_takeovers = counter(
            "himap_session_takeovers_total",
            "Sessions taken over from a replica that died or stopped (a store replicas share)",
        );
        let session_leases =
            IntGauge::new("himap_session_leases", "Session leases this replica holds in a store replicas share")
                .expect("metric");
        let session_resume_seconds = histogram(
            "himap_session_resume_seconds",
            "Wall time to take one session up again from the store",
            exp_buckets(0.001, 2.0, 16),
        );
        for model_id in &model_ids {
            build_info.with_label_values(&[env!("CARGO_PKG_VERSION"), model_id]).set(1);
        }
        for c in [
            Box::new(plans.clone()) as Box<dyn prometheus::core::Collector>,
            Box::new(searches.clone()),
            Box::new(search_duration.clone()),
            Box::new(gauges),
            Box::new(rejected.clone()),
            Box::new(live_plans.clone()),
            Box::new(plan_duration.clone()),
            Box::new(time_to_first_step.clone()),
            Box::new(step_duration.clone()),
            Box::new(batch_size),
            Box::new(agent_steps.clone()),
            Box::new(success_ratio.clone()),
            Box::new(build_info.clone()),
            Box::new(http_requests.clone()),
            Box::new(live_sessions.clone()),
            Box::new(session_step_duration.clone()),
            Box::new(session_overruns.clone()),
            Box::new(session_tasks_done.clone()),
            Box::new(session_goals_reached.clone()),
            Box::new(sessions_ended.clone()),
            Box::new(panics.clone()),
            Box::new(store_write_seconds.clone()),
            Box::new(store_bytes_written.clone()),
            Box::new(store_errors.clone()),
            Box::new(store_state_bytes.clone()),
            Box::new(sessions_resumed.clone()),
            Box::new(session_takeovers.clone()),
            Box::new(session_leases.clone()),
            Box::new(session_resume_seconds.clone()),
        ] {
            registry.register(c).expect("metric names are unique");
        }
        Metrics {
            registry,
            plans,
            searches,
            search_duration,
            rejected,
            live_plans,
            plan_duration,
            time_to_first_step,
            step_duration,
            agent_steps,
            success_ratio,
            build_info,
            http_requests,
            live_sessions,
            session_step_duration,
            session_overruns,
            session_tasks_done,
            session_goals_reached,
            sessions_ended,
            panics,
            store_write_seconds,
            store_bytes_written,
            store_errors,
            store_state_bytes,
            sessions_resumed,
            session_takeovers,
            session_leases,
            session_resume_seconds,
        }
    }

    /// The text exposition format.
    pub fn render(&self) -> String {
        let mut buf = Vec::new();
        let _ = TextEncoder::new().encode(&self.registry.gather(), &mut buf);
        String::from_utf8(buf).unwrap_or_default()
    }
}

/// `himap_inference_batch_size{model_id}`: each model's engine's own
/// forward-pass histogram, read at scrape time (the engine counts every pass;
/// nothing is sampled). A model without one (a source that does no
/// inference) shows an empty histogram.
struct BatchSizeCollector {
    source: Arc<dyn PlanSource>,
    desc: Desc,
}

const BATCH_NAME: &str = "himap_inference_batch_size";
const BATCH_HELP: &str = "Agent observations per inference forward pass (across plans when batching is on), by model";

impl BatchSizeCollector {
    fn new(source: Arc<dyn PlanSource>) -> BatchSizeCollector {
        let desc = Desc::new(BATCH_NAME.into(), BATCH_HELP.into(), vec!["model_id".into()], Default::default())
            .expect("metric");
        BatchSizeCollector { source, desc }
    }
}

impl Collector for BatchSizeCollector {
    fn desc(&self) -> Vec<&Desc> {
        vec![&self.desc]
    }

    fn collect(&self) -> Vec<proto::MetricFamily> {
        let metrics = self
            .source
            .models()
            .all()
            .iter()
            .map(|model| {
                let stats = self.source.batch_stats(&model.model_id).unwrap_or_default();
                let mut buckets = Vec::with_capacity(stats.bounds.len());
                let mut cumulative = 0;
                for (i, &bound) in stats.bounds.iter().enumerate() {
                    cumulative += stats.counts.get(i).copied().unwrap_or(0);
                    let mut b = proto::Bucket::default();
                    b.set_upper_bound(bound);
                    b.set_cumulative_count(cumulative);
                    buckets.push(b);
                }
                let mut h = proto::Histogram::default();
                h.set_sample_count(stats.count);
                h.set_sample_sum(stats.sum);
                h.set_bucket(buckets);
                let mut label = proto::LabelPair::default();
                label.set_name("model_id".into());
                label.set_value(model.model_id.clone());
                let mut m = proto::Metric::default();
                m.set_label(vec![label]);
                m.set_histogram(h);
                m
            })
            .collect();
        let mut family = proto::MetricFamily::default();
        family.set_name(BATCH_NAME.into());
        family.set_help(BATCH_HELP.into());
        family.set_field_type(proto::MetricType::HISTOGRAM);
        family.set_metric(metrics);
        vec![family]
    }
}

/// Gauges read when scraped: `himap_searches_running` (searches on the
/// blocking pool now) and `process_resident_memory_bytes` (from
/// /proc/self/statm; absent where that file does not exist).
struct ScrapeGauges {
    source: Arc<dyn PlanSource>,
    descs: Vec<Desc>,
}

const SEARCHES_RUNNING: (&str, &str) = ("himap_searches_running", "Searches running on the blocking pool now");
const RSS: (&str, &str) = ("process_resident_memory_bytes", "Resident memory of this process, in bytes");

impl ScrapeGauges {
    fn new(source: Arc<dyn PlanSource>) -> ScrapeGauges {
        let descs = [SEARCHES_RUNNING, RSS]
            .iter()
            .map(|(name, help)| Desc::new((*name).into(), (*help).into(), vec![], Default::default()).expect("metric"))
            .collect();
        ScrapeGauges { source, descs }
    }
}

fn gauge_family((name, help): (&str, &str), value: f64) -> proto::MetricFamily {
    let mut g = proto::Gauge::default();
    g.set_value(value);
    let mut m = proto::Metric::default();
    m.set_gauge(g);
    let mut family = proto::MetricFamily::default();
    family.set_name(name.into());
    family.set_help(help.into());
    family.set_field_type(proto::MetricType::GAUGE);
    family.set_metric(vec![m]);
    family
}

pub use crate::core::process::{peak_resident_bytes, resident_bytes};

impl Collector for ScrapeGauges {
    fn desc(&self) -> Vec<&Desc> {
        self.descs.iter().collect()
    }

    fn collect(&self) -> Vec<proto::MetricFamily> {
        let mut out = vec![gauge_family(SEARCHES_RUNNING, self.source.searches_running() as f64)];
        if let Some(rss) = resident_bytes() {
            out.push(gauge_family(RSS, rss as f64));
        }
        out
    }
}

/// Holds a gauge up by one while it lives, so that a run that unwinds
/// still brings it down.
pub struct GaugeHeld(prometheus::IntGauge);

impl GaugeHeld {
    pub fn new(gauge: &prometheus::IntGauge) -> GaugeHeld {
        gauge.inc();
        GaugeHeld(gauge.clone())
    }
}

impl Drop for GaugeHeld {
    fn drop(&mut self) {
        self.0.dec();
    }
}
