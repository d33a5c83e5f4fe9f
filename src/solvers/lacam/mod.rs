//! LaCAM* (Okumura: LaCAM, AAAI 2023; "Improving LaCAM for scalable
//! eventually optimal MAPF", IJCAI 2023), written from the papers.
//!
//! A depth-first search over joint configurations. Each high-level node is a
//! configuration; its successors are generated lazily by PIBT (with swap)
//! under a growing tree of low-level constraints ("agent i goes to cell v"),
//! one constraint set per visit, so a configuration is only expanded as far as
//! needed. Because the constraint tree eventually enumerates every joint move,
//! the search is complete: it finds a solution if one exists and reports that
//! none exists otherwise.
//!
//! LaCAM* goes on after the first solution: every configuration is kept once
//! in an explored graph with its cost from the start (g, LaCAM*'s sum of costs)
//! and the edges found to other configurations; reaching a known configuration
//! adds an edge and propagates any cheaper g along the edges (so the goal's
//! g, the incumbent's cost, drops whenever a cheaper way is found), and nodes
//! whose g + h cannot beat the incumbent are pruned. When the open stack runs
//! dry the incumbent is optimal; at the deadline the best plan so far is returned.

mod constraints;
mod explored;

use crate::core::feasibility;
use crate::core::{Cell, Instance, Solution};
use crate::solvers::budget::{Budget, Exhausted};
use crate::solvers::guidance::{self, Guidance};
use crate::solvers::pibt::Pibt;
use crate::solvers::preference::DistancePreference;
use crate::solvers::refine::{self, RefineStats};
use crate::solvers::{configurations_to_solution, Configurations};
use constraints::Constraints;
use explored::{sum_of_distances, transition_cost, ExploredGraph, NodeId};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::rc::Rc;
use std::sync::Arc;
use thiserror::Error;

#[derive(Debug, Error, PartialEq, Eq)]
pub enum LacamError {
    #[error("LaCAM proved the instance unsolvable ({explored} configurations explored)")]
    Unsolvable { explored: usize },
    #[error("LaCAM stopped ({why:?}) after {explored} configurations")]
    Exhausted { why: Exhausted, explored: usize },
}

/// What the search does beyond the basic LaCAM. `Default` is what pays (see
/// BENCHMARKS.md, "Solvers (issue 14)", for the ablation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LacamConfig {
    /// LaCAM*: keep improving after the first solution until the deadline,
    /// `improve_iterations` more iterations, or a proof of optimality.
    pub anytime: bool,
    /// Most high-level iterations spent improving after the first solution.
    /// An iteration bound, unlike the deadline, keeps the result a function of
    /// the seed.
    pub improve_iterations: usize,
    /// PIBT runs per expansion, each with its own random tie-breaks; the
    /// successor with the lowest g + h is kept.
    pub pibt_runs: usize,
    /// PIBT's swap operation in successor generation.
    pub swap: bool,
    /// Chance that reaching a known configuration sends the search back to
    /// the root instead of on from the known node (LaCAM3's random restart:
    /// the depth-first search otherwise keeps refining the end of its plan).
    pub restart_rate: f64,
    /// Most rounds of space-utilisation guidance (0: off): guide paths that
    /// spread robots, which PIBT follows while a robot is on time.
    pub guidance_passes: usize,
    /// How many steps longer than its shortest path a guide path may be.
    pub guidance_margin: u32,
    /// With `anytime`: once the search has stopped improving (iterations
    /// spent, or optimal under its own cost), refine the best plan by
    /// re-planning a few robots at a time (`solvers::refine`) until the
    /// deadline or until `refine_patience` attempts in a row bring nothing.
    pub refine: bool,
    /// Refinement attempts in a row without a gain after which it stops.
    pub refine_patience: usize,
}

const RESTART: f64 = 0.1;
const GUIDANCE: usize = 3;
const REFINE_PATIENCE: usize = 500;

impl Default for LacamConfig {
    fn default() -> Self {
        LacamConfig {
            anytime: true,
            improve_iterations: 20_000,
            pibt_runs: 1,
            swap: true,
            restart_rate: RESTART,
            guidance_passes: GUIDANCE,
            guidance_margin: guidance::MARGIN,
            refine: true,
            refine_patience: REFINE_PATIENCE,
        }
    }
}

impl LacamConfig {
    /// The basic LaCAM of AAAI 2023: first solution only, one PIBT run.
    pub fn first_solution() -> Self {
        LacamConfig { anytime: false, ..LacamConfig::default() }
    }
}

