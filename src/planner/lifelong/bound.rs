//! The congestion-free bound of a lifelong problem: the same tasks, the same
//! reveal and assignment rules, but every robot walks its shortest path as
//! if it were alone (robots pass through each other). Throughput against it
//! shows what congestion costs at each team size. It is a bound for this
//! assignment rule, not for every possible one.

use crate::core::goal_tables::{table_bytes, GoalTable, GoalTables, TableWidth};
use crate::core::grid::{Cell, Grid};
use crate::planner::lifelong::tasks::{Errands, Regions, TaskBoard};
use std::sync::Arc;

/// Tasks finished in `steps` steps with no robot ever in another's way.
pub fn congestion_free_tasks(
    grid: Arc<Grid>,
    starts: &[Cell],
    tasks: Vec<Errands>,
    pool_size: usize,
    steps: usize,
    table_cache_bytes: usize,
) -> usize {
    let mut board = TaskBoard::new(grid.clone(), Regions::of(&grid), tasks, pool_size, starts.len());
    let mut at = starts.to_vec();
    board.assign_free(&at, |_| false, None);
    // Room for every robot's table at once: a bound on throughput must not
    // have robots wait for memory.
    let one = table_bytes(grid.free_count(), TableWidth::for_map(&grid));
    let mut tables = GoalTables::new(grid.clone(), table_cache_bytes.max(one.saturating_mul(starts.len())));
    // Each robot keeps its errand's table, as a session does: the cache is
    // asked only when an errand changes.
    let mut held: Vec<Option<(Cell, GoalTable)>> = vec![None; starts.len()];
    for _ in 0..steps {
        for (r, slot) in held.iter_mut().enumerate() {
            if slot.as_ref().is_some_and(|(goal, _)| Some(*goal) != board.next_errand(r)) {
                *slot = None;
            }
        }
        for (r, here) in at.iter_mut().enumerate() {
            let Some(errand) = board.next_errand(r) else { continue };
            if held[r].is_none() {
                held[r] = tables.get(errand).map(|table| (errand, table));
            }
            let Some((_, table)) = &held[r] else { continue };
            let free = tables.free_cells();
            let d = |c: Cell| free.distance(table, c);
            if let Some(next) = grid.neighbors(*here).min_by_key(|&c| d(c)).filter(|&c| d(c) < d(*here)) {
                *here = next;
            }
        }
        for (r, &here) in at.iter().enumerate() {
            // Only the errand progress matters here; the board counts finishes.
            board.arrive(r, here);
        }
        board.assign_free(&at, |_| false, None);
    }
    board.finished()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alone_on_a_corridor_a_robot_walks_straight_to_each_errand() {
        let g = Arc::new(Grid::new(6, 1, vec![true; 6]).unwrap());
        // 5 steps out, 5 back, 5 out: three tasks in 15 steps.
        let tasks = vec![vec![Cell(5)], vec![Cell(0)], vec![Cell(5)], vec![Cell(0)]];
        assert_eq!(congestion_free_tasks(g.clone(), &[Cell(0)], tasks.clone(), 1, 15, 1 << 20), 3);
        assert_eq!(congestion_free_tasks(g, &[Cell(0)], tasks, 1, 14, 1 << 20), 2);
    }
}
