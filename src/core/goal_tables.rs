//! Cost-to-go tables per goal cell, for lifelong operation: every robot
//! heading for a cell shares that cell's table, and every table alive lives
//! in one cache under a byte bound.
//!
//! A table holds one distance per free cell (not per cell), as narrow as the
//! map allows while staying exact ([`TableWidth`]): `u16` while the free
//! cells are few enough that no distance reaches `u16::MAX` (the unreachable
//! mark), else `u32`. The width is chosen once per map, so that 10 000
//! robots' tables on LoRR's 140 × 500 warehouse (38 586 free cells) take
//! 77 KB each, and a 2 048-side floor's far errands still have a gradient.
//!
//! The bound counts every table alive, held by robots or only cached: a table
//! leaves the cache only when nothing else holds it, and a table that finds
//! no room is not computed ([`GoalTables::get`] answers None; the asker
//! waits until a holder lets go).

use crate::core::distance::UNREACHABLE;
use crate::core::grid::{Cell, Grid};
use std::collections::HashMap;
use std::sync::Arc;

const NOT_FREE: u32 = u32::MAX;

/// How wide a table's distances are on a map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TableWidth {
    /// `u16`: every distance below `u16::MAX`, which marks "no way".
    Narrow,
    /// `u32`: any map the grid admits.
    Wide,
}

impl TableWidth {
    /// The narrowest exact width for a map of `free_cells` free cells: no
    /// shortest path is longer than `free_cells - 1` steps.
    pub fn for_free_cells(free_cells: usize) -> TableWidth {
        if free_cells <= u16::MAX as usize {
            TableWidth::Narrow
        } else {
            TableWidth::Wide
        }
    }

    pub fn bytes(self) -> usize {
        match self {
            TableWidth::Narrow => std::mem::size_of::<u16>(),
            TableWidth::Wide => std::mem::size_of::<u32>(),
        }
    }
}

/// One goal's distances, indexed by free-cell number; the maximum of the
/// type marks a cell with no way to the goal.
#[derive(Debug)]
pub enum Distances {
    Narrow(Box<[u16]>),
    Wide(Box<[u32]>),
}

/// One goal's table, shared by every robot heading there.
pub type GoalTable = Arc<Distances>;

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
    pub fn distance(&self, table: &Distances, cell: Cell) -> u32 {
        let n = self.number[cell.index()];
        if n == NOT_FREE {
            return UNREACHABLE;
        }
        match table {
            Distances::Narrow(d) => match d[n as usize] {
                u16::MAX => UNREACHABLE,
                d => u32::from(d),
            },
            Distances::Wide(d) => d[n as usize],
        }
    }
}

struct Entry {
    table: GoalTable,
    last_asked: u64,
}

/// The cache: tables by goal cell, at most `capacity` of them alive.
pub struct GoalTables {
    grid: Arc<Grid>,
    free: FreeCells,
    width: TableWidth,
    tables: HashMap<Cell, Entry>,
    capacity: usize,
    clock: u64,
    computed: u64,
    /// The breadth-first queue of free-cell numbers, kept between tables.
    queue: Vec<u32>,
}

impl GoalTables {
    /// A cache whose tables, all of them, take at most `max_bytes` (room for
    /// none when one table is larger).
    pub fn new(grid: Arc<Grid>, max_bytes: usize) -> GoalTables {
        let free = FreeCells::new(&grid);
        let width = TableWidth::for_free_cells(free.count());
        let capacity = max_bytes / table_bytes(free.count(), width).max(1);
        GoalTables { grid, free, width, tables: HashMap::new(), capacity, clock: 0, computed: 0, queue: Vec::new() }
    }

    pub fn free_cells(&self) -> &FreeCells {
        &self.free
    }

    pub fn width(&self) -> TableWidth {
        self.width
    }

    /// Bytes of one table.
    pub fn table_bytes(&self) -> usize {
        table_bytes(self.free.count(), self.width)
    }

    /// Tables that may be alive at once.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Tables alive: every table anyone holds is here.
    pub fn len(&self) -> usize {
        self.tables.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tables.is_empty()
    }

