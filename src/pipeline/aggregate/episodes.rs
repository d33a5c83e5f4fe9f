//! Episode rollouts: the model rolled out on a fresh one-shot instance,
//! checked every few steps against the expert from where the robots stand,
//! and the configurations where it goes wrong (a regression, a stall, a
//! jump in what the expert says the rest costs, or time up short of the
//! goals) labelled with the expert's plan. Session rollouts are `sessions`.

use super::{configuration, AggregateConfig, Found, Labelled, Trigger};
use crate::core::{Instance, PlanMetrics, Solution};
use crate::planner::{Episode, PlannerOptions, RunError, StepBuffers};
use crate::policy::{BatchPolicy, TorchPolicy};
use std::sync::Arc;

/// A check of a rollout: the robots' sum of distances, and the expert's plan
/// from where they were with what it costs (the plan is taken when it is
/// labelled, the cost stays for judging the next window).
struct Check {
    t: usize,
    sum_of_distances: u64,
    cost: Option<PlanCost>,
    plan: Option<(Instance, Solution)>,
}

/// What judging a window needs of an expert plan.
struct PlanCost {
    sum_of_costs: u64,
    /// Each agent's arrival step in the plan.
    arrival: Vec<Option<usize>>,
}

pub(super) fn rollout(
    instance: Arc<Instance>,
    policy: &mut TorchPolicy,
    options: &PlannerOptions,
    config: &AggregateConfig,
    expert: &(dyn Fn(&Instance) -> Option<Solution> + Sync),
    seed: u64,
) -> Result<Found, RunError> {
    let spec = policy.spec();
    let mut episode = Episode::new(instance.clone(), options.clone(), spec, seed)?;
    let mut buffers = StepBuffers::new(spec);
    let mut found = Found { robots: instance.num_agents(), ..Found::default() };
    let mut last: Option<Check> = None;
    let mut windows = 0;
    loop {
        let t = episode.step();
        // The episode is done once every robot is home or at its step limit.
        let done = episode.is_done();
        if t % config.check_every == 0 || done {
            let positions = episode.positions();
            found.home = positions.iter().zip(instance.goals()).filter(|(p, g)| p == g).count();
            if found.home == positions.len() {
                found.all_home = true;
                break;
            }
            if windows == config.max_windows_per_rollout {
                // Nothing more will be labelled: roll on to the end for the
                // report, without asking the expert.
                if done {
                    break;
                }
                step_policy(&mut episode, policy, &mut buffers)?;
                continue;
            }
            found.checks += 1;
            let sum_of_distances =
                positions.iter().enumerate().map(|(a, &c)| instance.distances().get(a, c) as u64).sum();
            let plan = configuration(&instance, positions, instance.goals()).and_then(|i| expert(&i).map(|p| (i, p)));
            if plan.is_none() {
                found.expert_failures += 1;
            }
            let cost = plan.as_ref().map(|(i, p)| {
                let m = PlanMetrics::compute(i, p, None);
                PlanCost { sum_of_costs: m.sum_of_costs, arrival: m.arrival }
            });
            let mut check = Check { t, sum_of_distances, cost, plan };
            let triggers = judge(last.as_ref(), &check, done, config.cost_jump);
            if !triggers.is_empty() && windows < config.max_windows_per_rollout {
                windows += 1;
                found.windows_triggered += 1;
                triggers.iter().for_each(|&t| found.triggers.add(t));
                // Each end is labelled once: a window's start is the last
                // window's end, already taken if that window was labelled.
                let ends = [last.as_mut().and_then(|l| l.plan.take()), check.plan.take()];
                found.labelled.extend(ends.into_iter().flatten().map(|(instance, plan)| Labelled { instance, plan }));
            }
            last = Some(check);
            if done {
                break;
            }
        }
        step_policy(&mut episode, policy, &mut buffers)?;
    }
    Ok(found)
}

/// The policy's answer for the episode's current step, applied.
fn step_policy(episode: &mut Episode, policy: &mut TorchPolicy, buffers: &mut StepBuffers) -> Result<(), RunError> {
    episode.step_with(Some(policy), buffers).map(drop)
}

/// The triggers of the window from `last` to `now` (only short-of-goal for
/// the first check, which has no window behind it).
fn judge(last: Option<&Check>, now: &Check, at_limit: bool, cost_jump: f64) -> Vec<Trigger> {
    let mut out = Vec::new();
    if at_limit {
        out.push(Trigger::ShortOfGoal);
    }
    let Some(last) = last else { return out };
    if now.sum_of_distances > last.sum_of_distances {
        out.push(Trigger::Regression);
    } else if now.sum_of_distances == last.sum_of_distances {
        out.push(Trigger::Stall);
    }
    if let (Some(c0), Some(c1)) = (&last.cost, &now.cost) {
        let steps = now.t - last.t;
        // What following the expert's plan for the window would have saved.
        let progress: u64 = c0.arrival.iter().map(|a| a.unwrap_or(usize::MAX).min(steps) as u64).sum();
        let expected = c0.sum_of_costs.saturating_sub(progress);
        if progress > 0 && c1.sum_of_costs as f64 > expected as f64 + cost_jump * progress as f64 {
            out.push(Trigger::CostJump);
        }
    }
    out
}
