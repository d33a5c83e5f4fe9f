//! What every handler and plan runner shares. Its own module, so the routes
//! and the start-up code that builds it depend on it, not on each other.

use crate::service::config::Settings;
use crate::service::metrics::Metrics;
use crate::service::plan::store::PlanStore;
use crate::service::session::SessionHub;
use crate::service::shutdown::Shutdown;
use crate::service::source::PlanSource;
use std::sync::Arc;
use tokio::sync::Semaphore;

/// Shared by every handler and plan runner.
pub struct AppState {
    pub settings: Settings,
    pub source: Arc<dyn PlanSource>,
    pub store: PlanStore,
    /// Fleet sessions, live and recently ended.
    pub sessions: SessionHub,
    /// Shared with the session threads ([`crate::service::session::SessionServer`]).
    pub metrics: Arc<Metrics>,
    /// One permit per live plan: the bound on live plans.
    pub live: Arc<Semaphore>,
    pub shutdown: Shutdown,
}
