//! Flow guides, for goals that change (lifelong sessions). Each robot keeps a
//! guide path from where it stands to its goal of the moment, planned
//! against the traffic of every other robot's guide: a step along an aisle
//! costs more for each guide still to cross it the other way (head-on
//! meetings, where PIBT makes one robot back off) and for each guide still
//! to pass the cell it enters (crowding). Opposite streams so settle into
//! different aisles, as one-way lanes do in a real warehouse. The idea is
//! the traffic-flow guidance of Chen et al. ("Traffic Flow Optimisation for
//! Lifelong Multi-Agent Path Finding", AAAI 2024), re-derived here.
//!
//! Unlike the space-utilisation guides of [`crate::solvers::guidance`],
//! which plan from fixed starts to fixed goals in space-time, these carry no
//! times: goals change every few steps, robots run late as soon as they are
//! pushed, and what stays true is which way the traffic in an aisle flows.
//! A guide's edges count as traffic until its robot has crossed them. A
//! robot knocked off its guide, or given a new goal, is queued for a new
//! guide, planned when its driver next allows ([`FlowGuides::replan`]).

use crate::core::distance::Targets;
use crate::core::motion::Heading;
use crate::core::{Cell, Grid};
use crate::solvers::cell_search::CellSearch;
use crate::solvers::guides::{Follow, Guides};
use std::cmp::Reverse;
use std::collections::VecDeque;
use std::time::Instant;

/// How guides weigh traffic, in steps per guide met.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FlowWeights {
    /// Per guide still to cross the same edge the other way.
    pub contraflow: f32,
    /// Per guide still to pass the cell entered.
    pub crowding: f32,
    /// How many steps longer than its shortest path a guide may be.
    pub margin: u32,
    /// Per quarter turn along the guide, where robots turn (the rotation
    /// model, where a turn is a step; [`FlowWeights::for_turning`]).
    pub turn: f32,
}

impl Default for FlowWeights {
    fn default() -> Self {
        FlowWeights { contraflow: 1.0, crowding: 0.1, margin: 8, turn: 1.0 }
    }
}

impl FlowWeights {
    /// The weights for robots that turn (`true`: a quarter turn costs
    /// `turn`) or slide (turns cost nothing).
    pub fn for_turning(self, turning: bool) -> FlowWeights {
        FlowWeights { turn: if turning { self.turn } else { 0.0 }, ..self }
    }
}

/// Costs are integers in 1/SCALE steps, so that a heap orders them exactly.
const SCALE: f32 = 16.0;

/// The most nodes one guide's search expands before it settles for the
/// way down the distance table: a bound on any one robot's share of a step.
const MAX_EXPANSIONS: usize = 20_000;

/// A robot's guide: its cells from where it stood when planned to its goal,
/// and how far along them the robot is.
#[derive(Clone, Debug, Default)]
struct Guide {
    cells: Vec<Cell>,
    at: usize,
}

/// Every robot's guide and the traffic they make.
pub struct FlowGuides {
    guides: Vec<Option<Guide>>,
    traffic: Traffic,
    /// Robots waiting for a guide, oldest first; `queued` marks them.
    due: VecDeque<usize>,
    queued: Vec<bool>,
    search: Search,
    /// Guides planned so far (a counter for reports).
    planned: u64,
}

impl FlowGuides {
    /// No guides yet, for `robots` robots on `grid`.
    pub fn new(grid: &Grid, robots: usize, weights: FlowWeights) -> FlowGuides {
        FlowGuides {
            guides: vec![None; robots],
            traffic: Traffic {
                weights,
                width: grid.width(),
                flow: vec![0; grid.num_cells() * 4],
                load: vec![0; grid.num_cells()],
            },
            due: VecDeque::new(),
            queued: vec![false; robots],
            search: Search::new(grid.num_cells()),
            planned: 0,
        }
    }

    /// Guides planned so far.
    pub fn planned(&self) -> u64 {
        self.planned
    }

    /// Robots waiting for a guide.
    pub fn waiting(&self) -> usize {
        self.due.len()
    }

    /// Drops `robot`'s guide (its goal changed, or it was moved) and queues
    /// it for a new one.
    pub fn retarget(&mut self, robot: usize) {
        self.drop_guide(robot);
        if !self.queued[robot] {
            self.queued[robot] = true;
            self.due.push_back(robot);
        }
    }

