//! Session rollouts (issue 27): the model rolled out in all-day operation
//! rather than on one-shot plans. A generated instance gives the robots'
//! starts and first goals; the fleet session steps them in `shielded` (the
//! policy under the PIBT shield), and a robot that reaches its goal is given
//! the next one at once, uniform over the free cells no other robot is
//! heading for (POGEMA's lifelong goals; distinct goals keep every
//! configuration a one-shot instance the expert can plan).
//!
//! Every `check_every` steps the window since the last check is judged
//! ([`judge_window`]): did throughput fall, were many robots held up? A
//! triggered window stores the configuration where it began (what the
//! expert would have done) and where it ended (how to recover), each with
//! the expert's plan from there to the robots' current goals: a window
//! ahead labelled by search from the current configuration.

use super::{configuration, Found, Labelled, Trigger};
use crate::core::distance::UNREACHABLE;
use crate::core::{Cell, Instance, Solution};
use crate::planner::lifelong::fresh_goals::FreshGoals;
use crate::planner::lifelong::{Session, SessionConfig, SessionOptions};
use crate::planner::Mode;
use crate::policy::BatchPolicy;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a session rollout needs of the round's config.
#[derive(Clone, Copy, Debug)]
pub(super) struct SessionRollout {
    pub steps: usize,
    pub check_every: usize,
    pub throughput_drop: f64,
    pub delayed_share: f64,
    pub max_windows: usize,
}

/// One window of a session, as [`judge_window`] sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Window {
    /// Goals reached in the window.
    pub reached: usize,
    /// Robots that headed for one goal the whole window (the others reached
    /// theirs in it).
    pub heading: usize,
    /// Those of them that came at most half the window's steps nearer to it
    /// (held up for half the window or more; standing still included).
    pub delayed: usize,
}

/// The triggers of `now`, after the `earlier` windows' goals reached: a
/// throughput drop (fewer goals than `1 − throughput_drop` of the earlier
/// windows' mean, once two are behind it: the first window starts from
/// rest) and delayed robots (at least `delayed_share` of those heading for
/// one goal throughout).
pub(super) fn judge_window(earlier: &[usize], now: Window, throughput_drop: f64, delayed_share: f64) -> Vec<Trigger> {
    let mut out = Vec::new();
    if earlier.len() >= 2 {
        let mean = earlier.iter().sum::<usize>() as f64 / earlier.len() as f64;
        if (now.reached as f64) < (1.0 - throughput_drop) * mean {
            out.push(Trigger::ThroughputDrop);
        }
    }
    if now.heading > 0 && now.delayed as f64 >= delayed_share * now.heading as f64 {
        out.push(Trigger::Delayed);
    }
    out
}

