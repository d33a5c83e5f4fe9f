//! What the viewer page needs that a plan's events do not carry, kept with
//! each plan record: the map and every agent's start and goal (the request as
//! validated), and a one-line listing of the plan for the start page. These
//! answers are the viewer's own JSON (`GET /plans/{id}/instance`, `GET
//! /plans`), outside the proto schema of the plan messages.

use crate::core::grid::{Cell, Coord, Grid};
use crate::service::plan::plan_request::PlanRequest;
use serde::Serialize;
use uuid::Uuid;

/// A plan's instance, as a retained plan keeps it: the map's free cells one
/// bit each (the grid itself, with its step table, is 17 bytes a cell: a
/// 40 × 40 map 27 KB, kept by every retained plan) and the agents' ends.
pub struct PlanInstance {
    map: MapBits,
    agents: Vec<AgentEnds>,
}

/// Which cells of a `width` × `height` map are free, a bit each, row-major.
struct MapBits {
    width: u32,
    height: u32,
    bits: Box<[u64]>,
}

impl MapBits {
    fn of(g: &Grid) -> MapBits {
        let mut bits = vec![0u64; g.num_cells().div_ceil(64)];
        for c in g.passable_cells() {
            bits[c.index() / 64] |= 1 << (c.index() % 64);
        }
        MapBits { width: g.width(), height: g.height(), bits: bits.into() }
    }

    fn is_free(&self, x: u32, y: u32) -> bool {
        let i = (y * self.width + x) as usize;
        self.bits[i / 64] >> (i % 64) & 1 == 1
    }

    fn rows(&self) -> MapRows {
        let row = |y| (0..self.width).map(|x| if self.is_free(x, y) { '.' } else { '@' }).collect();
        MapRows { width: self.width, height: self.height, rows: (0..self.height).map(row).collect() }
    }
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
        PlanInstance { map: MapBits::of(grid), agents }
    }

    pub fn num_agents(&self) -> usize {
        self.agents.len()
    }

    /// What the instance holds on the heap, roughly: the map's bits and the
    /// agents' ends.
    pub fn heap_bytes(&self) -> usize {
        let agents = self.agents.iter().map(|a| a.id.len() + std::mem::size_of::<AgentEnds>()).sum::<usize>();
        self.map.bits.len() * 8 + agents
    }

    pub fn document(&self, plan_id: Uuid) -> InstanceDocument<'_> {
        InstanceDocument { plan_id, map: self.map.rows(), agents: &self.agents }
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
