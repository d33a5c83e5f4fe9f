//! Random maps and scenarios, seeded and reproducible.
//!
//! Two map styles:
//! - `Connected` (the paper's training maps): obstacles drawn cell by cell, then
//!   every free cell outside the largest connected component is filled, and the
//!   draw is repeated until the final density is within the tolerance of the
//!   target. Filling pockets raises the density, so the cell probability is
//!   adapted between draws: it starts at the target and moves by the last draw's
//!   error (p ← p + (target − density)), which settles in two or three draws.
//! - `Pockets` (like the DCC/DHC test maps): plain random cells, isolated free
//!   pockets left in place, redrawn until the density is within the tolerance.
//!
//! The tolerance is ±0.005, widened to one cell's share (1 / cells) on maps too
//! small for ±0.005 to contain a reachable density.
//!
//! Every map, and every scenario of a map, has its own RNG stream derived from the
//! run's seed and its index, so map 17 is the same whatever `--maps` says.
//!
//! A set (`write_set`) holds no scenario that [`proves_unsolvable`] condemns:
//! such a draw is drawn again from the same stream (on pocket maps, two robots
//! in a dead-end pocket that must trade places), so solvable draws are what
//! they always were.

use crate::core::distance::bfs;
use crate::core::feasibility::proves_unsolvable;
use crate::core::formats::scen::{ScenEntry, Scenario};
use crate::core::grid::{Cell, Coord, Grid};
use crate::core::Instance;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MapStyle {
    Connected,
    Pockets,
}

#[derive(Debug, Error)]
pub enum GeneratorError {
    #[error("density {0} is outside [0, 0.9]")]
    Density(f64),
    #[error("map side {0} is outside 2..={max}", max = Grid::MAX_SIDE)]
    Size(u32),
    #[error("no {size}x{size} map with density {density}±{tolerance} after {attempts} draws")]
    DensityNotReached { size: u32, density: f64, tolerance: f64, attempts: usize },
    #[error("cannot place {agents} agents with distinct starts and goals ({placed} placed)")]
    TooManyAgents { agents: usize, placed: usize },
    /// Which map of a set failed, and why (the cause is in the message, not
    /// in the error chain, so a printed chain says it once).
    #[error("map {map}: {cause}")]
    InSet { map: u32, cause: Box<GeneratorError> },
    #[error("{path}: its largest free component has {cells} cells, too few for {agents} robots with distinct starts and goals")]
    MapTooSmall { path: std::path::PathBuf, cells: usize, agents: usize },
    #[error("every one of {draws} scenarios of {agents} agents drawn on the map is unsolvable (robots that must pass each other in a dead-end corridor)")]
    NoSolvableScenario { agents: usize, draws: usize },
    #[error("a drawn scenario is not an instance: {0}")]
    Scenario(String),
    #[error("{path}: not a MovingAI map ({reason})")]
    Map { path: std::path::PathBuf, reason: String },
    #[error(transparent)]
    Io(#[from] crate::core::IoError),
}

/// A seeded set of benchmark instances: `maps` maps, one scenario per map and
/// agent count; or, with `map`, `maps` scenarios per agent count on that one
/// map (a warehouse's own floor plan).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetSpec {
    /// Side of the generated maps (unused with `map`).
    #[serde(default)]
    pub size: u32,
    pub maps: u32,
    /// A MovingAI map file: every scenario of the set is drawn on it (starts
    /// and goals in one component), and `size`, `density` and `style` are unused.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub map: Option<std::path::PathBuf>,
    #[serde(default = "SetSpec::default_density")]
    pub density: f64,
    #[serde(default = "SetSpec::default_agents")]
    pub agents: Vec<usize>,
    pub seed: u64,
    #[serde(default = "SetSpec::default_style")]
    pub style: MapStyle,
}

impl SetSpec {
    fn default_density() -> f64 {
        0.3
    }
    fn default_agents() -> Vec<usize> {
        vec![4, 8, 16, 32, 64]
    }
    fn default_style() -> MapStyle {
        MapStyle::Connected
    }

    /// The set's folder name in a pipeline's output: its size or map, and its seed.
    pub fn folder_name(&self) -> String {
        match &self.map {
            Some(path) => {
                let stem = path.file_stem().map_or_else(|| "map".into(), |s| s.to_string_lossy().into_owned());
                format!("map-{stem}-seed{}", self.seed)
            }
            None => format!("size{:03}-seed{}", self.size, self.seed),
        }
    }

