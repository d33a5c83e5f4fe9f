//! Layered settings: `config/default.toml` (compiled in, every key documented
//! there), then an optional file, then `HIMAP_<SECTION>__<KEY>` environment
//! variables. Unknown keys, in a file or in the environment, are errors.

use serde::Deserialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;
use thiserror::Error;

/// The documented defaults, the base layer of every configuration.
pub const DEFAULT_TOML: &str = include_str!("../../../config/default.toml");

/// Prefix of the environment overrides.
pub const ENV_PREFIX: &str = "HIMAP_";

#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("reading {0}")]
    Io(#[from] crate::core::IoError),
    #[error("{origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("environment variable {var}: {message}")]
    Env { var: String, message: String },
    #[error("{key}: {message}")]
    Invalid { key: &'static str, message: String },
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Settings {
    pub server: ServerSettings,
    pub model: ModelSettings,
    pub models: ExtraModels,
    pub workers: WorkerSettings,
    pub limits: Limits,
    pub plans: PlanStoreSettings,
    pub sessions: SessionSettings,
    pub defaults: PlanDefaults,
    pub shutdown: ShutdownSettings,
    pub log: LogSettings,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerSettings {
    pub listen: String,
    pub ops_listen: String,
    /// Empty: no gRPC listener.
    pub grpc_listen: String,
    pub body_limit_bytes: usize,
    pub auth: AuthMode,
    pub auth_token: Secret,
    pub keepalive_seconds: f64,
    /// The longest a short request (a document, a session command) may take
    /// before it is answered 504; never applied to plans, streams or a
    /// session's creation, which have their own budgets.
    pub request_timeout_seconds: f64,
    pub grpc_max_reply_bytes: usize,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSettings {
    pub path: PathBuf,
    /// `auto` (the fastest on this CPU), `f32` or `bf16`.
    pub precision: crate::policy::PrecisionChoice,
}

/// Models beside the default (`[model] path`), for `options.model` and for
/// requests on the map a fine-tuned model names (`service::models`).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtraModels {
    /// Every `*.safetensors` in it, by file name; empty: none.
    pub dir: PathBuf,
    pub paths: Vec<PathBuf>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkerSettings {
    pub inference_threads: usize,
    pub torch_threads: usize,
    pub max_batch: usize,
    pub cross_plan_batching: bool,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    pub max_live_plans: usize,
    pub retry_after_seconds: u64,
    pub max_map_side: u32,
    pub max_agents: usize,
    pub max_step_limit: usize,
    pub max_agent_steps: u64,
    pub max_plan_memory_mb: u64,
    pub plan_deadline_seconds: f64,
    pub max_searches: usize,
    pub search_seconds: f64,
    pub fallback_seconds: f64,
    pub search_memory_mb: usize,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanStoreSettings {
    pub retention_seconds: f64,
    pub max_retained: usize,
    pub max_retained_mb: usize,
}

/// Fleet sessions' own limits (`[sessions]`): a session is long-lived and
/// far larger than a one-shot plan, so none of `[limits]` applies to it.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionSettings {
    pub max_live: usize,
    pub max_robots: usize,
    pub max_map_side: u32,
    pub body_limit_bytes: usize,
    pub idle_timeout_seconds: f64,
    pub min_step_seconds: f64,
    pub max_step_seconds: f64,
    pub event_window_steps: usize,
    pub max_open_tasks: usize,
    pub table_cache_mb: usize,
    pub retention_seconds: f64,
    pub max_retained: usize,
    pub event_window_kb: usize,
    pub command_queue: usize,
    pub command_queue_kb: usize,
    pub idempotency_keys: usize,
    pub idempotency_kb: usize,
    pub max_task_errands: usize,
    pub max_errands: usize,
    pub max_session_memory_mb: usize,
    pub run_window_steps: usize,
    pub prepare_seconds: f64,
    /// `sqlite`, `memory` or a `postgres://` URL ([`crate::service::session::store`]).
    pub store: String,
    pub data_dir: PathBuf,
    /// With a store replicas share: how long a replica's hold on a session
    /// lasts unrenewed, and where the other replicas reach this one.
    pub lease_seconds: f64,
    pub advertise: String,
    pub advertise_grpc: String,
    pub snapshot_steps: usize,
    pub store_buffer_steps: usize,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanDefaults {
    pub mode: crate::planner::Mode,
    pub tau: f64,
    pub history: usize,
    pub prevent_revisit: bool,
    pub finished_as_obstacles: bool,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShutdownSettings {
    pub drain_seconds: f64,
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    Text,
    Json,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogSettings {
    pub format: LogFormat,
    pub level: String,
}

/// A string that never prints (Debug shows whether it is set, not its value).
/// Whether the API asks for a token (`server.auth`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AuthMode {
    /// `server.auth_token` is required on the API routes; a server on an
    /// address other machines can reach refuses to start without one.
    Token,
    /// No token, on purpose: for a server behind a proxy that authenticates.
    None,
}

#[derive(Clone, Default, Deserialize)]
#[serde(transparent)]
pub struct Secret(String);

impl Secret {
    pub fn new(s: impl Into<String>) -> Secret {
        Secret(s.into())
    }

    pub fn expose(&self) -> &str {
        &self.0
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_empty() { "Secret(unset)" } else { "Secret(***)" })
    }
}

impl Settings {
    /// The compiled-in defaults alone.
    pub fn defaults() -> Settings {
        Settings::layered(None, std::iter::empty()).expect("config/default.toml is valid")
    }

    /// Defaults, then `file` (when given), then the process environment.
    pub fn load(file: Option<&Path>) -> Result<Settings, ConfigError> {
        let file = match file {
            Some(path) => Some((
                path.display().to_string(),
                std::fs::read_to_string(path)
                    .map_err(|error| ConfigError::Io(crate::core::IoError { path: path.into(), error }))?,
            )),
            None => None,
        };
        Settings::layered(file.as_ref().map(|(o, t)| (o.as_str(), t.as_str())), std::env::vars())
    }

    /// The layering itself, with the file as (origin, text) and the environment given.
    pub fn layered(
        file: Option<(&str, &str)>,
        env: impl IntoIterator<Item = (String, String)>,
    ) -> Result<Settings, ConfigError> {
        let mut base = parse_table("config/default.toml", DEFAULT_TOML)?;
        if let Some((origin, text)) = file {
            let over = parse_table(origin, text)?;
            merge(&mut base, over, origin)?;
        }
        for (var, value) in env {
            let Some(rest) = var.strip_prefix(ENV_PREFIX) else { continue };
            let Some((section, key)) = rest.split_once("__") else { continue };
            set_from_env(&mut base, &var, &section.to_lowercase(), &key.to_lowercase(), &value)?;
        }
        let settings: Settings = toml::Value::Table(base).try_into().map_err(|e: toml::de::Error| {
            ConfigError::Parse { origin: "configuration".into(), message: e.to_string() }
        })?;
        settings.check()?;
        Ok(settings)
    }

    fn check(&self) -> Result<(), ConfigError> {
        let invalid = |key, message: &str| Err(ConfigError::Invalid { key, message: message.into() });
        self.check_auth()?;
        if self.workers.inference_threads == 0 {
            return invalid("workers.inference_threads", "must be at least 1");
        }
        if self.workers.max_batch == 0 {
            return invalid("workers.max_batch", "must be at least 1");
        }
        if self.limits.max_live_plans == 0 {
            return invalid("limits.max_live_plans", "must be at least 1");
        }
        if self.limits.max_searches == 0 {
            return invalid("limits.max_searches", "must be at least 1");
        }
        if self.limits.search_memory_mb == 0 {
            return invalid("limits.search_memory_mb", "must be at least 1");
        }
        // The defaults pass the same checks as a request's options.
        use crate::planner::options::{MAX_HISTORY, TAU_RANGE};
        if !TAU_RANGE.contains(&self.defaults.tau) {
            return invalid(
                "defaults.tau",
                &format!("must be a number from {:e} to {}", TAU_RANGE.start(), TAU_RANGE.end()),
            );
        }
        if self.defaults.history as u64 > MAX_HISTORY {
            return invalid("defaults.history", &format!("must be at most {MAX_HISTORY}"));
        }
        if self.limits.max_step_limit == 0 {
            return invalid("limits.max_step_limit", "must be at least 1");
        }
        if self.limits.max_plan_memory_mb == 0 {
            return invalid("limits.max_plan_memory_mb", "must be at least 1");
        }
        let ss = &self.sessions;
        for (key, v) in [
            ("sessions.max_live", ss.max_live),
            ("sessions.max_robots", ss.max_robots),
            ("sessions.max_map_side", ss.max_map_side as usize),
            ("sessions.event_window_steps", ss.event_window_steps),
            ("sessions.table_cache_mb", ss.table_cache_mb),
            ("sessions.event_window_kb", ss.event_window_kb),
            ("sessions.command_queue", ss.command_queue),
            ("sessions.command_queue_kb", ss.command_queue_kb),
            ("sessions.idempotency_keys", ss.idempotency_keys),
            ("sessions.max_task_errands", ss.max_task_errands),
            ("sessions.max_errands", ss.max_errands),
            ("sessions.max_session_memory_mb", ss.max_session_memory_mb),
            ("sessions.run_window_steps", ss.run_window_steps),
            ("sessions.snapshot_steps", ss.snapshot_steps),
            ("plans.max_retained_mb", self.plans.max_retained_mb),
        ] {
            if v == 0 {
                return invalid(key, "must be at least 1");
            }
        }
        let store = &ss.store;
        if !crate::service::session::store::KINDS.contains(&store.as_str())
            && !crate::service::session::store::is_postgres(store)
        {
            return invalid("sessions.store", "must be \"sqlite\", \"memory\" or a postgres:// URL");
        }
        if !(ss.lease_seconds >= 1.0 && ss.lease_seconds <= 600.0) {
            return invalid("sessions.lease_seconds", "must be from 1 to 600");
        }
        for (key, url) in [("sessions.advertise", &ss.advertise), ("sessions.advertise_grpc", &ss.advertise_grpc)] {
            if !(url.is_empty() || url.starts_with("http://") || url.starts_with("https://")) {
                return invalid(key, "must be empty or an http:// URL other replicas reach this one at");
            }
        }
        if ss.store == "sqlite" && ss.data_dir.as_os_str().is_empty() {
            return invalid("sessions.data_dir", "must name a directory for the sqlite store");
        }
        if !(ss.min_step_seconds > 0.0 && ss.min_step_seconds <= ss.max_step_seconds) {
            return invalid("sessions.min_step_seconds", "must be above 0 and at most sessions.max_step_seconds");
        }
        for (key, v) in [
            ("sessions.idle_timeout_seconds", ss.idle_timeout_seconds),
            ("sessions.max_step_seconds", ss.max_step_seconds),
            ("sessions.retention_seconds", ss.retention_seconds),
            ("sessions.prepare_seconds", ss.prepare_seconds),
            ("server.keepalive_seconds", self.server.keepalive_seconds),
            ("server.request_timeout_seconds", self.server.request_timeout_seconds),
            ("limits.plan_deadline_seconds", self.limits.plan_deadline_seconds),
            ("limits.search_seconds", self.limits.search_seconds),
            ("limits.fallback_seconds", self.limits.fallback_seconds),
            ("plans.retention_seconds", self.plans.retention_seconds),
            ("shutdown.drain_seconds", self.shutdown.drain_seconds),
        ] {
            if !(0.0..1e9).contains(&v) {
                return invalid(key, "must be a non-negative number of seconds");
            }
        }
        Ok(())
    }

    /// A server that other machines can reach serves the API only behind a
    /// token, unless `server.auth = "none"` says it should not: a Secret
    /// that failed to mount must not silently open the fleet to anyone.
    fn check_auth(&self) -> Result<(), ConfigError> {
        let api = self.listen_addr()?;
        self.ops_addr()?;
        let grpc = self.grpc_addr()?;
        let token = !self.server.auth_token.is_empty();
        match self.server.auth {
            AuthMode::None if token => Err(ConfigError::Invalid {
                key: "server.auth",
                message: "is `none` while server.auth_token is set: say `token` to use it, or unset the token".into(),
            }),
            AuthMode::Token if !token => {
                match [Some(api), grpc].into_iter().flatten().find(|a| !a.ip().is_loopback()) {
                    Some(open) => Err(ConfigError::Invalid {
                        key: "server.auth_token",
                        message: format!(
                            "is empty while the server listens on {open}, which other machines can reach: \
                         set a token (HIMAP_SERVER__AUTH_TOKEN), listen on a loopback address, or set \
                         server.auth = \"none\" to serve without one on purpose"
                        ),
                    }),
                    None => Ok(()),
                }
            }
            _ => Ok(()),
        }
    }

    pub fn listen_addr(&self) -> Result<SocketAddr, ConfigError> {
        parse_addr("server.listen", &self.server.listen)
    }

    /// The separate ops address, None when ops endpoints share the API listener.
    pub fn ops_addr(&self) -> Result<Option<SocketAddr>, ConfigError> {
        if self.server.ops_listen.trim().is_empty() {
            return Ok(None);
        }
        parse_addr("server.ops_listen", &self.server.ops_listen).map(Some)
    }

    /// The gRPC address, None when gRPC is off.
    pub fn grpc_addr(&self) -> Result<Option<SocketAddr>, ConfigError> {
        if self.server.grpc_listen.trim().is_empty() {
            return Ok(None);
        }
        parse_addr("server.grpc_listen", &self.server.grpc_listen).map(Some)
    }

    pub fn keepalive(&self) -> Duration {
        Duration::from_secs_f64(self.server.keepalive_seconds.max(0.05))
    }

    pub fn request_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.server.request_timeout_seconds.max(0.001))
    }

    pub fn plan_deadline(&self) -> Duration {
        Duration::from_secs_f64(self.limits.plan_deadline_seconds)
    }

    /// The memory budget of one search, in bytes.
    pub fn search_memory_bytes(&self) -> usize {
        self.limits.search_memory_mb.saturating_mul(1 << 20)
    }

    pub fn retention(&self) -> Duration {
        Duration::from_secs_f64(self.plans.retention_seconds)
    }

    pub fn drain(&self) -> Duration {
        Duration::from_secs_f64(self.shutdown.drain_seconds)
    }

    /// The model files to load: the default (`model.path`) first, then every
    /// `*.safetensors` in `models.dir` by file name, then `models.paths` in
    /// order. A file named twice (the default inside `models.dir`, say) is
    /// loaded once, where it first appears: it is one model, not two with the
    /// same id. Whether each file is a model is for the loader to say.
    pub fn model_files(&self) -> Result<Vec<PathBuf>, ConfigError> {
        let mut files = vec![self.model.path.clone()];
        let dir = &self.models.dir;
        if !dir.as_os_str().is_empty() {
            let io = |error| ConfigError::Io(crate::core::IoError { path: dir.clone(), error });
            let mut found = Vec::new();
            for entry in std::fs::read_dir(dir).map_err(io)? {
                let path = entry.map_err(io)?.path();
                if path.extension().is_some_and(|e| e == "safetensors") && path.is_file() {
                    found.push(path);
                }
            }
            found.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
            files.extend(found);
        }
        files.extend(self.models.paths.iter().cloned());
        // Compared as canonical paths where the file exists; a missing one
        // stays as written, for the loader's error to name.
        let mut seen = std::collections::HashSet::new();
        files.retain(|p| seen.insert(std::fs::canonicalize(p).unwrap_or_else(|_| p.clone())));
        Ok(files)
    }
}

fn parse_addr(key: &'static str, s: &str) -> Result<SocketAddr, ConfigError> {
    s.trim()
        .parse()
        .map_err(|_| ConfigError::Invalid { key, message: format!("`{s}` is not an address like 127.0.0.1:8080") })
}

fn parse_table(origin: &str, text: &str) -> Result<toml::Table, ConfigError> {
    text.parse::<toml::Table>().map_err(|e| ConfigError::Parse { origin: origin.into(), message: e.to_string() })
}

/// Overlays `over` onto `base`, section by section; keys must exist in `base`.
fn merge(base: &mut toml::Table, over: toml::Table, origin: &str) -> Result<(), ConfigError> {
    for (section, value) in over {
        let unknown = || ConfigError::Parse { origin: origin.into(), message: format!("unknown section `{section}`") };
        let Some(toml::Value::Table(target)) = base.get_mut(&section) else { return Err(unknown()) };
        let toml::Value::Table(values) = value else {
            return Err(ConfigError::Parse {
                origin: origin.into(),
                message: format!("`{section}` must be a section"),
            });
        };
        for (key, v) in values {
            if !target.contains_key(&key) {
                return Err(ConfigError::Parse {
                    origin: origin.into(),
                    message: format!("unknown key `{section}.{key}`"),
                });
            }
            target.insert(key, v);
        }
    }
    Ok(())
}

/// Sets `section.key` from an environment string, read as the type the key has.
fn set_from_env(base: &mut toml::Table, var: &str, section: &str, key: &str, raw: &str) -> Result<(), ConfigError> {
    let err = |message: String| ConfigError::Env { var: var.into(), message };
    let slot = base
        .get_mut(section)
        .and_then(|s| s.as_table_mut())
        .and_then(|t| t.get_mut(key))
        .ok_or_else(|| err(format!("names no configuration key (`{section}.{key}`)")))?;
    let value = match slot {
        toml::Value::String(_) => toml::Value::String(raw.into()),
        toml::Value::Integer(_) => {
            toml::Value::Integer(raw.trim().parse().map_err(|_| err(format!("`{raw}` is not an integer")))?)
        }
        toml::Value::Float(_) => {
            toml::Value::Float(raw.trim().parse().map_err(|_| err(format!("`{raw}` is not a number")))?)
        }
        toml::Value::Boolean(_) => {
            toml::Value::Boolean(raw.trim().parse().map_err(|_| err(format!("`{raw}` is not true or false")))?)
        }
        // The only lists are lists of paths (`models.paths`): comma-separated.
        toml::Value::Array(_) => toml::Value::Array(
            raw.split(',').map(str::trim).filter(|s| !s.is_empty()).map(|s| toml::Value::String(s.into())).collect(),
        ),
        _ => return Err(err("this key cannot be set from the environment".into())),
    };
    *slot = value;
    Ok(())
}

#[cfg(test)]
mod tests;
