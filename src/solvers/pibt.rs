//! PIBT: Priority Inheritance with Backtracking (Okumura et al., AIJ 2022),
//! written from the paper.
//!
//! One call of [`Pibt::step`] moves every agent by one time step: agents are
//! visited from highest priority down; each takes its most preferred free cell,
//! and an agent standing on that cell inherits the priority and must move out of
//! the way first (recursively), or the choice is backtracked. The result has no
//! vertex and no swap conflicts by construction.
//!
//! Preferences are pluggable ([`Preference`]): the classic one orders cells by
//! distance to goal; the learned planner's shield orders them by the policy's
//! action probabilities. Priorities rise each step an agent is not on its goal
//! and drop back to their fractional part when it arrives, so a blocked agent
//! eventually outranks everyone (the reachability argument of the paper).

use crate::core::distance::Targets;
use crate::core::motion::Heading;
use crate::core::{Cell, Instance, Solution};
use crate::solvers::budget::{Budget, Exhausted};
use crate::solvers::corridor;
use crate::solvers::guides::Follow;
use crate::solvers::preference::{DistancePreference, Preference};
use crate::solvers::{configurations_to_solution, Configurations};
use thiserror::Error;

const NONE: u32 = u32::MAX;

/// Rotation model: what staying costs beyond the best move, in steps. At 0
/// a stay ties the best move and wins wherever that cell is taken, and a
/// crowded floor jams (BENCHMARKS.md, "Figures behind constants").
const STAY_EXTRA: u32 = 1;

/// How far along a corridor [`Pibt::swaps_with`] looks for its dead end.
const DEAD_END_WALK: usize = 64;

/// PIBT's per-problem state: priorities and occupancy scratch buffers.
pub struct Pibt<'a> {
    targets: &'a dyn Targets,
    priorities: Vec<f64>,
    /// Agent standing on each cell now, or NONE.
    occupied_now: Vec<u32>,
    /// Agent that reserved each cell for the next step, or NONE.
    occupied_next: Vec<u32>,
    next: Vec<Cell>,
    decided: Vec<bool>,
    /// Cells reserved during the current step, to reset in O(agents).
    reserved: Vec<Cell>,
    /// How often the swap technique fired (a counter for reports).
    swaps: usize,
    candidates: Vec<Vec<Cell>>,
    /// The swap operation (on by default; off reproduces plain PIBT).
    use_swap: bool,
    /// Break distance ties towards free cells (on by default).
    free_ties: bool,
    /// In the rotation model, the way each agent faces: a cell costs its
    /// distance plus the quarter turns before the agent could move there.
    /// None: the grid model.
    facing: Option<&'a [Heading]>,
}

impl<'a> Pibt<'a> {
    pub fn new(instance: &'a Instance) -> Self {
        Pibt::over(instance, instance.starts())
    }

    /// PIBT towards `targets`' goals, its agents now on `from`.
    pub fn over(targets: &'a dyn Targets, from: &[Cell]) -> Self {
        let n = from.len();
        let cells = targets.grid().num_cells();
        // Initial priorities: a small tie-breaker favouring agents with farther goals.
        let priorities = (0..n).map(|a| targets.cost_to_go(a, from[a]) as f64 / (cells as f64 + 1.0)).collect();
        Pibt {
            targets,
            priorities,
            occupied_now: vec![NONE; cells],
            occupied_next: vec![NONE; cells],
            next: vec![Cell(0); n],
            decided: vec![false; n],
            reserved: Vec::with_capacity(2 * n),
            swaps: 0,
            candidates: vec![Vec::with_capacity(5); n],
            use_swap: true,
            free_ties: true,
            facing: None,
        }
    }

    /// The rotation model: a cell costs the quarter turns before the agent
    /// could move there, the move and its distance (the caller makes the
    /// turns). The swap then backs away only from a robot in a dead end
    /// ([`Pibt::swaps_with`]).
    pub fn set_facing(&mut self, facing: &'a [Heading]) {
        self.facing = Some(facing);
    }

    /// Switches breaking distance ties towards free cells on or off.
    pub fn with_free_ties(mut self, on: bool) -> Self {
        self.free_ties = on;
        self
    }

    /// Switches the swap operation on or off (plain PIBT).
    pub fn with_swap(mut self, on: bool) -> Self {
        self.use_swap = on;
        self
    }

    pub fn priorities(&self) -> &[f64] {
        &self.priorities
    }

    pub fn swaps(&self) -> usize {
        self.swaps
    }

    pub fn set_priorities(&mut self, priorities: &[f64]) {
        self.priorities.copy_from_slice(priorities);
    }

