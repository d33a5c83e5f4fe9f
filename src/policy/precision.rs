//! Inference and training precision: f32, or bf16 where the CPU makes it
//! pay. Which one a run takes by default is the rule in
//! [`crate::policy::precision_choice`].

use tch::Kind;

/// Numeric precision of a network's forward (and backward) pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    F32,
    /// Weights and activations in bfloat16 (oneDNN, AMX where the CPU has it); logits come back as f32.
    Bf16,
}

/// What a flag or a config key asks for: a precision, or `auto` (the default
/// of every entry point), which is [`Precision::fastest_here`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum PrecisionChoice {
    #[default]
    Auto,
    F32,
    Bf16,
}

impl Precision {
    /// The name used in config files and flags.
    pub fn as_str(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
        }
    }

    pub(crate) fn kind(self) -> Kind {
        match self {
            Precision::F32 => Kind::Float,
            Precision::Bf16 => Kind::BFloat16,
        }
    }
}
