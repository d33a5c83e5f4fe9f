//! PIBT steps and LaCAM solutions pass the independent validator on random
//! instances, dense ones included; LaCAM solves instances that force agents off
//! their goals and proves tiny unsolvable ones unsolvable.

mod common;

use common::{dense_instance, grid};
use himap::core::generator::{generate_agents, generate_map, map_rng, scenario_rng, MapStyle};
use himap::core::{validate, Coord, Instance, PlanMetrics, StepChecker};
use himap::solvers::guidance::Guidance;
use himap::solvers::lacam::{self, LacamConfig, LacamError};
use himap::solvers::pibt::{self, Pibt};
use himap::solvers::preference::DistancePreference;
use himap::solvers::refine::refine;
use himap::solvers::{configurations_to_solution, Budget, Exhausted};
use proptest::prelude::*;
use std::sync::Arc;
use std::time::{Duration, Instant};

fn c(x: i32, y: i32) -> Coord {
    Coord::new(x, y)
}

fn soon() -> &'static Budget {
    // A generous budget nobody stops: these tests are about results, not limits.
    static SOON: std::sync::OnceLock<Budget> = std::sync::OnceLock::new();
    SOON.get_or_init(|| Budget::seconds(3600.0))
}

proptest! {
    // A case a solver leaves unsolved in its budget is discarded, not passed
    // (`prop_assume!`); past as many discards as cases, the test fails: a
    // solver that stops solving cannot pass it on checks never reached.
    #![proptest_config(ProptestConfig { cases: 40, max_global_rejects: 40, ..ProptestConfig::default() })]

    /// Every PIBT step, on maps with up to half the free cells occupied, is a
    /// legal transition according to the validator's step check.
    #[test]
    fn pibt_steps_are_valid(seed in 0u64..100_000, size in 4u32..14, fill in 0.05f64..0.5) {
        let inst = dense_instance(seed, size, 0.2, fill);
        steps_are_valid(&inst, &mut DistancePreference::new(seed), 30)?;
    }

    /// With guide paths (which may detour, and which PIBT follows first
    /// while an agent is on time) every step is still legal.
    #[test]
    fn guided_pibt_steps_are_valid(seed in 0u64..100_000, size in 4u32..14, fill in 0.05f64..0.5) {
        let inst = dense_instance(seed, size, 0.2, fill);
        let guidance = Guidance::spread(&inst, inst.starts(), 3, soon()).expect("a generous budget");
        steps_are_valid(&inst, &mut DistancePreference::guided(seed, Arc::new(guidance)), 30)?;
    }

    /// Refining a plan (here plain PIBT's, which wastes steps on dense maps)
    /// keeps it valid and never makes it dearer.
    #[test]
    fn refined_plans_are_valid_and_no_dearer(seed in 0u64..100_000, size in 5u32..12, fill in 0.05f64..0.4) {
        let inst = dense_instance(seed, size, 0.2, fill);
        let configs = pibt_within_its_step_limit(pibt::solve_from(&inst, inst.starts(), 500, seed, soon()))?;
        let before = PlanMetrics::compute(&inst, &configurations_to_solution(&inst, &configs), None);
        let (refined, stats) = refine(&inst, &configs, seed, 30, soon());
        let s = configurations_to_solution(&inst, &refined);
        prop_assert_eq!(validate(&inst, &s), Ok(()));
        let after = PlanMetrics::compute(&inst, &s, None);
        prop_assert!(after.all_arrived());
        prop_assert_eq!(after.sum_of_costs as u64, stats.cost_after);
        prop_assert_eq!(before.sum_of_costs as u64, stats.cost_before);
        prop_assert!(stats.cost_after <= stats.cost_before);
    }

    /// LaCAM's plans are valid and bring every agent home, dense instances
    /// included. (How often it finishes in time is a benchmark matter, not a
    /// property: a few dense random instances take LaCAM longer than a test may.)
    #[test]
    fn lacam_solutions_are_valid(seed in 0u64..100_000, size in 4u32..10, fill in 0.05f64..0.45) {
        let inst = dense_instance(seed, size, 0.2, fill);
        let s = match lacam::solve(&inst, seed, &Budget::seconds(2.0)) {
            Ok(s) => s,
            // Out of time, or a dense map that admits no plan: nothing to check.
            Err(LacamError::Exhausted { why: Exhausted::Time, .. } | LacamError::Unsolvable { .. }) => {
                return Err(TestCaseError::reject("not solved within 2 s"));
            }
            Err(e) => return Err(TestCaseError::fail(format!("{e}"))),
        };
        prop_assert_eq!(validate(&inst, &s), Ok(()));
        prop_assert!(PlanMetrics::compute(&inst, &s, None).all_arrived());
    }

    /// PIBT as a solver on sparse instances: valid whenever it succeeds.
    #[test]
    fn pibt_solutions_are_valid(seed in 0u64..100_000, agents in 1usize..30) {
        let g = generate_map(20, 0.2, MapStyle::Connected, &mut map_rng(seed, 0)).unwrap();
        let a = generate_agents(&g, agents, &mut scenario_rng(seed, 0, agents as u64)).unwrap();
        let inst = Instance::new(Arc::new(g), &a).unwrap();
        let s = pibt_within_its_step_limit(pibt::solve(&inst, 500, seed, soon()))?;
        prop_assert_eq!(validate(&inst, &s), Ok(()));
        prop_assert!(PlanMetrics::compute(&inst, &s, None).all_arrived());
    }
}

