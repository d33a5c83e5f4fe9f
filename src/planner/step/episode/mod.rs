//! One episode: agents planned step by step as a plain state machine
//! (observe → apply) that never touches tch, so a synchronous driver, an async
//! service task, a lifelong session or a test can drive it with logits from
//! anywhere. The planner's one step: a one-shot plan is an episode whose
//! goals never change ([`Fixed`]); a lifelong session drives one whose goals
//! it changes between steps ([`Open`], [`Episode::steer`]).

mod fallback;
mod open_goals;

pub use fallback::SearchControl;

use crate::core::distance::Targets;
use crate::core::{Action, Cell, Coord, Instance, PlanMetrics, Solution, StepChecker, Violation};
use crate::planner::options::{PlannerOptions, PolicyOrder, PolicyReach, ShieldOptions, StepRule};
use crate::planner::step::aim::{Aim, Fixed};
use crate::planner::step::conflicts::ConflictResolver;
use crate::planner::step::shield::{Neighbourhoods, PolicyPreference, Progress, ShieldStats};
use crate::planner::step::techniques::{allowed_actions, choose, masked_softmax};
use crate::planner::step::turning::Turning;
use crate::policy::observation::{Encoder, ObservationBatch, ObservationError, ObservationSpec, World};
use crate::solvers::flow::FlowGuides;
use crate::solvers::guidance::Guidance;
use crate::solvers::guides::Guides;
use crate::solvers::pibt::Pibt;
use crate::solvers::Budget;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;
use std::sync::Arc;
use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum EpisodeError {
    #[error(transparent)]
    View(#[from] ObservationError),
    #[error("the temperature must be positive and finite, got {0}")]
    Temperature(f32),
    #[error("expected {expected} logits ({agents} acting agents × 5), got {got}")]
    LogitCount { expected: usize, agents: usize, got: usize },
    #[error("the episode is already done")]
    Done,
    /// A planner bug caught by the validator's step check before emitting.
    #[error("planner produced an invalid step: {0}")]
    InvalidStep(Violation),
    /// The paper's correction freezes agents on their goals for good, which
    /// goals that change cannot have.
    #[error("goals that change need a shielded step (the `shielded` or `pibt` mode)")]
    OpenNeedsShield,
    /// A planner bug: the rotation model's step is not one action.
    #[error("planner produced a rotation-model step that is not one action for agent {agent}")]
    NotOneAction { agent: usize },
}

/// What one step produced.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct StepOutcome {
    /// The time step just reached (1 after the first `apply`).
    pub step: usize,
    /// Every agent's position at `step`.
    pub positions: Vec<Coord>,
    /// Which agents are on their goal at `step`.
    pub on_goal: Vec<bool>,
    /// Agents whose action was changed by conflict resolution this step (in
    /// shielded mode: agents the shield did not give their first choice).
    pub sent_back: usize,
    /// Every agent is on its goal, or the step limit is reached.
    pub done: bool,
}

pub struct Episode<A: Aim = Fixed> {
    aim: A,
    options: PlannerOptions,
    step_limit: usize,
    rng: ChaCha8Rng,
    encoder: Encoder,
    resolver: ConflictResolver,
    checker: StepChecker,
    /// Positions per agent, oldest first: the whole plan for fixed goals
    /// (`paths[agent][t]`), the last `history` steps and now for open ones.
    paths: Vec<Vec<Cell>>,
    positions: Vec<Cell>,
    /// Frozen on the goal and drawn as an obstacle (technique 3 on).
    finished: Vec<bool>,
    /// Agents that act this step, in order: the rows of `observe`.
    acting: Vec<usize>,
    next: Vec<Cell>,
    t: usize,
    done: bool,
    /// The shielded step's state (None: the paper's conflict correction).
    shield: Option<Shield>,
    search: SearchControl,
    /// At most this many policy rows a step (None: every acting agent); the
    /// others take PIBT's shortest-path order.
    row_limit: Option<usize>,
    /// Where the next capped step's rows start among the agents due rows,
    /// so that the cap rotates over them.
    row_offset: usize,
    /// Goals or positions changed since `acting` was worked out.
    stale: bool,
    /// The rotation model's headings (None: the grid model).
    turning: Option<Turning>,
    /// Who has company, for the `contested` reach.
    neighbourhoods: Neighbourhoods,
}

