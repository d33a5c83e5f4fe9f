//! Planner tests: every plan passes the independent validator (random instances
//! and the dcc-40x40 test set, random network), the techniques behave as
//! stated, and plans are reproducible.

mod common;

use common::{paper, RandomLogits};
use himap::core::formats::folder::list_instances;
use himap::core::formats::map::parse_map;
use himap::core::generator::{generate_agents, generate_map, map_rng, MapStyle};
use himap::core::{validate, Coord, Grid, Instance};
use himap::planner::eval::{drive, Job};
use himap::planner::{Engine, EngineConfig, Episode, PlannerOptions};
use himap::policy::observation::ObservationBatch;
use himap::policy::{BatchPolicy, ModelFile, Precision, TorchPolicy};
use proptest::prelude::*;
use rand::SeedableRng;
use std::path::Path;
use std::sync::Arc;

fn model() -> ModelFile {
    ModelFile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/random-h32-v11.safetensors")).unwrap()
}

fn policy() -> TorchPolicy {
    himap::policy::torch::set_threads(1);
    TorchPolicy::new(&model(), Precision::F32)
}

/// (start (x, y), goal (x, y)) per agent.
type Agents<'a> = &'a [((i32, i32), (i32, i32))];

fn instance(rows: &[&str], agents: Agents<'_>) -> Arc<Instance> {
    let text = format!("type octile\nheight {}\nwidth {}\nmap\n{}\n", rows.len(), rows[0].len(), rows.join("\n"));
    let grid = Arc::new(parse_map(&text).unwrap());
    let pairs: Vec<(Coord, Coord)> =
        agents.iter().map(|&((sx, sy), (gx, gy))| (Coord::new(sx, sy), Coord::new(gx, gy))).collect();
    Arc::new(Instance::new(grid, &pairs).unwrap())
}

fn random_instance(seed: u64, size: u32, agents: usize) -> Arc<Instance> {
    let grid: Grid = generate_map(size, 0.3, MapStyle::Pockets, &mut map_rng(seed, 0)).unwrap();
    let pairs = generate_agents(&grid, agents, &mut map_rng(seed, 1)).unwrap();
    Arc::new(Instance::new(Arc::new(grid), &pairs).unwrap())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 16, ..ProptestConfig::default() })]

    #[test]
    fn random_instances_give_valid_plans(
        seed in 0u64..10_000,
        size in 6u32..20,
        agents in 1usize..24,
        history in prop_oneof![Just(0usize), Just(5)],
        tcao in any::<bool>(),
        greedy in any::<bool>(),
    ) {
        let inst = random_instance(seed, size, agents.min((size * size / 4) as usize));
        let options = PlannerOptions { history, finished_as_obstacles: tcao, greedy, max_steps: Some(48), ..Default::default() };
        let mut ep = Episode::new(inst.clone(), options, paper(11), seed).unwrap();
        ep.run_with(&mut policy()).unwrap();
        let solution = ep.solution();
        prop_assert_eq!(validate(&inst, &solution), Ok(()));
        prop_assert!(solution.horizon() <= 48);
    }
}

#[test]
fn dcc_instances_give_valid_plans_through_the_engine() {
    let Some(dir) = common::dcc_benchmarks() else { return };
    let file = model();
    let engine = Engine::start(
        TorchPolicy::factory(file, Precision::F32),
        EngineConfig { workers: 1, torch_threads: 1, ..Default::default() },
    )
    .unwrap();
    let mut jobs = Vec::new();
    for agents in ["agents-016", "agents-064"] {
        for f in list_instances(&dir.join(agents)).unwrap().into_iter().take(2) {
            jobs.push(Job { id: jobs.len(), instance: Arc::new(f.load(None).unwrap()), seed: 1 });
        }
    }
    let n = jobs.len();
    let mut checked = 0;
    let options = PlannerOptions::default();
    drive(Some(&engine), jobs, &options, 4, |job, ep, _, _| {
        assert_eq!(validate(&job.instance, &ep.solution()), Ok(()), "job {}", job.id);
        assert!(ep.solution().horizon() <= 256);
        checked += 1;
    })
    .unwrap();
    assert_eq!(checked, n);
    let stats = engine.stats();
    assert!(stats.forwards > 0 && stats.rows >= stats.forwards);
    // Four episodes in flight: forwards merge them (fewer forwards than requests).
    assert!(stats.forwards < stats.requests, "{stats:?}");
}

