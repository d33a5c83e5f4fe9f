use crate::core::generator::{write_set, MapStyle, SetSpec};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// Side of the square maps.
    #[arg(long, default_value_t = 40)]
    size: u32,
    /// Obstacle density of the final maps.
    #[arg(long, default_value_t = 0.3)]
    density: f64,
    /// Number of maps (with --map: scenarios per agent count).
    #[arg(long, default_value_t = 100)]
    maps: u32,
    /// Draw every scenario on this MovingAI map instead of generating maps
    /// (--size, --density and --style are then unused).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Agent counts: one scenario per map and count.
    #[arg(long, value_delimiter = ',', default_value = "4,8,16,32,64")]
    agents: Vec<usize>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// `connected` keeps only the largest free component (training maps);
    /// `pockets` leaves isolated free cells (like the DCC test maps).
    #[arg(long, value_enum, default_value_t = MapStyle::Connected)]
    style: MapStyle,
    /// Output folder: one `agents-NNN/` folder per count, each with `MMM.map` + `MMM.scen`.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let spec = SetSpec {
        size: args.size,
        maps: args.maps,
        map: args.map,
        density: args.density,
        agents: args.agents,
        seed: args.seed,
        style: args.style,
    };
    write_set(&spec, &args.out).with_context(|| format!("generating into {}", args.out.display()))?;
    match &spec.map {
        Some(map) => println!(
            "wrote {} scenarios x {} agent counts on {} to {}",
            spec.maps,
            spec.agents.len(),
            map.display(),
            args.out.display()
        ),
        None => println!("wrote {} maps x {} agent counts to {}", spec.maps, spec.agents.len(), args.out.display()),
    }
    Ok(ExitCode::SUCCESS)
}
