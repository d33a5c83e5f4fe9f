//! Space-utilisation guidance (the idea behind LaCAM3's lower sum of costs,
//! "Engineering LaCAM*", AAMAS 2024, after Han and Yu's space-utilisation
//! optimisation), re-derived here. Each robot gets a guide path that meets the
//! others' guide paths as little as possible, so that robots spread over
//! parallel aisles instead of queueing in one and go round cells where
//! another robot is already parked on its goal. A guide may be up to
//! [`MARGIN`] steps longer than a shortest path: a robot pushed off its goal
//! pays for the whole time since it arrived, so a two-step detour round it is
//! usually the cheaper plan. PIBT tries the guide's next cell first while the
//! robot is on its guide and on time.
//!
//! A guide path has no waits, so a robot planned to be on its `t`-th cell at
//! time `t`: meetings are counted in space-time from that (the same cell at
//! the same time, the same edge crossed in opposite directions at the same
//! time, a cell entered after its owner has parked there for good).

use crate::core::{Cell, Instance};
use crate::solvers::budget::{Budget, Exhausted};
use crate::solvers::cell_search::CellSearch;
use crate::solvers::guides::{Follow, Guides};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::cmp::Reverse;
use std::collections::HashMap;

/// A parked robot pushed off its goal pays for the whole time since it
/// arrived, so passing its cell weighs more than meeting a moving robot
/// (chosen on generated 80×80 maps, for the shortest-path guides before the
/// margin came).
const PARKED_WEIGHT: u32 = 4;

/// How many steps longer than its shortest path a guide path may be (0: the
/// shortest-path guides of before). Chosen among 0, 4 and 8 on generated
/// scenarios (BENCHMARKS.md, "Guides that may detour, and refinement"): 8 costs the fewest
/// robot-steps on both warehouse maps and on random 80×80 maps, 0 on the
/// room map (by 1–4 %).
pub const MARGIN: u32 = 8;

/// How many steps behind its guide's schedule an agent may run and still
/// take the guide's next cell first. A later agent's guide was planned
/// against where the others would have been, so it goes by distance again
/// (the guide only breaks ties); this also lets the most urgent agent make
/// PIBT's progress towards its goal (chosen among 2, 5 and 10 on generated
/// scenarios, BENCHMARKS.md "Guides that may detour, and refinement").
const GUIDE_LATENESS: u32 = 2;

/// One guide path per agent (from its start to its goal, one cell per step).
pub struct Guidance {
    paths: Vec<Vec<Cell>>,
    /// Per agent, (cell, next cell on its guide path, planned time there),
    /// sorted by cell: a guide path visits a cell at most once, so a robot's
    /// place on its guide is found from its cell alone, however late it runs.
    next: Vec<Vec<(Cell, Cell, u32)>>,
}

impl Guidance {
    /// Guide paths from `from` with the default [`MARGIN`]; see [`Guidance::spread_within`].
    pub fn spread(instance: &Instance, from: &[Cell], rounds: usize, budget: &Budget) -> Result<Guidance, Exhausted> {
        Guidance::spread_within(instance, from, rounds, MARGIN, budget)
    }

    /// Guide paths from `from`, each at most `margin` steps longer than the
    /// robot's shortest path. The first round plans the robots one by one
    /// against those planned before; each later round re-plans every robot
    /// against all the others, in a seeded random order, while the meetings
    /// keep falling, for at most `rounds` rounds. When the budget runs out the
    /// best complete round is kept; it is an error only before the first
    /// round is complete.
    pub fn spread_within(
        instance: &Instance,
        from: &[Cell],
        rounds: usize,
        margin: u32,
        budget: &Budget,
    ) -> Result<Guidance, Exhausted> {
        let n = from.len();
        let mut table = Table::new(instance.grid().num_cells());
        let mut search = Search::new(instance.grid().num_cells());
        let mut rng = ChaCha8Rng::seed_from_u64(0x05CA_77E2);
        let mut paths: Vec<Vec<Cell>> = Vec::with_capacity(n);
        for a in 0..n {
            budget.check()?;
            paths.push(search.path(instance, a, from[a], margin, &table));
            table.enrol(&paths[a], true);
        }
        let mut best = (table.meetings(instance, &paths), paths.clone());
        let mut order: Vec<usize> = (0..n).collect();
        for _ in 1..rounds {
            if best.0 == 0 {
                break;
            }
            order.shuffle(&mut rng);
            for &a in &order {
                if budget.check().is_err() {
                    return Ok(Guidance::from_paths(best.1));
                }
                table.enrol(&paths[a], false);
                paths[a] = search.path(instance, a, from[a], margin, &table);
                table.enrol(&paths[a], true);
            }
            let meetings = table.meetings(instance, &paths);
            if meetings >= best.0 {
                break;
            }
            best = (meetings, paths.clone());
        }
        Ok(Guidance::from_paths(best.1))
    }

