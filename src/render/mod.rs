//! Pictures of a plan for papers and reports: an SVG of the map with every
//! path drawn (`svg`), or an animated PNG with one frame per time step
//! (`animation`, drawn by `raster`). `render_files` is what `himap render`
//! runs. Agent colours (`palette`) match the service's viewer page.
//! Depends on `core` only.

pub mod animation;
pub mod palette;
pub mod raster;
pub mod svg;

pub use animation::{AnimationOptions, AnimationReport};

use crate::core::formats::folder::{load_instance, LoadError};
use crate::core::{Instance, IoError, Solution};
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum RenderError {
    #[error(transparent)]
    Load(#[from] LoadError),
    #[error(transparent)]
    Io(#[from] IoError),
    #[error("{path}: {message}")]
    Solution { path: PathBuf, message: String },
    #[error("agent {agent} is at ({x},{y}) at step {step}, off the {width}x{height} map")]
    OffMap { agent: usize, step: usize, x: i32, y: i32, width: u32, height: u32 },
    #[error("the solution has an agent without a single position")]
    EmptyPath,
    #[error(
        "the animation would be {frames} frames of {width}x{height} px ({megapixels:.1} Mpx), over the limit of \
         {limit} Mpx: pass a smaller --cell or a larger --max-megapixels"
    )]
    TooLarge { frames: u64, width: u64, height: u64, megapixels: f64, limit: f64 },
    #[error("--cell must be at least 1 pixel")]
    ZeroCell,
    #[error("{path}: {wanted} is written to a file ending {extensions}")]
    Extension { path: PathBuf, wanted: &'static str, extensions: &'static str },
    #[error("encoding the PNG: {0}")]
    Encode(#[from] png::EncodingError),
}

/// What `himap render` was asked for.
#[derive(Clone, Debug)]
pub struct RenderJob {
    pub map: PathBuf,
    pub scen: PathBuf,
    pub solution: PathBuf,
    pub out: PathBuf,
    /// None: the SVG; Some: the animation with these options.
    pub animate: Option<AnimationOptions>,
}

/// What was written.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RenderReport {
    Svg { agents: usize, steps: usize, bytes: usize },
    Animation(AnimationReport),
}

/// Reads the instance (the scenario's first rows, one per agent of the
/// solution) and the solution, checks that every position is on the map, and
/// writes the SVG or the animation. The file appears whole or not at all
/// (written beside it, then renamed).
pub fn render_files(job: &RenderJob) -> Result<RenderReport, RenderError> {
    check_extension(&job.out, job.animate.is_some())?;
    let text = std::fs::read_to_string(&job.solution).map_err(IoError::at(&job.solution))?;
    let solution = Solution::parse(&text)
        .map_err(|e| RenderError::Solution { path: job.solution.clone(), message: e.to_string() })?;
    let instance = load_for(&job.map, &job.scen, &solution)?;
    check_on_map(&instance, &solution)?;
    let partial = partial_path(&job.out);
    let report = match &job.animate {
        None => {
            let svg = svg::plan_svg(&instance, &solution);
            std::fs::write(&partial, &svg).map_err(IoError::at(&partial))?;
            RenderReport::Svg { agents: solution.num_agents(), steps: solution.horizon(), bytes: svg.len() }
        }
        Some(options) => {
            // Checked before the file is created, so a refused job leaves nothing behind.
            animation::plan_size(&instance, &solution, options)?;
            let file = std::fs::File::create(&partial).map_err(IoError::at(&partial))?;
            let result = animation::write_apng(&instance, &solution, options, std::io::BufWriter::new(file));
            if result.is_err() {
                let _ = std::fs::remove_file(&partial);
            }
            RenderReport::Animation(result?)
        }
    };
    std::fs::rename(&partial, &job.out).map_err(IoError::at(&job.out))?;
    Ok(report)
}

/// The scenario's first rows, one per agent of the solution (a scenario with
/// fewer rows is the core's `NotEnoughAgents`, naming both counts).
fn load_for(map: &Path, scen: &Path, solution: &Solution) -> Result<Instance, RenderError> {
    Ok(load_instance(map, scen, Some(solution.num_agents()))?)
}

/// Every position on the map: the pictures index pixels by it. (Conflicts
/// are drawn as they are; `himap validate` is the checker.)
fn check_on_map(instance: &Instance, solution: &Solution) -> Result<(), RenderError> {
    let grid = instance.grid();
    for (agent, path) in solution.paths().iter().enumerate() {
        if path.is_empty() {
            return Err(RenderError::EmptyPath);
        }
        if let Some((step, at)) = path.iter().enumerate().find(|(_, c)| grid.cell(**c).is_none()) {
            let (width, height) = (grid.width(), grid.height());
            return Err(RenderError::OffMap { agent, step, x: at.x, y: at.y, width, height });
        }
    }
    Ok(())
}

fn check_extension(out: &Path, animate: bool) -> Result<(), RenderError> {
    let ext = out.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default();
    let ok = if animate { ext == "png" || ext == "apng" } else { ext == "svg" };
    if ok {
        return Ok(());
    }
    let (wanted, extensions) =
        if animate { ("the animation (APNG)", ".png or .apng") } else { ("the SVG (without --animate)", ".svg") };
    Err(RenderError::Extension { path: out.to_owned(), wanted, extensions })
}

/// `FILE.partial` beside `FILE`.
fn partial_path(out: &Path) -> PathBuf {
    let mut name = out.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".partial");
    out.with_file_name(name)
}