/// PIBT's plan, or the case discarded when PIBT (incomplete) did not bring
/// every agent home within its step limit; any other end is a failure (the
/// budget is one nobody stops).
fn pibt_within_its_step_limit<T>(result: Result<T, pibt::PibtError>) -> Result<T, TestCaseError> {
    match result {
        Ok(plan) => Ok(plan),
        Err(pibt::PibtError::StepLimit { .. }) => Err(TestCaseError::reject("PIBT did not finish in 500 steps")),
        Err(e) => Err(TestCaseError::fail(format!("{e}"))),
    }
}

/// A fixed sweep of random instances (sparse maps, so that they are solvable),
/// with 30 % of the free cells occupied:
/// LaCAM must solve every one (or prove it unsolvable) within the limit.
#[test]
fn lacam_solves_a_fixed_sweep_of_dense_instances() {
    for seed in 0..40 {
        let inst = dense_instance(seed, 8 + (seed % 5) as u32, 0.1, 0.3);
        // The first solution only: this sweep is about completeness.
        match lacam::solve_from_with(&inst, inst.starts(), seed, &LacamConfig::first_solution(), soon()) {
            Ok((configs, _)) => {
                let s = himap::solvers::configurations_to_solution(&inst, &configs);
                assert_eq!(validate(&inst, &s), Ok(()), "seed {seed}")
            }
            Err(LacamError::Unsolvable { .. }) => {}
            Err(e) => panic!("seed {seed}: {e}"),
        }
    }
}

#[test]
fn lacam_moves_an_agent_off_its_goal_to_let_another_pass() {
    // A corridor with one side pocket. Agent 0 starts on its goal in the corridor;
    // agent 1 must pass through it, so agent 0 has to step into the pocket and back.
    let g = grid(&["@@.@@", "....."]);
    let inst = Instance::new(g, &[(c(2, 1), c(2, 1)), (c(0, 1), c(4, 1))]).unwrap();
    let s = lacam::solve(&inst, 1, soon()).unwrap();
    assert_eq!(validate(&inst, &s), Ok(()));
    let m = PlanMetrics::compute(&inst, &s, None);
    assert!(m.all_arrived());
    assert!(s.paths()[0].iter().any(|&p| p != c(2, 1)), "agent 0 never left its goal");
}

