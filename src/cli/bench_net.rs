//! `himap bench-net`: forward-pass throughput of the network alone, on the same
//! kind of inputs as scripts/bench_torch.py (0/1 maps with density 0.3 from the
//! same LCG), one JSON line per configuration, for the side-by-side benchmark.

use crate::policy::observation::{ObservationBatch, ObservationSpec};
use crate::policy::{BatchPolicy, ModelFile, Precision, TorchPolicy};
use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    model: PathBuf,
    #[arg(long, value_delimiter = ',', default_value = "64,512")]
    batch: Vec<usize>,
    #[arg(long, value_enum, value_delimiter = ',', default_value = "f32,bf16")]
    precision: Vec<Precision>,
    /// libtorch threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Minimum seconds of timed forwards per configuration.
    #[arg(long, default_value_t = 3.0)]
    seconds: f64,
}

/// The LCG of scripts/himap_net.py `fixed_inputs`.
fn fixed_inputs(batch: usize, spec: ObservationSpec, seed: u32) -> ObservationBatch {
    let mut state = seed;
    let mut next = || {
        state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        state as f64 / 4_294_967_296.0
    };
    let mut b = ObservationBatch::new(spec);
    for _ in 0..batch {
        let (m, _) = b.push_zeroed();
        for x in m.iter_mut() {
            *x = if next() < 0.3 { 1.0 } else { 0.0 };
        }
    }
    // Goal vectors follow the maps in the LCG stream, as in the Python.
    let vectors: Vec<f32> = (0..batch * 3).map(|_| (next() * 2.0 - 1.0) as f32).collect();
    let mut out = ObservationBatch::new(spec);
    for row in 0..batch {
        let (m, v) = out.push_zeroed();
        m.copy_from_slice(b.map(row));
        v.copy_from_slice(&vectors[row * 3..row * 3 + 3]);
    }
    out
}

pub fn run(args: Args) -> Result<ExitCode> {
    let file = ModelFile::load(&args.model)?;
    let threads = args.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    crate::policy::torch::set_threads(threads);
    let spec = file.config().observation_spec();
    for &precision in &args.precision {
        let mut policy = TorchPolicy::new(&file, precision);
        for &batch in &args.batch {
            let input = fixed_inputs(batch, spec, 1);
            let mut out = Vec::new();
            for _ in 0..3 {
                policy.logits(&input, &mut out)?;
            }
            let mut times = Vec::new();
            let start = Instant::now();
            while start.elapsed().as_secs_f64() < args.seconds || times.len() < 5 {
                let t = Instant::now();
                policy.logits(&input, &mut out)?;
                times.push(t.elapsed().as_secs_f64());
            }
            times.sort_by(f64::total_cmp);
            let median = times[times.len() / 2];
            println!(
                "{}",
                serde_json::json!({
                    "impl": "rust-tch", "precision": format!("{precision:?}").to_lowercase(), "hidden": file.config().hidden,
                    "view": spec.view, "observation": spec.kind.as_str(), "batch": batch, "threads": threads, "iters": times.len(),
                    "median_ms": median * 1e3, "min_ms": times[0] * 1e3, "rows_per_s": batch as f64 / median,
                })
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