/// State of a shielded episode.
struct Shield {
    options: ShieldOptions,
    /// How the policy orders cells; None: PIBT alone (no policy rows).
    order: Option<PolicyOrder>,
    progress: Progress,
    priorities: Vec<f64>,
    probs: Vec<Option<[f32; Action::COUNT]>>,
    first_choice: Vec<Option<Cell>>,
    /// LaCAM's plan from a fallback, still to be walked.
    queued: VecDeque<Vec<Cell>>,
    /// The episode has stalled and a deferred fallback waits for its driver.
    fallback_due: bool,
    /// Guide paths from the starts (None: guidance off, or it did not finish
    /// within its budget).
    guidance: Option<Guidance>,
    /// Flow guides for open goals (None: off).
    flow: Option<FlowGuides>,
    stats: ShieldStats,
    seed: u64,
}

/// The most one episode spends on its guide paths before the first step.
const GUIDANCE_SECONDS: f64 = 1.0;

impl Episode<Fixed> {
    /// A one-shot plan of `instance`. `spec` is the policy's observation;
    /// `seed` fixes the sampling.
    pub fn new(
        instance: Arc<Instance>,
        options: PlannerOptions,
        spec: ObservationSpec,
        seed: u64,
    ) -> Result<Episode, EpisodeError> {
        let step_limit = options.step_limit(instance.grid());
        let starts = instance.starts().to_vec();
        let mut ep = Episode::start(Fixed(instance.clone()), &starts, options, spec, seed, step_limit)?;
        if let Some(shield) = ep.shield.as_mut() {
            let passes = shield.options.guidance_passes;
            shield.guidance = (passes > 0)
                .then(|| Guidance::spread(&instance, &starts, passes, &Budget::seconds(GUIDANCE_SECONDS)).ok())
                .flatten();
        }
        Ok(ep)
    }

    pub fn instance(&self) -> &Arc<Instance> {
        &self.aim.0
    }

    /// The plan so far (the whole plan once done).
    pub fn solution(&self) -> Solution {
        Solution::from_cells(self.aim.grid(), &self.paths)
    }

    /// The plan's metrics, non-arrived agents costing the step limit.
    pub fn metrics(&self) -> PlanMetrics {
        PlanMetrics::compute(&self.aim.0, &self.solution(), Some(self.step_limit))
    }
}

impl<A: Aim> Episode<A> {
    fn start(
        aim: A,
        starts: &[Cell],
        options: PlannerOptions,
        spec: ObservationSpec,
        seed: u64,
        step_limit: usize,
    ) -> Result<Episode<A>, EpisodeError> {
        let encoder = Encoder::new(spec)?;
        if !(options.temperature > 0.0 && options.temperature.is_finite()) {
            return Err(EpisodeError::Temperature(options.temperature));
        }
        let grid = aim.grid();
        let positions = starts.to_vec();
        let n = positions.len();
        let shield_rule = match &options.step {
            StepRule::Corrected => None,
            StepRule::Shielded { shield, order } => Some((shield.clone(), Some(*order))),
            StepRule::Pibt(shield) => Some((shield.clone(), None)),
        };
        let shield = shield_rule.map(|(o, order)| Shield {
            guidance: None,
            flow: None,
            options: o,
            order,
            progress: Progress::new(&aim, starts),
            priorities: Vec::with_capacity(n),
            probs: vec![None; n],
            first_choice: vec![None; n],
            queued: VecDeque::new(),
            fallback_due: false,
            stats: ShieldStats::default(),
            seed,
        });
        let mut ep = Episode {
            shield,
            resolver: ConflictResolver::new(grid.num_cells()),
            checker: StepChecker::new(grid),
            paths: positions.iter().map(|&c| vec![c]).collect(),
            finished: vec![false; n],
            acting: Vec::with_capacity(n),
            next: positions.clone(),
            positions,
            encoder,
            rng: ChaCha8Rng::seed_from_u64(seed),
            step_limit,
            options,
            aim,
            t: 0,
            done: false,
            search: SearchControl::default(),
            row_limit: None,
            row_offset: 0,
            stale: false,
            turning: None,
            neighbourhoods: Neighbourhoods::default(),
        };
        ep.after_step();
        Ok(ep)
    }