/// Counters of one search.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct LacamStats {
    /// High-level iterations that consumed a constraint set.
    pub explored: usize,
    /// Configurations added to the explored graph.
    pub generated: usize,
    pub failed_successors: usize,
    /// Times PIBT's swap technique fired while generating successors.
    pub swaps: usize,
    /// LaCAM*'s cost (sum of costs increments) of the first and of the best
    /// plan the search found.
    pub first_cost: Option<u64>,
    pub best_cost: Option<u64>,
    /// What the refinement after the search did, if it ran.
    pub refine: Option<RefineStats>,
    /// Iterations before the first solution.
    pub iterations_to_first: Option<usize>,
    /// The open stack ran dry with a solution: it is optimal for LaCAM*'s cost.
    pub proven_optimal: bool,
}

pub fn solve(instance: &Instance, seed: u64, budget: &Budget) -> Result<Solution, LacamError> {
    solve_from(instance, instance.starts(), seed, budget)
        .map(|(configs, _)| configurations_to_solution(instance, &configs))
}

/// [`solve_from_with`] with the default configuration.
pub fn solve_from(
    instance: &Instance,
    from: &[Cell],
    seed: u64,
    budget: &Budget,
) -> Result<(Configurations, LacamStats), LacamError> {
    solve_from_with(instance, from, seed, &LacamConfig::default(), budget)
}

/// The search's state besides the explored graph: per node, PIBT's
/// priorities (f32: they only order agents) and the constraint sets left.
struct Frontier {
    agents: usize,
    priorities: Vec<f32>,
    trees: Vec<VecDeque<Rc<Constraints>>>,
    constraint_sets: usize,
}

impl Frontier {
    fn push(&mut self, priorities: &[f64]) {
        self.priorities.extend(priorities.iter().map(|&p| p as f32));
        self.trees.push(VecDeque::from([Constraints::root()]));
        self.constraint_sets += 1;
    }

    fn priorities(&self, id: NodeId, out: &mut Vec<f64>) {
        let at = id as usize * self.agents;
        out.clear();
        out.extend(self.priorities[at..at + self.agents].iter().map(|&p| p as f64));
    }

    fn bytes(&self) -> usize {
        use std::mem::size_of;
        self.priorities.capacity() * size_of::<f32>()
            + self.trees.len() * size_of::<VecDeque<Rc<Constraints>>>()
            + self.constraint_sets * (size_of::<Constraints>() + 2 * size_of::<usize>())
    }
}

/// Agents by priority, highest first (ties by index), as PIBT plans them.
fn order_of(priorities: &[f64], out: &mut Vec<usize>) {
    out.clear();
    out.extend(0..priorities.len());
    out.sort_by(|&x, &y| priorities[y].total_cmp(&priorities[x]).then(x.cmp(&y)));
}

