//! The shielded step (beyond the paper): the policy proposes, PIBT disposes.
//!
//! Each step every agent's candidate cells (its neighbours and its own cell)
//! are ordered by the policy's action probabilities, after τ and the re-visit
//! ban, and PIBT (priority inheritance with backtracking) picks the joint move
//! from those orders. PIBT never sends an agent back: it pushes whoever stands
//! in the way, by priority, so head-on swaps and the paper's cascades of
//! corrections cannot form. Agents on their goal ask to stay, but a pushed one
//! leaves and comes back later.
//!
//! Priorities are PIBT's: the steps since an agent was last on its goal, so an
//! agent kept from its goal eventually outranks everyone and keeps the lead
//! until it arrives. An agent that has made no progress (no new best distance
//! to its goal) for `patience` steps also trades the policy's order for the
//! shortest-path order, which is what PIBT's reachability argument needs. When the whole episode stalls (no new best
//! sum of distances for `stall_window` steps), the episode hands over to LaCAM
//! from the current configuration (see [`crate::planner::Episode`]).

use crate::core::distance::Targets;
use crate::core::{Action, Cell, Grid};
use crate::planner::options::PolicyOrder;
use crate::solvers::guides::Guides;
use crate::solvers::preference::Preference;
use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// What the shield did over an episode.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ShieldStats {
    /// Times the episode handed over to search (LaCAM's first plan, then EECBS), plan found or not.
    pub fallbacks: usize,
    /// Fallbacks that ran out of time without a plan.
    pub fallback_failures: usize,
    /// Due fallbacks the driver skipped for lack of search capacity.
    pub fallbacks_postponed: usize,
    /// Time steps taken from the fallback plans.
    pub fallback_steps: usize,
    /// Agent-steps where PIBT did not give an agent its first choice.
    pub overridden: u64,
}

/// Per-agent progress bookkeeping: the priorities of the shield.
pub struct Progress {
    /// Best distance to goal since the agent last left its goal.
    best: Vec<u32>,
    /// Steps since the agent last improved `best` (0 on its goal).
    stuck: Vec<usize>,
    /// Steps since the agent was last on its goal (PIBT's priority).
    away: Vec<usize>,
    /// A fixed fractional tie-breaker per agent: farther starts first.
    tie: Vec<f64>,
    /// Best sum of distances so far, and the step it was reached.
    best_total: u64,
    best_total_at: usize,
}

impl Progress {
    /// Progress of agents standing on `starts`.
    pub fn new(targets: &dyn Targets, starts: &[Cell]) -> Progress {
        let cells = targets.grid().num_cells() as f64 + 1.0;
        let best: Vec<u32> = starts.iter().enumerate().map(|(a, &c)| targets.cost_to_go(a, c)).collect();
        let tie = best.iter().map(|&b| b as f64 / cells).collect();
        let best_total = best.iter().map(|&b| b as u64).sum();
        Progress { stuck: vec![0; best.len()], away: vec![0; best.len()], best, tie, best_total, best_total_at: 0 }
    }

    /// Records the configuration reached at step `t`.
    pub fn update(&mut self, targets: &dyn Targets, at: &[Cell], t: usize) {
        let mut total = 0u64;
        for (a, &c) in at.iter().enumerate() {
            let now = targets.cost_to_go(a, c);
            total += now as u64;
            self.away[a] = if now == 0 { 0 } else { self.away[a] + 1 };
            if now == 0 {
                self.best[a] = 0;
                self.stuck[a] = 0;
            } else if self.best[a] == 0 || now < self.best[a] {
                // Pushed off its goal, or a new best: progress either way.
                self.best[a] = now;
                self.stuck[a] = 0;
            } else {
                self.stuck[a] += 1;
            }
        }
        if total < self.best_total {
            self.best_total = total;
            self.best_total_at = t;
        }
    }

    /// `agent` has a new goal, `now` steps away: its best distance starts
    /// over (its priority does not: it keeps counting the steps since the
    /// agent was last on a goal).
    pub fn retarget(&mut self, agent: usize, now: u32) {
        self.best[agent] = now;
        self.stuck[agent] = 0;
    }