#[test]
fn lacam_solves_a_swap_through_a_side_pocket() {
    // Two agents must exchange ends of a corridor with a single pocket.
    let g = grid(&["@@.@@", "....."]);
    let inst = Instance::new(g, &[(c(0, 1), c(4, 1)), (c(4, 1), c(0, 1))]).unwrap();
    let s = lacam::solve(&inst, 3, soon()).unwrap();
    assert_eq!(validate(&inst, &s), Ok(()));
    assert!(PlanMetrics::compute(&inst, &s, None).all_arrived());
}

#[test]
fn lacam_proves_a_corridor_swap_unsolvable() {
    let g = grid(&["...."]);
    let inst = Instance::new(g, &[(c(0, 0), c(3, 0)), (c(3, 0), c(0, 0))]).unwrap();
    assert!(matches!(lacam::solve(&inst, 0, soon()), Err(LacamError::Unsolvable { .. })));
}

#[test]
fn lacam_respects_its_deadline() {
    let inst = dense_instance(5, 30, 0.2, 0.4);
    let past = Budget::until(Instant::now() - Duration::from_millis(1));
    assert!(matches!(lacam::solve(&inst, 0, &past), Err(LacamError::Exhausted { why: Exhausted::Time, .. })));
}

#[test]
fn lacam_is_deterministic() {
    let inst = dense_instance(11, 12, 0.2, 0.3);
    // Both runs must solve: two runs that fail alike would compare equal too.
    let a = lacam::solve(&inst, 4, soon()).expect("LaCAM solves the instance");
    let b = lacam::solve(&inst, 4, soon()).expect("LaCAM solves it again");
    assert_eq!(validate(&inst, &a), Ok(()));
    assert_eq!(a.to_text(), b.to_text());
}

/// `steps` PIBT steps with `pref` from the starts, each checked by the
/// validator's step check.
fn steps_are_valid(inst: &Instance, pref: &mut DistancePreference, steps: usize) -> Result<(), TestCaseError> {
    let mut p = Pibt::new(inst);
    let mut checker = StepChecker::new(inst.grid());
    let mut at = inst.starts().to_vec();
    for t in 1..=steps {
        let order = p.order();
        let next = p.step(&at, &order, &[], pref).expect("unpinned PIBT always succeeds");
        prop_assert_eq!(checker.check(inst.grid(), t, &at, &next), Ok(()));
        p.update_priorities(&next);
        at = next;
    }
    Ok(())
}

/// Steps PIBT (swap on or off) until every agent is home; the steps taken, if so.
fn steps_home(inst: &Instance, swap: bool, max_steps: usize) -> Option<usize> {
    let mut p = Pibt::new(inst).with_swap(swap);
    let mut pref = DistancePreference::new(0);
    let mut checker = StepChecker::new(inst.grid());
    let mut at = inst.starts().to_vec();
    for t in 1..=max_steps {
        let order = p.order();
        let next = p.step(&at, &order, &[], &mut pref).expect("unpinned PIBT always succeeds");
        assert_eq!(checker.check(inst.grid(), t, &at, &next), Ok(()));
        p.update_priorities(&next);
        at = next;
        if at == inst.goals() {
            return Some(t);
        }
    }
    None
}

#[test]
fn pibt_swap_lets_two_robots_cross_in_a_one_cell_aisle() {
    // A warehouse aisle between two junctions (columns 1 and 8). The robots
    // face each other and each goal lies behind the other: pushing only makes
    // them chase each other back and forth; the swap backs one up to a
    // junction so that they pass.
    let g = grid(&["@.@@@@@@.@", "..........", "@.@@@@@@.@"]);
    let inst = Instance::new(g, &[(c(4, 1), c(6, 1)), (c(5, 1), c(3, 1))]).unwrap();
    assert_eq!(steps_home(&inst, false, 200), None, "plain PIBT livelocks here");
    let steps = steps_home(&inst, true, 200).expect("PIBT with swap gets both home");
    assert!(steps <= 20, "{steps} steps");
}

#[test]
fn pibt_swap_backs_out_of_a_dead_end() {
    // A dead-end corridor off a crossroads: the robot inside must come out
    // past the one that wants to go in.
    let g = grid(&["@@@@@.@", ".......", "@@@@@.@"]);
    let inst = Instance::new(g, &[(c(1, 1), c(3, 1)), (c(2, 1), c(0, 1))]).unwrap();
    let steps = steps_home(&inst, true, 200).expect("PIBT with swap gets both home");
    assert!(steps <= 20, "{steps} steps");
}