    /// Follows every robot along its guide after a step: the edges it
    /// crossed stop counting as traffic, and a robot that left its guide
    /// (pushed, or gave way) is queued for a new one.
    pub fn advance(&mut self, positions: &[Cell]) {
        for (robot, &now) in positions.iter().enumerate() {
            let Some(guide) = self.guides[robot].as_mut() else { continue };
            if guide.cells[guide.at] == now {
                continue;
            }
            if guide.cells.get(guide.at + 1) == Some(&now) {
                self.traffic.unrecord(guide.cells[guide.at], now);
                guide.at += 1;
            } else {
                self.retarget(robot);
            }
        }
    }

    /// Plans guides for queued robots, oldest first, until `by` (every one
    /// when None). A robot on its goal, or whose goal cannot be reached,
    /// gets none and leaves the queue.
    pub fn replan(&mut self, targets: &dyn Targets, positions: &[Cell], by: Option<Instant>) {
        while let Some(&robot) = self.due.front() {
            if by.is_some_and(|by| Instant::now() >= by) {
                return;
            }
            self.due.pop_front();
            // Queued robots hold no guide: `retarget` dropped it.
            self.queued[robot] = false;
            let from = positions[robot];
            if matches!(targets.cost_to_go(robot, from), 0 | u32::MAX) {
                continue;
            }
            let cells = self.search.path(targets, robot, from, &self.traffic);
            for w in cells.windows(2) {
                self.traffic.record(w[0], w[1]);
            }
            self.guides[robot] = Some(Guide { cells, at: 0 });
            self.planned += 1;
        }
    }

    /// The cell `robot`'s guide goes to next from `at`, if `at` is where
    /// the guide has it now.
    pub fn next(&self, robot: usize, at: Cell) -> Option<Cell> {
        let guide = self.guides[robot].as_ref()?;
        (guide.cells[guide.at] == at).then(|| guide.cells.get(guide.at + 1).copied()).flatten()
    }

    /// The rest of `robot`'s guide, from where the robot is on it.
    pub fn path(&self, robot: usize) -> Option<&[Cell]> {
        self.guides[robot].as_ref().map(|g| &g.cells[g.at..])
    }

    fn drop_guide(&mut self, robot: usize) {
        let Some(guide) = self.guides[robot].take() else { return };
        for w in guide.cells[guide.at..].windows(2) {
            self.traffic.unrecord(w[0], w[1]);
        }
    }
}

/// The traffic the guides make.
struct Traffic {
    weights: FlowWeights,
    width: u32,
    /// Per directed edge (`cell * 4 + direction`): guides still to cross it.
    flow: Vec<u32>,
    /// Per cell: guides still to enter it.
    load: Vec<u32>,
}

impl Traffic {
    /// The directed edge `from -> to` (neighbours).
    fn edge(&self, from: Cell, to: Cell) -> usize {
        let direction = if to.0 == from.0 + 1 {
            0
        } else if to.0 + 1 == from.0 {
            1
        } else if to.0 == from.0 + self.width {
            2
        } else {
            3
        };
        from.index() * 4 + direction
    }

    fn record(&mut self, from: Cell, to: Cell) {
        let e = self.edge(from, to);
        self.flow[e] += 1;
        self.load[to.index()] += 1;
    }

    fn unrecord(&mut self, from: Cell, to: Cell) {
        let e = self.edge(from, to);
        self.flow[e] = self.flow[e].saturating_sub(1);
        self.load[to.index()] = self.load[to.index()].saturating_sub(1);
    }

    /// The cost of a step `from -> to` against the traffic, in 1/SCALE steps.
    fn cost(&self, from: Cell, to: Cell) -> u32 {
        let against = self.flow[self.edge(to, from)] as f32;
        let crowd = self.load[to.index()] as f32;
        let w = self.weights;
        (SCALE * (1.0 + w.contraflow * against + w.crowding * crowd)).round() as u32
    }