    /// Priorities after an agent moves to `at`: +1 while away from its goal,
    /// back to the fractional tie-breaker on arrival.
    pub fn update_priorities(&mut self, at: &[Cell]) {
        for (a, &c) in at.iter().enumerate() {
            if c == self.targets.goals()[a] {
                self.priorities[a] = self.priorities[a].fract();
            } else {
                self.priorities[a] += 1.0;
            }
        }
    }

    /// Computes the next configuration from `current`. `fixed` pins agents to
    /// given next cells (LaCAM's constraints). Agents are planned in `order`
    /// (highest priority first). Returns None when the pinned moves collide or
    /// leave some agent no legal move; without pins it always succeeds.
    pub fn step(
        &mut self,
        current: &[Cell],
        order: &[usize],
        fixed: &[(usize, Cell)],
        preference: &mut dyn Preference,
    ) -> Option<Vec<Cell>> {
        for (a, &c) in current.iter().enumerate() {
            self.occupied_now[c.index()] = a as u32;
            self.decided[a] = false;
        }
        let ok = self.pin(current, fixed)
            && order.iter().all(|&a| self.decided[a] || self.plan(a, None, current, preference));
        let result = ok.then(|| self.next.clone());
        for &c in current {
            self.occupied_now[c.index()] = NONE;
        }
        for c in self.reserved.drain(..) {
            self.occupied_next[c.index()] = NONE;
        }
        result
    }

    /// The rotation model's step: each `held` agent keeps the neighbour it
    /// set out for (reserved before anyone is planned, and not planned
    /// again), the rest are planned in `order`. An agent that can go
    /// nowhere stays, even on a held cell: the turn step
    /// ([`crate::solvers::rotation::Turner`]) then cancels the move onto it.
    pub fn step_holding(
        &mut self,
        current: &[Cell],
        order: &[usize],
        held: &[(usize, Cell)],
        preference: &mut dyn Preference,
    ) -> Vec<Cell> {
        for (a, &c) in current.iter().enumerate() {
            self.occupied_now[c.index()] = a as u32;
            self.decided[a] = false;
        }
        for &(a, c) in held {
            if !self.decided[a] && self.occupied_next[c.index()] == NONE && !self.would_swap(a, c, current) {
                self.reserve(a, c);
            }
        }
        for &a in order {
            if !self.decided[a] {
                self.plan(a, None, current, preference);
            }
        }
        for &c in current {
            self.occupied_now[c.index()] = NONE;
        }
        for c in self.reserved.drain(..) {
            self.occupied_next[c.index()] = NONE;
        }
        self.next.clone()
    }

    /// Applies pinned moves; false if one is not a legal move or two collide.
    fn pin(&mut self, current: &[Cell], fixed: &[(usize, Cell)]) -> bool {
        for &(a, c) in fixed {
            let legal = c == current[a] || self.targets.grid().neighbors(current[a]).any(|n| n == c);
            if !legal || self.decided[a] || self.occupied_next[c.index()] != NONE || self.would_swap(a, c, current) {
                return false;
            }
            self.reserve(a, c);
        }
        true
    }

    /// Moving `a` to `v` swaps with the agent standing on `v` if that one has
    /// already decided to move to `a`'s cell.
    fn would_swap(&self, a: usize, v: Cell, current: &[Cell]) -> bool {
        let j = self.occupied_now[v.index()];
        j != NONE && j as usize != a && self.decided[j as usize] && self.next[j as usize] == current[a]
    }

    fn reserve(&mut self, a: usize, v: Cell) {
        self.next[a] = v;
        self.decided[a] = true;
        self.occupied_next[v.index()] = a as u32;
        self.reserved.push(v);
    }