    /// Updates who is finished, who acts next and whether the plan has ended.
    fn after_step(&mut self) {
        self.stale = false;
        let goals = self.aim.goals();
        let mut all_home = true;
        self.acting.clear();
        // Shielded: who is on its goal now (a pushed agent acts again); no
        // rows while a fallback plan is walked or without a policy.
        let shield_rows = self.shield.as_ref().map(|s| s.order.is_some() && s.queued.is_empty());
        let reach = self.shield.as_ref().map_or(PolicyReach::Every, |s| s.options.reach);
        let contested = matches!((shield_rows, reach), (Some(true), PolicyReach::Contested));
        if contested {
            self.neighbourhoods.update(self.aim.grid(), &self.positions);
        }
        for (i, &p) in self.positions.iter().enumerate() {
            let home = p == goals[i];
            all_home &= home;
            match shield_rows {
                None if self.options.finished_as_obstacles && home => self.finished[i] = true,
                None => {}
                Some(_) => self.finished[i] = home && self.options.finished_as_obstacles,
            }
            let acts = match shield_rows {
                None => !self.finished[i],
                Some(rows) => rows && !home && (!contested || self.neighbourhoods.contested(i)),
            };
            if acts {
                self.acting.push(i);
            }
        }
        self.cap_rows();
        let ends_home = self.aim.instance().is_some();
        self.done = (all_home && ends_home) || self.t >= self.step_limit;
    }

    /// Keeps at most `row_limit` of the agents due rows, taking the next
    /// ones in turn each step (shielded only: the rest go by distance).
    fn cap_rows(&mut self) {
        let Some(limit) = self.row_limit.filter(|&l| l < self.acting.len() && self.shield.is_some()) else {
            return;
        };
        let due = self.acting.len();
        let from = self.row_offset % due;
        self.acting.rotate_left(from);
        self.acting.truncate(limit);
        // Row order stays agent order, as uncapped steps have it.
        self.acting.sort_unstable();
        self.row_offset = from + limit;
    }

    /// Sets how many policy rows a step may have at most (None: no cap).
    /// In the shielded step the agents left out take PIBT's shortest-path
    /// order this step; a driver short of time for inference caps its rows.
    /// Ignored by the paper's step, whose agents all need rows.
    pub fn set_row_limit(&mut self, limit: Option<usize>) {
        if self.row_limit != limit {
            self.row_limit = limit;
            self.stale = true;
        }
    }

    fn refresh(&mut self) {
        if self.stale {
            self.after_step();
        }
    }

    pub fn options(&self) -> &PlannerOptions {
        &self.options
    }

    /// The observation the episode encodes (its policy's).
    pub fn spec(&self) -> ObservationSpec {
        self.encoder.spec()
    }

    pub fn is_done(&self) -> bool {
        self.done
    }

    /// The current time step.
    pub fn step(&self) -> usize {
        self.t
    }

    pub fn step_limit(&self) -> usize {
        self.step_limit
    }

    pub fn positions(&self) -> &[Cell] {
        &self.positions
    }

    /// The agents whose observations `observe` writes, in row order (as of
    /// the last step or `observe`: goals steered since count from the next).
    pub fn acting_agents(&self) -> &[usize] {
        &self.acting
    }