#[test]
fn cross_episode_batching_off_runs_one_request_per_forward() {
    let engine = Engine::start(
        TorchPolicy::factory(model(), Precision::F32),
        EngineConfig { workers: 1, torch_threads: 1, cross_episode_batching: false, ..Default::default() },
    )
    .unwrap();
    let jobs: Vec<Job> =
        (0..3).map(|i| Job { id: i, instance: random_instance(i as u64, 12, 6), seed: i as u64 }).collect();
    let options = PlannerOptions { max_steps: Some(20), ..Default::default() };
    drive(Some(&engine), jobs, &options, 3, |job, ep, _, _| {
        assert_eq!(validate(&job.instance, &ep.solution()), Ok(()))
    })
    .unwrap();
    let s = engine.stats();
    assert_eq!(s.forwards, s.requests);
}

#[test]
fn a_broken_model_file_fails_engine_start_cleanly() {
    let factory: himap::policy::PolicyFactory = Arc::new(|| {
        Ok(Box::new(TorchPolicy::load(Path::new("/nonexistent/model"), Precision::F32)?) as Box<dyn BatchPolicy>)
    });
    assert!(Engine::start(factory, EngineConfig::default()).is_err());
}

#[test]
fn same_seed_same_plan() {
    let inst = random_instance(5, 16, 12);
    let plan = |seed| {
        let mut ep =
            Episode::new(inst.clone(), PlannerOptions { max_steps: Some(64), ..Default::default() }, paper(11), seed)
                .unwrap();
        ep.run_with(&mut policy()).unwrap();
        ep.solution()
    };
    assert_eq!(plan(3), plan(3));
    assert_ne!(plan(3), plan(4));
}

/// With the window on, no agent ever *moves* into a cell of its window; a lone
/// agent (no conflicts to send it back) stays on a banned cell only when every
/// action was banned or blocked.
#[test]
fn banned_cells_are_entered_only_by_forced_stays() {
    for seed in 0..20u64 {
        let inst = random_instance(seed, 10, if seed % 2 == 0 { 1 } else { 8 });
        let options =
            PlannerOptions { history: 5, finished_as_obstacles: false, max_steps: Some(60), ..Default::default() };
        let mut ep = Episode::new(inst.clone(), options, paper(11), seed).unwrap();
        ep.run_with(&mut RandomLogits(rand_chacha::ChaCha8Rng::seed_from_u64(seed), 11)).unwrap();
        let grid = inst.grid();
        for (agent, path) in ep.solution().paths().iter().enumerate() {
            for t in 0..path.len() - 1 {
                let window = &path[t.saturating_sub(5)..t];
                let (now, next) = (path[t], path[t + 1]);
                if next != now {
                    assert!(
                        !window.contains(&next),
                        "seed {seed} agent {agent} moved into a banned cell at t={}",
                        t + 1
                    );
                } else if window.contains(&now) && inst.num_agents() == 1 {
                    let cell = grid.cell(now).unwrap();
                    let free = grid.neighbors(cell).any(|n| !window.contains(&grid.coord(n)));
                    assert!(!free, "seed {seed}: stayed on a banned cell with a free move at t={}", t + 1);
                }
            }
        }
    }
}

/// Scripted logits: each acting agent's preferred action, others very unlikely.
fn prefer(actions: &[usize]) -> Vec<f32> {
    actions.iter().flat_map(|&a| (0..5).map(move |i| if i == a { 50.0 } else { -50.0 })).collect()
}

const DOWN: usize = 0;
const RIGHT: usize = 1;
const UP: usize = 2;
const LEFT: usize = 3;
const STAY: usize = 4;

