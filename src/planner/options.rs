//! Every planner setting, its default and its range, in one place: the modes
//! and how each plans, the options an episode runs with, the settings a
//! caller gives whatever the mode ([`PlanSettings`]: what `himap plan`/`eval`
//! flags, a service request and `config/default.toml`'s `[defaults]` fill in),
//! and the ranges a request is checked against.
//!
//! Defaults are the paper's (τ = 2, H = 5, finished agents as obstacles, the
//! step limit of [`default_step_limit`]) and the shipped shield's (stall
//! window 24, patience 8, fallback 5 s, blend weight 0.3).

use crate::core::Grid;
use crate::planner::method::{Method, WholeSearch};
use serde::{Deserialize, Serialize};
use std::ops::RangeInclusive;

/// The softmax temperatures a request may ask for. The planner divides
/// logits by `tau as f32` and refuses a temperature that is not a positive
/// finite f32, so the bounds keep that cast a normal positive f32 (a τ under
/// about 1e-45 became 0.0); below 1e-6 sampling is greedy already at f32's
/// precision, so nothing plannable is refused.
pub const TAU_RANGE: RangeInclusive<f64> = 1e-6..=1000.0;

/// The longest revisit window (`history`) a request may ask for.
pub const MAX_HISTORY: u64 = 64;

/// The mode `plan`, `eval` and the service use unless told otherwise: the one
/// with the highest all-agents success on dcc-40x40, ties to the lower mean
/// sum of costs at 64 agents, with the shipped model (BENCHMARKS.md,
/// "Figures behind constants").
pub const DEFAULT_MODE: Mode = Mode::Shielded;

/// How a plan is made: the five modes of `himap plan`, `himap eval` and the
/// service's `mode` option.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The learned policy behind a PIBT shield, LaCAM when the episode stalls.
    Shielded,
    /// The paper's HiMAP: the learned policy with conflict correction.
    Himap,
    /// PIBT alone (shortest-path preferences), with the same LaCAM fallback.
    Pibt,
    /// LaCAM from the start: complete search, no policy.
    Lacam,
    /// The EECBS expert (w = 1.2), no policy.
    Eecbs,
}

impl Mode {
    pub const ALL: [Mode; 5] = [Mode::Shielded, Mode::Himap, Mode::Pibt, Mode::Lacam, Mode::Eecbs];

    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Shielded => "shielded",
            Mode::Himap => "himap",
            Mode::Pibt => "pibt",
            Mode::Lacam => "lacam",
            Mode::Eecbs => "eecbs",
        }
    }

    pub fn parse(text: &str) -> Option<Mode> {
        Mode::ALL.into_iter().find(|m| m.as_str() == text)
    }

    /// Does this mode run the learned policy?
    pub fn uses_model(self) -> bool {
        matches!(PlanSettings::default().method(self), Method::Stepped(o) if o.step.uses_policy())
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How a stepped episode chooses the next configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StepRule {
    /// The paper's step: sample every acting agent's action, then send agents
    /// back until no conflict remains.
    Corrected,
    /// The policy orders each agent's cells, PIBT picks the joint move, search
    /// takes over when the episode stalls.
    Shielded { shield: ShieldOptions, order: PolicyOrder },
    /// PIBT alone (shortest-path order, no observations, no model), with the
    /// same stall fallback.
    Pibt(ShieldOptions),
}

impl StepRule {
    /// Does a step ask the policy for logits?
    pub fn uses_policy(&self) -> bool {
        matches!(self, StepRule::Corrected | StepRule::Shielded { .. })
    }

    /// The shield's settings (None for the paper's step).
    pub fn shield(&self) -> Option<&ShieldOptions> {
        match self {
            StepRule::Corrected => None,
            StepRule::Shielded { shield, .. } | StepRule::Pibt(shield) => Some(shield),
        }
    }
}

/// The PIBT shield's settings, shared by the shielded and PIBT modes.
/// `Default` is the shipped shielded mode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShieldOptions {
    /// Hand over to search after this many steps without a new best sum of
    /// distances; 0 switches the fallback off.
    pub stall_window: usize,
    /// The search's time budget per fallback, in seconds.
    pub fallback_seconds: f64,
    /// An agent without progress for this many steps takes the shortest-path
    /// order instead of the policy's.
    pub patience: usize,
    /// Most rounds of space-utilisation guidance computed at the start (0:
    /// off): each robot's guide path meets the others' least, at most
    /// `guidance::MARGIN` steps longer than its shortest; PIBT takes the
    /// guide's next cell first for agents on time (`solvers::pibt`) whose
    /// order is PIBT's (no policy row, or the `ties` order).
    pub guidance_passes: usize,
    /// Which robots the policy orders (the shielded mode; the others take
    /// PIBT's own order).
    pub reach: PolicyReach,
}

