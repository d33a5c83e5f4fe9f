//! What the viewer page needs that a plan's events do not carry, kept with
//! each plan record: the map and every agent's start and goal (the request as
//! validated), and a one-line listing of the plan for the start page. These
//! answers are the viewer's own JSON (`GET /plans/{id}/instance`, `GET
//! /plans`), outside the proto schema of the plan messages.

use crate::core::grid::{Cell, Coord, Grid};
use crate::service::plan::plan_request::PlanRequest;
use serde::Serialize;
use std::sync::Arc;
use uuid::Uuid;

/// A plan's instance. The grid is the request's, shared, not copied; the
/// instance's distance tables are not kept (they are the planner's, and large).
pub struct PlanInstance {
    grid: Arc<Grid>,
    agents: Vec<AgentEnds>,
}

/// `GET /plans/{id}/instance`: the shape of a `POST /plan` body's `map` (as
/// rows) and `agents`, so a client can draw the plan or send it again.
#[derive(Serialize)]
pub struct InstanceDocument<'a> {
    pub plan_id: Uuid,
    pub map: MapRows,
    pub agents: &'a [AgentEnds],
}

#[derive(Serialize)]
pub struct MapRows {
    pub width: u32,
    pub height: u32,
    /// Top row first; `.` free, `@` blocked.
    pub rows: Vec<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct AgentEnds {
    pub id: String,
    pub start: Coord,
    pub goal: Coord,
}

impl PlanInstance {
    pub fn of(request: &PlanRequest) -> PlanInstance {
        let instance = &request.instance;
        let grid = instance.grid();
        let agents = request
            .agent_ids
            .iter()
            .zip(instance.starts().iter().zip(instance.goals()))
            .map(|(id, (&s, &g))| AgentEnds { id: id.clone(), start: grid.coord(s), goal: grid.coord(g) })
            .collect();
        PlanInstance { grid: instance.shared_grid().clone(), agents }
    }

    pub fn num_agents(&self) -> usize {
        self.agents.len()
    }

    /// What the instance holds on the heap, roughly: the map (once the plan
    /// has ended, the store holds its only copy) and the agents' ends.
    pub fn heap_bytes(&self) -> usize {
        self.grid.num_cells() + self.agents.iter().map(|a| a.id.len() + std::mem::size_of::<AgentEnds>()).sum::<usize>()
    }

    pub fn document(&self, plan_id: Uuid) -> InstanceDocument<'_> {
        InstanceDocument { plan_id, map: MapRows::of(&self.grid), agents: &self.agents }
    }
}

impl MapRows {
    /// A grid as the `rows` form of a request's map.
    pub fn of(g: &crate::core::grid::Grid) -> MapRows {
        let rows = (0..g.height())
            .map(|y| (0..g.width()).map(|x| if g.is_passable(Cell(y * g.width() + x)) { '.' } else { '@' }).collect())
            .collect();
        MapRows { width: g.width(), height: g.height(), rows }
    }
}

/// One row of `GET /plans`.
#[derive(Clone, Debug, Serialize)]
pub struct PlanListing {
    pub plan_id: Uuid,
    /// `running`, `done` or `error`.
    pub state: &'static str,
    pub mode: String,
    pub agents: usize,
    /// The last step recorded so far.
    pub steps: u32,
    /// Seconds since the plan was accepted.
    pub age_seconds: f64,
}

/// `GET /plans`: newest first.
#[derive(Serialize)]
pub struct PlanList {
    pub plans: Vec<PlanListing>,
}
