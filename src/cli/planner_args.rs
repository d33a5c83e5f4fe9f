//! Flags shared by `plan` and `eval`: the techniques and how inference runs.

use crate::planner::{PlannerOptions, ShieldOptions};
use crate::policy::Precision;

#[derive(clap::Args, Clone, Debug)]
pub struct TechniqueArgs {
    /// Switch off preventing re-visit (technique 1).
    #[arg(long)]
    pub no_history: bool,
    /// Re-visit window H.
    #[arg(long, default_value_t = 5)]
    pub history: usize,
    /// Softmax temperature τ (1 = the technique off).
    #[arg(long, default_value_t = 2.0)]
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
}

impl TechniqueArgs {
    pub fn options(&self) -> PlannerOptions {
        PlannerOptions {
            history: if self.no_history { 0 } else { self.history },
            temperature: self.temperature,
            finished_as_obstacles: !self.no_tcao,
            greedy: self.greedy,
            max_steps: self.max_steps,
            shield: None,
        }
    }
}

#[derive(clap::Args, Clone, Debug)]
pub struct InferenceArgs {
    /// Inference precision.
    #[arg(long, value_enum, default_value_t = Precision::Bf16)]
    pub precision: Precision,
    /// libtorch threads per inference worker (default: every core). On a machine
    /// shared with other jobs, 1 degrades more gracefully.
    #[arg(long)]
    pub threads: Option<usize>,
}

impl InferenceArgs {
    pub fn threads(&self) -> usize {
        self.threads.unwrap_or_else(|| crate::planner::EngineConfig::default().torch_threads).max(1)
    }
}

/// The shielded and PIBT modes' settings.
#[derive(clap::Args, Clone, Debug)]
pub struct ShieldArgs {
    /// Steps without a new best sum of distances before LaCAM takes over.
    #[arg(long, default_value_t = ShieldOptions::default().stall_window)]
    pub stall_window: usize,
    /// No LaCAM fallback (the shield alone).
    #[arg(long)]
    pub no_fallback: bool,
    /// LaCAM's seconds per fallback.
    #[arg(long, default_value_t = ShieldOptions::default().fallback_seconds)]
    pub fallback_seconds: f64,
    /// Steps without progress after which an agent takes the shortest-path order.
    #[arg(long, default_value_t = ShieldOptions::default().patience)]
    pub patience: usize,
    /// Order cells by distance − W·ln p (W ≥ 0); `sample` draws them in
    /// proportion to the policy's probabilities instead.
    #[arg(long, default_value = "0.3", value_parser = parse_blend)]
    pub blend: Blend,
}

/// `--blend`: a weight, or `sample`.
#[derive(Clone, Copy, Debug)]
pub struct Blend(pub Option<f32>);

fn parse_blend(text: &str) -> Result<Blend, String> {
    if text == "sample" {
        return Ok(Blend(None));
    }
    match text.parse::<f32>() {
        Ok(w) if w.is_finite() && w >= 0.0 => Ok(Blend(Some(w))),
        _ => Err(format!("expected a weight >= 0 or `sample`, got `{text}`")),
    }
}

impl ShieldArgs {
    pub fn options(&self) -> ShieldOptions {
        ShieldOptions {
            use_policy: true,
            stall_window: if self.no_fallback { 0 } else { self.stall_window },
            fallback_seconds: self.fallback_seconds,
            patience: self.patience,
            blend: self.blend.0,
        }
    }
}
