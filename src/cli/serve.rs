//! `himap serve [--config FILE]`: load settings and the model, then serve
//! until SIGTERM/SIGINT. All of it lives in `crate::service`; this only wires
//! it to the process (telemetry, runtime, signals, exit code).

use crate::service::{shutdown, telemetry, Application, Settings};
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Used when --config is not given and the file exists in the working directory.
const DEFAULT_CONFIG: &str = "config/default.toml";

#[derive(clap::Args)]
pub struct Args {
    /// A TOML file over the compiled-in defaults (every key: config/default.toml);
    /// HIMAP_<SECTION>__<KEY> environment variables override both.
    #[arg(long)]
    config: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let file = args.config.or_else(|| Path::new(DEFAULT_CONFIG).exists().then(|| DEFAULT_CONFIG.into()));
    let settings = Settings::load(file.as_deref()).context("reading the configuration")?;
    telemetry::init(&settings.log);
    crate::core::process::cap_malloc_arenas();
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build().context("starting the runtime")?;
    runtime.block_on(async {
        // Loads the model and starts the inference workers before binding.
        let app = Application::build(settings).await?;
        app.run_until_stopped(shutdown::signal()).await
    })?;
    Ok(ExitCode::SUCCESS)
}