    /// The given map, read and parsed (None: maps are generated).
    pub fn fixed_map(&self) -> Result<Option<Grid>, GeneratorError> {
        let Some(path) = &self.map else { return Ok(None) };
        let text = std::fs::read_to_string(path)
            .map_err(|error| GeneratorError::Io(crate::core::IoError { path: path.clone(), error }))?;
        crate::core::formats::map::parse_map(&text)
            .map(Some)
            .map_err(|e| GeneratorError::Map { path: path.clone(), reason: e.to_string() })
    }
}

/// Writes a set as benchmark folders, the layout of the shared test set:
/// `out/agents-NNN/MMM.map` and `MMM.scen` for every map and agent count.
pub fn write_set(spec: &SetSpec, out: &std::path::Path) -> Result<(), GeneratorError> {
    let io = |path: std::path::PathBuf| move |error| GeneratorError::Io(crate::core::IoError { path, error });
    let folder = |k: usize| out.join(format!("agents-{k:03}"));
    for &k in &spec.agents {
        std::fs::create_dir_all(folder(k)).map_err(io(folder(k)))?;
    }
    let fixed = spec.fixed_map()?;
    if let (Some(grid), Some(path), Some(&agents)) = (&fixed, &spec.map, spec.agents.iter().max()) {
        let cells = grid.components().1.into_iter().max().unwrap_or(0);
        if agents > cells {
            return Err(GeneratorError::MapTooSmall { path: path.clone(), cells, agents });
        }
    }
    for m in 0..spec.maps {
        let in_set = |e: GeneratorError| GeneratorError::InSet { map: m, cause: Box::new(e) };
        let grid = match &fixed {
            Some(grid) => grid.clone(),
            None => {
                generate_map(spec.size, spec.density, spec.style, &mut map_rng(spec.seed, m as u64)).map_err(in_set)?
            }
        };
        let name = format!("{m:03}");
        let map_text = crate::core::formats::map::write_map(&grid);
        for &k in &spec.agents {
            let agents = solvable_agents(&grid, k, &mut scenario_rng(spec.seed, m as u64, k as u64)).map_err(in_set)?;
            let scen = scenario_for(&grid, &format!("{name}.map"), &agents);
            let (map_path, scen_path) = (folder(k).join(format!("{name}.map")), folder(k).join(format!("{name}.scen")));
            std::fs::write(&map_path, &map_text).map_err(io(map_path.clone()))?;
            std::fs::write(&scen_path, crate::core::formats::scen::write_scen(&scen)).map_err(io(scen_path.clone()))?;
        }
    }
    Ok(())
}

/// Draws before giving up on the density window.
const MAX_DRAWS: usize = 10_000;

/// Scenario draws before a set gives up on a map whose every draw is
/// provably unsolvable.
const MAX_SCENARIO_DRAWS: usize = 100;

/// [`generate_agents`], drawn again (from the same generator, so a scenario
/// that was solvable is unchanged) while [`proves_unsolvable`] says no plan
/// exists: maps with pockets put two robots in a 2–3 cell pocket that must
/// trade places, and a benchmark of impossible instances measures nothing.
fn solvable_agents(grid: &Grid, agents: usize, rng: &mut impl Rng) -> Result<Vec<(Coord, Coord)>, GeneratorError> {
    let shared = std::sync::Arc::new(grid.clone());
    for _ in 0..MAX_SCENARIO_DRAWS {
        let pairs = generate_agents(grid, agents, rng)?;
        let instance = Instance::new(shared.clone(), &pairs).map_err(|e| GeneratorError::Scenario(e.to_string()))?;
        if !proves_unsolvable(&instance, instance.starts()) {
            return Ok(pairs);
        }
    }
    Err(GeneratorError::NoSolvableScenario { agents, draws: MAX_SCENARIO_DRAWS })
}

/// splitmix64: decorrelates the seeds of neighbouring streams.
pub fn mix_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(0x6A09_E667_F3BC_C909);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

pub fn map_rng(seed: u64, map_index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(mix_seed(seed, map_index))
}

pub fn scenario_rng(seed: u64, map_index: u64, agents: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(mix_seed(mix_seed(seed, map_index), agents.wrapping_add(1 << 32)))
}

/// The density window half-width used for a map of `cells` cells.
pub fn density_tolerance(cells: usize) -> f64 {
    0.005f64.max(1.0 / cells as f64)
}

