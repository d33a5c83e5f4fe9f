//! What a session holds in memory, estimated before it is built, so that a
//! server can refuse a session it cannot afford (`POST /sessions`, as
//! `POST /plan` does with `service::plan::plan_footprint`), and the rule that
//! refuses a session whose robots could not all hold a goal table at once.
//!
//! The constants are measured, not derived: the live heap of real sessions
//! (allocation counting, the grid and tasks included) at several map sizes,
//! robot counts and task counts, at the peak over creation, the first
//! tables and guides, and a run of steps; each constant is the upper
//! envelope of the fits, rounded up (`tests/session_memory.rs` checks the
//! estimate against fresh measurements). The goal tables are counted apart,
//! exactly: their bytes follow from the map and the bound.

use super::SessionOptions;
use crate::core::goal_tables::{table_bytes, TableWidth};
use crate::core::grid::Grid;
use thiserror::Error;

/// Heap bytes per map cell: the grid, the free-cell numbering (the
/// session's and its episode's), the map's parts, the board's index of open
/// tasks by cell, the searches' scratch, the episode's and the flow guides'
/// per-cell state.
const BYTES_PER_CELL: u64 = 144;
/// Heap bytes per robot whatever the map: positions, trails, the shield's
/// and PIBT's per-robot state, the task it holds.
const BYTES_PER_ROBOT: u64 = 512;
/// Heap bytes per robot per cell of map side (width + height): its flow
/// guide, a path about as long as the map is wide.
const BYTES_PER_ROBOT_SIDE: u64 = 4;
/// Heap bytes per errand of the session's tasks: a task as the board keeps
/// it, open (by id and by its first cell) or hidden, with its errand cells;
/// the figure of tasks of one errand, the costliest per errand.
const BYTES_PER_ERRAND: u64 = 192;
/// Bytes per robot per observation float in `shielded` mode: the step's
/// observation batch and its encoder's scratch.
const BYTES_PER_ROBOT_FLOAT: u64 = 8;
/// What any session holds beside the above.
const FIXED_BYTES: u64 = 64 << 10;

/// A session's memory by part, in bytes, before it is built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SessionFootprint {
    /// Everything that grows with the map's cells.
    pub map_bytes: u64,
    /// Everything that grows with the robots (their guides included).
    pub robots_bytes: u64,
    /// The tasks the session starts with.
    pub errands_bytes: u64,
    /// What any session holds.
    pub fixed_bytes: u64,
    /// One goal table of this map (its width chosen for the map).
    pub table_bytes: u64,
    /// Tables the bound has room for.
    pub table_capacity: u64,
    /// Tables its tasks can make alive: one per distinct errand cell, at
    /// most the bound's room.
    pub tables_reachable: u64,
    /// The bound itself: what the tables may ever take, however many goals
    /// and tasks are given later.
    pub table_bound_bytes: u64,
    robots: u64,
}

impl SessionFootprint {
    /// The footprint of a session of `robots` on `grid` whose tasks have
    /// `errands` errands in all (distinct cells, or all of them as an upper
    /// bound), planned with `options`.
    pub fn estimate(grid: &Grid, robots: usize, errands: usize, options: &SessionOptions) -> SessionFootprint {
        let (robots, errands) = (robots as u64, errands as u64);
        let free = grid.free_count();
        let table = table_bytes(free, TableWidth::for_map(grid)) as u64;
        let bound = options.table_cache_bytes as u64;
        let capacity = bound / table.max(1);
        let side = u64::from(grid.width()) + u64::from(grid.height());
        let floats = if options.planner.step.uses_policy() { options.spec.map_len() as u64 } else { 0 };
        let per_robot = BYTES_PER_ROBOT + BYTES_PER_ROBOT_SIDE * side + BYTES_PER_ROBOT_FLOAT * floats;
        SessionFootprint {
            map_bytes: BYTES_PER_CELL.saturating_mul(grid.num_cells() as u64),
            robots_bytes: per_robot.saturating_mul(robots),
            errands_bytes: BYTES_PER_ERRAND.saturating_mul(errands),
            fixed_bytes: FIXED_BYTES,
            table_bytes: table,
            table_capacity: capacity,
            tables_reachable: capacity.min(errands),
            table_bound_bytes: bound,
            robots,
        }
    }

    /// What the session holds once its tasks' tables are alive: the figure
    /// to admit it by against the memory free now.
    pub fn total_bytes(&self) -> u64 {
        self.base_bytes().saturating_add(self.tables_reachable.saturating_mul(self.table_bytes))
    }

    /// The most the session can hold, its tables at their bound (tasks and
    /// goals given later may bring it there).
    pub fn ceiling_bytes(&self) -> u64 {
        self.base_bytes().saturating_add(self.table_capacity.saturating_mul(self.table_bytes))
    }

