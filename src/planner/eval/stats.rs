//! The statistics `himap eval` reports: one record per run, summaries per
//! (configuration, folder) with 95 % confidence intervals over instances.

use crate::core::PlanMetrics;
use crate::planner::step::episode::Episode;

/// Two-sided 97.5 % quantiles of Student's t for 1..=30 degrees of freedom.
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131, 2.120,
    2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
];

/// The `q` quantile (0 to 1) of ascending `sorted` values, by nearest rank;
/// NaN when there are none.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Mean and the half-width of its 95 % confidence interval (Student's t over
/// the values; 0 half-width for fewer than two values).
pub fn mean_ci95(values: &[f64]) -> (f64, f64) {
    let n = values.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let df = n - 1;
    let t = match df {
        1..=30 => T975[df - 1],
        31..=60 => 2.000,
        61..=120 => 1.980,
        _ => 1.960,
    };
    (mean, t * (var / n as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confidence_interval_of_known_values() {
        let (m, h) = mean_ci95(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert!((m - 3.0).abs() < 1e-12);
        // s = √2.5, t(4) = 2.776: 2.776 · √2.5 / √5.
        assert!((h - 2.776 * (2.5f64 / 5.0).sqrt()).abs() < 1e-9);
        assert_eq!(mean_ci95(&[7.0]), (7.0, 0.0));
    }
}

/// One finished episode as `himap eval` records it (a row of `--json`/`--csv`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct RunRecord {
    pub config: String,
    pub folder: String,
    pub instance: String,
    pub agents: usize,
    pub seed: u64,
    pub success_rate: f64,
    pub all_arrived: bool,
    pub makespan: Option<usize>,
    pub sum_of_costs: u64,
    pub steps: usize,
    pub step_limit: usize,
    pub agent_steps: u64,
    pub seconds: f64,
    /// Shielded and PIBT modes: LaCAM fallbacks, and the steps taken from them.
    pub fallbacks: usize,
    pub fallback_steps: usize,
}

impl RunRecord {
    /// The record of a finished episode; `seconds` and `agent_steps` as
    /// [`drive`] reports them.
    pub fn new(
        config: &str,
        folder: &str,
        instance: &str,
        seed: u64,
        episode: &Episode,
        seconds: f64,
        agent_steps: u64,
    ) -> RunRecord {
        let m = episode.metrics();
        let mut r = RunRecord::of_metrics(config, folder, instance, seed, &m, episode.step_limit(), seconds);
        r.agent_steps = agent_steps;
        if let Some(s) = episode.shield_stats() {
            r.fallbacks = s.fallbacks;
            r.fallback_steps = s.fallback_steps;
        }
        r
    }

    /// The record of a plan from metrics (whole-plan solvers, or a failed
    /// solve: metrics of the starts alone, nobody arrived).
    pub fn of_metrics(
        config: &str,
        folder: &str,
        instance: &str,
        seed: u64,
        m: &PlanMetrics,
        step_limit: usize,
        seconds: f64,
    ) -> RunRecord {
        RunRecord {
            config: config.to_string(),
            folder: folder.to_string(),
            instance: instance.to_string(),
            agents: m.num_agents(),
            seed,
            success_rate: m.success_rate(),
            all_arrived: m.all_arrived(),
            makespan: m.makespan,
            sum_of_costs: m.sum_of_costs,
            steps: m.steps,
            step_limit,
            agent_steps: (m.steps * m.num_agents()) as u64,
            seconds,
            fallbacks: 0,
            fallback_steps: 0,
        }
    }
}

/// A value with its 95 % confidence half-width.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Estimate {
    pub mean: f64,
    pub ci95: f64,
    /// Values it is over (instances, or solved instances).
    pub n: usize,
}

impl Estimate {
    pub fn of(values: &[f64]) -> Estimate {
        let (mean, ci95) = mean_ci95(values);
        Estimate { mean, ci95, n: values.len() }
    }
}

/// One (configuration, folder) line of the report. Per instance, seeds are
/// averaged first; the intervals are then over instances. Makespan and sum of
/// costs are over solved runs (every agent arrived) only.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    pub config: String,
    pub folder: String,
    pub mean_agents: f64,
    pub instances: usize,
    pub success_rate: Estimate,
    pub all_agents_success: Estimate,
    pub makespan: Estimate,
    pub sum_of_costs: Estimate,
    /// Per instance: agent-steps over its time in flight. Episodes in flight
    /// share the engine, so this is the instance's share of the throughput; the
    /// aggregate is `DriveTimings::agent_steps / wall_seconds`.
    pub agent_steps_per_second: Estimate,
    /// Wall seconds per run (per instance, seeds averaged).
    pub seconds: Estimate,
    /// Share of runs with at least one LaCAM fallback, and the mean number of
    /// steps per run taken from fallback plans.
    pub fallback_share: f64,
    pub fallback_steps: f64,
}