impl Default for ShieldOptions {
    fn default() -> Self {
        ShieldOptions {
            stall_window: 24,
            fallback_seconds: 5.0,
            patience: 8,
            guidance_passes: 3,
            reach: PolicyReach::default(),
        }
    }
}

/// Which robots get a policy row in the shielded step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PolicyReach {
    /// Every robot off its goal.
    #[default]
    Every,
    /// Robots off their goal with another robot at most two cells away (by
    /// rows plus columns): the only ones whose next cell another robot can
    /// also want. A robot alone in its neighbourhood follows PIBT's order,
    /// which is then the shortest path (or its guide) anyway, so the policy
    /// is asked only where there is traffic to resolve.
    Contested,
}

impl PolicyReach {
    pub const ALL: [PolicyReach; 2] = [PolicyReach::Every, PolicyReach::Contested];

    pub fn as_str(self) -> &'static str {
        match self {
            PolicyReach::Every => "every",
            PolicyReach::Contested => "contested",
        }
    }

    /// `--reach`'s text: a reach's name.
    pub fn parse(text: &str) -> Result<PolicyReach, String> {
        PolicyReach::ALL
            .into_iter()
            .find(|r| r.as_str() == text)
            .ok_or_else(|| format!("unknown reach `{text}` (every, contested)"))
    }
}

impl std::fmt::Display for PolicyReach {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How the shielded mode turns the policy's probabilities into an order of cells.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PolicyOrder {
    /// By distance to goal minus w · ln(probability), so the policy picks
    /// among near-equal cells and overrides the distance where it is
    /// confident (w ≥ 0).
    Blend(f32),
    /// By distance to goal, the policy only breaking ties among equally short
    /// cells (CS-PIBT's use of a learned policy): the policy never lengthens
    /// a path, it chooses which shortest one.
    Ties,
    /// Drawn without replacement in proportion to the probabilities (or
    /// sorted with `greedy`), distance only breaking ties.
    Sample,
    /// PIBT's own order first, as `ties` (distance, the flow guide, the
    /// cells PIBT avoids), then the policy's say: cells ranked by their
    /// place in that order minus w · ln p (w > 0), so a cell overtakes one
    /// place where the policy finds it e^(1/w) times likelier. Unlike a
    /// blend, a robot keeps its guide unless the policy is sure.
    Rank(f32),
}

impl PolicyOrder {
    /// `--blend`'s text: a weight ≥ 0, `ties`, `sample` or `rank:W` (W > 0).
    pub fn parse(text: &str) -> Result<PolicyOrder, String> {
        match text {
            "sample" => return Ok(PolicyOrder::Sample),
            "ties" => return Ok(PolicyOrder::Ties),
            _ => {}
        }
        let weight = |w: &str| w.parse::<f32>().ok().filter(|w| w.is_finite() && *w >= 0.0);
        let order = match text.strip_prefix("rank:") {
            Some(w) => weight(w).filter(|&w| w > 0.0).map(PolicyOrder::Rank),
            None => weight(text).map(PolicyOrder::Blend),
        };
        order.ok_or_else(|| format!("expected a weight >= 0, `ties`, `sample` or `rank:W` (W > 0), got `{text}`"))
    }
}