    fn from_paths(paths: Vec<Vec<Cell>>) -> Guidance {
        let next = paths
            .iter()
            .map(|p| {
                let mut steps: Vec<(Cell, Cell, u32)> =
                    p.windows(2).enumerate().map(|(t, w)| (w[0], w[1], t as u32)).collect();
                steps.sort_by_key(|&(c, _, _)| c.0);
                steps
            })
            .collect();
        Guidance { paths, next }
    }

    /// `agent`'s guide path, from its start to its goal.
    pub fn path(&self, agent: usize) -> &[Cell] {
        &self.paths[agent]
    }

    /// The guide's next cell for `agent` standing on `at`, and the time the
    /// guide planned it to stand there, if `at` lies on its guide path.
    pub fn next(&self, agent: usize, at: Cell) -> Option<(Cell, u32)> {
        let steps = &self.next[agent];
        steps.binary_search_by_key(&at.0, |&(c, _, _)| c.0).ok().map(|k| (steps[k].1, steps[k].2))
    }
}

/// An agent on its guide and on time (`elapsed` within [`GUIDE_LATENESS`]
/// of the time its guide planned it there) takes the guide's next cell
/// first; a late one only among equally short ways.
impl Guides for Guidance {
    fn guide(&self, agent: usize, at: Cell, elapsed: f64) -> Option<(Cell, Follow)> {
        let (next, planned) = self.next(agent, at)?;
        let on_time = elapsed <= f64::from(planned + GUIDE_LATENESS);
        Some((next, if on_time { Follow::First } else { Follow::Ties }))
    }
}

/// Space-time use of the guide paths enrolled so far.
struct Table {
    /// (cell, time) -> robots there.
    vertex: HashMap<(u32, u32), u32>,
    /// (from, to, time of leaving) -> robots crossing.
    edge: HashMap<(u32, u32, u32), u32>,
    /// Per cell, the times robots pass it without stopping (so that a robot
    /// parking there is charged for everyone who passes later).
    passes: Vec<Vec<u32>>,
    /// Per goal cell, when its owner parks there for good (u32::MAX: not
    /// enrolled, or nobody's goal).
    parked_from: Vec<u32>,
}

impl Table {
    fn new(cells: usize) -> Table {
        Table {
            vertex: HashMap::new(),
            edge: HashMap::new(),
            passes: vec![Vec::new(); cells],
            parked_from: vec![u32::MAX; cells],
        }
    }

    /// Adds `path` (`add`) or takes it out again.
    fn enrol(&mut self, path: &[Cell], add: bool) {
        let count = |c: &mut u32| {
            if add {
                *c += 1
            } else {
                *c = c.saturating_sub(1)
            }
        };
        let Some((&end, way)) = path.split_last() else { return };
        for (t, c) in path.iter().enumerate() {
            count(self.vertex.entry((c.0, t as u32)).or_default());
        }
        for (t, c) in way.iter().enumerate() {
            let passes = &mut self.passes[c.index()];
            if add {
                passes.push(t as u32);
            } else if let Some(k) = passes.iter().position(|&x| x == t as u32) {
                passes.swap_remove(k);
            }
        }
        for (t, w) in path.windows(2).enumerate() {
            count(self.edge.entry((w[0].0, w[1].0, t as u32)).or_default());
        }
        self.parked_from[end.index()] = if add { way.len() as u32 } else { u32::MAX };
    }

    /// Meetings of a move `from` -> `to` leaving at `t` with the enrolled
    /// paths; `parks`: `to` is the mover's goal, where it stays.
    fn cost(&self, from: Cell, to: Cell, t: u32, parks: bool) -> u32 {
        let vertex = self.vertex.get(&(to.0, t + 1)).copied().unwrap_or(0);
        let head_on = self.edge.get(&(to.0, from.0, t)).copied().unwrap_or(0);
        let parked = if parks {
            self.passes[to.index()].iter().filter(|&&x| x > t + 1).count() as u32
        } else {
            u32::from(t + 1 >= self.parked_from[to.index()])
        };
        vertex + head_on + PARKED_WEIGHT * parked
    }

    /// All meetings of the enrolled `paths` (each path counted against the
    /// others; its own presence taken out).
    fn meetings(&self, instance: &Instance, paths: &[Vec<Cell>]) -> u64 {
        let goals = instance.goals();
        let own = |a: usize, w: &[Cell], t: usize| {
            let cost = self.cost(w[0], w[1], t as u32, w[1] == goals[a]);
            u64::from(cost.saturating_sub(1))
        };
        paths.iter().enumerate().map(|(a, p)| p.windows(2).enumerate().map(|(t, w)| own(a, w, t)).sum::<u64>()).sum()
    }
}

/// An open node's rank, lowest first: (meetings, f = steps + distance left,
/// deeper first, node).
type OpenKey = (u32, u32, Reverse<u32>, u32);

/// The guide search: steps from the start as each node's payload.
struct Search(CellSearch<u32, OpenKey>);

impl Search {
    fn new(cells: usize) -> Search {
        Search(CellSearch::new(cells))
    }