    /// The cost of the quarter turns between a step `before -> at` and the
    /// step `at -> to`, in 1/SCALE steps.
    fn turning(&self, grid: &Grid, before: Cell, at: Cell, to: Cell) -> u32 {
        let (Some(came), Some(goes)) = (Heading::between(grid, before, at), Heading::between(grid, at, to)) else {
            return 0;
        };
        (SCALE * self.weights.turn * came.turns_to(goes) as f32).round() as u32
    }
}

/// An open node: (f = cost so far + distance left, both in 1/SCALE steps;
/// deeper first; node).
type OpenKey = (u32, Reverse<u32>, u32);

/// The guide search (A* over cells, the robot's distance table as its
/// heuristic: exact without traffic, and never above the cost with it,
/// since every step costs at least one), each node's payload its steps and
/// its cost from the start.
struct Search(CellSearch<(u32, u32), OpenKey>);

impl Search {
    fn new(cells: usize) -> Search {
        Search(CellSearch::new(cells))
    }

    /// The cheapest path from `start` to `robot`'s goal at most `margin`
    /// steps longer than the shortest; after [`MAX_EXPANSIONS`], the way
    /// down the distance table from the best node so far.
    fn path(&mut self, targets: &dyn Targets, robot: usize, start: Cell, traffic: &Traffic) -> Vec<Cell> {
        let h = |c: Cell| targets.cost_to_go(robot, c);
        let scaled = |d: u32| (d as f32 * SCALE) as u32;
        let bound = h(start).saturating_add(traffic.weights.margin);
        let search = &mut self.0;
        search.begin(start, (0, 0), |id| (scaled(h(start)), Reverse(0), id));
        let mut expansions = 0;
        // The expanded node nearest the goal, for a search cut short.
        let mut nearest = (h(start), 0u32);
        while let Some((_, _, id)) = search.pop() {
            let node = search.node(id);
            let (v, parent, (steps, g)) = (node.cell, node.parent, node.data);
            if !search.close(v) {
                continue;
            }
            let left = h(v);
            if left == 0 {
                return search.walk_back(id);
            }
            if left < nearest.0 {
                nearest = (left, id);
            }
            expansions += 1;
            if expansions > MAX_EXPANSIONS {
                break;
            }
            // The start's parent is u32::MAX, past every node: no turn is charged there.
            let before = (parent != u32::MAX).then(|| search.node(parent).cell);
            for u in targets.grid().neighbors(v) {
                let to_go = h(u);
                if search.is_closed(u) || to_go == u32::MAX || steps + 1 + to_go > bound {
                    continue;
                }
                // Turns are charged on the way a node was first reached:
                // not exact (cells, not poses, are closed), but it keeps
                // guides straight where a turn costs a step.
                let turns = before.map_or(0, |b| traffic.turning(targets.grid(), b, v, u));
                let g = g + traffic.cost(v, u) + turns;
                search.push(u, id, (steps + 1, g), |n| (g + scaled(to_go), Reverse(steps + 1), n));
            }
        }
        let mut path = search.walk_back(nearest.1);
        descend(targets, robot, &mut path);
        path
    }
}

/// Extends `path` down `robot`'s distance table to its goal.
fn descend(targets: &dyn Targets, robot: usize, path: &mut Vec<Cell>) {
    let Some(&mut mut at) = path.last_mut() else { return };
    while targets.cost_to_go(robot, at) > 0 {
        let here = targets.cost_to_go(robot, at);
        let Some(next) = targets.grid().neighbors(at).find(|&n| targets.cost_to_go(robot, n) < here) else {
            return;
        };
        path.push(next);
        at = next;
    }
}