pub fn generate_map(size: u32, density: f64, style: MapStyle, rng: &mut impl Rng) -> Result<Grid, GeneratorError> {
    if !(0.0..=0.9).contains(&density) {
        return Err(GeneratorError::Density(density));
    }
    if !(2..=Grid::MAX_SIDE).contains(&size) {
        return Err(GeneratorError::Size(size));
    }
    let cells = size as usize * size as usize;
    let tolerance = density_tolerance(cells);
    let mut p = density;
    for _ in 0..MAX_DRAWS {
        let passable: Vec<bool> = (0..cells).map(|_| !rng.random_bool(p.clamp(0.0, 1.0))).collect();
        let mut grid = Grid::new(size, size, passable).expect("dimensions checked above");
        if style == MapStyle::Connected {
            grid = keep_largest_component(&grid);
        }
        let got = grid.obstacle_density();
        if (got - density).abs() <= tolerance && grid.free_count() > 0 {
            return Ok(grid);
        }
        if style == MapStyle::Connected {
            p = (p + density - got).clamp(0.0, 0.95);
        }
    }
    Err(GeneratorError::DensityNotReached { size, density, tolerance, attempts: MAX_DRAWS })
}

/// Fills every free cell outside the largest connected free component.
pub fn keep_largest_component(grid: &Grid) -> Grid {
    let (labels, sizes) = grid.components();
    let largest = sizes.iter().enumerate().max_by_key(|&(i, &s)| (s, std::cmp::Reverse(i))).map(|(i, _)| i as u32);
    let passable = labels.iter().map(|l| l.is_some() && *l == largest).collect();
    Grid::new(grid.width(), grid.height(), passable).expect("same dimensions")
}

/// `agents` (start, goal) pairs: distinct starts, distinct goals, start ≠ goal,
/// each goal in its start's component, all drawn uniformly.
pub fn generate_agents(grid: &Grid, agents: usize, rng: &mut impl Rng) -> Result<Vec<(Coord, Coord)>, GeneratorError> {
    let (labels, sizes) = grid.components();
    // Cells still free to be a goal, per component.
    let mut goal_pool: Vec<Vec<Cell>> = vec![Vec::new(); sizes.len()];
    for c in grid.passable_cells() {
        if let Some(l) = labels[c.index()] {
            goal_pool[l as usize].push(c);
        }
    }
    let mut start_candidates: Vec<Cell> = grid.passable_cells().collect();
    start_candidates.shuffle(rng);
    let mut out = Vec::with_capacity(agents);
    for start in start_candidates {
        if out.len() == agents {
            break;
        }
        let Some(label) = labels[start.index()] else {
            continue;
        };
        let pool = &mut goal_pool[label as usize];
        let choices = pool.iter().filter(|&&g| g != start).count();
        if choices == 0 {
            continue;
        }
        // Uniform among the pool's cells other than the start.
        let mut pick = rng.random_range(0..choices);
        let index = pool
            .iter()
            .position(|&g| {
                if g == start {
                    return false;
                }
                if pick == 0 {
                    return true;
                }
                pick -= 1;
                false
            })
            .expect("pick < choices");
        let goal = pool.swap_remove(index);
        out.push((grid.coord(start), grid.coord(goal)));
    }
    if out.len() < agents {
        return Err(GeneratorError::TooManyAgents { agents, placed: out.len() });
    }
    Ok(out)
}