fn greedy() -> PlannerOptions {
    PlannerOptions { greedy: true, history: 0, finished_as_obstacles: false, ..Default::default() }
}

#[test]
fn a_planted_swap_sends_both_back() {
    let inst = instance(&["....."], &[((1, 0), (4, 0)), ((2, 0), (0, 0))]);
    let mut ep = Episode::new(inst, greedy(), paper(9), 0).unwrap();
    let out = ep.apply(&prefer(&[RIGHT, LEFT])).unwrap();
    assert_eq!(out.positions, vec![Coord::new(1, 0), Coord::new(2, 0)]);
    assert_eq!(out.sent_back, 2);
}

#[test]
fn a_planted_vertex_conflict_goes_to_the_stayer_or_the_lowest_index() {
    // Two movers into (1,0): agent 0 (lower index) wins.
    let inst = instance(&["...", "..."], &[((0, 0), (2, 1)), ((2, 0), (0, 1))]);
    let mut ep = Episode::new(inst, greedy(), paper(9), 0).unwrap();
    let out = ep.apply(&prefer(&[RIGHT, LEFT])).unwrap();
    assert_eq!(out.positions, vec![Coord::new(1, 0), Coord::new(2, 0)]);
    // A stayer keeps its cell against a lower-index mover.
    let inst = instance(&["...", "..."], &[((0, 0), (2, 1)), ((1, 0), (0, 1))]);
    let mut ep = Episode::new(inst, greedy(), paper(9), 0).unwrap();
    let out = ep.apply(&prefer(&[RIGHT, STAY])).unwrap();
    assert_eq!(out.positions, vec![Coord::new(0, 0), Coord::new(1, 0)]);
}

#[test]
fn a_planted_chain_unwinds() {
    // 0 → 1 → 2 → 3 follow each other right; 3 runs into 4, which stays.
    let inst = instance(
        &["......"],
        &[((0, 0), (5, 0)), ((1, 0), (0, 0)), ((2, 0), (1, 0)), ((3, 0), (2, 0)), ((4, 0), (3, 0))],
    );
    let mut ep = Episode::new(inst, greedy(), paper(9), 0).unwrap();
    let out = ep.apply(&prefer(&[RIGHT, RIGHT, RIGHT, RIGHT, STAY])).unwrap();
    assert_eq!(out.positions, (0..5).map(|x| Coord::new(x, 0)).collect::<Vec<_>>());
    assert_eq!(out.sent_back, 4);
}

#[test]
fn with_every_move_masked_the_agent_stays() {
    // Agent 0 sits on an isolated cell (its goal); with finished agents ordinary
    // and the window on, even staying is banned after one step: forced stays.
    let inst = instance(&["..@."], &[((3, 0), (3, 0)), ((0, 0), (1, 0))]);
    let options = PlannerOptions {
        history: 5,
        finished_as_obstacles: false,
        greedy: true,
        max_steps: Some(10),
        ..Default::default()
    };
    let mut ep = Episode::new(inst, options, paper(9), 0).unwrap();
    for step in 0..4 {
        let out = ep.apply(&prefer(&[LEFT, if step == 0 { RIGHT } else { UP }])).unwrap();
        assert_eq!(out.positions[0], Coord::new(3, 0));
        if out.done {
            break;
        }
    }
    let _ = DOWN;
}

#[test]
fn finished_agents_are_frozen_and_not_observed() {
    let inst = instance(&["....."], &[((0, 0), (0, 0)), ((4, 0), (2, 0))]);
    let mut ep = Episode::new(inst, PlannerOptions { greedy: true, ..Default::default() }, paper(9), 0).unwrap();
    assert_eq!(ep.acting_agents(), &[1]);
    let mut b = ObservationBatch::new(paper(9));
    assert_eq!(ep.observe(&mut b), 1);
    assert!(ep.apply(&prefer(&[LEFT, LEFT])).is_err(), "logits for a frozen agent are refused");
    let out = ep.apply(&prefer(&[LEFT])).unwrap();
    assert_eq!(out.positions, vec![Coord::new(0, 0), Coord::new(3, 0)]);
    let out = ep.apply(&prefer(&[LEFT])).unwrap();
    assert!(out.done && out.on_goal == vec![true, true]);
    assert_eq!(ep.metrics().sum_of_costs, 2);
}

