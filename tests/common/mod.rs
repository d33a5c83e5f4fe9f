//! Shared by the integration tests that read the project's shared data.

use std::path::PathBuf;

/// `../shared/benchmarks/dcc-40x40-d0.3` beside the checkout, where CI and the
/// sessions lay it. None on a checkout without it (the tests using it then
/// skip), but under CI (`CI` set) its absence is a failure, so those tests
/// cannot pass by skipping there.
#[allow(dead_code)]
pub fn dcc_benchmarks() -> Option<PathBuf> {
    shared_benchmark("dcc-40x40-d0.3")
}

/// `../shared/benchmarks/NAME` beside the checkout, with the same rule as
/// [`dcc_benchmarks`].
#[allow(dead_code)]
pub fn shared_benchmark(name: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/benchmarks").join(name);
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

/// A dcc-40x40 64-agent instance as a `POST /plan` body in `mode` (seed 327,
/// step limit 256). `agents-064/002` is the one on which EECBS (w = 1.2, ours
/// and the C++ original) runs out of 60 s, growing by about 25 MB/s: the
/// search the budget tests stop.
#[allow(dead_code)]
pub fn dcc64_body(case: &str, mode: &str) -> serde_json::Value {
    let dir = dcc_benchmarks().expect("the shared dcc-40x40 benchmark").join("agents-064");
    instance_body(&dir, case, serde_json::json!({"mode": mode, "seed": 327, "step_limit": 256}))
}

/// `DIR/CASE.map` and `DIR/CASE.scen` (every entry) as a `POST /plan` body with `options`.
#[allow(dead_code)]
pub fn instance_body(dir: &std::path::Path, case: &str, options: serde_json::Value) -> serde_json::Value {
    let map = std::fs::read_to_string(dir.join(format!("{case}.map"))).expect("the map");
    let scen = std::fs::read_to_string(dir.join(format!("{case}.scen"))).expect("the scenario");
    let scen = himap::core::formats::scen::parse_scen(&scen).expect("the scenario parses");
    let agents: Vec<serde_json::Value> = scen
        .entries
        .iter()
        .map(|e| serde_json::json!({"start": {"x": e.start.x, "y": e.start.y}, "goal": {"x": e.goal.x, "y": e.goal.y}}))
        .collect();
    serde_json::json!({"map": {"movingai": map}, "agents": agents, "options": options})
}

/// The long search of the budget tests: EECBS on dcc-40x40 `agents-064/002`.
#[allow(dead_code)]
pub fn hard_search_body() -> serde_json::Value {
    dcc64_body("002", "eecbs")
}

/// The paper's observation at `view`.
#[allow(dead_code)]
pub fn paper(view: usize) -> himap::policy::observation::ObservationSpec {
    himap::policy::observation::ObservationSpec::paper(view).expect("an odd view of at least 3")
}

/// Logits from a seeded RNG: a stand-in policy that exercises every branch
/// of the policy's steps (rows of the paper's observation at the view).
#[allow(dead_code)]
pub struct RandomLogits(pub rand_chacha::ChaCha8Rng, pub usize);

impl himap::policy::BatchPolicy for RandomLogits {
    fn spec(&self) -> himap::policy::observation::ObservationSpec {
        paper(self.1)
    }

    fn logits(
        &mut self,
        batch: &himap::policy::observation::ObservationBatch,
        out: &mut Vec<f32>,
    ) -> Result<(), himap::policy::PolicyError> {
        use rand::Rng;
        out.clear();
        out.extend((0..batch.rows() * 5).map(|_| self.0.random_range(-3.0f32..3.0)));
        Ok(())
    }
}

/// Lifelong problems for the session tests and their golden runs.
#[allow(dead_code)]
pub mod lifelong {
    use himap::core::generator::{generate_map, map_rng, MapStyle};
    use himap::core::{Cell, Grid};
    use rand::seq::SliceRandom;
    use rand::{Rng, SeedableRng};
    use std::sync::Arc;

    /// A random connected map, `robots` distinct starts and `tasks` tasks of 1–3 errands.
    pub fn lifelong_problem(
        seed: u64,
        size: u32,
        robots: usize,
        tasks: usize,
    ) -> (Arc<Grid>, Vec<Cell>, Vec<Vec<Cell>>) {
        let grid = Arc::new(generate_map(size, 0.2, MapStyle::Connected, &mut map_rng(seed, 0)).expect("a map"));
        let (starts, tasks) = task_stream(&grid, seed, robots, tasks);
        (grid, starts, tasks)
    }

    /// `robots` distinct free starts and `tasks` tasks of 1–3 errands on free cells.
    pub fn task_stream(grid: &Grid, seed: u64, robots: usize, tasks: usize) -> (Vec<Cell>, Vec<Vec<Cell>>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut free: Vec<Cell> = grid.passable_cells().collect();
        free.shuffle(&mut rng);
        let tasks = (0..tasks)
            .map(|_| (0..rng.random_range(1..=3)).map(|_| free[rng.random_range(0..free.len())]).collect())
            .collect();
        (free[..robots].to_vec(), tasks)
    }
}
