//! The messages of a plan, as sent in SSE events and in the JSON answer. Their
//! schema is `proto/himap/v1/api.proto`; `tests/api/proto.rs` decodes the
//! server's real output into it, so a field added here must be added there.

use crate::core::grid::Coord;
use crate::service::error::ErrorBody;
use serde::{Deserialize, Serialize};
use uuid::Uuid;

/// First event of every stream.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Accepted {
    pub plan_id: Uuid,
    pub model_id: String,
    pub seed: u64,
    pub step_limit: u32,
    pub agent_ids: Vec<String>,
    /// The planner mode (`shielded`, `himap`, `pibt`, `lacam`, `eecbs`).
    pub mode: String,
}

/// Every agent's position at time `step` (0 = the starts); the SSE event id.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Step {
    pub step: u32,
    pub positions: Vec<Coord>,
    /// Per agent: on its goal at this step.
    pub at_goal: Vec<bool>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AgentSummary {
    pub id: String,
    pub arrived: bool,
    /// The last step at which it entered its goal and stayed (when arrived).
    pub arrival_step: Option<u32>,
}

/// Last event of a plan that ran to its end.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Summary {
    pub plan_id: Uuid,
    /// `solved` (every agent on its goal) or `step_limit`.
    pub outcome: String,
    /// Agents arrived / agents (the paper's success rate).
    pub success_rate: f64,
    /// Every agent arrived.
    pub all_agents_success: bool,
    /// The step at which every agent was home; null unless solved.
    pub makespan: Option<u32>,
    /// Sum of arrival steps, a non-arrived agent counting as the step limit.
    pub sum_of_costs: u64,
    /// Last time step of the plan.
    pub steps: u32,
    pub step_limit: u32,
    pub wall_time_seconds: f64,
    pub agents: Vec<AgentSummary>,
    pub model_id: String,
    pub seed: u64,
}

/// One event of a plan's stream.
#[derive(Clone, Debug)]
pub enum PlanEvent {
    Accepted(Accepted),
    Step(Step),
    Done(Summary),
    Error(ErrorBody),
}

impl PlanEvent {
    /// What the event holds on the heap, roughly (its vectors and strings),
    /// for the store's byte bound.
    pub fn heap_bytes(&self) -> usize {
        let text = |s: &String| s.len();
        match self {
            PlanEvent::Accepted(a) => a.agent_ids.iter().map(|id| id.len() + 24).sum::<usize>() + text(&a.model_id),
            PlanEvent::Step(s) => s.positions.len() * std::mem::size_of::<Coord>() + s.at_goal.len(),
            PlanEvent::Done(d) => d.agents.iter().map(|a| a.id.len() + std::mem::size_of::<AgentSummary>()).sum(),
            PlanEvent::Error(e) => text(&e.code) + text(&e.message),
        }
    }

    /// The SSE event name.
    pub fn name(&self) -> &'static str {
        match self {
            PlanEvent::Accepted(_) => "accepted",
            PlanEvent::Step(_) => "step",
            PlanEvent::Done(_) => "done",
            PlanEvent::Error(_) => "error",
        }
    }

    pub fn is_final(&self) -> bool {
        matches!(self, PlanEvent::Done(_) | PlanEvent::Error(_))
    }

    pub fn to_json(&self) -> serde_json::Value {
        let v = match self {
            PlanEvent::Accepted(a) => serde_json::to_value(a),
            PlanEvent::Step(s) => serde_json::to_value(s),
            PlanEvent::Done(d) => serde_json::to_value(d),
            PlanEvent::Error(e) => serde_json::to_value(e),
        };
        v.unwrap_or(serde_json::Value::Null)
    }
}

/// The JSON answer of `POST /plan` and `GET /plans/{id}`: the same plan whole.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PlanDocument {
    pub plan_id: Uuid,
    /// `running`, `done` or `error`.
    pub state: String,
    pub accepted: Accepted,
    pub steps: Vec<Step>,
    pub summary: Option<Summary>,
    pub error: Option<ErrorBody>,
}