/// Two workers and batches too small for all queued requests: workers carry
/// requests over between drains. (This once deadlocked: a worker holding a
/// carried request waited for the queue lock held by a worker waiting for new
/// requests.)
#[test]
fn two_workers_with_small_batches_finish_every_episode() {
    let engine = Engine::start(
        TorchPolicy::factory(model(), Precision::F32),
        EngineConfig { workers: 2, torch_threads: 1, max_batch_agents: 8, ..Default::default() },
    )
    .unwrap();
    let jobs: Vec<Job> =
        (0..6).map(|i| Job { id: i, instance: random_instance(i as u64, 12, 6), seed: i as u64 }).collect();
    let options = PlannerOptions { max_steps: Some(30), ..Default::default() };
    let mut done = 0;
    drive(Some(&engine), jobs, &options, 6, |job, ep, _, _| {
        assert_eq!(validate(&job.instance, &ep.solution()), Ok(()));
        done += 1;
    })
    .unwrap();
    assert_eq!(done, 6);
    assert!(engine.stats().batch_histogram.iter().skip(4).all(|&n| n == 0), "no forward above 8 rows");
}

/// Minimal executor: polls a future on this thread, parking between wake-ups.
/// Enough to show the engine's async API works without pulling in a runtime.
fn block_on<F: std::future::Future>(future: F) -> F::Output {
    struct Unpark(std::thread::Thread);
    impl std::task::Wake for Unpark {
        fn wake(self: Arc<Self>) {
            self.0.unpark();
        }
    }
    let waker = std::task::Waker::from(Arc::new(Unpark(std::thread::current())));
    let mut cx = std::task::Context::from_waker(&waker);
    let mut future = std::pin::pin!(future);
    loop {
        if let std::task::Poll::Ready(v) = future.as_mut().poll(&mut cx) {
            return v;
        }
        std::thread::park();
    }
}

#[test]
fn an_async_caller_drives_an_episode_through_the_engine() {
    let engine = Engine::start(
        TorchPolicy::factory(model(), Precision::F32),
        EngineConfig { workers: 1, torch_threads: 1, ..Default::default() },
    )
    .unwrap();
    let inst = random_instance(9, 12, 5);
    let options = PlannerOptions { max_steps: Some(20), ..Default::default() };
    let mut ep = Episode::new(inst.clone(), options.clone(), engine.spec(), 7).unwrap();
    let mut batch = ObservationBatch::new(engine.spec());
    let mut steps = 0;
    block_on(async {
        while !ep.is_done() {
            batch.clear(engine.spec());
            ep.observe(&mut batch);
            let inferred =
                engine.infer(std::mem::replace(&mut batch, ObservationBatch::new(engine.spec()))).await.unwrap();
            let outcome = ep.apply(&inferred.logits).unwrap();
            batch = inferred.batch;
            steps = outcome.step;
        }
    });
    assert_eq!(validate(&inst, &ep.solution()), Ok(()));
    assert_eq!(steps, ep.step());
    // The same plan as a synchronous run with the same seed (same batches: one episode).
    let mut sync = Episode::new(inst, options, paper(11), 7).unwrap();
    sync.run_with(&mut policy()).unwrap();
    assert_eq!(sync.solution(), ep.solution());
}

/// The service shares one engine among tokio tasks (`Arc<Engine>`) and moves
/// episodes between threads.
#[test]
fn the_engine_is_shareable_and_episodes_are_sendable() {
    fn send_sync<T: Send + Sync>() {}
    fn send<T: Send>() {}
    send_sync::<Engine>();
    send::<Episode>();
    send::<himap::planner::engine::Pending>();
}
