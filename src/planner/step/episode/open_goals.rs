//! An episode on open goals (lifelong sessions): its driver sets each
//! robot's goal between steps, places robots a report moved, and turns on
//! flow guides.

use super::Episode;
use super::EpisodeError;
use crate::core::distance::Targets;
use crate::core::goal_tables::{FreeCells, GoalTable};
use crate::core::grid::{Cell, Grid};
use crate::core::motion::{ActionModel, Heading};
use crate::planner::step::aim::Open;
use crate::planner::step::turning::Turning;
use crate::planner::PlannerOptions;
use crate::policy::observation::ObservationSpec;
use crate::solvers::flow::{FlowGuides, FlowWeights};
use std::sync::Arc;

impl Episode<Open> {
    /// An episode whose goals its driver sets between steps
    /// ([`Episode::steer`]), every agent parked where it starts (facing
    /// east in the rotation model). It never ends by itself. `free` numbers
    /// the map's free cells as the goal tables it is given do.
    pub fn open(
        grid: Arc<Grid>,
        free: FreeCells,
        starts: &[Cell],
        model: ActionModel,
        options: PlannerOptions,
        spec: ObservationSpec,
        seed: u64,
    ) -> Result<Episode<Open>, EpisodeError> {
        if options.step.shield().is_none() {
            return Err(EpisodeError::OpenNeedsShield);
        }
        let mut ep = Episode::start(Open::parked(grid.clone(), free, starts), starts, options, spec, seed, usize::MAX)?;
        if model == ActionModel::Rotation {
            ep.turning = Some(Turning::new(&grid, starts));
        }
        Ok(ep)
    }

    /// Every agent's heading, in the rotation model (None in the grid model).
    pub fn headings(&self) -> Option<&[Heading]> {
        self.turning.as_ref().map(|t| t.facing())
    }

    /// The goals of the moment.
    pub fn aim(&self) -> &Open {
        &self.aim
    }

    /// Points `agent` at `goal`, by `table` (None: parked on `goal`, which
    /// should then be where it stands).
    pub fn steer(&mut self, agent: usize, goal: Cell, table: Option<GoalTable>) {
        if self.aim.set(agent, goal, table) {
            let now = self.aim.cost_to_go(agent, self.positions[agent]);
            if let Some(shield) = self.shield.as_mut() {
                shield.progress.retarget(agent, now);
                if let Some(flow) = shield.flow.as_mut() {
                    flow.retarget(agent);
                }
            }
            self.stale = true;
        }
    }

    /// Lets go of `agent`'s table before its driver steers it again (within
    /// the same refresh: [`Open::release`]), so that its room is free first.
    pub fn release_table(&mut self, agent: usize) {
        self.aim.release(agent);
    }

    /// Steers agents along flow guides ([`FlowGuides`]) from now on, every
    /// agent queued for its first guide ([`Episode::plan_guides`]).
    pub fn guide_by_flow(&mut self, weights: FlowWeights) {
        let Some(shield) = self.shield.as_mut() else { return };
        let weights = weights.for_turning(self.turning.is_some());
        let mut flow = FlowGuides::new(self.aim.grid(), self.positions.len(), weights);
        for agent in 0..self.positions.len() {
            flow.retarget(agent);
        }
        shield.flow = Some(flow);
    }

    /// Plans the flow guides of agents waiting for one, oldest first, until
    /// `by` (all of them when None); those left wait for the next call and
    /// go by distance meanwhile.
    pub fn plan_guides(&mut self, by: Option<std::time::Instant>) {
        if let Some(flow) = self.shield.as_mut().and_then(|s| s.flow.as_mut()) {
            flow.replan(&self.aim, &self.positions, by);
        }
    }

    /// The flow guides, if on.
    pub fn flow_guides(&self) -> Option<&FlowGuides> {
        self.shield.as_ref().and_then(|s| s.flow.as_ref())
    }

    /// Puts agents where their driver says they are (a teleport, not a
    /// step: the caller has checked the cells). Their recent trail, and so
    /// the re-visit ban, starts over.
    pub fn place(&mut self, positions: &[Cell]) {
        for (agent, (&now, &at)) in self.positions.iter().zip(positions).enumerate() {
            if now != at {
                self.paths[agent].clear();
                self.paths[agent].push(at);
                if let Some(shield) = self.shield.as_mut() {
                    shield.progress.retarget(agent, self.aim.cost_to_go(agent, at));
                    if let Some(flow) = shield.flow.as_mut() {
                        flow.retarget(agent);
                    }
                }
            }
        }
        self.positions.copy_from_slice(positions);
        self.stale = true;
    }

    /// Takes the episode up at step `t` with every agent on `positions`
    /// (facing `headings` in the rotation model), as a journal recorded it:
    /// a teleport like [`Episode::place`], not a step.
    pub fn resume_at(&mut self, t: usize, positions: &[Cell], headings: Option<&[Heading]>) {
        self.place(positions);
        if let (Some(turning), Some(headings)) = (self.turning.as_mut(), headings) {
            turning.face(headings);
        }
        self.t = t;
    }
}