#[test]
fn lacam_star_improves_on_its_first_solution_and_never_gets_worse() {
    let mut improved = 0;
    for seed in 0..12 {
        let inst = dense_instance(100 + seed, 10, 0.2, 0.25);
        let (configs, stats) = lacam::solve_from(&inst, inst.starts(), seed, soon()).unwrap();
        let s = himap::solvers::configurations_to_solution(&inst, &configs);
        assert_eq!(validate(&inst, &s), Ok(()), "seed {seed}");
        let (first, best) = (stats.first_cost.unwrap(), stats.best_cost.unwrap());
        assert!(best <= first, "seed {seed}: {best} > {first}");
        assert!(best >= inst.sum_of_distances(), "seed {seed}: below the lower bound");
        improved += usize::from(best < first);
    }
    assert!(improved >= 3, "LaCAM* improved only {improved} of 12 first solutions");
}

#[test]
fn lacam_star_returns_its_incumbent_at_the_deadline_but_not_when_stopped() {
    let inst = dense_instance(7, 24, 0.2, 0.3);
    let config = LacamConfig { improve_iterations: usize::MAX, ..LacamConfig::default() };
    let budget = Budget::seconds(1.0);
    let t = Instant::now();
    let (configs, stats) = lacam::solve_from_with(&inst, inst.starts(), 0, &config, &budget).unwrap();
    assert!(t.elapsed() < Duration::from_millis(1500));
    assert!(stats.proven_optimal || stats.best_cost <= stats.first_cost);
    assert_eq!(configs.last().map(|c| c.as_slice()), Some(inst.goals()));
    let stopped = Budget::seconds(60.0);
    stopped.stop_flag().raise();
    assert!(matches!(
        lacam::solve_from_with(&inst, inst.starts(), 0, &config, &stopped),
        Err(LacamError::Exhausted { why: Exhausted::Stopped, .. })
    ));
}

#[test]
fn lacam_reports_a_plan_longer_than_the_step_limit() {
    use himap::solvers::{ConfiguredLacam, SolveError, Solver};
    // Agent 0 needs 4 steps; a limit of 2 must be reported, not silently met.
    let g = grid(&["....."]);
    let inst = Instance::new(g, &[(c(0, 0), c(4, 0))]).unwrap();
    let short = ConfiguredLacam { max_steps: Some(2), ..ConfiguredLacam::default() };
    assert_eq!(short.solve(&inst, soon()).unwrap_err(), SolveError::StepLimit { solver: "lacam", steps: 2 });
    let enough = ConfiguredLacam { max_steps: Some(4), ..ConfiguredLacam::default() };
    assert!(enough.solve(&inst, soon()).is_ok());
}

#[test]
fn lacam_proves_at_once_that_robots_cannot_trade_places_in_an_isolated_pocket() {
    // An open room with many robots, and a walled-off three-cell pocket where
    // two robots would have to pass each other: unsolvable, and proven so
    // without searching the joint space of all the robots.
    let mut rows = vec!["..........@...".to_string(); 10];
    rows.push("@@@@@@@@@@@...".to_string());
    rows.push("...@@@@@@@@...".to_string());
    let rows: Vec<&str> = rows.iter().map(String::as_str).collect();
    let g = grid(&rows);
    let mut agents: Vec<(Coord, Coord)> = (0..8).map(|i| (c(i, 0), c(i, 9))).collect();
    agents.push((c(0, 11), c(2, 11)));
    agents.push((c(1, 11), c(0, 11)));
    let inst = Instance::new(g, &agents).unwrap();
    let t = Instant::now();
    assert!(matches!(lacam::solve(&inst, 0, soon()), Err(LacamError::Unsolvable { .. })));
    assert!(t.elapsed() < Duration::from_secs(1));
}