pub fn summarize(records: &[RunRecord]) -> Vec<Summary> {
    let mut keys: Vec<(String, String)> = Vec::new();
    for r in records {
        let k = (r.config.clone(), r.folder.clone());
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    keys.into_iter()
        .map(|(config, folder)| {
            let rows: Vec<&RunRecord> = records.iter().filter(|r| r.config == config && r.folder == folder).collect();
            let mut names: Vec<&str> = rows.iter().map(|r| r.instance.as_str()).collect();
            names.sort();
            names.dedup();
            let per_instance = |f: &dyn Fn(&RunRecord) -> Option<f64>| -> Vec<f64> {
                names
                    .iter()
                    .filter_map(|n| {
                        let v: Vec<f64> = rows.iter().filter(|r| r.instance == *n).filter_map(|r| f(r)).collect();
                        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
                    })
                    .collect()
            };
            let solved = |r: &RunRecord| r.all_arrived;
            Summary {
                mean_agents: rows.iter().map(|r| r.agents as f64).sum::<f64>() / rows.len().max(1) as f64,
                instances: names.len(),
                success_rate: Estimate::of(&per_instance(&|r| Some(r.success_rate))),
                all_agents_success: Estimate::of(&per_instance(&|r| Some(if r.all_arrived { 1.0 } else { 0.0 }))),
                makespan: Estimate::of(&per_instance(&|r| if solved(r) { r.makespan.map(|m| m as f64) } else { None })),
                sum_of_costs: Estimate::of(&per_instance(&|r| solved(r).then_some(r.sum_of_costs as f64))),
                agent_steps_per_second: Estimate::of(&per_instance(&|r| {
                    (r.seconds > 0.0).then(|| r.agent_steps as f64 / r.seconds)
                })),
                seconds: Estimate::of(&per_instance(&|r| Some(r.seconds))),
                fallback_share: rows.iter().filter(|r| r.fallbacks > 0).count() as f64 / rows.len().max(1) as f64,
                fallback_steps: rows.iter().map(|r| r.fallback_steps as f64).sum::<f64>() / rows.len().max(1) as f64,
                config,
                folder,
            }
        })
        .collect()
}

#[cfg(test)]
mod summary_tests {
    use super::*;

    fn record(instance: &str, seed: u64, success: f64, all: bool, soc: u64) -> RunRecord {
        RunRecord {
            config: "himap".into(),
            folder: "agents-004".into(),
            instance: instance.into(),
            agents: 4,
            seed,
            success_rate: success,
            all_arrived: all,
            makespan: all.then_some(10),
            sum_of_costs: soc,
            steps: 10,
            step_limit: 256,
            agent_steps: 40,
            seconds: 1.0,
            fallbacks: 0,
            fallback_steps: 0,
        }
    }

    #[test]
    fn seeds_are_averaged_per_instance_and_costs_are_over_solved_runs() {
        let rows = vec![
            record("000", 0, 1.0, true, 30),
            record("000", 1, 0.5, false, 500),
            record("001", 0, 1.0, true, 50),
            record("001", 1, 1.0, true, 70),
        ];
        let s = &summarize(&rows)[0];
        assert_eq!(s.instances, 2);
        assert!((s.success_rate.mean - 0.875).abs() < 1e-12);
        assert!((s.all_agents_success.mean - 0.75).abs() < 1e-12);
        // Instance 000: only the solved run (30); instance 001: mean of 50 and 70.
        assert!((s.sum_of_costs.mean - 45.0).abs() < 1e-12);
        assert_eq!(s.sum_of_costs.n, 2);
    }
}
