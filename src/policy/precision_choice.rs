//! The one rule every entry point (`himap plan`, `eval`, `finetune`,
//! `pipeline`, the service) uses for its default precision:
//! [`PrecisionChoice::Auto`], resolved by [`Precision::fastest_here`].
//!
//! Why a rule and not a constant: bf16 is 1.4–3× faster than f32 where the
//! CPU has AMX tiles, and 9–15× slower where libtorch must emulate it
//! (BENCHMARKS.md, "Precision by CPU"). No fixed default is right on both.

use crate::policy::model_file::{ModelFile, NetConfig};
use crate::policy::network::Network;
use crate::policy::precision::{Precision, PrecisionChoice};
use std::sync::OnceLock;
use std::time::Instant;
use tch::{Device, Kind, Tensor};

impl PrecisionChoice {
    /// The precision to run: the one named, or the fastest on this CPU.
    pub fn resolve(self) -> Precision {
        match self {
            PrecisionChoice::Auto => Precision::fastest_here(),
            PrecisionChoice::F32 => Precision::F32,
            PrecisionChoice::Bf16 => Precision::Bf16,
        }
    }
}

/// What the CPU's flags alone say about bf16.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CpuVerdict {
    /// AMX bf16 tiles: bf16 measured 1.4–3× faster than f32.
    Bf16,
    /// No bf16 instructions at all: libtorch emulates bf16, measured 9–15× slower.
    F32,
    /// AVX-512 bf16 without AMX: native bf16 dot products but f32 elsewhere;
    /// not measured on this project's machines, so measured at load.
    Measure,
}

impl CpuVerdict {
    /// Reads the `flags` lines of a `/proc/cpuinfo` text.
    pub fn from_cpuinfo(cpuinfo: &str) -> CpuVerdict {
        let has = |flag: &str| {
            cpuinfo.lines().filter(|l| l.starts_with("flags")).any(|l| l.split_whitespace().any(|f| f == flag))
        };
        if has("amx_bf16") {
            CpuVerdict::Bf16
        } else if has("avx512_bf16") {
            CpuVerdict::Measure
        } else {
            CpuVerdict::F32
        }
    }
}

/// bf16 must beat f32 by this factor in the load-time measurement to be
/// chosen: a tie keeps f32, which is exact and the same on every machine.
const BF16_MARGIN: f64 = 0.9;

impl Precision {
    /// The faster precision on this CPU: from its flags ([`CpuVerdict`]),
    /// and where they cannot tell, a short forward-pass measurement of both
    /// (a few hundred milliseconds, once per process). f32 where
    /// `/proc/cpuinfo` cannot be read.
    pub fn fastest_here() -> Precision {
        static CHOSEN: OnceLock<Precision> = OnceLock::new();
        *CHOSEN.get_or_init(|| {
            let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
            match CpuVerdict::from_cpuinfo(&cpuinfo) {
                CpuVerdict::Bf16 => Precision::Bf16,
                CpuVerdict::F32 => Precision::F32,
                CpuVerdict::Measure => Precision::measured_fastest(),
            }
        })
    }

    /// Times a forward pass of a shipped-size network (hidden 128, view 11,
    /// 64 rows) in both precisions and keeps bf16 only if clearly faster.
    fn measured_fastest() -> Precision {
        let Ok(file) = ModelFile::random(NetConfig::paper(128, 11), 0, None) else {
            return Precision::F32;
        };
        let seconds = |precision: Precision| -> f64 {
            let net = Network::new(&file, precision, Device::Cpu);
            let maps = Tensor::rand([64, 4, 11, 11], (Kind::Float, Device::Cpu));
            let vectors = Tensor::rand([64, 3], (Kind::Float, Device::Cpu));
            let _guard = tch::no_grad_guard();
            let _ = net.forward(&maps, &vectors);
            let mut best = f64::INFINITY;
            let started = Instant::now();
            // Best of up to 5, within 0.2 s: enough to tell 1.4× from 0.1×.
            for _ in 0..5 {
                let t = Instant::now();
                let _ = net.forward(&maps, &vectors);
                best = best.min(t.elapsed().as_secs_f64());
                if started.elapsed().as_secs_f64() > 0.2 {
                    break;
                }
            }
            best
        };
        let (f32_s, bf16_s) = (seconds(Precision::F32), seconds(Precision::Bf16));
        tracing::info!(f32_ms = f32_s * 1e3, bf16_ms = bf16_s * 1e3, "measured the forward pass to pick a precision");
        if bf16_s < BF16_MARGIN * f32_s {
            Precision::Bf16
        } else {
            Precision::F32
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPYC: &str = "processor\t: 0\nflags\t\t: fpu sse sse2 avx avx2 fma\n";
    const SAPPHIRE: &str = "processor\t: 0\nflags\t\t: avx512f avx512_bf16 amx_bf16 amx_tile amx_int8\n";
    const ZEN4: &str = "processor\t: 0\nflags\t\t: avx2 avx512f avx512_bf16\n";

    #[test]
    fn the_cpu_flags_decide_where_they_can() {
        assert_eq!(CpuVerdict::from_cpuinfo(EPYC), CpuVerdict::F32);
        assert_eq!(CpuVerdict::from_cpuinfo(SAPPHIRE), CpuVerdict::Bf16);
        assert_eq!(CpuVerdict::from_cpuinfo(ZEN4), CpuVerdict::Measure);
        assert_eq!(CpuVerdict::from_cpuinfo(""), CpuVerdict::F32, "unreadable cpuinfo: f32");
        // A flag's name inside another word is not the flag.
        assert_eq!(CpuVerdict::from_cpuinfo("flags\t: xamx_bf16y\n"), CpuVerdict::F32);
    }

    #[test]
    fn auto_resolves_through_the_one_rule_and_names_win() {
        assert_eq!(PrecisionChoice::default(), PrecisionChoice::Auto);
        assert_eq!(PrecisionChoice::Auto.resolve(), Precision::fastest_here());
        assert_eq!(PrecisionChoice::F32.resolve(), Precision::F32);
        assert_eq!(PrecisionChoice::Bf16.resolve(), Precision::Bf16);
    }

    /// Where the flags say bf16 is emulated (about 15x slower), the
    /// measurement must agree; elsewhere it must at least run both passes.
    #[test]
    fn the_measurement_agrees_with_the_flags_where_they_are_sure() {
        let measured = Precision::measured_fastest();
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        if CpuVerdict::from_cpuinfo(&cpuinfo) == CpuVerdict::F32 {
            assert_eq!(measured, Precision::F32);
        }
    }
}
