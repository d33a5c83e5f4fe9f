//! Cost-to-go tables per goal cell, for lifelong operation: every robot
//! heading for a cell shares that cell's table, and every table alive lives
//! in one cache under a byte bound.
//!
//! A table holds one distance per free cell (not per cell), as narrow as the
//! map allows while staying exact ([`TableWidth`]): `u16` while no distance
//! on the map can reach `u16::MAX` (the unreachable mark), else `u32`. The
//! width is chosen once per map, so that 10 000 robots' tables on LoRR's
//! 140 × 500 warehouse (38 586 free cells) take 77 KB each, and a long
//! corridor's far errands still have a gradient.
//!
//! The bound counts every table alive, held by robots or only cached: a table
//! leaves the cache only when nothing else holds it, and a table that finds
//! no room is not computed ([`GoalTables::get`] answers None; the asker
//! waits until a holder lets go).
//!
//! Tables no robot holds are kept for reuse, but only an eighth of the bound
//! of them ([`IDLE_SHARE`]): LoRR's task files draw errands from tens of
//! thousands of cells, so a cache free to fill the whole bound with tables
//! no one holds would creep toward it for hours (measured: 617 → 912 MiB
//! over 400 steps of a 5 000-robot session) for a hit rate a BFS of a
//! fraction of a millisecond makes up for. A session's tables settle at
//! what its robots hold plus that share within its first steps.

use crate::core::distance::UNREACHABLE;
use crate::core::grid::{Cell, Grid};
use std::collections::HashMap;
use std::sync::Arc;

const NOT_FREE: u32 = u32::MAX;

/// Tables no one holds are kept up to the bound's capacity divided by this.
pub const IDLE_SHARE: usize = 8;

/// How wide a table's distances are on a map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TableWidth {
    /// `u16`: every distance below `u16::MAX`, which marks "no way".
    Narrow,
    /// `u32`: any map the grid admits.
    Wide,
}