/// Ties: measured best of the five orders on generated 40×40 maps (BENCHMARKS.md,
/// "The learned policy under the shield"): the only one cheaper than PIBT alone.
impl Default for PolicyOrder {
    fn default() -> Self {
        PolicyOrder::Ties
    }
}

impl std::fmt::Display for PolicyOrder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PolicyOrder::Blend(w) => write!(f, "{w}"),
            PolicyOrder::Ties => f.write_str("ties"),
            PolicyOrder::Sample => f.write_str("sample"),
            PolicyOrder::Rank(w) => write!(f, "rank:{w}"),
        }
    }
}

/// How an episode plans. `Default` is the paper's configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlannerOptions {
    /// Technique 1, preventing re-visit: the window H of past positions an agent
    /// may not move (or stay) into; 0 switches it off. Default 5.
    pub history: usize,
    /// Technique 2, softmax temperature τ; 1 is the training temperature (the
    /// technique off). Default 2.
    pub temperature: f32,
    /// Technique 3: agents on their goal are frozen and drawn as obstacles.
    /// Off: they stay ordinary agents that may move again. Default on.
    pub finished_as_obstacles: bool,
    /// Take the most probable allowed action instead of sampling.
    pub greedy: bool,
    /// Step limit; None applies [`default_step_limit`].
    pub max_steps: Option<usize>,
    /// How each step is chosen. Default: the paper's conflict correction.
    pub step: StepRule,
}

impl Default for PlannerOptions {
    fn default() -> Self {
        PlanSettings::default().options(StepRule::Corrected)
    }
}

/// What a caller sets, whatever the mode: the techniques, the step limit, the
/// shield and the policy order. [`PlanSettings::for_mode`] turns it into the
/// options of a stepped mode. `Default` is the paper's techniques with the
/// shipped shield.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanSettings {
    pub history: usize,
    pub temperature: f32,
    pub finished_as_obstacles: bool,
    pub greedy: bool,
    pub max_steps: Option<usize>,
    pub shield: ShieldOptions,
    pub order: PolicyOrder,
}

impl Default for PlanSettings {
    fn default() -> Self {
        PlanSettings {
            history: 5,
            temperature: 2.0,
            finished_as_obstacles: true,
            greedy: false,
            max_steps: None,
            shield: ShieldOptions::default(),
            order: PolicyOrder::default(),
        }
    }
}

impl PlanSettings {
    /// How `mode` plans with these settings: the one place that says which
    /// modes step and how.
    pub fn method(&self, mode: Mode) -> Method {
        let stepped = |step| Method::Stepped(self.options(step));
        match mode {
            Mode::Shielded => stepped(StepRule::Shielded { shield: self.shield.clone(), order: self.order }),
            Mode::Himap => stepped(StepRule::Corrected),
            Mode::Pibt => stepped(StepRule::Pibt(self.shield.clone())),
            Mode::Lacam => Method::Whole(WholeSearch::Lacam),
            Mode::Eecbs => Method::Whole(WholeSearch::Eecbs),
        }
    }

    /// The episode options of `mode`; None for a whole-plan mode.
    pub fn for_mode(&self, mode: Mode) -> Option<PlannerOptions> {
        match self.method(mode) {
            Method::Stepped(options) => Some(options),
            Method::Whole(_) => None,
        }
    }

    fn options(&self, step: StepRule) -> PlannerOptions {
        PlannerOptions {
            history: self.history,
            temperature: self.temperature,
            finished_as_obstacles: self.finished_as_obstacles,
            greedy: self.greedy,
            max_steps: self.max_steps,
            step,
        }
    }
}

impl PlannerOptions {
    /// This episode's step limit on `grid` ([`step_limit`]).
    pub fn step_limit(&self, grid: &Grid) -> usize {
        step_limit(self.max_steps, grid, usize::MAX)
    }
}

