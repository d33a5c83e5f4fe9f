//! Shared by the integration tests that read the project's shared data.

use std::path::PathBuf;

/// `../shared/benchmarks/dcc-40x40-d0.3` beside the checkout, where CI and the
/// sessions lay it. None on a checkout without it (the tests using it then
/// skip), but under CI (`CI` set) its absence is a failure, so those tests
/// cannot pass by skipping there.
#[allow(dead_code)]
pub fn dcc_benchmarks() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/benchmarks/dcc-40x40-d0.3");
    if dir.is_dir() {
        return Some(dir);
    }
    assert!(std::env::var_os("CI").is_none(), "CI is set but {} is missing", dir.display());
    eprintln!("{} not present: skipped", dir.display());
    None
}

/// A map from rows of `.` and `@`.
#[allow(dead_code)]
pub fn grid(rows: &[&str]) -> std::sync::Arc<himap::core::Grid> {
    let text = format!("type octile\nheight {}\nwidth {}\nmap\n{}\n", rows.len(), rows[0].len(), rows.join("\n"));
    std::sync::Arc::new(himap::core::formats::map::parse_map(&text).unwrap())
}

/// A random connected map of obstacle `density` with agents on `fill` of its free cells.
#[allow(dead_code)]
pub fn dense_instance(seed: u64, size: u32, density: f64, fill: f64) -> himap::core::Instance {
    use himap::core::generator::{generate_agents, generate_map, map_rng, scenario_rng, MapStyle};
    let g = generate_map(size, density, MapStyle::Connected, &mut map_rng(seed, 0)).unwrap();
    let agents = ((g.free_count() as f64 * fill) as usize).max(1);
    let a = generate_agents(&g, agents, &mut scenario_rng(seed, 0, agents as u64)).unwrap();
    himap::core::Instance::new(std::sync::Arc::new(g), &a).unwrap()
}