    /// Appends the acting agents' observations to `batch` (which must have this
    /// episode's view) and returns how many rows it wrote; 0 once done.
    pub fn observe(&mut self, batch: &mut ObservationBatch) -> usize {
        self.refresh();
        if self.done {
            return 0;
        }
        let drawn: &[bool] = if self.options.finished_as_obstacles { &self.finished } else { &[] };
        let world = World { targets: &self.aim, positions: &self.positions, drawn_as_obstacles: drawn };
        self.encoder.encode(&world, &self.acting, batch);
        self.acting.len()
    }

    /// Takes the logits of the rows `observe` wrote (`acting × 5`), chooses and
    /// corrects every agent's action, checks the transition and advances.
    pub fn apply(&mut self, logits: &[f32]) -> Result<StepOutcome, EpisodeError> {
        self.refresh();
        if self.done {
            return Err(EpisodeError::Done);
        }
        let expected = self.acting.len() * Action::COUNT;
        if logits.len() != expected {
            return Err(EpisodeError::LogitCount { expected, agents: self.acting.len(), got: logits.len() });
        }
        let sent_back = if self.shield.is_some() { self.shielded_moves(logits) } else { self.corrected_moves(logits) };
        self.turn_moves()?;
        let grid = self.aim.grid();
        self.checker.check(grid, self.t + 1, &self.positions, &self.next).map_err(EpisodeError::InvalidStep)?;
        std::mem::swap(&mut self.positions, &mut self.next);
        if let Some(turning) = self.turning.as_mut() {
            turning.advance();
        }
        // Open goals keep only the trail the re-visit ban reads.
        let keep = if self.aim.instance().is_some() { usize::MAX } else { self.options.history + 1 };
        for (path, &p) in self.paths.iter_mut().zip(&self.positions) {
            if path.len() >= keep {
                path.remove(0);
            }
            path.push(p);
        }
        self.t += 1;
        self.after_shielded_step();
        self.after_step();
        let grid = self.aim.grid();
        let goals = self.aim.goals();
        Ok(StepOutcome {
            step: self.t,
            positions: self.positions.iter().map(|&c| grid.coord(c)).collect(),
            on_goal: self.positions.iter().zip(goals).map(|(p, g)| p == g).collect(),
            sent_back,
            done: self.done,
        })
    }

    /// In the rotation model, makes the step's cell moves forward moves and
    /// turns ([`Turning::commit`]), every agent's step checked to be one action.
    fn turn_moves(&mut self) -> Result<(), EpisodeError> {
        let Some(turning) = self.turning.as_mut() else { return Ok(()) };
        let flow = self.shield.as_ref().and_then(|s| s.flow.as_ref());
        turning
            .commit(&self.aim, &self.positions, flow, &mut self.next)
            .map_err(|agent| EpisodeError::NotOneAction { agent })
    }

    /// The paper's step: sample each acting agent's action, then send agents
    /// back until no conflict remains. Returns how many were sent back.
    fn corrected_moves(&mut self, logits: &[f32]) -> usize {
        self.next.copy_from_slice(&self.positions);
        for (row, &agent) in self.acting.iter().enumerate() {
            let grid = self.aim.grid();
            let at = self.positions[agent];
            let allowed = allowed_actions(grid, at, recent(&self.paths[agent], self.options.history));
            let l = &logits[row * Action::COUNT..(row + 1) * Action::COUNT];
            // Nothing allowed: a forced stay, the only way a banned cell is taken.
            let action = match masked_softmax(l, self.options.temperature, &allowed) {
                Some(p) => choose(&p, self.options.greedy, &mut self.rng),
                None => Action::Stay,
            };
            self.next[agent] = grid.step(at, action).unwrap_or(at);
        }
        self.resolver.resolve(&self.positions, &mut self.next)
    }