impl TableWidth {
    /// The narrowest width that holds every distance on `grid` exactly. No
    /// shortest path is longer than the free cells less one, nor than twice
    /// the farthest any cell of its part is from one cell of that part (a
    /// breadth-first search per part, run only when the first bound does
    /// not settle it), so open floors of any side the grid admits stay
    /// narrow and only long winding corridors go wide.
    pub fn for_map(grid: &Grid) -> TableWidth {
        let narrow = |longest: usize| longest < u16::MAX as usize;
        if narrow(grid.free_count().saturating_sub(1)) || narrow(2 * farthest_in_a_part(grid)) {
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

/// One goal's table, shared by every robot heading there: its distances
/// indexed by free-cell number, the maximum of the type marking a cell with
/// no way to the goal. The width is the variant, so a lookup reads the
/// distances with no pointer between.
#[derive(Clone, Debug)]
pub enum GoalTable {
    Narrow(Arc<[u16]>),
    Wide(Arc<[u32]>),
}

impl GoalTable {
    /// The same table (not merely equal distances).
    pub fn same(&self, other: &GoalTable) -> bool {
        match (self, other) {
            (GoalTable::Narrow(a), GoalTable::Narrow(b)) => Arc::ptr_eq(a, b),
            (GoalTable::Wide(a), GoalTable::Wide(b)) => Arc::ptr_eq(a, b),
            _ => false,
        }
    }

    /// References to this table alive, the cache's included.
    fn holders(&self) -> usize {
        match self {
            GoalTable::Narrow(d) => Arc::strong_count(d),
            GoalTable::Wide(d) => Arc::strong_count(d),
        }
    }
}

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
    pub fn distance(&self, table: &GoalTable, cell: Cell) -> u32 {
        let n = self.number[cell.index()];
        if n == NOT_FREE {
            return UNREACHABLE;
        }
        match table {
            GoalTable::Narrow(d) => match d[n as usize] {
                u16::MAX => UNREACHABLE,
                d => u32::from(d),
            },
            GoalTable::Wide(d) => d[n as usize],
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
    /// Tables no one holds kept at most (checked every `sweep_every`
    /// insertions, since a robot letting go is not seen when it happens).
    idle_capacity: usize,
    inserted_since_sweep: usize,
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
        let width = TableWidth::for_map(&grid);
        let capacity = max_bytes / table_bytes(free.count(), width).max(1);
        GoalTables {
            grid,
            free,
            width,
            tables: HashMap::new(),
            capacity,
            idle_capacity: capacity / IDLE_SHARE,
            inserted_since_sweep: 0,
            clock: 0,
            computed: 0,
            queue: Vec::new(),
        }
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
    /// if it must, or when they pass their share. None when every table
    /// alive is held and the bound is full: the asker waits until a holder
    /// lets go.
    pub fn get(&mut self, goal: Cell) -> Option<GoalTable> {
        if let Some(t) = self.cached(goal) {
            return Some(t);
        }
        let full = self.tables.len() >= self.capacity;
        if full || self.inserted_since_sweep >= self.sweep_every() {
            self.sweep();
            if self.tables.len() >= self.capacity {
                return None;
            }
        }
        let table = self.compute(goal);
        self.tables.insert(goal, Entry { table: table.clone(), last_asked: self.clock });
        self.inserted_since_sweep += 1;
        Some(table)
    }

    /// Insertions between two sweeps: an eighth of the idle share, so that
    /// the scan over every table is paid once per many insertions and the
    /// share is passed by at most that many.
    fn sweep_every(&self) -> usize {
        (self.idle_capacity / 8).max(1)
    }

    fn compute(&mut self, goal: Cell) -> GoalTable {
        self.computed += 1;
        let count = self.free.count();
        // Filled in place: a table costs no copy beside itself.
        match self.width {
            TableWidth::Narrow => {
                let mut d: Arc<[u16]> = std::iter::repeat_n(u16::MAX, count).collect();
                self.fill(goal, Arc::get_mut(&mut d).expect("a new table"), u16::MAX, |d| d as u16);
                GoalTable::Narrow(d)
            }
            TableWidth::Wide => {
                let mut d: Arc<[u32]> = std::iter::repeat_n(u32::MAX, count).collect();
                self.fill(goal, Arc::get_mut(&mut d).expect("a new table"), u32::MAX, |d| d);
                GoalTable::Wide(d)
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

    /// Drops the least recently asked-for of the tables no one holds: down
    /// to seven eighths of their share, and when the bound is full at least
    /// an eighth of them (one at the least), so that the scan is paid once
    /// per many insertions.
    fn sweep(&mut self) {
        self.inserted_since_sweep = 0;
        let mut ages: Vec<(u64, Cell)> =
            self.tables.iter().filter(|(_, e)| !is_held(&e.table)).map(|(&c, e)| (e.last_asked, c)).collect();
        let mut drop = ages.len().saturating_sub(self.idle_capacity - self.idle_capacity / 8);
        if self.tables.len() >= self.capacity {
            drop = drop.max((ages.len() / 8).max(1)).min(ages.len());
        }
        if drop == 0 {
            return;
        }
        ages.select_nth_unstable(drop - 1);
        for &(_, c) in &ages[..drop] {
            self.tables.remove(&c);
        }
    }
}

/// Over the map's parts, the largest distance from the first cell of the
/// part (in index order) to any cell of it.
fn farthest_in_a_part(grid: &Grid) -> usize {
    let mut depth = vec![u32::MAX; grid.num_cells()];
    let mut queue = Vec::new();
    let mut farthest = 0;
    for start in grid.passable_cells() {
        if depth[start.index()] != u32::MAX {
            continue;
        }
        depth[start.index()] = 0;
        queue.clear();
        queue.push(start);
        let mut head = 0;
        while let Some(&c) = queue.get(head) {
            head += 1;
            let d = depth[c.index()];
            farthest = farthest.max(d as usize);
            for n in grid.neighbors(c) {
                if depth[n.index()] == u32::MAX {
                    depth[n.index()] = d + 1;
                    queue.push(n);
                }
            }
        }
    }
    farthest
}

/// Bytes of one table of `free_cells` entries of `width`.
pub fn table_bytes(free_cells: usize, width: TableWidth) -> usize {
    free_cells.saturating_mul(width.bytes())
}

/// Something besides the cache holds `table`. The cache's is the one
/// reference when no robot's is left; nothing holds weak references.
fn is_held(table: &GoalTable) -> bool {
    table.holders() > 1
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

    /// `corridors` rows of `width` cells joined at alternate ends through
    /// gaps in the walls between: one path through every free cell.
    fn winding(width: u32, corridors: u32) -> Grid {
        let passable = (0..2 * corridors - 1)
            .flat_map(|y| (0..width).map(move |x| y % 2 == 0 || x == if (y / 2) % 2 == 0 { width - 1 } else { 0 }))
            .collect();
        Grid::new(width, 2 * corridors - 1, passable).unwrap()
    }

    #[test]
    fn the_width_is_the_narrowest_that_holds_every_distance() {
        // 65 535 free cells: 65 534 steps at most, narrow.
        assert_eq!(winding(255, 256).free_count(), 65_535);
        assert_eq!(TableWidth::for_map(&winding(255, 256)), TableWidth::Narrow);
        // An open floor of 300 × 300 (90 000 free cells) is 598 steps across.
        assert_eq!(TableWidth::for_map(&Grid::new(300, 300, vec![true; 90_000]).unwrap()), TableWidth::Narrow);
        // Two parts of 40 000 cells each: neither is long.
        let mut halves = vec![true; 400 * 201];
        halves[200 * 400..201 * 400].fill(false);
        assert_eq!(TableWidth::for_map(&Grid::new(400, 201, halves).unwrap()), TableWidth::Narrow);
        // 65 791 free cells in one corridor: its ends are 65 790 steps apart,
        // past the narrow type; the wide table reads them exactly.
        let g = Arc::new(winding(256, 256));
        let mut cache = GoalTables::new(g.clone(), 1 << 20);
        assert_eq!((cache.width(), cache.table_bytes()), (TableWidth::Wide, 4 * 65_791));
        let table = cache.get(Cell(0)).unwrap();
        let full = bfs(&g, Cell(0));
        assert_eq!(full.iter().filter(|&&d| d != UNREACHABLE).max(), Some(&65_790));
        for c in g.passable_cells() {
            assert_eq!(cache.free_cells().distance(&table, c), full[c.index()]);
        }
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
        // A 9-cell floor with room for sixteen tables, two of them idle.
        let g = Arc::new(Grid::new(3, 3, vec![true; 9]).unwrap());
        let mut cache = GoalTables::new(g, 16 * 2 * 9);
        assert_eq!((cache.capacity(), cache.idle_capacity), (16, 2));
        drop(cache.get(Cell(0)));
        drop(cache.get(Cell(2)));
        drop(cache.get(Cell(0))); // 0 is now the most recent
        drop(cache.get(Cell(8))); // the share is checked before an insertion
        assert_eq!(cache.len(), 3);
        drop(cache.get(Cell(5))); // three idle, past the share: evicts 2
        assert_eq!(cache.len(), 3);
        assert!([0, 8, 5].iter().all(|&c| cache.cached(Cell(c)).is_some()));
        assert!(cache.cached(Cell(2)).is_none());
        assert_eq!(cache.computed(), 4);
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
    fn tables_no_one_holds_are_kept_up_to_their_share() {
        // 60 × 1 corridor; room for 32 tables, 4 of them idle.
        let g = Arc::new(Grid::new(60, 1, vec![true; 60]).unwrap());
        let mut cache = GoalTables::new(g, 32 * 2 * 60);
        assert_eq!((cache.capacity(), cache.idle_capacity, cache.sweep_every()), (32, 4, 1));
        // Twelve tables held throughout, and forty more asked once and let go.
        let held: Vec<GoalTable> = (0..12).map(|c| cache.get(Cell(c)).unwrap()).collect();
        for c in 12..52 {
            drop(cache.get(Cell(c)).unwrap());
            let idle = cache.len() - cache.held();
            assert!(idle <= 4 + cache.sweep_every(), "{idle} idle tables after asking for {c}");
        }
        assert_eq!(cache.held(), 12);
        // The idle ones kept are the most recent.
        assert!(cache.cached(Cell(51)).is_some() && cache.cached(Cell(12)).is_none());
        drop(held);
    }

    #[test]
    fn a_bound_under_one_table_holds_none() {
        let mut cache = GoalTables::new(grid(), 2 * 7 - 1);
        assert_eq!(cache.capacity(), 0);
        assert!(cache.get(Cell(0)).is_none());
        assert_eq!(cache.bytes(), 0);
    }
}
