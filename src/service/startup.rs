//! `Application::build` binds the listeners (port 0 in tests) and exposes the
//! bound addresses; `run_until_stopped` serves until a stop signal, then drains.

use crate::service::config::Settings;
use crate::service::metrics::Metrics;
use crate::service::plan::engine_source::EngineSource;
use crate::service::plan::store::PlanStore;
use crate::service::routes;
use crate::service::session::store::{self, writer::StoreWriter, Replica, SessionStore};
use crate::service::session::SessionServer;
use crate::service::shutdown::Shutdown;
use crate::service::source::PlanSource;
use crate::service::state::AppState;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use thiserror::Error;
use tokio::net::TcpListener;
use tokio::sync::Semaphore;

#[derive(Debug, Error)]
pub enum StartupError {
    #[error("configuration: {0}")]
    Config(#[from] crate::service::config::ConfigError),
    #[error("binding {addr}: {source}")]
    Bind { addr: SocketAddr, source: std::io::Error },
    #[error("loading the model: {0}")]
    Model(String),
    #[error("serving: {0}")]
    Serve(std::io::Error),
    #[error("serving gRPC: {0}")]
    Grpc(#[from] tonic::transport::Error),
}

/// Opens `sessions.store`, or says why it could not: the server then
/// starts for plans and refuses sessions, rather than not start at all.
async fn open_session_store(settings: &Settings, replica: Replica) -> Result<Arc<dyn SessionStore>, String> {
    let (kind, dir) = (settings.sessions.store.clone(), settings.sessions.data_dir.clone());
    match tokio::task::spawn_blocking(move || store::open(&kind, &dir, &replica)).await {
        Ok(opened) => opened.map_err(|e| e.to_string()),
        Err(e) => Err(e.to_string()),
    }
}

/// This process as the replicas sharing a store know it: a name of its own
/// (the host's, and a random part: a restarted replica is a new holder) and
/// where its API and its gRPC listener answer them (`sessions.advertise`,
/// `sessions.advertise_grpc`, or else the bound addresses).
pub fn replica(settings: &Settings, api: SocketAddr, grpc: Option<SocketAddr>) -> Replica {
    let host = std::env::var("HOSTNAME").unwrap_or_else(|_| "himap".into());
    let id = format!("{host}-{}", &uuid::Uuid::new_v4().simple().to_string()[..12]);
    let shared = store::is_postgres(&settings.sessions.store);
    let advertised = |set: &str, bound: SocketAddr, key: &str| match set.trim_end_matches('/') {
        "" => {
            let mut bound = bound;
            if bound.ip().is_unspecified() {
                bound.set_ip(std::net::Ipv4Addr::LOCALHOST.into());
                if shared {
                    tracing::warn!(%bound, "sessions.{key} is not set: other replicas reach this one at its loopback address, right only on one host");
                }
            }
            format!("http://{bound}")
        }
        set => set.to_owned(),
    };
    let sessions = &settings.sessions;
    Replica {
        id,
        address: advertised(&sessions.advertise, api, "advertise"),
        grpc_address: grpc.map(|g| advertised(&sessions.advertise_grpc, g, "advertise_grpc")),
        lease: std::time::Duration::from_secs_f64(sessions.lease_seconds),
    }
}

/// Starts the store's writer (None for a store that keeps nothing).
fn start_writer(
    store: Result<Arc<dyn SessionStore>, String>,
    metrics: &Arc<Metrics>,
) -> (Option<Arc<StoreWriter>>, Option<String>) {
    let store = match store {
        Ok(store) => store,
        Err(e) => {
            tracing::error!(error = %e, "the session store could not be opened; sessions are refused until a restart");
            return (None, Some(e));
        }
    };
    if !store.is_durable() {
        return (None, None);
    }
    match StoreWriter::start(store, metrics.clone()) {
        Ok(writer) => (Some(Arc::new(writer)), None),
        Err(e) => (None, Some(format!("its writer thread did not start: {e}"))),
    }
}

/// The server's listeners, bound (port 0 in tests) before anything else, so
/// that the store learns where this replica answers.
struct Listeners {
    api: TcpListener,
    ops: Option<TcpListener>,
    grpc: Option<TcpListener>,
    api_addr: SocketAddr,
    ops_addr: Option<SocketAddr>,
    grpc_addr: Option<SocketAddr>,
}

impl Listeners {
    async fn bind(settings: &Settings) -> Result<Listeners, StartupError> {
        let addr = settings.listen_addr()?;
        let api = TcpListener::bind(addr).await.map_err(|source| StartupError::Bind { addr, source })?;
        let ops = bind(settings.ops_addr()?).await?;
        let grpc = bind(settings.grpc_addr()?).await?;
        let api_addr = api.local_addr().map_err(StartupError::Serve)?;
        let (ops_addr, grpc_addr) = (local(&ops)?, local(&grpc)?);
        Ok(Listeners { api, ops, grpc, api_addr, ops_addr, grpc_addr })
    }
}

pub struct Application {
    state: Arc<AppState>,
    listeners: Listeners,
}

async fn bind(addr: Option<SocketAddr>) -> Result<Option<TcpListener>, StartupError> {
    match addr {
        Some(addr) => Ok(Some(TcpListener::bind(addr).await.map_err(|source| StartupError::Bind { addr, source })?)),
        None => Ok(None),
    }
}

fn local(listener: &Option<TcpListener>) -> Result<Option<SocketAddr>, StartupError> {
    listener.as_ref().map(|l| l.local_addr().map_err(StartupError::Serve)).transpose()
}

impl Application {
    /// Loads the models and starts the planner's inference workers (the
    /// production source), then binds the listeners.
    pub async fn build(settings: Settings) -> Result<Application, StartupError> {
        let for_load = settings.clone();
        let source = tokio::task::spawn_blocking(move || EngineSource::load(&for_load))
            .await
            .map_err(|e| StartupError::Model(e.to_string()))?
            .map_err(|e| StartupError::Model(e.to_string()))?;
        for m in source.models().all() {
            tracing::info!(
                model_id = %m.model_id,
                path = %m.path.as_deref().unwrap_or(std::path::Path::new("")).display(),
                default = m.default,
                map = m.map.as_ref().map(|b| b.name.as_str()),
                "model loaded"
            );
        }
        Application::build_with_source(settings, Arc::new(source)).await
    }

    /// Builds the application on a plan source that is already loaded.
    pub async fn build_with_source(
        settings: Settings,
        source: Arc<dyn PlanSource>,
    ) -> Result<Application, StartupError> {
        let listeners = Listeners::bind(&settings).await?;
        let replica = replica(&settings, listeners.api_addr, listeners.grpc_addr);
        let store = open_session_store(&settings, replica).await;
        Application::assemble(settings, source, store, listeners).await
    }

    /// Builds the application on a plan source and a session store that are
    /// already open (`Err`: why the store could not be opened).
    pub async fn build_with_store(
        settings: Settings,
        source: Arc<dyn PlanSource>,
        store: Result<Arc<dyn SessionStore>, String>,
    ) -> Result<Application, StartupError> {
        let listeners = Listeners::bind(&settings).await?;
        Application::assemble(settings, source, store, listeners).await
    }

    async fn assemble(
        settings: Settings,
        source: Arc<dyn PlanSource>,
        store: Result<Arc<dyn SessionStore>, String>,
        listeners: Listeners,
    ) -> Result<Application, StartupError> {
        let metrics = Arc::new(Metrics::new(source.clone()));
        let shutdown = Shutdown::new();
        let (writer, store_error) = start_writer(store, &metrics);
        let state = Arc::new(AppState {
            store: PlanStore::new(
                settings.retention(),
                settings.plans.max_retained,
                settings.plans.max_retained_mb << 20,
            ),
            live: Arc::new(Semaphore::new(settings.limits.max_live_plans)),
            sessions: crate::service::session::SessionHub::new(
                SessionServer {
                    limits: settings.sessions.clone(),
                    metrics: metrics.clone(),
                    shutdown: shutdown.clone(),
                    writer,
                },
                store_error,
            ),
            metrics,
            source,
            shutdown,
            settings,
        });
        let resumed = crate::service::session::api::resume_all(&state).await;
        if resumed > 0 {
            tracing::info!(sessions = resumed, "sessions taken up from the store");
        }
        crate::service::session::api::sweep_for_takeovers(&state);
        Ok(Application { state, listeners })
    }

    pub fn address(&self) -> SocketAddr {
        self.listeners.api_addr
    }

    pub fn ops_address(&self) -> Option<SocketAddr> {
        self.listeners.ops_addr
    }

    /// The gRPC listener's address, None when gRPC is off.
    pub fn grpc_address(&self) -> Option<SocketAddr> {
        self.listeners.grpc_addr
    }

    pub fn state(&self) -> Arc<AppState> {
        self.state.clone()
    }

    /// Serves until `stop` resolves; then refuses new plans (503) and fails
    /// `/readyz`, lets live plans run
    /// for the drain time, ends the rest with an `error` event, and returns.
    pub async fn run_until_stopped(self, stop: impl Future<Output = ()> + Send + 'static) -> Result<(), StartupError> {
        let Application { state, listeners } = self;
        let Listeners { api, ops, grpc, api_addr, ops_addr, grpc_addr } = listeners;
        tracing::info!(
            addr = %api_addr,
            ops_addr = ?ops_addr,
            grpc_addr = %grpc_addr.map(|a| a.to_string()).unwrap_or_default(),
            model_id = %state.source.models().default_model().model_id,
            models = state.source.models().all().len(),
            max_live_plans = state.settings.limits.max_live_plans,
            "listening"
        );
        let drainer = {
            let state = state.clone();
            tokio::spawn(async move {
                stop.await;
                tracing::info!(
                    drain_seconds = state.settings.shutdown.drain_seconds,
                    "shutting down: draining live plans"
                );
                state.shutdown.begin();
                let all = state.settings.limits.max_live_plans as u32;
                let drained = tokio::time::timeout(state.settings.drain(), state.live.acquire_many(all)).await;
                if drained.is_err() {
                    tracing::warn!(live = state.metrics.live_plans.get(), "drain time over: ending live plans");
                    state.shutdown.force();
                }
                state.shutdown.close();
            })
        };
        let serve = |listener: TcpListener, router: axum::Router| {
            let shutdown = state.shutdown.clone();
            // New connections are still answered (503 for new plans) while
            // the live plans drain; the listener closes only after that.
            async move { axum::serve(listener, router).with_graceful_shutdown(async move { shutdown.closed().await }).await }
        };
        let api_server = serve(api, routes::api_router(state.clone(), ops.is_none()));
        let ops_server = async {
            match ops {
                Some(ops) => serve(ops, routes::ops_router(state.clone())).await,
                None => Ok(()),
            }
        };
        // gRPC closes with the HTTP listeners (the drain's last phase).
        let grpc_server = async {
            match grpc {
                Some(grpc) => crate::service::grpc::serve(grpc, state.clone()).await,
                None => Ok(()),
            }
        };
        let (api_result, ops_result, grpc_result) = tokio::join!(api_server, ops_server, grpc_server);
        let result =
            api_result.and(ops_result).map_err(StartupError::Serve).and(grpc_result.map_err(StartupError::from));
        // Connections are closed; make sure no plan is left running.
        state.shutdown.force();
        let _ = tokio::time::timeout(
            std::time::Duration::from_secs(5),
            state.live.acquire_many(state.settings.limits.max_live_plans as u32),
        )
        .await;
        drainer.abort();
        // Sessions the store keeps stop at their thread's next look at the
        // shutdown (a step or 100 ms), each writing its state; the process
        // goes only once those writes are committed.
        let stopping = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while state.sessions.live() > 0 && std::time::Instant::now() < stopping {
            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        }
        let flushing = state.clone();
        let flushed =
            tokio::task::spawn_blocking(move || flushing.sessions.flush(std::time::Duration::from_secs(5))).await;
        if !matches!(flushed, Ok(true)) {
            tracing::error!("the session store did not take the sessions' last writes before the process stopped");
        }
        tracing::info!("stopped");
        result
    }
}
