//! Diagnostic (issue 27): is the expert that labels the traffic model a
//! better all-day planner than PIBT? If the teacher, planning every step
//! from the current configuration, reaches fewer goals than PIBT with flow
//! guides, a policy imitating it cannot beat PIBT either.
//!
//! Both arms run the same POGEMA-style goals (as the aggregation rollouts
//! do): the starts and first goals are drawn from the seed, and a robot that
//! reaches its goal is given a new one at once, uniform over the free cells
//! no robot is heading for. Arms:
//! - `pibt`: a fleet session in `pibt` (flow guides on, the session's own
//!   defaults), goals set as robots reach theirs;
//! - `lacam`: each step, LaCAM* (with refinement) plans from the current
//!   configuration to the current goals within `SECONDS`, and every robot
//!   takes its plan's first move;
//! - `lacam1`: the same with LaCAM's first solution (no improvement).
//!
//! Every step of both arms passes the core's step checker (no vertex or
//! swap conflict, every move a wait or a step to a free neighbour).
//!
//! usage: teacher_in_loop MAP ROBOTS SEEDS STEPS SECONDS ARMS
//!   e.g. teacher_in_loop floor.map 192 0,1,2,3,4 256 0.25 pibt,lacam
use himap::core::formats::map::parse_map;
use himap::core::{Cell, Coord, Grid, Instance, StepChecker};
use himap::planner::lifelong::fresh_goals::FreshGoals;
use himap::planner::lifelong::{Session, SessionOptions};
use himap::solvers::lacam::{solve_from_with, LacamConfig};
use himap::solvers::Budget;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 7 {
        eprintln!("usage: teacher_in_loop MAP ROBOTS SEEDS STEPS SECONDS ARMS");
        std::process::exit(2);
    }
    let text = std::fs::read_to_string(&args[1]).expect("a readable map");
    let grid = Arc::new(parse_map(&text).expect("a map file"));
    let robots: usize = args[2].parse().expect("ROBOTS");
    let seeds: Vec<u64> = args[3].split(',').map(|s| s.parse().expect("SEEDS")).collect();
    let steps: usize = args[4].parse().expect("STEPS");
    let seconds: f64 = args[5].parse().expect("SECONDS");
    // Goals are distinct cells no robot heads for: a robot that reaches one
    // needs another free cell to be given.
    assert!(robots < grid.free_count(), "{robots} robots need more than {} free cells", grid.free_count());
    println!("robots\tseed\tarm\tgoals_reached\tseconds");
    for &seed in &seeds {
        for arm in args[6].split(',') {
            let started = Instant::now();
            let reached = match arm {
                "pibt" => run_pibt(&grid, robots, seed, steps),
                "lacam" => run_lacam(&grid, robots, seed, steps, seconds, LacamConfig::default()),
                "lacam1" => run_lacam(&grid, robots, seed, steps, seconds, LacamConfig::first_solution()),
                other => panic!("unknown arm {other}"),
            };
            println!("{robots}\t{seed}\t{arm}\t{reached}\t{:.1}", started.elapsed().as_secs_f64());
        }
    }
}

/// The goal rule of both arms (the rollouts' own), over every free cell.
fn goal_rule(grid: &Grid, seed: u64) -> FreshGoals {
    let free = (0..grid.num_cells() as u32).map(Cell).filter(|&c| grid.is_passable(c)).collect();
    FreshGoals::new(grid.num_cells(), free, ChaCha8Rng::seed_from_u64(seed ^ 0x7EAC_0E55))
}

/// Distinct starts and first goals, drawn from `seed` alike for both arms.
fn draw_starts(grid: &Grid, robots: usize, seed: u64) -> (Vec<Cell>, FreshGoals, Vec<Cell>) {
    let mut starts_rule = goal_rule(grid, seed ^ 0x5747);
    let starts: Vec<Cell> = (0..robots).map(|_| starts_rule.draw().expect("a free cell")).collect();
    let mut goals = goal_rule(grid, seed);
    let first = (0..robots).map(|_| goals.draw().expect("a free cell")).collect();
    (starts, goals, first)
}

fn run_pibt(grid: &Arc<Grid>, robots: usize, seed: u64, steps: usize) -> usize {
    let (starts, mut rule, mut goals) = draw_starts(grid, robots, seed);
    let options = SessionOptions { step_seconds: 60.0, seed, ..SessionOptions::default() };
    let mut session = Session::new(grid.clone(), &starts, Vec::new(), 0, options).expect("a session");
    let first: Vec<(usize, Option<Cell>)> = goals.iter().enumerate().map(|(r, &g)| (r, Some(g))).collect();
    session.set_goals(&first).expect("reachable goals");
    let mut checker = StepChecker::new(grid);
    let mut reached = 0;
    for t in 1..=steps {
        let before = session.positions().to_vec();
        let report = session.step(None).expect("pibt needs no policy");
        checker.check(grid, t, &before, session.positions()).expect("a valid step");
        let mut next = Vec::new();
        for &r in &report.reached {
            goals[r] = rule.replace(goals[r]);
            next.push((r, Some(goals[r])));
        }
        reached += report.reached.len();
        session.set_goals(&next).expect("reachable goals");
    }
    reached
}

fn run_lacam(grid: &Arc<Grid>, robots: usize, seed: u64, steps: usize, seconds: f64, config: LacamConfig) -> usize {
    let (mut at, mut rule, mut goals) = draw_starts(grid, robots, seed);
    let mut checker = StepChecker::new(grid);
    let mut reached = 0;
    for t in 1..=steps {
        let pairs: Vec<(Coord, Coord)> = at.iter().zip(&goals).map(|(&p, &q)| (grid.coord(p), grid.coord(q))).collect();
        let instance = Instance::new(grid.clone(), &pairs).expect("distinct starts and goals");
        let budget = Budget::seconds(seconds);
        let next = match solve_from_with(&instance, instance.starts(), seed ^ t as u64, &config, &budget) {
            Ok((configs, _)) if configs.len() > 1 => configs[1].clone(),
            // No plan in time (or everyone is home): everyone waits.
            _ => at.clone(),
        };
        checker.check(grid, t, &at, &next).expect("a valid step");
        at = next;
        for r in 0..robots {
            if at[r] == goals[r] {
                goals[r] = rule.replace(goals[r]);
                reached += 1;
            }
        }
    }
    reached
}
