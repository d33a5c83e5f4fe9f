//! How many policy rows a shielded session step can afford.
//!
//! Inference is the step's one cost that grows with the robots the policy
//! orders, so the session measures it (seconds per row, from the steps
//! before) and caps the next step's rows to what the time left in its budget
//! buys. Robots left out that step go by distance under the same PIBT, so an
//! unaffordable policy degrades to `pibt` instead of overrunning.

use std::time::Duration;

/// Rows of the first step, before any measurement: a batch the engine
/// runs in tens of milliseconds on 2 cores.
const FIRST_ROWS: usize = 256;
/// Share of the time left that inference may plan to use: the rest covers
/// PIBT, bookkeeping and a forward pass slower than the last ones. At 0.7,
/// `warehouse_large_5000` in `shielded` ran its step p99 to 1.04 s and
/// overran 14 steps of 1 000 (BENCHMARKS.md, "Lifelong operation").
const INFERENCE_SHARE: f64 = 0.6;
/// Weight of the newest measurement in the running mean.
const NEWEST: f64 = 0.3;

#[derive(Clone, Debug, Default)]
pub struct RowBudget {
    /// Running mean of a step's seconds per policy row (None: not measured).
    seconds_per_row: Option<f64>,
}

impl RowBudget {
    /// The rows a step with `left` of its budget may infer (at least one,
    /// so the measurement never stops).
    pub fn affordable(&self, left: Duration) -> usize {
        match self.seconds_per_row {
            None => FIRST_ROWS,
            Some(s) => ((left.as_secs_f64() * INFERENCE_SHARE / s) as usize).max(1),
        }
    }

    /// A step inferred `rows` rows and took `took` (its whole policy step:
    /// encoding, the forward pass and PIBT, so the cap errs low).
    pub fn record(&mut self, rows: usize, took: Duration) {
        if rows == 0 {
            return;
        }
        let now = took.as_secs_f64() / rows as f64;
        self.seconds_per_row = Some(match self.seconds_per_row {
            None => now,
            Some(mean) => mean + NEWEST * (now - mean),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cap_follows_the_measured_cost_per_row() {
        let mut rows = RowBudget::default();
        assert_eq!(rows.affordable(Duration::from_secs(1)), FIRST_ROWS);
        rows.record(0, Duration::from_millis(5));
        assert_eq!(rows.affordable(Duration::from_secs(1)), FIRST_ROWS, "a step without rows measures nothing");
        rows.record(1000, Duration::from_millis(100));
        // 0.1 ms a row, 60 % of 1 s: 6 000 rows (less a rounding).
        assert!((5990..=6000).contains(&rows.affordable(Duration::from_secs(1))));
        // Slower steps lower the cap; it never falls to 0.
        rows.record(100, Duration::from_secs(10));
        assert!(rows.affordable(Duration::from_secs(1)) < 100);
        assert_eq!(rows.affordable(Duration::ZERO), 1);
    }
}