/// Rolls `policy` out on `instance` as a session and labels its triggered
/// windows with `expert`.
pub(super) fn rollout(
    instance: &Instance,
    policy: &mut dyn BatchPolicy,
    rules: SessionRollout,
    expert: &(dyn Fn(&Instance) -> Option<Solution> + Sync),
    seed: u64,
) -> Result<Found, String> {
    let grid = instance.shared_grid().clone();
    let n = instance.num_agents();
    // Training data should not depend on how busy the machine is: a budget
    // this wide gives every robot its policy row at every step.
    let config = SessionConfig { mode: Mode::Shielded, step_seconds: 60.0, seed, ..SessionConfig::default() };
    let options =
        config.options(policy.spec(), SessionOptions::default().table_cache_bytes).map_err(|e| e.to_string())?;
    let mut session =
        Session::new(grid.clone(), instance.starts(), Vec::new(), 0, options).map_err(|e| e.to_string())?;
    let mut goals = instance.goals().to_vec();
    let first: Vec<(usize, Option<Cell>)> = goals.iter().enumerate().map(|(r, &g)| (r, Some(g))).collect();
    session.set_goals(&first).map_err(|e| e.to_string())?;
    // Goals come from the robots' own part of the map (they all share one).
    let reachable = |c: Cell| grid.is_passable(c) && instance.distances().get(0, c) != UNREACHABLE;
    let free: Vec<Cell> = (0..grid.num_cells() as u32).map(Cell).filter(|&c| reachable(c)).collect();
    let mut rule = FreshGoals::new(grid.num_cells(), free, ChaCha8Rng::seed_from_u64(seed ^ 0x6A05_1500));
    goals.iter().for_each(|&g| rule.claim(g));

    let mut found = Found { robots: n, ..Found::default() };
    let mut window_start = (session.positions().to_vec(), goals.clone());
    let mut reached_in_window = 0;
    let mut earlier = Vec::new();
    let mut labelled_windows = 0;
    let mut last_labelled = false;
    for t in 1..=rules.steps {
        let report = session.step(Some(&mut *policy)).map_err(|e| e.to_string())?;
        let mut next = Vec::with_capacity(report.reached.len());
        for &r in &report.reached {
            goals[r] = rule.replace(goals[r]);
            next.push((r, Some(goals[r])));
        }
        session.set_goals(&next).map_err(|e| e.to_string())?;
        reached_in_window += report.reached.len();
        found.goals_reached += report.reached.len();
        if t % rules.check_every != 0 || labelled_windows == rules.max_windows {
            continue;
        }
        found.checks += 1;
        let positions = session.positions();
        let (mut heading, mut delayed) = (0, 0);
        // A robot with one goal the whole window is steered by that goal's
        // table, which the session already holds.
        for r in (0..n).filter(|&r| goals[r] == window_start.1[r]) {
            heading += 1;
            let came = session.cost_to_go(r, window_start.0[r]).saturating_sub(session.cost_to_go(r, positions[r]));
            delayed += (2 * came as usize <= rules.check_every) as usize;
        }
        found.heading += heading;
        found.delayed += delayed;
        let window = Window { reached: reached_in_window, heading, delayed };
        let triggers = judge_window(&earlier, window, rules.throughput_drop, rules.delayed_share);
        if !triggers.is_empty() {
            labelled_windows += 1;
            found.windows_triggered += 1;
            triggers.iter().for_each(|&t| found.triggers.add(t));
            // A window's start is the last window's end, already labelled
            // if that window was.
            let start = (!last_labelled).then_some((&window_start.0[..], &window_start.1[..]));
            for (at, towards) in start.into_iter().chain([(positions, &goals[..])]) {
                let plan = configuration(instance, at, towards).and_then(|i| expert(&i).map(|p| (i, p)));
                match plan {
                    Some((instance, plan)) => found.labelled.push(Labelled { instance, plan }),
                    None => found.expert_failures += 1,
                }
            }
        }
        last_labelled = !triggers.is_empty();
        earlier.push(reached_in_window);
        reached_in_window = 0;
        window_start = (positions.to_vec(), goals.clone());
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn window(reached: usize, delayed: usize) -> Window {
        Window { reached, heading: 100, delayed }
    }

    #[test]
    fn a_window_well_below_the_earlier_mean_is_a_throughput_drop() {
        assert_eq!(judge_window(&[10, 12], window(8, 0), 0.2, 0.25), vec![Trigger::ThroughputDrop]);
        assert!(judge_window(&[10, 12], window(9, 0), 0.2, 0.25).is_empty(), "8.8 is the line");
        // One window behind is not enough to judge (the first starts from rest).
        assert!(judge_window(&[10], window(0, 0), 0.2, 0.25).is_empty());
    }

    #[test]
    fn a_window_with_many_robots_held_up_is_delayed() {
        assert_eq!(judge_window(&[], window(5, 25), 0.2, 0.25), vec![Trigger::Delayed]);
        assert!(judge_window(&[], window(5, 24), 0.2, 0.25).is_empty());
        let both = judge_window(&[10, 10], window(0, 30), 0.2, 0.25);
        assert_eq!(both, vec![Trigger::ThroughputDrop, Trigger::Delayed]);
        // Every robot reached its goal in the window: nobody to judge.
        let none = Window { reached: 9, heading: 0, delayed: 0 };
        assert!(judge_window(&[], none, 0.2, 0.0).is_empty());
    }
}
