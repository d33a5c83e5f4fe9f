//! The animated PNG (APNG) of a plan: one frame per time step, 0 to the last
//! (steps + 1 frames), every frame the whole image. The `png` crate encodes;
//! the size limit is checked before anything is drawn or written.

use super::raster::Painter;
use super::RenderError;
use crate::core::{Instance, Solution};
use std::io::Write;

/// Largest side of the default cell choice, in pixels.
const TARGET_SIDE_PX: u32 = 800;

#[derive(Clone, Debug)]
pub struct AnimationOptions {
    /// Pixels per cell; None picks one that makes the longer side about 800 px.
    pub cell: Option<u32>,
    /// How long each frame shows, in milliseconds.
    pub frame_ms: u16,
    /// Limit on frames × width × height, in millions of pixels.
    pub max_megapixels: f64,
}

impl Default for AnimationOptions {
    fn default() -> AnimationOptions {
        AnimationOptions { cell: None, frame_ms: 100, max_megapixels: 256.0 }
    }
}

/// What was written.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AnimationReport {
    pub frames: u32,
    pub width: u32,
    pub height: u32,
}

/// 2 to 24 pixels per cell: the largest that keeps the longer side near 800 px.
pub fn default_cell(width: u32, height: u32) -> u32 {
    (TARGET_SIDE_PX / width.max(height).max(1)).clamp(2, 24)
}

/// The frame size and count `options` give, or `TooLarge` past the limit.
pub fn plan_size(
    instance: &Instance,
    solution: &Solution,
    options: &AnimationOptions,
) -> Result<AnimationReport, RenderError> {
    let grid = instance.grid();
    let cell = options.cell.unwrap_or_else(|| default_cell(grid.width(), grid.height()));
    if cell == 0 {
        return Err(RenderError::ZeroCell);
    }
    let frames = solution.horizon() as u64 + 1;
    let (width, height) = (grid.width() as u64 * cell as u64, grid.height() as u64 * cell as u64);
    let megapixels = (frames * width * height) as f64 / 1e6;
    if megapixels > options.max_megapixels || width > u32::MAX as u64 || height > u32::MAX as u64 {
        return Err(RenderError::TooLarge { frames, width, height, megapixels, limit: options.max_megapixels });
    }
    Ok(AnimationReport { frames: frames as u32, width: width as u32, height: height as u32 })
}

/// Encodes the animation into `out` (it loops forever).
pub fn write_apng<W: Write>(
    instance: &Instance,
    solution: &Solution,
    options: &AnimationOptions,
    out: W,
) -> Result<AnimationReport, RenderError> {
    let report = plan_size(instance, solution, options)?;
    let grid = instance.grid();
    let cell = report.width / grid.width();
    let goals: Vec<_> = instance.goals().iter().map(|&g| grid.coord(g)).collect();
    let painter = Painter::new(grid, &goals, cell);
    let mut encoder = png::Encoder::new(out, report.width, report.height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_animated(report.frames, 0)?;
    encoder.set_frame_delay(options.frame_ms, 1000)?;
    let mut writer = encoder.write_header()?;
    for t in 0..report.frames as usize {
        let positions = solution.configuration(t).ok_or(RenderError::EmptyPath)?;
        writer.write_image_data(&painter.frame(&positions).data)?;
    }
    writer.finish()?;
    Ok(report)
}