    /// Steps since the sum of distances last reached a new best.
    pub fn stalled_for(&self, t: usize) -> usize {
        t - self.best_total_at
    }

    /// Forgets the stall (after a fallback attempt), so the next one waits a
    /// whole window again.
    pub fn reset_stall(&mut self, t: usize) {
        self.best_total_at = t;
    }

    pub fn stuck(&self, agent: usize) -> usize {
        self.stuck[agent]
    }

    /// PIBT priorities: steps since the agent was last on its goal, plus the
    /// tie-breaker. (Steps since the last new best distance would reset the
    /// leader's priority as soon as it advances, and two agents then take turns
    /// pushing each other back; PIBT's rule keeps the leader leading until it
    /// arrives: on the first 20 instances of dcc agents-064, PIBT mode's
    /// makespan was 75.4 this way against 89.6 by progress, at equal success.)
    pub fn priorities(&self, out: &mut Vec<f64>) {
        out.clear();
        out.extend(self.away.iter().zip(&self.tie).map(|(&s, &t)| s as f64 + t));
    }
}

/// The (row, column) offsets of the cells at most two steps away, rows plus
/// columns, the cell itself left out.
const WITHIN_TWO: [(i64, i64); 12] =
    [(-2, 0), (-1, -1), (-1, 0), (-1, 1), (0, -2), (0, -1), (0, 1), (0, 2), (1, -1), (1, 0), (1, 1), (2, 0)];

/// Which robots have another robot at most two cells away (rows plus
/// columns), for the `contested` reach: two robots farther apart cannot want
/// the same cell, or each other's, in one step.
#[derive(Default)]
pub struct Neighbourhoods {
    /// Cells with a robot on them; all false between updates.
    occupied: Vec<bool>,
    /// Per robot, as of the last update.
    contested: Vec<bool>,
}

impl Neighbourhoods {
    pub fn update(&mut self, grid: &Grid, positions: &[Cell]) {
        self.occupied.resize(grid.num_cells(), false);
        for &c in positions {
            self.occupied[c.index()] = true;
        }
        let (w, h) = (grid.width() as i64, grid.height() as i64);
        self.contested.clear();
        for &at in positions {
            let (r, c) = grid.row_col(at);
            let near = WITHIN_TWO.iter().any(|&(dr, dc)| {
                let (nr, nc) = (r as i64 + dr, c as i64 + dc);
                (0..h).contains(&nr) && (0..w).contains(&nc) && self.occupied[(nr * w + nc) as usize]
            });
            self.contested.push(near);
        }
        for &c in positions {
            self.occupied[c.index()] = false;
        }
    }

    /// Whether `robot` had company at the last update.
    pub fn contested(&self, robot: usize) -> bool {
        self.contested[robot]
    }
}

/// The preference PIBT consults: the policy's probabilities for agents that
/// have a row, the shortest-path order for the others (agents on their goal,
/// impatient agents, and every agent in PIBT-alone mode).
pub struct PolicyPreference<'a> {
    /// Each agent's action probabilities, or None for the shortest-path order.
    pub probs: &'a [Option<[f32; Action::COUNT]>],
    pub greedy: bool,
    /// How the probabilities order the cells (None: PIBT alone, no rows).
    pub order: Option<PolicyOrder>,
    pub rng: &'a mut ChaCha8Rng,
    /// Each agent's first choice, recorded as PIBT asks.
    pub first_choice: &'a mut [Option<Cell>],
    /// Guide paths that break distance ties of agents without a policy row.
    pub guidance: Option<&'a dyn Guides>,
}