/// Searches from an arbitrary configuration `from` (the planner's stall
/// fallback starts mid-episode). Returns the configurations from `from` to the
/// goals, and the search counters. With `anytime`, a deadline or memory limit
/// reached after the first solution returns the best plan found; a raised
/// stop flag returns the error (the caller is gone).
pub fn solve_from_with(
    instance: &Instance,
    from: &[Cell],
    seed: u64,
    config: &LacamConfig,
    budget: &Budget,
) -> Result<(Configurations, LacamStats), LacamError> {
    let goals = instance.goals();
    let n = from.len();
    if feasibility::proves_unsolvable(instance, from) {
        return Err(LacamError::Unsolvable { explored: 0 });
    }
    let mut pibt = Pibt::new(instance).with_swap(config.swap);
    let mut preference = if config.guidance_passes > 0 {
        let guidance = Guidance::spread_within(instance, from, config.guidance_passes, config.guidance_margin, budget)
            .map_err(|why| LacamError::Exhausted { why, explored: 0 })?;
        DistancePreference::guided(seed, Arc::new(guidance))
    } else {
        DistancePreference::new(seed)
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1ACA);
    let mut stats = LacamStats::default();

    let mut graph = ExploredGraph::new(n);
    let mut frontier = Frontier { agents: n, priorities: Vec::new(), trees: Vec::new(), constraint_sets: 0 };
    graph.insert(from, None, 0, sum_of_distances(instance, from));
    frontier.push(pibt.priorities());
    let mut open: Vec<NodeId> = vec![0];
    let mut goal: Option<NodeId> = None;
    let mut improving = 0usize;
    let (mut pins, mut order, mut priorities) = (Vec::new(), Vec::new(), Vec::new());

    let finish = |graph: &ExploredGraph, goal: NodeId, mut stats: LacamStats, swaps: usize| {
        stats.best_cost = Some(graph.g[goal as usize]);
        stats.swaps = swaps;
        let plan = graph.path_to(goal);
        if !(config.anytime && config.refine) || budget.check().is_err() {
            return Ok((plan, stats));
        }
        let (plan, refined) = refine::refine(instance, &plan, seed, config.refine_patience, budget);
        stats.refine = Some(refined);
        Ok((plan, stats))
    };

    while let Some(&top) = open.last() {
        let bytes = graph.bytes() + frontier.bytes() + open.capacity() * std::mem::size_of::<NodeId>();
        if let Err(why) = budget.check().and_then(|()| budget.check_memory(bytes)) {
            return match goal {
                Some(g) if why != Exhausted::Stopped => finish(&graph, g, stats, pibt.swaps()),
                _ => Err(LacamError::Exhausted { why, explored: graph.len() }),
            };
        }
        if goal.is_none() && graph.config(top) == goals {
            goal = Some(top);
            stats.first_cost = Some(graph.g[top as usize]);
            stats.iterations_to_first = Some(stats.explored);
            if !config.anytime {
                return finish(&graph, top, stats, pibt.swaps());
            }
        }
        if let Some(g) = goal {
            improving += 1;
            if improving > config.improve_iterations {
                return finish(&graph, g, stats, pibt.swaps());
            }
            let t = top as usize;
            if graph.g[t] + graph.h[t] >= graph.g[g as usize] {
                open.pop(); // cannot beat the incumbent
                continue;
            }
        }
        let Some(constraints) = frontier.trees[top as usize].pop_front() else {
            open.pop();
            continue;
        };
        stats.explored += 1;
        frontier.priorities(top, &mut priorities);
        order_of(&priorities, &mut order);
        // Grow the constraint tree below this set: pin the next agent in order to
        // each of its possible cells, in random order.
        let depth = constraints.depth;
        if depth < n {
            let agent = order[depth];
            let at = graph.config(top)[agent];
            let mut cells: Vec<Cell> = instance.grid().neighbors(at).collect();
            cells.push(at);
            cells.shuffle(&mut rng);
            frontier.constraint_sets += cells.len();
            for cell in cells {
                frontier.trees[top as usize].push_back(constraints.child(agent, cell));
            }
        }
        constraints.pins(&mut pins);
        let current = graph.config(top).to_vec();
        let mut best_next: Option<(Vec<Cell>, u64)> = None;
        for _ in 0..config.pibt_runs.max(1) {
            pibt.set_priorities(&priorities);
            if let Some(next) = pibt.step(&current, &order, &pins, &mut preference) {
                let f = transition_cost(goals, &current, &next) + sum_of_distances(instance, &next);
                if best_next.as_ref().is_none_or(|(_, best)| f < *best) {
                    best_next = Some((next, f));
                }
            }
        }
        let Some((next, _)) = best_next else {
            stats.failed_successors += 1;
            continue;
        };
        let cost = transition_cost(goals, &current, &next);
        if let Some(known) = graph.find(&next) {
            // LaCAM*: remember the edge, pass on a cheaper g, and search on
            // from the known configuration (its remaining constraint sets).
            graph.add_edge(top, known, cost);
            let incumbent = goal.map(|g| graph.g[g as usize]);
            let reopened = &mut open;
            graph.rewrite(top, |m, g, h| {
                if incumbent.is_some_and(|best| g + h < best) {
                    reopened.push(m);
                }
            });
            let next_node = if rng.random::<f64>() < config.restart_rate { 0 } else { known };
            let k = next_node as usize;
            if goal.is_none_or(|g| graph.g[k] + graph.h[k] < graph.g[g as usize]) {
                open.push(next_node);
            }
            continue;
        }
        pibt.set_priorities(&priorities);
        pibt.update_priorities(&next);
        let id = graph.insert(&next, Some(top), graph.g[top as usize] + cost, sum_of_distances(instance, &next));
        graph.add_edge(top, id, cost);
        frontier.push(pibt.priorities());
        open.push(id);
        stats.generated += 1;
    }
    match goal {
        Some(g) => {
            stats.proven_optimal = true;
            finish(&graph, g, stats, pibt.swaps())
        }
        None => Err(LacamError::Unsolvable { explored: graph.len() }),
    }
}
