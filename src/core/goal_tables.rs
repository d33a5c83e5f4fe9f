//! Cost-to-go tables per goal cell, for lifelong operation: every robot
//! heading for a cell shares that cell's table, and the tables live in a
//! cache under a memory bound (least recently asked for go first).
//!
//! A table holds one `u16` per free cell (not per cell), so that 10 000
//! robots' tables on LoRR's 140 × 500 warehouse (38 586 free cells) take
//! 77 KB each, 0.77 GB in all, against 2.8 GB as `u32` over every cell.
//! Distances of 65 535 steps or more (maps of that many free cells) read as
//! 65 534: still far, still ordered against nearer cells.

use crate::core::distance::{bfs, UNREACHABLE};
use crate::core::grid::{Cell, Grid};
use std::collections::HashMap;
use std::sync::Arc;

const NOT_FREE: u32 = u32::MAX;
const FAR: u16 = u16::MAX - 1;
const NO_WAY: u16 = u16::MAX;

/// One goal's distances, indexed by free-cell number.
pub type GoalTable = Arc<[u16]>;

/// The map's free cells, numbered densely.
#[derive(Clone, Debug)]
pub struct FreeCells {
    /// Cell index → free-cell number, or NOT_FREE.
    number: Vec<u32>,
    count: usize,
}

impl FreeCells {
    pub fn new(grid: &Grid) -> FreeCells {
        let mut count = 0usize;
        let number = (0..grid.num_cells())
            .map(|i| {
                if grid.is_passable(Cell(i as u32)) {
                    count += 1;
                    (count - 1) as u32
                } else {
                    NOT_FREE
                }
            })
            .collect();
        FreeCells { number, count }
    }

    pub fn count(&self) -> usize {
        self.count
    }

    /// Steps from `cell` to the table's goal, as the solvers read distances.
    #[inline]
    pub fn distance(&self, table: &[u16], cell: Cell) -> u32 {
        match self.number[cell.index()] {
            NOT_FREE => UNREACHABLE,
            n => match table[n as usize] {
                NO_WAY => UNREACHABLE,
                d => d as u32,
            },
        }
    }
}

struct Entry {
    table: GoalTable,
    last_asked: u64,
}

/// The cache: tables by goal cell, at most `capacity` of them.
pub struct GoalTables {
    grid: Arc<Grid>,
    free: FreeCells,
    tables: HashMap<Cell, Entry>,
    capacity: usize,
    clock: u64,
    computed: u64,
}

impl GoalTables {
    /// A cache holding at most `max_bytes` of tables (at least one).
    pub fn new(grid: Arc<Grid>, max_bytes: usize) -> GoalTables {
        let free = FreeCells::new(&grid);
        let capacity = (max_bytes / (2 * free.count().max(1))).max(1);
        GoalTables { grid, free, tables: HashMap::new(), capacity, clock: 0, computed: 0 }
    }

    pub fn free_cells(&self) -> &FreeCells {
        &self.free
    }

    /// Bytes of one table.
    pub fn table_bytes(&self) -> usize {
        2 * self.free.count()
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn len(&self) -> usize {
        self.tables.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tables.is_empty()
    }

    /// Tables computed so far (cache misses).
    pub fn computed(&self) -> u64 {
        self.computed
    }

    /// The cached table of `goal`, if any (marked as recently asked for).
    pub fn cached(&mut self, goal: Cell) -> Option<GoalTable> {
        self.clock += 1;
        let clock = self.clock;
        self.tables.get_mut(&goal).map(|e| {
            e.last_asked = clock;
            e.table.clone()
        })
    }

    /// The table of `goal`, computed (a BFS over the map) if not cached.
    pub fn get(&mut self, goal: Cell) -> GoalTable {
        if let Some(t) = self.cached(goal) {
            return t;
        }
        let table = self.compute(goal);
        if self.tables.len() >= self.capacity {
            self.evict();
        }
        self.tables.insert(goal, Entry { table: table.clone(), last_asked: self.clock });
        table
    }

    fn compute(&mut self, goal: Cell) -> GoalTable {
        self.computed += 1;
        let dist = bfs(&self.grid, goal);
        let mut table = Vec::with_capacity(self.free.count());
        for (i, &d) in dist.iter().enumerate() {
            if self.free.number[i] != NOT_FREE {
                table.push(match d {
                    UNREACHABLE => NO_WAY,
                    d => d.min(FAR as u32) as u16,
                });
            }
        }
        table.into()
    }

    /// Drops the least recently asked-for eighth (at least one), so that
    /// eviction's scan is paid once per many insertions.
    fn evict(&mut self) {
        let drop = (self.tables.len() / 8).max(1);
        let mut ages: Vec<(u64, Cell)> = self.tables.iter().map(|(&c, e)| (e.last_asked, c)).collect();
        ages.select_nth_unstable(drop - 1);
        for &(_, c) in &ages[..drop] {
            self.tables.remove(&c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::formats::map::parse_map;

    fn grid() -> Arc<Grid> {
        Arc::new(parse_map("type octile\nheight 3\nwidth 3\nmap\n.@.\n.@.\n...\n").unwrap())
    }

    #[test]
    fn a_table_reads_as_the_bfs_distances() {
        let g = grid();
        let mut cache = GoalTables::new(g.clone(), 1 << 20);
        let goal = Cell(2);
        let table = cache.get(goal);
        let full = bfs(&g, goal);
        for (i, &d) in full.iter().enumerate() {
            assert_eq!(cache.free_cells().distance(&table, Cell(i as u32)), d, "cell {i}");
        }
        assert_eq!(cache.table_bytes(), 2 * 7);
    }

    #[test]
    fn the_cache_is_bounded_and_keeps_the_recently_asked() {
        let g = grid();
        // Room for two tables of 7 free cells.
        let mut cache = GoalTables::new(g, 2 * 2 * 7);
        assert_eq!(cache.capacity(), 2);
        cache.get(Cell(0));
        cache.get(Cell(2));
        cache.get(Cell(0)); // 0 is now the most recent
        cache.get(Cell(8)); // evicts 2
        assert_eq!(cache.len(), 2);
        assert!(cache.cached(Cell(0)).is_some() && cache.cached(Cell(8)).is_some());
        assert!(cache.cached(Cell(2)).is_none());
        assert_eq!(cache.computed(), 3);
    }
}