    /// What the session holds beside its goal tables.
    pub fn base_bytes(&self) -> u64 {
        self.map_bytes
            .saturating_add(self.robots_bytes)
            .saturating_add(self.errands_bytes)
            .saturating_add(self.fixed_bytes)
    }

    /// Whether the session's tables fit its bound: one table at least, and
    /// one per robot, so that every robot can hold its own at once and none
    /// ever waits for room (a robot waiting for room moves for no one).
    pub fn admit(&self) -> Result<(), SessionRefusal> {
        if self.table_capacity == 0 {
            return Err(SessionRefusal::MapTooLarge {
                table_bytes: self.table_bytes,
                bound_bytes: self.table_bound_bytes,
            });
        }
        if self.robots > self.table_capacity {
            return Err(SessionRefusal::TooManyRobots {
                robots: self.robots,
                max_robots: self.table_capacity,
                table_bytes: self.table_bytes,
                bound_bytes: self.table_bound_bytes,
            });
        }
        Ok(())
    }
}

/// Why a session's tables cannot fit its bound.
#[derive(Clone, Copy, Debug, Error, PartialEq, Eq)]
pub enum SessionRefusal {
    #[error("one goal table of this map takes {table_bytes} bytes, over the session table bound of {bound_bytes}")]
    MapTooLarge { table_bytes: u64, bound_bytes: u64 },
    #[error(
        "{robots} robots need a goal table each ({table_bytes} bytes on this map); the session table bound of \
         {bound_bytes} bytes holds {max_robots}"
    )]
    TooManyRobots { robots: u64, max_robots: u64, table_bytes: u64, bound_bytes: u64 },
}

impl SessionRefusal {
    /// The request field at fault: the map, or the robots.
    pub fn field(&self) -> &'static str {
        match self {
            SessionRefusal::MapTooLarge { .. } => "map",
            SessionRefusal::TooManyRobots { .. } => "robots",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options(table_bytes: usize) -> SessionOptions {
        SessionOptions { table_cache_bytes: table_bytes, ..SessionOptions::default() }
    }

    #[test]
    fn tables_follow_the_map_width_and_the_bound() {
        // 300 × 300 open floor: 90 000 free cells, 598 steps across: 2 bytes each.
        let open = Grid::new(300, 300, vec![true; 90_000]).unwrap();
        let f = SessionFootprint::estimate(&open, 10, 1_000, &options(36_000_000));
        assert_eq!((f.table_bytes, f.table_capacity, f.tables_reachable), (180_000, 200, 200));
        assert_eq!(f.ceiling_bytes(), f.total_bytes());
        let f = SessionFootprint::estimate(&open, 10, 40, &options(36_000_000));
        assert_eq!(f.tables_reachable, 40, "no more tables than errands");
        assert_eq!(f.ceiling_bytes() - f.total_bytes(), 160 * 180_000);
        // One corridor winding through 80 199 cells: 4 bytes each.
        let winding = Grid::new(400, 399, (0..399 * 400).map(|i| winding_free(i % 400, i / 400)).collect()).unwrap();
        assert_eq!(SessionFootprint::estimate(&winding, 1, 1, &options(1 << 20)).table_bytes, 4 * 80_199);
    }

    /// Rows of 400 cells joined at alternate ends through gaps in the walls between.
    fn winding_free(x: usize, y: usize) -> bool {
        y.is_multiple_of(2) || x == if (y / 2).is_multiple_of(2) { 399 } else { 0 }
    }

    #[test]
    fn admission_refuses_a_map_whose_table_does_not_fit_and_more_robots_than_tables() {
        let open = Grid::new(300, 300, vec![true; 90_000]).unwrap();
        let f = SessionFootprint::estimate(&open, 10, 10, &options(179_999));
        assert_eq!(f.admit(), Err(SessionRefusal::MapTooLarge { table_bytes: 180_000, bound_bytes: 179_999 }));
        assert_eq!(f.admit().unwrap_err().field(), "map");
        let f = SessionFootprint::estimate(&open, 201, 10, &options(36_000_000));
        let e = f.admit().unwrap_err();
        assert_eq!(
            e,
            SessionRefusal::TooManyRobots {
                robots: 201,
                max_robots: 200,
                table_bytes: 180_000,
                bound_bytes: 36_000_000
            }
        );
        assert_eq!(e.field(), "robots");
        assert!(e.to_string().contains("holds 200"), "{e}");
        assert_eq!(SessionFootprint::estimate(&open, 200, 10, &options(36_000_000)).admit(), Ok(()));
    }

    #[test]
    fn the_figures_saturate() {
        let open = Grid::new(300, 300, vec![true; 90_000]).unwrap();
        let f = SessionFootprint::estimate(&open, usize::MAX, usize::MAX, &options(usize::MAX));
        assert_eq!((f.total_bytes(), f.ceiling_bytes()), (u64::MAX, u64::MAX));
    }
}