/// A MovingAI scenario for `agents`, its last column the BFS distance.
pub fn scenario_for(grid: &Grid, map_name: &str, agents: &[(Coord, Coord)]) -> Scenario {
    let entries = agents
        .iter()
        .map(|&(start, goal)| {
            let from_goal = bfs(grid, grid.cell(goal).expect("generated on this grid"));
            let length = from_goal[grid.cell(start).expect("generated on this grid").index()];
            ScenEntry {
                bucket: 0,
                map_name: map_name.to_string(),
                map_width: grid.width(),
                map_height: grid.height(),
                start,
                goal,
                optimal_length: length as f64,
            }
        })
        .collect();
    Scenario { entries }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_map() {
        let a = generate_map(20, 0.3, MapStyle::Connected, &mut map_rng(7, 3)).unwrap();
        let b = generate_map(20, 0.3, MapStyle::Connected, &mut map_rng(7, 3)).unwrap();
        let c = generate_map(20, 0.3, MapStyle::Connected, &mut map_rng(7, 4)).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    /// A set on a given map: every folder holds that map, each scenario a
    /// different draw on it, every goal reachable from its start.
    #[test]
    fn a_set_holds_no_scenario_proven_unsolvable() {
        let dir = std::env::temp_dir().join(format!("himap-generator-solvable-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        // A 4x3 room and, apart from it, a dead-end corridor of three cells
        // (x = 5..7, y = 1): two robots drawn there in the wrong order can never pass.
        let grid = Grid::new(8, 3, (0..24).map(|i| i % 8 < 4 || (13..16).contains(&i)).collect()).unwrap();
        let map = dir.join("pocket.map");
        std::fs::write(&map, crate::core::formats::map::write_map(&grid)).unwrap();
        let spec = SetSpec {
            size: 0,
            maps: 40,
            map: Some(map),
            density: 0.3,
            agents: vec![8],
            seed: 9,
            style: MapStyle::Pockets,
        };
        let shared = std::sync::Arc::new(grid.clone());
        let condemned = |pairs: &[(Coord, Coord)]| {
            let instance = Instance::new(shared.clone(), pairs).unwrap();
            proves_unsolvable(&instance, instance.starts())
        };
        // The plain draws of these 40 scenarios include unsolvable ones ...
        let raw =
            (0..40u64).filter(|&m| condemned(&generate_agents(&grid, 8, &mut scenario_rng(9, m, 8)).unwrap())).count();
        assert!(raw > 0, "the test needs a map where plain draws can be unsolvable");
        // ... the set written from the same streams has none.
        write_set(&spec, &dir.join("set")).unwrap();
        for files in crate::core::formats::folder::list_instances(&dir.join("set/agents-008")).unwrap() {
            let instance = files.load(None).unwrap();
            assert!(!proves_unsolvable(&instance, instance.starts()), "{}", files.scen.display());
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_set_on_a_given_map_draws_every_scenario_on_it() {
        let dir = std::env::temp_dir().join(format!("himap-generator-fixed-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        // Two components: a 5x3 room and an isolated cell (x = 6, y = 1).
        let grid = Grid::new(7, 3, (0..21).map(|i| i % 7 < 5 || i == 13).collect()).unwrap();
        let map = dir.join("floor.map");
        std::fs::write(&map, crate::core::formats::map::write_map(&grid)).unwrap();
        let spec = SetSpec {
            size: 0,
            maps: 3,
            map: Some(map.clone()),
            density: 0.3,
            agents: vec![2, 6],
            seed: 4,
            style: MapStyle::Connected,
        };
        assert_eq!(spec.folder_name(), "map-floor-seed4");
        let out = dir.join("set");
        write_set(&spec, &out).unwrap();
        let mut scenarios = std::collections::BTreeSet::new();
        for k in [2usize, 6] {
            let files = crate::core::formats::folder::list_instances(&out.join(format!("agents-{k:03}"))).unwrap();
            assert_eq!(files.len(), 3);
            for f in files {
                let instance = f.load(None).unwrap();
                assert_eq!(instance.grid(), &grid);
                assert_eq!(instance.num_agents(), k);
                scenarios.insert(std::fs::read_to_string(&f.scen).unwrap());
            }
        }
        assert_eq!(scenarios.len(), 6, "every scenario is its own draw");
        // 15 cells in the room: 16 agents cannot have distinct starts there.
        let crowded = SetSpec { agents: vec![16], ..spec.clone() };
        let err = write_set(&crowded, &dir.join("crowded"));
        assert!(matches!(err, Err(GeneratorError::MapTooSmall { cells: 15, agents: 16, .. })), "{err:?}");
        let missing = SetSpec { map: Some(dir.join("nope.map")), ..spec };
        assert!(matches!(write_set(&missing, &dir.join("missing")), Err(GeneratorError::Io(_))));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(matches!(
            generate_map(10, 0.95, MapStyle::Pockets, &mut map_rng(0, 0)),
            Err(GeneratorError::Density(_))
        ));
        assert!(matches!(generate_map(1, 0.3, MapStyle::Pockets, &mut map_rng(0, 0)), Err(GeneratorError::Size(1))));
        let g = generate_map(4, 0.0, MapStyle::Connected, &mut map_rng(0, 0)).unwrap();
        assert!(matches!(generate_agents(&g, 17, &mut map_rng(0, 0)), Err(GeneratorError::TooManyAgents { .. })));
    }
}
