//! The shielded planner: its plans pass the independent validator whatever the
//! policy says (random, adversarial or sensible logits), dense instances
//! included; a parked agent is pushed off its goal and comes back; the LaCAM
//! fallback fires on a constructed deadlock and is what solves it; the solver
//! trait and the whole-plan modes give valid plans.

mod common;

use common::grid;
use common::paper;
use himap::core::{validate, Action, Coord, Instance, PlanMetrics};
use himap::planner::{
    Episode, Method, Mode, PlanSettings, PlannerOptions, PolicyOrder, PolicyReach, ShieldOptions, StepRule,
};
use himap::solvers::{Budget, EecbsSolver, LacamSolver, PibtSolver, SolveError, Solver};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

fn dense_instance(seed: u64, size: u32, fill: f64) -> Arc<Instance> {
    Arc::new(common::dense_instance(seed, size, 0.2, fill))
}

/// What the test's stand-in policy says.
#[derive(Clone, Copy, Debug)]
enum FakePolicy {
    /// Logits falling with the distance to goal after the move.
    TowardGoal,
    /// Uniform random logits.
    Random,
    /// Always stay (a policy deadlock).
    Stay,
}

fn logits(ep: &Episode, policy: FakePolicy, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let inst = ep.instance().clone();
    let mut out = Vec::new();
    for &a in ep.acting_agents() {
        let at = ep.positions()[a];
        for action in Action::ALL {
            out.push(match policy {
                FakePolicy::TowardGoal => match inst.grid().step(at, action) {
                    Some(c) => -3.0 * inst.distances().get(a, c) as f32,
                    None => -100.0,
                },
                FakePolicy::Random => rng.random_range(-3.0..3.0),
                FakePolicy::Stay => {
                    if action == Action::Stay {
                        20.0
                    } else {
                        -20.0
                    }
                }
            });
        }
    }
    out
}

fn run(ep: &mut Episode, policy: FakePolicy, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    while !ep.is_done() {
        let l = logits(ep, policy, &mut rng);
        ep.apply(&l).expect("every shielded step passes the episode's own step check");
    }
}

fn shielded(shield: ShieldOptions, max_steps: usize) -> PlannerOptions {
    shielded_with(shield, max_steps, PolicyOrder::default())
}

fn shielded_with(shield: ShieldOptions, max_steps: usize, order: PolicyOrder) -> PlannerOptions {
    let step = StepRule::Shielded { shield, order };
    PlannerOptions { max_steps: Some(max_steps), step, ..Default::default() }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// Whatever the policy proposes, the shielded plan is valid, on maps with
    /// up to 45 % of the free cells occupied.
    #[test]
    fn shielded_plans_are_valid(seed in 0u64..100_000, size in 4u32..12, fill in 0.05f64..0.45, pick in 0usize..3) {
        let inst = dense_instance(seed, size, fill);
        let policy = [FakePolicy::TowardGoal, FakePolicy::Random, FakePolicy::Stay][pick];
        let shield = ShieldOptions { fallback_seconds: 0.5, stall_window: 8, ..Default::default() };
        let mut ep = Episode::new(inst.clone(), shielded(shield, 60), paper(9), seed).unwrap();
        run(&mut ep, policy, seed);
        prop_assert_eq!(validate(&inst, &ep.solution()), Ok(()));
    }

    /// The contested reach: rows exactly for the robots off their goal with
    /// another robot at most two cells away (checked against a scan of every
    /// pair at every step), and the plan valid whatever the policy says.
    #[test]
    fn contested_reach_asks_only_robots_with_company(seed in 0u64..100_000, size in 5u32..12, fill in 0.02f64..0.3, pick in 0usize..3) {
        let inst = dense_instance(seed, size, fill);
        let policy = [FakePolicy::TowardGoal, FakePolicy::Random, FakePolicy::Stay][pick];
        let shield = ShieldOptions { fallback_seconds: 0.5, stall_window: 8, reach: PolicyReach::Contested, ..Default::default() };
        let mut ep = Episode::new(inst.clone(), shielded(shield, 60), paper(9), seed).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let grid = inst.grid().clone();
        while !ep.is_done() {
            let at: Vec<Coord> = ep.positions().iter().map(|&c| grid.coord(c)).collect();
            let company = |a: usize| (0..at.len()).any(|b| b != a && (at[a].x - at[b].x).abs() + (at[a].y - at[b].y).abs() <= 2);
            // Once a fallback plan is queued its steps have no rows; from the
            // first fallback on, only validity is checked.
            let fallen_back = ep.shield_stats().is_some_and(|s| s.fallbacks > 0);
            if !fallen_back {
                let expected: Vec<usize> =
                    (0..at.len()).filter(|&a| ep.positions()[a] != inst.goals()[a] && company(a)).collect();
                prop_assert_eq!(ep.acting_agents(), expected.as_slice());
            }
            let l = logits(&ep, policy, &mut rng);
            ep.apply(&l).expect("every shielded step passes the episode's own step check");
        }
        prop_assert_eq!(validate(&inst, &ep.solution()), Ok(()));
    }

    /// PIBT alone (no rows, no policy) through the same episode machinery.
    #[test]
    fn pibt_mode_plans_are_valid(seed in 0u64..100_000, size in 4u32..12, fill in 0.05f64..0.45) {
        let inst = dense_instance(seed, size, fill);
        let shield = ShieldOptions { fallback_seconds: 0.5, ..Default::default() };
        let options = PlanSettings { max_steps: Some(60), shield, ..Default::default() }.for_mode(Mode::Pibt).unwrap();
        let mut ep = Episode::new(inst.clone(), options, paper(3), seed).unwrap();
        ep.run_to_end(None).expect("PIBT mode never asks for the policy");
        prop_assert_eq!(validate(&inst, &ep.solution()), Ok(()));
    }
}