/// A robot on its guide takes the guide's next cell first where it is free,
/// even a step longer (the guide goes round traffic, and carries no schedule
/// to fall behind). Where another robot stands on it, the guide only breaks
/// distance ties: measured on a 40 × 40 shelf map with 200 robots (the API
/// soak's), insisting on taken cells jammed the floor within 500 steps
/// (1 786 tasks in 3 000 steps against 10 529 by distance alone; 12 587 so).
impl Guides for FlowGuides {
    fn guide(&self, agent: usize, at: Cell, _elapsed: f64) -> Option<(Cell, Follow)> {
        self.next(agent, at).map(|c| (c, Follow::FirstIfFree))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::distance::GoalDistances;
    use crate::core::formats::map::parse_map;
    use crate::core::Coord;

    /// Two parallel aisles (rows 0 and 2) joined at both ends through
    /// (0, 1) and (6, 1); the rest of row 1 is a wall.
    fn two_aisles() -> Grid {
        parse_map("type octile\nheight 3\nwidth 7\nmap\n.......\n.@@@@@.\n.......\n").unwrap()
    }

    fn at(grid: &Grid, x: i32, y: i32) -> Cell {
        grid.cell(Coord::new(x, y)).unwrap()
    }

    /// Robot 0 runs west to east along one aisle; robot 1, from (6, 1)
    /// to (0, 1), could take either aisle at equal length and takes the
    /// other one, away from robot 0's stream: whichever aisle robot 0 is in.
    #[test]
    fn opposite_streams_take_different_aisles() {
        let grid = two_aisles();
        for (stream, other) in [(0, 2), (2, 0)] {
            let starts = [at(&grid, 0, stream), at(&grid, 6, 1)];
            let goals = [at(&grid, 6, stream), at(&grid, 0, 1)];
            let targets = GoalDistances::new(&grid, &goals);
            let mut guides = FlowGuides::new(&grid, 2, FlowWeights::default());
            guides.retarget(0);
            guides.replan(&targets, &starts, None);
            guides.retarget(1);
            guides.replan(&targets, &starts, None);
            let first = guides.path(0).unwrap().to_vec();
            assert!(first.iter().all(|c| grid.coord(*c).y == stream), "{first:?}");
            let second = guides.path(1).unwrap().to_vec();
            assert_eq!(second.len(), 9, "a shortest way round: {second:?}");
            let rows: Vec<i32> = second.iter().map(|c| grid.coord(*c).y).collect();
            assert!(rows.contains(&other) && !rows.contains(&stream), "aisle {other}: {second:?}");
        }
    }

    #[test]
    fn robots_follow_their_guides_and_leave_them_when_pushed() {
        let grid = two_aisles();
        let starts = [at(&grid, 0, 0)];
        let goals = [at(&grid, 6, 0)];
        let targets = GoalDistances::new(&grid, &goals);
        let mut guides = FlowGuides::new(&grid, 1, FlowWeights::default());
        guides.retarget(0);
        assert_eq!(guides.waiting(), 1);
        guides.replan(&targets, &starts, None);
        assert_eq!((guides.waiting(), guides.planned()), (0, 1));
        let path = guides.path(0).unwrap().to_vec();
        assert_eq!(guides.next(0, path[0]), Some(path[1]));
        // One step along: the crossed edge no longer counts.
        guides.advance(&[path[1]]);
        assert_eq!(guides.next(0, path[1]), Some(path[2]));
        assert_eq!(guides.traffic.flow.iter().sum::<u32>() as usize, path.len() - 2);
        // Pushed back to where it started, off the rest of its guide: queued.
        let off = at(&grid, 0, 0);
        guides.advance(&[off]);
        assert_eq!((guides.next(0, off), guides.waiting()), (None, 1));
        assert_eq!(guides.traffic.flow.iter().sum::<u32>(), 0, "a dropped guide leaves no traffic");
        assert!(guides.traffic.load.iter().all(|&l| l == 0));
    }

    #[test]
    fn a_robot_on_its_goal_gets_no_guide() {
        let grid = two_aisles();
        let starts = [at(&grid, 3, 0)];
        let targets = GoalDistances::new(&grid, &starts);
        let mut guides = FlowGuides::new(&grid, 1, FlowWeights::default());
        guides.retarget(0);
        guides.replan(&targets, &starts, None);
        assert_eq!((guides.path(0), guides.waiting()), (None, 0));
    }

    #[test]
    fn a_spent_deadline_plans_nothing() {
        let grid = two_aisles();
        let starts = [at(&grid, 0, 0)];
        let goals = [at(&grid, 6, 2)];
        let targets = GoalDistances::new(&grid, &goals);
        let mut guides = FlowGuides::new(&grid, 1, FlowWeights::default());
        guides.retarget(0);
        guides.replan(&targets, &starts, Some(Instant::now()));
        assert_eq!((guides.path(0), guides.waiting()), (None, 1));
    }
}
