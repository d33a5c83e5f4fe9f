//! What one plan holds in memory, so a server can refuse a plan it cannot
//! afford before starting it (the service's `limits.max_plan_memory_mb`).
//!
//! The figure is measured, not derived: peak RSS of `himap plan` on
//! warehouse-20-40-10-2-1 (321 × 123) at 200, 400 and 800 robots grows by
//! 6.4 to 8.2 bytes per robot per map cell in `shielded` mode (runs vary)
//! and 4.3 in `pibt` (BENCHMARKS.md, "Memory per plan"); this takes the
//! upper envelope. The cost-to-go table is 4 of them
//! (`core::distance`, a u32 per robot per cell). The model and libtorch
//! (120 to 210 MB, the fits' intercepts) are paid once per server, not per plan.

/// Bytes per robot per map cell of the costliest stepped mode, rounded up.
pub const BYTES_PER_ROBOT_CELL: u64 = 9;

/// Estimated resident bytes of one plan of `robots` on a map of `cells` cells.
pub fn plan_bytes(cells: usize, robots: usize) -> u64 {
    BYTES_PER_ROBOT_CELL.saturating_mul(cells as u64).saturating_mul(robots as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_largest_shared_instance_costs_about_what_was_measured() {
        // 800 robots on 321 x 123: 322 to 439 MB peak RSS measured, 120 to 210 MB of it the model.
        let mb = plan_bytes(321 * 123, 800) as f64 / 1e6;
        assert!((250.0..300.0).contains(&mb), "{mb}");
        assert_eq!(plan_bytes(usize::MAX, usize::MAX), u64::MAX, "saturates");
    }
}
