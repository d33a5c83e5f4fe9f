//! How a session plans, whoever asks: [`SessionConfig`] is what the CLI's
//! flags (`himap lifelong`), a request's options (`POST /sessions`) and the
//! rollouts all set, checked once ([`SessionConfig::check`], one error
//! naming the setting at fault), and turned into the planner's
//! [`SessionOptions`] in one place.

use crate::core::motion::ActionModel;
use crate::planner::{Mode, PlanSettings, PlannerOptions, PolicyOrder, PolicyReach, ShieldOptions};
use crate::policy::observation::{ObservationSpec, NO_OBSERVATION};
use crate::solvers::flow::FlowWeights;
use thiserror::Error;

/// The modes a session plans in: those whose step has a shield (the
/// paper's correction freezes robots on their goals; whole-plan solvers
/// need goals that stay put).
pub const SESSION_MODES: [Mode; 2] = [Mode::Pibt, Mode::Shielded];

/// The settings of a session's planning.
#[derive(Clone, Debug, PartialEq)]
pub struct SessionConfig {
    /// `pibt` or `shielded` ([`SESSION_MODES`]).
    pub mode: Mode,
    /// Wall-clock budget of one step, in seconds.
    pub step_seconds: f64,
    /// Flow guides and their weights (None: robots go by distance alone).
    pub guides: Option<FlowWeights>,
    /// How robots move; the rotation model plans in `pibt` only.
    pub action_model: ActionModel,
    /// `shielded`: how the policy orders a robot's cells.
    pub order: PolicyOrder,
    /// `shielded`: which robots the policy orders.
    pub reach: PolicyReach,
    pub seed: u64,
}

impl Default for SessionConfig {
    fn default() -> Self {
        SessionConfig {
            mode: Mode::Pibt,
            step_seconds: 1.0,
            guides: Some(FlowWeights::default()),
            action_model: ActionModel::Grid,
            order: PlanSettings::default().order,
            reach: PlanSettings::default().shield.reach,
            seed: 0,
        }
    }
}

/// Why a session cannot plan as configured.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SessionConfigError {
    #[error("mode `{0}` does not plan sessions; sessions plan in {modes}", modes = session_modes())]
    Mode(Mode),
    #[error("mode `{0}` plans in the grid model only (its learned policy knows no turns); the rotation model plans in `pibt`")]
    RotationNeedsPibt(Mode),
    #[error("a step's budget must be a positive number of seconds, not {0}")]
    StepSeconds(f64),
}

impl SessionConfigError {
    /// The setting at fault, as the request and the CLI name it.
    pub fn field(&self) -> &'static str {
        match self {
            SessionConfigError::Mode(_) => "mode",
            SessionConfigError::RotationNeedsPibt(_) => "action_model",
            SessionConfigError::StepSeconds(_) => "step_seconds",
        }
    }
}

fn session_modes() -> String {
    SESSION_MODES.map(Mode::as_str).join(", ")
}

/// A session's mode by name, as a flag reads it: a name that is no mode
/// and a mode that plans no sessions are refused alike.
pub fn session_mode(text: &str) -> Result<Mode, String> {
    Mode::parse(text)
        .filter(|m| SESSION_MODES.contains(m))
        .ok_or_else(|| format!("expected one of {}", session_modes()))
}

impl SessionConfig {
    /// The one check of a session's settings.
    pub fn check(&self) -> Result<(), SessionConfigError> {
        if !SESSION_MODES.contains(&self.mode) {
            return Err(SessionConfigError::Mode(self.mode));
        }
        if self.action_model == ActionModel::Rotation && self.mode.uses_model() {
            return Err(SessionConfigError::RotationNeedsPibt(self.mode));
        }
        if !(self.step_seconds.is_finite() && self.step_seconds > 0.0) {
            return Err(SessionConfigError::StepSeconds(self.step_seconds));
        }
        Ok(())
    }

    /// The planner's options for these settings, with a policy that
    /// observes `spec` ([`NO_OBSERVATION`] in `pibt`) and goal tables
    /// within `table_cache_bytes`.
    pub fn options(
        &self,
        spec: ObservationSpec,
        table_cache_bytes: usize,
    ) -> Result<SessionOptions, SessionConfigError> {
        self.check()?;
        let defaults = PlanSettings::default();
        let shield = ShieldOptions { reach: self.reach, ..defaults.shield.clone() };
        let settings = PlanSettings { order: self.order, shield, ..defaults };
        let planner = settings.for_mode(self.mode).ok_or(SessionConfigError::Mode(self.mode))?;
        Ok(SessionOptions {
            step_seconds: self.step_seconds,
            table_cache_bytes,
            seed: self.seed,
            planner,
            spec,
            flow: self.guides,
            model: self.action_model,
            ..SessionOptions::default()
        })
    }
}

/// How a session plans.
#[derive(Clone, Debug)]
pub struct SessionOptions {
    /// Wall-clock budget of one step, in seconds.
    pub step_seconds: f64,
    /// Share of the step budget that computing new goal tables may take.
    pub table_share: f64,
    /// Memory bound of the session's goal tables, in bytes: every table
    /// alive counts, those robots steer by and those only cached. A robot
    /// whose table finds no room waits parked until a holder lets go.
    pub table_cache_bytes: usize,
    pub seed: u64,
    /// The step: `pibt` or `shielded` options ([`PlanSettings::for_mode`]).
    /// Goals that change take no guide paths from the starts and no stall
    /// fallback (both plan towards goals that stay put).
    pub planner: PlannerOptions,
    /// The policy's observation (`shielded`; [`NO_OBSERVATION`] for `pibt`).
    pub spec: ObservationSpec,
    /// Flow guides (None: robots go by distance alone).
    pub flow: Option<FlowWeights>,
    /// How robots move. The rotation model plans with PIBT alone (`pibt`):
    /// the learned policy knows only the grid model's moves.
    pub model: ActionModel,
    /// Share of the step budget by which new flow guides are planned
    /// (counted from the step's start, tables included); robots still
    /// waiting for one go by distance this step.
    pub guide_share: f64,
    /// Share of the step budget by which free robots take tasks (posted
    /// tasks measured first); the rest is the step's tail, so that an
    /// assignment that runs to its deadline does not make the step late.
    pub assign_share: f64,
}

impl Default for SessionOptions {
    fn default() -> Self {
        let planner = PlanSettings::default().for_mode(Mode::Pibt).expect("pibt is a stepped mode");
        SessionOptions {
            step_seconds: 1.0,
            table_share: 0.5,
            table_cache_bytes: 1024 << 20,
            seed: 0,
            planner,
            spec: NO_OBSERVATION,
            flow: Some(FlowWeights::default()),
            model: ActionModel::Grid,
            guide_share: 0.6,
            assign_share: 0.9,
        }
    }
}