impl PlanSettings {
    /// A plan's step limit on `grid` ([`step_limit`]), with no cap.
    pub fn step_limit(&self, grid: &Grid) -> usize {
        step_limit(self.max_steps, grid, usize::MAX)
    }
}

/// The one rule for a plan's step limit, for the CLI, evaluation and the
/// service alike: the limit asked for, else the map's [`default_step_limit`],
/// no larger than `cap` (a server's `limits.max_step_limit`; `usize::MAX`
/// where nothing caps it). A limit asked for is checked against the cap by
/// the caller, which can name the field at fault.
pub fn step_limit(requested: Option<usize>, grid: &Grid, cap: usize) -> usize {
    requested.unwrap_or_else(|| default_step_limit(grid).min(cap))
}

/// The paper's limits, 256 steps on 40×40 and 386 on 80×80, extended to other
/// sizes by the line through those two points on the longer side:
/// `126 + ⌈3.25 · max(width, height)⌉`.
pub fn default_step_limit(grid: &Grid) -> usize {
    let side = grid.width().max(grid.height()) as usize;
    126 + (side * 13).div_ceil(4)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_limits_match_the_paper() {
        let g = |s: u32| Grid::new(s, s, vec![true; (s * s) as usize]).unwrap();
        assert_eq!(default_step_limit(&g(40)), 256);
        assert_eq!(default_step_limit(&g(80)), 386);
        assert_eq!(default_step_limit(&Grid::new(10, 3, vec![true; 30]).unwrap()), 159);
    }

    #[test]
    fn a_step_limit_asked_for_wins_and_the_map_default_is_capped() {
        let wide = Grid::new(321, 123, vec![true; 321 * 123]).unwrap();
        assert_eq!(step_limit(None, &wide, usize::MAX), 1170);
        assert_eq!(step_limit(None, &wide, 1000), 1000);
        assert_eq!(step_limit(Some(77), &wide, 1000), 77);
        let s = PlanSettings { max_steps: None, ..PlanSettings::default() };
        assert_eq!(s.step_limit(&wide), 1170);
        assert_eq!(s.for_mode(Mode::Pibt).unwrap().step_limit(&wide), 1170);
    }

    #[test]
    fn each_mode_says_how_it_plans() {
        let s = PlanSettings::default();
        assert_eq!(s.for_mode(Mode::Himap).unwrap().step, StepRule::Corrected);
        assert_eq!(s.for_mode(Mode::Pibt).unwrap().step, StepRule::Pibt(ShieldOptions::default()));
        assert!(matches!(s.for_mode(Mode::Shielded).unwrap().step, StepRule::Shielded { .. }));
        assert!(s.for_mode(Mode::Lacam).is_none() && s.for_mode(Mode::Eecbs).is_none());
        let model: Vec<Mode> = Mode::ALL.into_iter().filter(|m| m.uses_model()).collect();
        assert_eq!(model, [Mode::Shielded, Mode::Himap]);
        assert_eq!(PlannerOptions::default(), s.for_mode(Mode::Himap).unwrap());
    }

    #[test]
    fn blend_parses_a_weight_or_sample() {
        assert_eq!(PolicyOrder::parse("0.3"), Ok(PolicyOrder::Blend(0.3)));
        assert_eq!(PolicyOrder::parse("sample"), Ok(PolicyOrder::Sample));
        assert_eq!(PolicyOrder::parse("rank:1.5"), Ok(PolicyOrder::Rank(1.5)));
        assert!(PolicyOrder::parse("rank:0").is_err() && PolicyOrder::parse("rank:").is_err());
        assert_eq!(PolicyOrder::Rank(2.0).to_string(), "rank:2");
        assert!(PolicyOrder::parse("-1").is_err() && PolicyOrder::parse("inf").is_err());
        assert_eq!(PolicyOrder::parse(&PolicyOrder::default().to_string()), Ok(PolicyOrder::default()));
        for reach in PolicyReach::ALL {
            assert_eq!(PolicyReach::parse(&reach.to_string()), Ok(reach));
        }
        assert!(PolicyReach::parse("some").is_err());
    }
}