    /// The shielded step: the policy's probabilities (after τ and the re-visit
    /// ban) order each acting agent's cells and PIBT picks the joint move; or
    /// the next configuration of a fallback plan. Returns how many agents did
    /// not get their first choice.
    fn shielded_moves(&mut self, logits: &[f32]) -> usize {
        let Some(shield) = self.shield.as_mut() else { return 0 };
        if let Some(config) = shield.queued.pop_front() {
            self.next.copy_from_slice(&config);
            shield.stats.fallback_steps += 1;
            return 0;
        }
        shield.probs.fill(None);
        let grid = self.aim.grid();
        for (row, &agent) in self.acting.iter().enumerate() {
            if shield.progress.stuck(agent) >= shield.options.patience {
                continue; // impatient: the shortest-path order
            }
            let allowed =
                allowed_actions(grid, self.positions[agent], recent(&self.paths[agent], self.options.history));
            let l = &logits[row * Action::COUNT..(row + 1) * Action::COUNT];
            shield.probs[agent] = masked_softmax(l, self.options.temperature, &allowed);
        }
        shield.progress.priorities(&mut shield.priorities);
        let mut pibt = Pibt::over(&self.aim, &self.positions);
        pibt.set_priorities(&shield.priorities);
        let order = pibt.order();
        shield.first_choice.fill(None);
        let mut preference = PolicyPreference {
            probs: &shield.probs,
            greedy: self.options.greedy,
            order: shield.order,
            rng: &mut self.rng,
            first_choice: &mut shield.first_choice,
            guidance: match (&shield.guidance, &shield.flow) {
                (Some(g), _) => Some(g as &dyn Guides),
                (None, Some(f)) => Some(f as &dyn Guides),
                (None, None) => None,
            },
        };
        let next = match self.turning.as_mut() {
            Some(turning) => {
                let (facing, held) = turning.for_step(grid, &self.positions);
                pibt.set_facing(facing);
                pibt.step_holding(&self.positions, &order, held, &mut preference)
            }
            None => {
                pibt.step(&self.positions, &order, &[], &mut preference).expect("no pinned moves, so PIBT cannot fail")
            }
        };
        self.next.copy_from_slice(&next);
        let overridden = self.acting.iter().filter(|&&a| shield.first_choice[a].is_some_and(|c| c != next[a])).count();
        shield.stats.overridden += overridden as u64;
        overridden
    }

    /// Shielded bookkeeping after a step: progress, and (fixed goals only)
    /// the fallback when the episode has stalled for a whole window (run
    /// now, or marked due).
    fn after_shielded_step(&mut self) {
        let Some(shield) = self.shield.as_mut() else { return };
        shield.progress.update(&self.aim, &self.positions, self.t);
        if let Some(flow) = shield.flow.as_mut() {
            flow.advance(&self.positions);
        }
        let Some(instance) = self.aim.instance() else { return };
        let window = shield.options.stall_window;
        let home = self.positions.as_slice() == instance.goals();
        if window == 0 || home || !shield.queued.is_empty() || self.t >= self.step_limit {
            return;
        }
        if shield.progress.stalled_for(self.t) < window {
            return;
        }
        shield.fallback_due = true;
        if !self.search.deferred {
            // A failed fallback is counted in the stats; the episode steps on.
            let _ = self.run_fallback();
        }
    }

    /// What the shield did so far (None for the paper's mode).
    pub fn shield_stats(&self) -> Option<&ShieldStats> {
        self.shield.as_ref().map(|s| &s.stats)
    }
}

/// The last `history` cells of `path` before its last (where the agent is
/// now): the cells the re-visit ban forbids.
fn recent(path: &[Cell], history: usize) -> &[Cell] {
    let now = path.len() - 1;
    &path[now.saturating_sub(history)..now]
}

/// Driving an episode with a policy can fail in either.
#[derive(Debug, Error)]
pub enum RunError {
    #[error(transparent)]
    Episode(#[from] EpisodeError),
    #[error(transparent)]
    Policy(#[from] crate::policy::PolicyError),
    #[error("this step needs the policy, but none was given")]
    NoPolicy,
}
