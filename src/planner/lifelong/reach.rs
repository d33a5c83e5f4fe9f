//! The task board's two map searches, each stopped as soon as its answer is
//! known, so that a step's assignments cost a neighbourhood, not a table per
//! open task: how far apart two errands are (A*), and which open task a
//! robot reaches soonest (a breadth-first search from the robot that stops
//! once no farther task can beat the best found).
//!
//! Both reuse one scratch: a cell is "seen" in the current search when its
//! stamp equals the search's number, so no array is cleared between searches.

use crate::core::grid::{Cell, Grid};
use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};

pub struct Reach {
    /// The search that last wrote each cell's `depth`.
    stamp: Vec<u32>,
    depth: Vec<u32>,
    search: u32,
    queue: VecDeque<Cell>,
    heap: BinaryHeap<Reverse<(u32, Reverse<u32>, Cell)>>,
}

impl Reach {
    pub fn new(grid: &Grid) -> Reach {
        Reach {
            stamp: vec![0; grid.num_cells()],
            depth: vec![0; grid.num_cells()],
            search: 0,
            queue: VecDeque::new(),
            heap: BinaryHeap::new(),
        }
    }

    fn begin(&mut self) {
        self.search = self.search.wrapping_add(1);
        if self.search == 0 {
            // Stamps wrapped: every old stamp could look current.
            self.stamp.fill(0);
            self.search = 1;
        }
    }

    fn seen(&self, cell: Cell) -> Option<u32> {
        (self.stamp[cell.index()] == self.search).then(|| self.depth[cell.index()])
    }

    fn mark(&mut self, cell: Cell, depth: u32) {
        self.stamp[cell.index()] = self.search;
        self.depth[cell.index()] = depth;
    }

    /// Steps from `from` to `to` on the map (4-connected), None when `to`
    /// cannot be reached. A* with the Manhattan distance, which is exact on
    /// open floor, so on warehouse maps it walks little more than the path.
    pub fn distance(&mut self, grid: &Grid, from: Cell, to: Cell) -> Option<u32> {
        self.begin();
        let goal = grid.coord(to);
        let estimate = |c: Cell| {
            let at = grid.coord(c);
            at.x.abs_diff(goal.x) + at.y.abs_diff(goal.y)
        };
        self.heap.clear();
        self.mark(from, 0);
        // Ties on the estimate go to the deeper cell: it is nearer the goal.
        self.heap.push(Reverse((estimate(from), Reverse(0), from)));
        while let Some(Reverse((_, Reverse(depth), cell))) = self.heap.pop() {
            if cell == to {
                return Some(depth);
            }
            if self.seen(cell).is_some_and(|d| d < depth) {
                continue;
            }
            for next in grid.neighbors(cell) {
                let d = depth + 1;
                if self.seen(next).is_none_or(|old| d < old) {
                    self.mark(next, d);
                    self.heap.push(Reverse((d + estimate(next), Reverse(d), next)));
                }
            }
        }
        None
    }

    /// The least `(cost, key)` over the candidates `at(cell)` offers on the
    /// cells reachable from `from`, where a candidate's cost is the cell's
    /// distance from `from` plus its own `extra`. Cells are visited nearest
    /// first and the search stops once the distance alone exceeds the best
    /// cost, so the answer is exact and the search as small as it can be.
    pub fn nearest<K: Ord + Copy, I: IntoIterator<Item = (u32, K)>>(
        &mut self,
        grid: &Grid,
        from: Cell,
        mut at: impl FnMut(Cell) -> I,
    ) -> Option<(u32, K)> {
        self.begin();
        self.queue.clear();
        self.mark(from, 0);
        self.queue.push_back(from);
        let mut best: Option<(u32, K)> = None;
        while let Some(cell) = self.queue.pop_front() {
            let depth = self.depth[cell.index()];
            if best.is_some_and(|(cost, _)| depth > cost) {
                break;
            }
            for (extra, key) in at(cell) {
                let candidate = (depth + extra, key);
                if best.is_none_or(|b| candidate < b) {
                    best = Some(candidate);
                }
            }
            for next in grid.neighbors(cell) {
                if self.seen(next).is_none() {
                    self.mark(next, depth + 1);
                    self.queue.push_back(next);
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::distance::bfs;

    /// A 7 × 5 map with a wall across the middle row but for its last cell.
    fn walled() -> Grid {
        let mut passable = vec![true; 35];
        for x in 0..6 {
            passable[2 * 7 + x] = false;
        }
        Grid::new(7, 5, passable).unwrap()
    }

    #[test]
    fn distance_is_the_breadth_first_distance() {
        let g = walled();
        let mut reach = Reach::new(&g);
        for from in g.passable_cells() {
            let table = bfs(&g, from);
            for to in g.passable_cells() {
                assert_eq!(reach.distance(&g, from, to), Some(table[to.index()]), "{from:?} to {to:?}");
            }
        }
        let island = Grid::new(3, 1, vec![true, false, true]).unwrap();
        assert_eq!(Reach::new(&island).distance(&island, Cell(0), Cell(2)), None);
    }

    #[test]
    fn nearest_counts_the_way_round_a_wall_and_each_candidates_extra() {
        let g = walled();
        let mut reach = Reach::new(&g);
        // From (0, 0): (0, 4) is 4 away by Manhattan but 16 round the wall;
        // (3, 0) is 3 away.
        let below = Cell(4 * 7);
        let along = Cell(3);
        let offers = |extra_along: u32| {
            move |c: Cell| match c {
                c if c == below => vec![(0, 1)],
                c if c == along => vec![(extra_along, 2)],
                _ => vec![],
            }
        };
        assert_eq!(reach.nearest(&g, Cell(0), offers(0)), Some((3, 2)));
        assert_eq!(reach.nearest(&g, Cell(0), offers(13)), Some((16, 1)), "a tie goes to the lower key");
        assert_eq!(reach.nearest(&g, Cell(0), offers(14)), Some((16, 1)));
        assert_eq!(reach.nearest(&g, Cell(0), |_| Vec::<(u32, u32)>::new()), None);
    }
}