    /// PIBT's recursive function: agent `a` takes its most preferred cell that is
    /// neither reserved nor a swap, pushing whoever stands there (priority
    /// inheritance); if the pushed agent cannot move, try the next cell. With no
    /// cell left, `a` stays, reclaiming its own cell from whoever pushed it, and
    /// reports failure so the pusher backtracks. `pusher` is the agent whose
    /// move into `a`'s cell started this call, if any.
    fn plan(&mut self, a: usize, pusher: Option<usize>, current: &[Cell], preference: &mut dyn Preference) -> bool {
        let mut candidates = std::mem::take(&mut self.candidates[a]);
        candidates.clear();
        candidates.extend(self.targets.grid().neighbors(current[a]));
        candidates.push(current[a]);
        preference.order(self.targets, a, current[a], &mut candidates);
        let here = current[a];
        if self.free_ties && preference.ties_by_occupancy(a) {
            let targets = self.targets;
            let dist = |c: Cell| targets.cost_to_go(a, c);
            let occupant = |c: Cell| Some(self.occupied_now[c.index()]).filter(|&k| k != NONE && c != here);
            // A robot parked on its goal pays for the whole time since it
            // arrived if pushed off: among equally short ways, avoid it first.
            let parked = |c: Cell| occupant(c).is_some_and(|k| targets.goals()[k as usize] == c);
            // Steps since the agent last left its goal (its priority's
            // whole part).
            let guide = preference.guidance().and_then(|g| g.guide(a, here, self.priorities[a].trunc()));
            let next = guide.map(|(c, _)| c);
            let off_guide = |c: Cell| next != Some(c);
            // Rotation model: quarter turns before the agent could move to `c`.
            let turns = |c: Cell| match self.facing {
                Some(facing) => Heading::between(targets.grid(), here, c).map_or(0, |h| facing[a].turns_to(h)),
                None => 0,
            };
            // How far from its goal taking `c` leaves the agent. In the grid
            // model, `c`'s distance. In the rotation model, the steps to turn
            // to `c`, move and go on from there; and staying costs a step
            // more than the best of those. (Valued at its cell's distance, a
            // stay beat turning round to a neighbour one step nearer, and
            // two robots meeting head-on, each with its guide through the
            // other, stayed put for good.)
            let best_move = self.facing.and_then(|_| {
                targets.grid().neighbors(here).map(|n| turns(n).saturating_add(1).saturating_add(dist(n))).min()
            });
            let ahead = |c: Cell| match (self.facing, c == here) {
                (None, _) => dist(c),
                (Some(_), false) => turns(c).saturating_add(1).saturating_add(dist(c)),
                (Some(_), true) if dist(here) == 0 => 0,
                (Some(_), true) => best_move.map_or(dist(here), |m| m.saturating_add(STAY_EXTRA)),
            };
            let leads = match guide {
                Some((_, Follow::First)) => true,
                Some((c, Follow::FirstIfFree)) => occupant(c).is_none(),
                Some((_, Follow::Ties)) | None => false,
            };
            if leads {
                // On its guide and on time: the guide's next cell first, even
                // where it is a step longer (the guide goes round a parked
                // robot or a crowd), then PIBT's distance order.
                candidates.sort_by_key(|&c| (off_guide(c), dist(c), turns(c), parked(c), occupant(c).is_some()));
            } else {
                candidates.sort_by_key(|&c| (ahead(c), parked(c), off_guide(c), occupant(c).is_some()));
            }
        }
        preference.rerank(self.targets, a, here, &mut candidates);
        let partner = if self.use_swap { self.swap_partner(a, candidates[0], current) } else { None };
        if partner.is_some() {
            self.swaps += 1;
            // Back away, least preferred cell first, pulling the partner after.
            candidates.reverse();
            if self.facing.is_some() {
                // In the rotation model staying ranks just after the best
                // move, so reversed it would come before the ways back and
                // back nobody away: it goes just before the partner's cell.
                if let Some(at) = candidates.iter().position(|&c| c == here) {
                    let stay = candidates.remove(at);
                    let last = candidates.len().saturating_sub(1);
                    candidates.insert(last, stay);
                }
            }
        } else if let Some(p) = pusher.filter(|_| self.use_swap) {
            self.yield_to_pusher(a, p, current, &mut candidates);
        }
        let mut secured = false;
        // The partner's cell comes last in the reversed order: reaching it
        // means backing away failed (e.g. the pusher stands behind `a`), and
        // `a` pushes the partner after all, as plain PIBT would.
        let mut pulling = partner;
        for &v in &candidates {
            if self.occupied_next[v.index()] != NONE || self.would_swap(a, v, current) {
                continue;
            }
            if pulling.is_some_and(|j| current[j] == v) {
                pulling = None;
            }
            self.reserve(a, v);
            let k = self.occupied_now[v.index()];
            if k != NONE
                && k as usize != a
                && !self.decided[k as usize]
                && !self.plan(k as usize, Some(a), current, preference)
            {
                continue;
            }
            secured = true;
            break;
        }
        self.candidates[a] = candidates;
        if !secured {
            self.reserve(a, here);
        }
        if let Some(j) = pulling {
            // Pull the partner into the cell `a` left.
            if secured && self.next[a] != here && !self.decided[j] && self.occupied_next[here.index()] == NONE {
                self.reserve(j, here);
            }
        }
        secured
    }

