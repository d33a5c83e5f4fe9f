//! `himap render`: an SVG of a plan with every path drawn, or with
//! `--animate` an animated PNG with one frame per time step.

use crate::render::{render_files, AnimationOptions, RenderJob, RenderReport};
use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    map: PathBuf,
    #[arg(long)]
    scen: PathBuf,
    /// Solution file (format in the README); its agents are the scenario's first rows.
    #[arg(long)]
    solution: PathBuf,
    /// Output: `.svg`, or `.png`/`.apng` with --animate.
    #[arg(long)]
    out: PathBuf,
    /// Write an animated PNG (steps + 1 frames) instead of the SVG.
    #[arg(long)]
    animate: bool,
    /// Pixels per cell of the animation (default: the longer side near 800 px).
    #[arg(long, requires = "animate")]
    cell: Option<u32>,
    /// Milliseconds per frame of the animation.
    #[arg(long, default_value_t = 100, requires = "animate")]
    frame_ms: u16,
    /// Refuse animations over this many million pixels (frames x width x height).
    #[arg(long, default_value_t = 256.0, requires = "animate")]
    max_megapixels: f64,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let animate = args.animate.then_some(AnimationOptions {
        cell: args.cell,
        frame_ms: args.frame_ms,
        max_megapixels: args.max_megapixels,
    });
    let job = RenderJob { map: args.map, scen: args.scen, solution: args.solution, out: args.out, animate };
    match render_files(&job)? {
        RenderReport::Svg { agents, steps, bytes } => {
            println!("{}: SVG of {agents} paths over {steps} steps, {bytes} bytes", job.out.display())
        }
        RenderReport::Animation(a) => {
            println!("{}: APNG of {} frames of {}x{} px", job.out.display(), a.frames, a.width, a.height)
        }
    }
    Ok(ExitCode::SUCCESS)
}