impl Preference for PolicyPreference<'_> {
    fn order(&mut self, targets: &dyn Targets, agent: usize, from: Cell, candidates: &mut Vec<Cell>) {
        let dist = |c: Cell| targets.cost_to_go(agent, c);
        // Shuffle first so that every later stable sort breaks ties at random.
        candidates.shuffle(&mut *self.rng);
        candidates.sort_by_key(|&c| dist(c));
        if let Some(p) = self.probs[agent] {
            let grid = targets.grid();
            let prob =
                |c: Cell| Action::ALL.iter().find(|&&a| grid.step(from, a) == Some(c)).map_or(0.0, |a| p[a.index()]);
            let weights: Vec<f32> = candidates.iter().map(|&c| prob(c)).collect();
            let mut idx: Vec<usize> = (0..candidates.len()).collect();
            match self.order {
                Some(PolicyOrder::Blend(w)) => {
                    // Zero probability (banned, or into a wall) costs +inf: last, by distance.
                    let cost = |i: usize| dist(candidates[i]) as f32 - w * weights[i].ln();
                    idx.sort_by(|&x, &y| cost(x).total_cmp(&cost(y)));
                }
                // Rank starts from the ties order; `rerank` has its say after PIBT's rules.
                Some(PolicyOrder::Ties | PolicyOrder::Rank(_)) => {
                    // Already sorted by distance; a stable sort by (distance,
                    // more probable first) keeps the distance order.
                    let d = |i: usize| dist(candidates[i]);
                    idx.sort_by(|&x, &y| d(x).cmp(&d(y)).then(weights[y].total_cmp(&weights[x])));
                }
                Some(PolicyOrder::Sample) | None if self.greedy => {
                    idx.sort_by(|&x, &y| weights[y].total_cmp(&weights[x]));
                }
                Some(PolicyOrder::Sample) | None => plackett_luce(&weights, &mut idx, &mut *self.rng),
            }
            let ordered: Vec<Cell> = idx.iter().map(|&i| candidates[i]).collect();
            candidates.copy_from_slice(&ordered);
        }
        self.first_choice[agent] = candidates.first().copied();
    }

    /// Agents without a policy row are ordered by distance alone, so PIBT may
    /// break their ties towards free cells (and away from robots parked on
    /// their goals), as it does in the `pibt` solver and in LaCAM.
    /// With the `ties` order PIBT's own tie rules come first for every agent
    /// (a parked robot, the guide path, a free cell): the policy then picks
    /// among the cells those rules leave equal (the sort is stable).
    fn ties_by_occupancy(&self, agent: usize) -> bool {
        self.probs[agent].is_none() || matches!(self.order, Some(PolicyOrder::Ties | PolicyOrder::Rank(_)))
    }

    /// With the `rank` order: each cell's place in PIBT's order minus
    /// w · ln p; cells the policy gives no chance (banned, into a wall) keep
    /// their places behind the others.
    fn rerank(&mut self, targets: &dyn Targets, agent: usize, from: Cell, candidates: &mut Vec<Cell>) {
        let (Some(PolicyOrder::Rank(w)), Some(p)) = (self.order, self.probs[agent]) else { return };
        let grid = targets.grid();
        let prob = |c: Cell| Action::ALL.iter().find(|&&a| grid.step(from, a) == Some(c)).map_or(0.0, |a| p[a.index()]);
        let cost = |(place, &c): (usize, &Cell)| match prob(c) {
            q if q > 0.0 => place as f32 - w * q.ln(),
            _ => f32::INFINITY,
        };
        let mut ranked: Vec<(f32, Cell)> = candidates.iter().enumerate().map(|x| (cost(x), *x.1)).collect();
        // A stable sort: equal costs (and the infinite ones) keep PIBT's order.
        ranked.sort_by(|x, y| x.0.total_cmp(&y.0));
        candidates.iter_mut().zip(&ranked).for_each(|(c, r)| *c = r.1);
        self.first_choice[agent] = candidates.first().copied();
    }

    fn guidance(&self) -> Option<&dyn Guides> {
        self.guidance
    }
}