    /// The swap's trigger: `a`'s favourite cell `best` holds an undecided agent
    /// `j`, pushing `j` along the corridor is futile (it cannot step aside
    /// before `a` stops, so it would have to come back past `a`), and backing
    /// away pulls `j` to a branch where they can pass. Returns `j` then.
    fn swap_partner(&self, a: usize, best: Cell, current: &[Cell]) -> Option<usize> {
        let here = current[a];
        if best == here {
            return None;
        }
        let j = self.occupied_now[best.index()];
        if j == NONE || self.decided[j as usize] {
            return None;
        }
        let j = j as usize;
        let occupant = &self.occupied_now;
        let futile = corridor::push_is_futile(self.targets, occupant, a, j, here, best);
        let pulls = futile && corridor::pull_reaches_branch(self.targets, occupant, here, best);
        (pulls && self.swaps_with(here, best)).then_some(j)
    }

    /// Whether the swap may back away, from `here`, from a robot standing on
    /// `cell`. In the grid model always. In the rotation model only from a
    /// dead end (a corridor from `cell`, away from `here`, that ends without
    /// a branch), which the robot in it can leave no other way: backing
    /// away takes a half turn first, and elsewhere two robots then turned
    /// round again and again (a generated 2 000-robot warehouse over 1 000
    /// steps: 8 stuck for good, none with the swap off), while with the swap
    /// off robots in dead ends never got out (generated random floors
    /// jammed).
    fn swaps_with(&self, here: Cell, cell: Cell) -> bool {
        if self.facing.is_none() {
            return true;
        }
        let grid = self.targets.grid();
        let (mut behind, mut at) = (here, cell);
        for _ in 0..DEAD_END_WALK {
            let mut on = grid.neighbors(at).filter(|&n| n != behind);
            match (on.next(), on.next()) {
                (None, _) => return true,
                (Some(next), None) => (behind, at) = (at, next),
                _ => return false,
            }
        }
        false
    }

    /// The end of a swap: `a`, pushed by `p`, stands on a branch. Leading `p`
    /// down a corridor where `a` would stop first (its goal on `p`'s way) only
    /// restarts the chase, so such cells go after the side exits.
    fn yield_to_pusher(&self, a: usize, p: usize, current: &[Cell], candidates: &mut [Cell]) {
        let here = current[a];
        if self.targets.grid().neighbors(here).count() < 3 {
            return; // in a corridor there is nowhere else to go
        }
        let dp = |c: Cell| self.targets.cost_to_go(p, c);
        let leads_in_vain = |w: Cell| {
            w != here && dp(w) < dp(here) && corridor::push_is_futile(self.targets, &self.occupied_now, p, a, here, w)
        };
        // A stable partition: cells that do not lead `p` in vain keep their order, first.
        let mut keyed: Vec<(bool, Cell)> = candidates.iter().map(|&w| (leads_in_vain(w), w)).collect();
        keyed.sort_by_key(|&(vain, _)| vain);
        for (slot, (_, w)) in candidates.iter_mut().zip(keyed) {
            *slot = w;
        }
    }

    /// Agents ordered by priority, highest first (ties by index).
    pub fn order(&self) -> Vec<usize> {
        let mut order: Vec<usize> = (0..self.priorities.len()).collect();
        order.sort_by(|&x, &y| self.priorities[y].total_cmp(&self.priorities[x]).then(x.cmp(&y)));
        order
    }
}

#[derive(Debug, Error, PartialEq, Eq)]
pub enum PibtError {
    #[error("PIBT did not bring every agent home within {steps} steps")]
    StepLimit { steps: usize },
    #[error("PIBT stopped after {steps} steps: {why:?}")]
    Exhausted { why: Exhausted, steps: usize },
}

/// PIBT as a solver: step until every agent is on its goal.
pub fn solve(instance: &Instance, max_steps: usize, seed: u64, budget: &Budget) -> Result<Solution, PibtError> {
    solve_from(instance, instance.starts(), max_steps, seed, budget)
        .map(|configs| configurations_to_solution(instance, &configs))
}