    /// The path from `start` to `agent`'s goal, at most `margin` steps
    /// longer than the shortest, with the fewest meetings, the shortest among
    /// those. Each cell is closed at its first expansion, so the path visits
    /// a cell once (the time at a cell is then that of the way found first:
    /// a guide, not an optimum).
    fn path(&mut self, instance: &Instance, agent: usize, start: Cell, margin: u32, table: &Table) -> Vec<Cell> {
        let dist = instance.distances().of_agent(agent);
        let goal = instance.goals()[agent];
        if dist[start.index()] == u32::MAX {
            return vec![start];
        }
        let bound = dist[start.index()] + margin;
        let search = &mut self.0;
        search.begin(start, 0, |id| (0, dist[start.index()], Reverse(0), id));
        while let Some((meetings, _, _, id)) = search.pop() {
            let (v, g) = (search.node(id).cell, search.node(id).data);
            if !search.close(v) {
                continue;
            }
            if v == goal {
                return search.walk_back(id);
            }
            for u in instance.grid().neighbors(v) {
                let left = dist[u.index()];
                if search.is_closed(u) || left == u32::MAX || g + 1 + left > bound {
                    continue;
                }
                let m = meetings + table.cost(v, u, g, u == goal);
                search.push(u, id, g + 1, |n| (m, g + 1 + left, Reverse(g + 1), n));
            }
        }
        unreachable!("a shortest path lies within the bound")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::formats::map::parse_map;
    use crate::core::Coord;
    use std::sync::Arc;

    type Xy = (i32, i32);

    fn instance(text: &str, pairs: &[(Xy, Xy)]) -> Instance {
        let g = Arc::new(parse_map(text).unwrap());
        let c = |(x, y)| Coord::new(x, y);
        let pairs: Vec<_> = pairs.iter().map(|&(s, t)| (c(s), c(t))).collect();
        Instance::new(g, &pairs).unwrap()
    }

    fn assert_walks(inst: &Instance, guidance: &Guidance, margin: u32) {
        for (a, path) in guidance.paths.iter().enumerate() {
            assert_eq!(path.first(), Some(&inst.starts()[a]));
            assert_eq!(path.last(), Some(&inst.goals()[a]));
            assert!(path.len() as u32 - 1 <= inst.distances().get(a, inst.starts()[a]) + margin, "too long");
            for w in path.windows(2) {
                assert!(inst.grid().neighbors(w[0]).any(|n| n == w[1]), "not a move");
            }
        }
    }

    #[test]
    fn shortest_guides_avoid_head_on_meetings() {
        // Two robots crossing an open 5×5 room in opposite directions along
        // the same row: with no margin the guides are shortest and do not
        // meet head-on.
        let text = "type octile\nheight 5\nwidth 5\nmap\n.....\n.....\n.....\n.....\n.....\n";
        let inst = instance(text, &[((0, 2), (4, 3)), ((4, 2), (0, 3))]);
        let guidance = Guidance::spread_within(&inst, inst.starts(), 3, 0, &Budget::seconds(10.0)).unwrap();
        assert_walks(&inst, &guidance, 0);
        let (p, q) = (&guidance.paths[0], &guidance.paths[1]);
        let meets = (0..p.len().min(q.len())).filter(|&t| p[t] == q[t]).count();
        let crosses = (0..p.len().min(q.len()) - 1).filter(|&t| p[t] == q[t + 1] && p[t + 1] == q[t]).count();
        assert_eq!((meets, crosses), (0, 0));
        // `next` follows the path and gives up off it.
        assert_eq!(guidance.next(0, p[1]), Some((p[2], 1)));
        assert_eq!(guidance.next(0, inst.goals()[0]), None);
    }

    #[test]
    fn a_guide_detours_round_a_parked_robot() {
        // A two-lane corridor: robot 1 parks at once on (2, 0); robot 0 runs
        // along row 0 from (0, 0) to (5, 0). Its shortest way passes robot
        // 1's goal after it parked; with a margin of 2 it takes the other lane.
        let text = "type octile\nheight 2\nwidth 6\nmap\n......\n......\n";
        let inst = instance(text, &[((0, 0), (5, 0)), ((2, 0), (2, 0))]);
        let parked = inst.goals()[1];
        let shortest = Guidance::spread_within(&inst, inst.starts(), 3, 0, &Budget::seconds(10.0)).unwrap();
        assert!(shortest.paths[0].contains(&parked));
        let detour = Guidance::spread_within(&inst, inst.starts(), 3, 2, &Budget::seconds(10.0)).unwrap();
        assert_walks(&inst, &detour, 2);
        assert!(!detour.paths[0].contains(&parked), "{:?}", detour.paths[0]);
        assert_eq!(detour.paths[0].len(), 8, "a detour of two steps");
    }

    #[test]
    fn a_spent_budget_stops_the_spreading() {
        let text = "type octile\nheight 5\nwidth 5\nmap\n.....\n.....\n.....\n.....\n.....\n";
        let inst = instance(text, &[((0, 2), (4, 3)), ((4, 2), (0, 3))]);
        let past = Budget::until(std::time::Instant::now());
        assert_eq!(Guidance::spread(&inst, inst.starts(), 1, &past).err(), Some(Exhausted::Time));
    }
}