    /// Tables something besides the cache holds (a robot steering by it).
    pub fn held(&self) -> usize {
        self.tables.values().filter(|e| is_held(&e.table)).count()
    }

    /// Bytes of every table alive.
    pub fn bytes(&self) -> usize {
        self.len() * self.table_bytes()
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

    /// Whether a table not cached could be computed now: the bound has room,
    /// or a table no one holds can make it.
    pub fn has_room(&self) -> bool {
        self.tables.len() < self.capacity || self.tables.values().any(|e| !is_held(&e.table))
    }

    /// The table of `goal`: cached, or computed (a breadth-first search over
    /// the map) when the bound has room for it, evicting tables no one holds
    /// if it must. None when every table alive is held and the bound is
    /// full: the asker waits until a holder lets go.
    pub fn get(&mut self, goal: Cell) -> Option<GoalTable> {
        if let Some(t) = self.cached(goal) {
            return Some(t);
        }
        if self.tables.len() >= self.capacity && !self.evict() {
            return None;
        }
        let table = Arc::new(self.compute(goal));
        self.tables.insert(goal, Entry { table: table.clone(), last_asked: self.clock });
        Some(table)
    }

    fn compute(&mut self, goal: Cell) -> Distances {
        self.computed += 1;
        let count = self.free.count();
        match self.width {
            TableWidth::Narrow => {
                let mut d = vec![u16::MAX; count];
                self.fill(goal, &mut d, u16::MAX, |d| d as u16);
                Distances::Narrow(d.into())
            }
            TableWidth::Wide => {
                let mut d = vec![u32::MAX; count];
                self.fill(goal, &mut d, u32::MAX, |d| d);
                Distances::Wide(d.into())
            }
        }
    }

    /// Breadth-first from `goal` over free-cell numbers straight into the
    /// table (`unvisited` everywhere at first), so that a table costs no
    /// full-map scratch beside itself and the queue.
    fn fill<T: Copy + Eq>(&mut self, goal: Cell, table: &mut [T], unvisited: T, of: impl Fn(u32) -> T) {
        let Some(&start) = self.free.number.get(goal.index()).filter(|&&n| n != NOT_FREE) else { return };
        // Cells in the order they are reached, so depths rise level by level.
        let mut cells = std::mem::take(&mut self.queue);
        cells.clear();
        cells.push(goal.0);
        table[start as usize] = of(0);
        let (mut head, mut level_end, mut depth) = (0, 1, 0u32);
        while head < cells.len() {
            if head == level_end {
                depth += 1;
                level_end = cells.len();
            }
            let c = Cell(cells[head]);
            head += 1;
            for n in self.grid.neighbors(c) {
                let k = self.free.number[n.index()] as usize;
                if table[k] == unvisited {
                    table[k] = of(depth + 1);
                    cells.push(n.0);
                }
            }
        }
        self.queue = cells;
    }

    /// Drops the least recently asked-for eighth of the tables no one holds
    /// (at least one), so that eviction's scan is paid once per many
    /// insertions. False when every table is held.
    fn evict(&mut self) -> bool {
        let mut ages: Vec<(u64, Cell)> =
            self.tables.iter().filter(|(_, e)| !is_held(&e.table)).map(|(&c, e)| (e.last_asked, c)).collect();
        if ages.is_empty() {
            return false;
        }
        let drop = (ages.len() / 8).max(1);
        ages.select_nth_unstable(drop - 1);
        for &(_, c) in &ages[..drop] {
            self.tables.remove(&c);
        }
        true
    }
}

/// Bytes of one table of `free_cells` entries of `width`.
pub fn table_bytes(free_cells: usize, width: TableWidth) -> usize {
    free_cells.saturating_mul(width.bytes())
}

/// Something besides the cache holds `table`. The cache's is the one
/// reference when no robot's is left; nothing holds weak references.
fn is_held(table: &GoalTable) -> bool {
    Arc::strong_count(table) > 1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::distance::bfs;
    use crate::core::formats::map::parse_map;

    fn grid() -> Arc<Grid> {
        Arc::new(parse_map("type octile\nheight 3\nwidth 3\nmap\n.@.\n.@.\n...\n").unwrap())
    }

    #[test]
    fn a_table_reads_as_the_bfs_distances() {
        let g = grid();
        let mut cache = GoalTables::new(g.clone(), 1 << 20);
        let goal = Cell(2);
        let table = cache.get(goal).unwrap();
        let full = bfs(&g, goal);
        for (i, &d) in full.iter().enumerate() {
            assert_eq!(cache.free_cells().distance(&table, Cell(i as u32)), d, "cell {i}");
        }
        assert_eq!(cache.table_bytes(), 2 * 7);
    }

    #[test]
    fn the_width_is_the_narrowest_that_holds_every_distance() {
        assert_eq!(TableWidth::for_free_cells(u16::MAX as usize), TableWidth::Narrow);
        assert_eq!(TableWidth::for_free_cells(u16::MAX as usize + 1), TableWidth::Wide);
        // 65 536 free cells in a row: the far end is 65 535 steps away,
        // the narrow type's "no way" mark; the wide table reads it exactly.
        let g = Arc::new(Grid::new(1 << 16, 1, vec![true; 1 << 16]).unwrap());
        let mut cache = GoalTables::new(g.clone(), 1 << 20);
        assert_eq!((cache.width(), cache.table_bytes()), (TableWidth::Wide, 4 << 16));
        let table = cache.get(Cell(0)).unwrap();
        assert_eq!(cache.free_cells().distance(&table, Cell(u16::MAX as u32)), u16::MAX as u32);
        assert_eq!(cache.free_cells().distance(&table, Cell(12_345)), 12_345);
    }

    #[test]
    fn unreachable_and_blocked_cells_read_as_unreachable() {
        let g = Arc::new(Grid::new(3, 1, vec![true, false, true]).unwrap());
        let mut cache = GoalTables::new(g, 1 << 10);
        let table = cache.get(Cell(0)).unwrap();
        let free = cache.free_cells();
        assert_eq!([0, 1, 2].map(|c| free.distance(&table, Cell(c))), [0, UNREACHABLE, UNREACHABLE]);
    }

    #[test]
    fn the_cache_is_bounded_and_keeps_the_recently_asked() {
        let g = grid();
        // Room for two tables of 7 free cells.
        let mut cache = GoalTables::new(g, 2 * 2 * 7);
        assert_eq!(cache.capacity(), 2);
        drop(cache.get(Cell(0)));
        drop(cache.get(Cell(2)));
        drop(cache.get(Cell(0))); // 0 is now the most recent
        drop(cache.get(Cell(8))); // evicts 2
        assert_eq!(cache.len(), 2);
        assert!(cache.cached(Cell(0)).is_some() && cache.cached(Cell(8)).is_some());
        assert!(cache.cached(Cell(2)).is_none());
        assert_eq!(cache.computed(), 3);
    }

    #[test]
    fn a_held_table_is_never_evicted_and_a_full_bound_computes_nothing() {
        let g = grid();
        let mut cache = GoalTables::new(g, 2 * 2 * 7);
        let a = cache.get(Cell(0)).unwrap();
        let b = cache.get(Cell(2)).unwrap();
        assert!(!cache.has_room());
        assert!(cache.get(Cell(8)).is_none(), "both tables are held");
        assert_eq!((cache.len(), cache.held(), cache.computed()), (2, 2, 2));
        assert!(cache.get(Cell(2)).is_some(), "a cached table costs no room");
        drop(a);
        assert!(cache.has_room());
        let c = cache.get(Cell(8)).expect("0's table was let go");
        assert!(cache.cached(Cell(0)).is_none() && cache.cached(Cell(2)).is_some());
        assert_eq!((cache.len(), cache.bytes()), (2, 2 * 2 * 7));
        drop((b, c));
        assert_eq!(cache.held(), 0);
    }

    #[test]
    fn a_bound_under_one_table_holds_none() {
        let mut cache = GoalTables::new(grid(), 2 * 7 - 1);
        assert_eq!(cache.capacity(), 0);
        assert!(cache.get(Cell(0)).is_none());
        assert_eq!(cache.bytes(), 0);
    }
}