#[test]
fn the_fallback_fires_on_a_policy_deadlock_and_solves_it() {
    let inst = dense_instance(7, 10, 0.3);
    // Impatient agents would take the shortest-path order; this test wants the
    // policy's deadlock to stand, so patience exceeds the episode.
    let stuck = ShieldOptions { stall_window: 6, patience: 1000, fallback_seconds: 10.0, ..Default::default() };
    // A heavy blend lets the policy's "stay" win over a shorter cell (the
    // default `ties` order would never let a policy hold an agent back).
    let order = PolicyOrder::Blend(100.0);
    let options = PlannerOptions { history: 0, ..shielded_with(stuck.clone(), 200, order) };
    let mut ep = Episode::new(inst.clone(), options.clone(), paper(9), 1).unwrap();
    run(&mut ep, FakePolicy::Stay, 1);
    let stats = ep.shield_stats().unwrap().clone();
    assert!(stats.fallbacks >= 1, "{stats:?}");
    assert!(stats.fallback_steps > 0, "{stats:?}");
    assert_eq!(validate(&inst, &ep.solution()), Ok(()));
    assert!(ep.metrics().all_arrived(), "LaCAM's plan brings everyone home");

    // Without the fallback the same deadlock keeps everyone where they are.
    let off = PlannerOptions { history: 0, ..shielded_with(ShieldOptions { stall_window: 0, ..stuck }, 200, order) };
    let mut ep = Episode::new(inst.clone(), off, paper(9), 1).unwrap();
    run(&mut ep, FakePolicy::Stay, 1);
    assert_eq!(ep.shield_stats().unwrap().fallbacks, 0);
    assert!(!ep.metrics().all_arrived());
}

#[test]
fn a_parked_agent_is_pushed_off_its_goal_and_returns() {
    // Agent 0 is parked on (2,1) in a corridor; agent 1 must pass through it.
    let g = grid(&["@@.@@", "....."]);
    let pairs = [(Coord::new(2, 1), Coord::new(2, 1)), (Coord::new(0, 1), Coord::new(4, 1))];
    let inst = Arc::new(Instance::new(g.clone(), &pairs).unwrap());
    let mut ep = Episode::new(inst.clone(), shielded(ShieldOptions::default(), 40), paper(9), 0).unwrap();
    run(&mut ep, FakePolicy::TowardGoal, 0);
    let solution = ep.solution();
    assert_eq!(validate(&inst, &solution), Ok(()));
    assert!(ep.metrics().all_arrived());
    let left = solution.paths()[0].iter().any(|&p| p != Coord::new(2, 1));
    assert!(left, "agent 0 had to leave its goal for agent 1 to pass");
}

#[test]
fn a_sensible_policy_solves_without_fallback_and_beats_the_step_limit() {
    let inst = dense_instance(3, 12, 0.15);
    let mut ep = Episode::new(inst.clone(), shielded(ShieldOptions::default(), 100), paper(9), 0).unwrap();
    run(&mut ep, FakePolicy::TowardGoal, 0);
    assert_eq!(validate(&inst, &ep.solution()), Ok(()));
    assert!(ep.metrics().all_arrived());
    assert_eq!(ep.shield_stats().unwrap().fallbacks, 0, "the shield alone solved it");
    assert!(ep.step() < ep.step_limit(), "finished before the step limit");
}

#[test]
fn every_solver_behind_the_trait_gives_valid_plans_or_typed_failures() {
    let inst = dense_instance(11, 8, 0.2);
    let solvers: Vec<Box<dyn Solver>> = vec![
        Box::new(EecbsSolver::default()),
        Box::new(PibtSolver { max_steps: 200, seed: 0 }),
        Box::new(LacamSolver { seed: 0 }),
    ];
    for s in &solvers {
        let solution = s.solve(&inst, &Budget::seconds(20.0)).unwrap_or_else(|e| panic!("{}: {e}", s.name()));
        assert_eq!(validate(&inst, &solution), Ok(()), "{}", s.name());
        assert!(PlanMetrics::compute(&inst, &solution, None).all_arrived(), "{}", s.name());
    }
    // Two agents swapping in a dead-end corridor: no plan exists.
    let g = grid(&["..."]);
    let pairs = [(Coord::new(0, 0), Coord::new(2, 0)), (Coord::new(2, 0), Coord::new(0, 0))];
    let impossible = Instance::new(g, &pairs).unwrap();
    assert_eq!(
        LacamSolver { seed: 0 }.solve(&impossible, &Budget::seconds(5.0)).unwrap_err(),
        SolveError::Unsolvable { solver: "lacam" }
    );
    assert!(matches!(
        PibtSolver { max_steps: 20, seed: 0 }.solve(&impossible, &Budget::seconds(5.0)),
        Err(SolveError::StepLimit { .. })
    ));
    for mode in Mode::ALL {
        match PlanSettings::default().method(mode) {
            Method::Whole(search) => {
                assert!(matches!(mode, Mode::Lacam | Mode::Eecbs), "{mode} searches whole");
                let solution = search.solve(&inst, 0, &Budget::seconds(20.0)).unwrap();
                assert_eq!(validate(&inst, &solution), Ok(()), "{mode}");
            }
            Method::Stepped(options) => {
                assert!(matches!(mode, Mode::Shielded | Mode::Himap | Mode::Pibt), "{mode} steps");
                assert_eq!(
                    options.step.uses_policy(),
                    mode != Mode::Pibt,
                    "{mode}: only pibt plans without the policy"
                );
            }
        }
    }
}