/// Reorders `idx` as a draw without replacement, each step picking among the
/// remaining items with probability proportional to its weight; items of
/// weight 0 keep their order at the end.
fn plackett_luce(weights: &[f32], idx: &mut [usize], rng: &mut impl Rng) {
    for k in 0..idx.len() {
        let total: f32 = idx[k..].iter().map(|&i| weights[i]).sum();
        if total <= 0.0 {
            // Only zero weights left: a stable move of the positive ones is done.
            break;
        }
        let mut u = rng.random::<f32>() * total;
        let mut pick = k;
        for (j, &i) in idx.iter().enumerate().skip(k) {
            if weights[i] <= 0.0 {
                continue;
            }
            pick = j;
            if u < weights[i] {
                break;
            }
            u -= weights[i];
        }
        idx[k..=pick].rotate_right(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn plackett_luce_follows_the_weights_and_keeps_zeros_last() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let weights = [0.0, 0.7, 0.3, 0.0];
        let mut firsts = [0usize; 4];
        for _ in 0..2000 {
            let mut idx = [0, 1, 2, 3];
            plackett_luce(&weights, &mut idx, &mut rng);
            assert_eq!(&idx[2..], &[0, 3], "zero weights stay behind, in order");
            firsts[idx[0]] += 1;
        }
        assert!((1250..1550).contains(&firsts[1]), "{firsts:?}");
        assert_eq!(firsts[1] + firsts[2], 2000);
    }

    /// An agent in the middle of an open 3x3 map, goal in the top-right
    /// corner: up and right are equally short. The policy prefers left (a
    /// longer way), then right.
    fn order_with(order: PolicyOrder) -> Vec<Cell> {
        let grid = std::sync::Arc::new(crate::core::Grid::new(3, 3, vec![true; 9]).unwrap());
        let at = crate::core::Coord::new(1, 1);
        let instance = crate::core::Instance::new(grid, &[(at, crate::core::Coord::new(2, 0))]).unwrap();
        let from = instance.starts()[0];
        let mut p = [0.0f32; Action::COUNT];
        p[Action::Left.index()] = 0.6;
        p[Action::Right.index()] = 0.3;
        p[Action::Up.index()] = 0.05;
        p[Action::Down.index()] = 0.03;
        p[Action::Stay.index()] = 0.02;
        let probs = [Some(p)];
        let mut first = [None];
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut pref = PolicyPreference {
            probs: &probs,
            greedy: false,
            order: Some(order),
            rng: &mut rng,
            first_choice: &mut first,
            guidance: None,
        };
        let mut candidates: Vec<Cell> = instance.grid().neighbors(from).chain([from]).collect();
        crate::solvers::preference::Preference::order(&mut pref, &instance, 0, from, &mut candidates);
        // PIBT's tie rules find nothing to change on this empty map; then the
        // preference has its last say.
        crate::solvers::preference::Preference::rerank(&mut pref, &instance, 0, from, &mut candidates);
        candidates
    }

    #[test]
    fn ties_order_keeps_the_distance_order_and_lets_the_policy_pick_among_equals() {
        let g = crate::core::Grid::new(3, 3, vec![true; 9]).unwrap();
        let cell = |x, y| g.cell(crate::core::Coord::new(x, y)).unwrap();
        let (up, right, left, down, here) = (cell(1, 0), cell(2, 1), cell(0, 1), cell(1, 2), cell(1, 1));
        let ties = order_with(PolicyOrder::Ties);
        // Right and up are one step shorter; the policy prefers right.
        assert_eq!(&ties[..2], &[right, up]);
        // Staying is the middle distance; left and down are the longest,
        // the policy ordering them too (left 0.6 before down 0.03).
        assert_eq!(&ties[2..], &[here, left, down]);
        // A heavy blend lets the policy's favourite (left) go first.
        assert_eq!(order_with(PolicyOrder::Blend(10.0))[0], left);
    }

    #[test]
    fn rank_order_lets_the_policy_overtake_pibts_order_only_where_it_is_sure() {
        let g = crate::core::Grid::new(3, 3, vec![true; 9]).unwrap();
        let cell = |x, y| g.cell(crate::core::Coord::new(x, y)).unwrap();
        let (up, right, left, down, here) = (cell(1, 0), cell(2, 1), cell(0, 1), cell(1, 2), cell(1, 1));
        // PIBT's order is right, up, here, left, down (as `ties`). At w = 1
        // a place is worth a factor e: left (0.6) overtakes up (0.05) and
        // staying (0.02), not right (0.3, one place ahead, half as likely).
        assert_eq!(order_with(PolicyOrder::Rank(1.0)), vec![right, left, up, here, down]);
        // At w = 10 the policy's order all but decides.
        assert_eq!(order_with(PolicyOrder::Rank(10.0)), vec![left, right, up, down, here]);
    }
}