/// PIBT from the configuration `from`: the configurations to the goals,
/// `from` first, at most `max_steps` steps.
pub fn solve_from(
    instance: &Instance,
    from: &[Cell],
    max_steps: usize,
    seed: u64,
    budget: &Budget,
) -> Result<Configurations, PibtError> {
    let mut pibt = Pibt::new(instance);
    let mut preference = DistancePreference::new(seed);
    let mut configs = vec![from.to_vec()];
    for step in 0..max_steps {
        let current = configs.last().expect("from pushed");
        if current.as_slice() == instance.goals() {
            break;
        }
        budget.check().map_err(|why| PibtError::Exhausted { why, steps: step })?;
        let order = pibt.order();
        let next = pibt.step(current, &order, &[], &mut preference).expect("no pinned moves, so PIBT cannot fail");
        pibt.update_priorities(&next);
        configs.push(next);
    }
    if configs.last().map(|c| c.as_slice()) != Some(instance.goals()) {
        return Err(PibtError::StepLimit { steps: max_steps });
    }
    Ok(configs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::distance::GoalDistances;
    use crate::core::grid::Grid;
    use crate::core::motion::Pose;
    use crate::solvers::guides::Guides;
    use crate::solvers::rotation::{Commitments, Turner};

    /// Distance order, ties towards free cells, each agent's guide a fixed
    /// next cell.
    struct Guided(Vec<Cell>);

    impl Guides for Guided {
        fn guide(&self, agent: usize, _at: Cell, _elapsed: f64) -> Option<(Cell, Follow)> {
            Some((self.0[agent], Follow::FirstIfFree))
        }
    }

    impl Preference for Guided {
        fn order(&mut self, targets: &dyn Targets, agent: usize, _from: Cell, candidates: &mut Vec<Cell>) {
            candidates.sort_by_key(|&c| targets.cost_to_go(agent, c));
        }
        fn ties_by_occupancy(&self, _agent: usize) -> bool {
            true
        }
        fn guidance(&self) -> Option<&dyn Guides> {
            Some(self)
        }
    }

    /// Two robots face each other in a one-cell corridor (cells 0 to 4,
    /// top to bottom), each guided through the other's cell. Robot 0, on
    /// cell 2 facing south, is nearer its goal (cell 0) the way it came;
    /// robot 1, on cell 3 facing north, wants cell 2. Valued at its cell's
    /// distance, staying beat turning round for robot 0, which was planned
    /// first, and robot 1 could not push it: both stayed for good.
    #[test]
    fn robots_meeting_head_on_in_a_corridor_do_not_stay_put() {
        let grid = Grid::new(1, 5, vec![true; 5]).unwrap();
        let goals = [Cell(0), Cell(0)];
        let targets = GoalDistances::new(&grid, &goals);
        let mut poses = vec![Pose::new(Cell(2), Heading::South), Pose::new(Cell(3), Heading::North)];
        let mut preference = Guided(vec![Cell(3), Cell(2)]);
        let (mut turner, mut held) = (Turner::new(&grid), Commitments::new(2));
        let start = poses.clone();
        let mut moved = false;
        for _ in 0..6 {
            let cells: Vec<Cell> = poses.iter().map(|p| p.cell).collect();
            let facing: Vec<Heading> = poses.iter().map(|p| p.heading).collect();
            let mut pibt = Pibt::over(&targets, &cells);
            pibt.set_priorities(&[2.0, 1.0]);
            pibt.set_facing(&facing);
            let holds = held.held(&grid, &cells).to_vec();
            let chosen = pibt.step_holding(&cells, &[0, 1], &holds, &mut preference);
            let mut next = chosen.clone();
            let mut after = facing.clone();
            turner.commit(&grid, &poses, &mut next, &mut after, |_| None);
            held.record(&cells, &chosen, &next);
            poses = next.iter().zip(&after).map(|(&c, &h)| Pose::new(c, h)).collect();
            moved |= poses != start;
        }
        assert!(moved, "both robots stayed put: {poses:?}");
    }

    /// In the rotation model the swap backs away from robots in a dead end
    /// (which they could leave no other way) and from nowhere else; in the
    /// grid model from anywhere.
    #[test]
    fn the_rotation_swap_backs_away_from_a_dead_end_only() {
        // A row of five (cells 0 to 4) with a dead end hanging below cell 2
        // (cells 7 and 12, 12 at the bottom).
        let mut free = vec![true; 5 * 3];
        for (i, slot) in free.iter_mut().enumerate() {
            *slot = i < 5 || i == 7 || i == 12;
        }
        let grid = Grid::new(5, 3, free).unwrap();
        let (mouth, inside, bottom) = (Cell(2), Cell(7), Cell(12));
        let targets = GoalDistances::new(&grid, &[Cell(0)]);
        let facing = [Heading::South];
        let mut pibt = Pibt::over(&targets, &[mouth]);
        pibt.set_facing(&facing);
        assert!(pibt.swaps_with(mouth, inside), "a robot in the dead end below");
        assert!(pibt.swaps_with(inside, bottom), "and one at its bottom");
        assert!(!pibt.swaps_with(Cell(0), Cell(1)), "cell 1 leads on to a branch");
        let grid_model = Pibt::over(&targets, &[mouth]);
        assert!(grid_model.swaps_with(Cell(0), Cell(1)), "the grid model swaps anywhere");
    }
}
