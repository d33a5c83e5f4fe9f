//! Flags shared by `plan` and `eval`: the planner's settings and how inference runs.

use crate::planner::{PlanSettings, PolicyOrder, PolicyReach, ShieldOptions};
use crate::policy::observation::ObservationSpec;
use crate::policy::{ModelFile, Precision, PrecisionChoice, TorchPolicy};
use anyhow::{Context, Result};
use std::path::Path;

/// Every planner setting as flags; the defaults are [`PlanSettings::default`].
#[derive(clap::Args, Clone, Debug)]
pub struct PlanArgs {
    /// Switch off preventing re-visit (technique 1).
    #[arg(long)]
    pub no_history: bool,
    /// Re-visit window H.
    #[arg(long, default_value_t = PlanSettings::default().history)]
    pub history: usize,
    /// Softmax temperature τ (1 = the technique off).
    #[arg(long, default_value_t = PlanSettings::default().temperature)]
    pub temperature: f32,
    /// Switch off treating completed agents as obstacles (technique 3).
    #[arg(long)]
    pub no_tcao: bool,
    /// Take the most probable action instead of sampling.
    #[arg(long)]
    pub greedy: bool,
    /// Step limit (default: 256 on 40×40, 386 on 80×80, 126 + ⌈3.25·side⌉ otherwise).
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Shielded and PIBT modes: steps without a new best sum of distances before search takes over.
    #[arg(long, default_value_t = ShieldOptions::default().stall_window)]
    pub stall_window: usize,
    /// No search fallback (the shield alone).
    #[arg(long)]
    pub no_fallback: bool,
    /// The search's seconds per fallback.
    #[arg(long, default_value_t = ShieldOptions::default().fallback_seconds)]
    pub fallback_seconds: f64,
    /// Steps without progress after which an agent takes the shortest-path order.
    #[arg(long, default_value_t = ShieldOptions::default().patience)]
    pub patience: usize,
    /// Most rounds of space-utilisation guidance for the shield's PIBT (0: off).
    #[arg(long, default_value_t = ShieldOptions::default().guidance_passes)]
    pub guidance_passes: usize,
    /// Shielded mode: order cells by distance − W·ln p (W ≥ 0); `ties`: by
    /// distance, the policy breaking ties only; `sample` draws them in
    /// proportion to the policy's probabilities.
    #[arg(long, default_value_t = PolicyOrder::default(), value_parser = PolicyOrder::parse)]
    pub blend: PolicyOrder,
    /// Shielded mode: which robots the policy orders: `every` robot off its
    /// goal, or only the `contested` (another robot at most two cells away).
    #[arg(long, default_value_t = ShieldOptions::default().reach, value_parser = PolicyReach::parse)]
    pub reach: PolicyReach,
}

impl PlanArgs {
    pub fn settings(&self) -> PlanSettings {
        PlanSettings {
            history: if self.no_history { 0 } else { self.history },
            temperature: self.temperature,
            finished_as_obstacles: !self.no_tcao,
            greedy: self.greedy,
            max_steps: self.max_steps,
            shield: ShieldOptions {
                stall_window: if self.no_fallback { 0 } else { self.stall_window },
                fallback_seconds: self.fallback_seconds,
                patience: self.patience,
                guidance_passes: self.guidance_passes,
                reach: self.reach,
            },
            order: self.blend,
        }
    }
}

#[derive(clap::Args, Clone, Debug)]
pub struct InferenceArgs {
    /// Inference precision: `auto` is the fastest on this CPU (bf16 with AMX,
    /// f32 without; measured at load where the CPU's flags cannot tell).
    #[arg(long, value_enum, default_value_t = PrecisionChoice::Auto)]
    pub precision: PrecisionChoice,
    /// libtorch threads per inference worker (default: every core). On a machine
    /// shared with other jobs, 1 degrades more gracefully.
    #[arg(long)]
    pub threads: Option<usize>,
}

impl InferenceArgs {
    /// The precision to run, `auto` resolved.
    pub fn precision(&self) -> Precision {
        self.precision.resolve()
    }

    pub fn threads(&self) -> usize {
        self.threads.unwrap_or_else(|| crate::planner::EngineConfig::default().torch_threads).max(1)
    }
}

/// The policy of the model file at `path`, run as `inference` says, with
/// its model id and observation.
pub fn load_policy(path: &Path, inference: &InferenceArgs) -> Result<(TorchPolicy, String, ObservationSpec)> {
    let file = ModelFile::load(path).with_context(|| format!("loading the model {}", path.display()))?;
    crate::policy::torch::set_threads(inference.threads());
    let id = file.meta.model_id.clone();
    Ok((TorchPolicy::new(&file, inference.precision()), id, file.config().observation_spec()))
}
