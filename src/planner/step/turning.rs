//! An episode's rotation model: every robot's heading, and the step that
//! turns PIBT's cell moves into forward moves and quarter turns.
//!
//! PIBT (with the cells robots hold, [`Commitments`]) picks each robot's
//! next cell; [`Turner`] makes that a rotation-model step.

use crate::core::distance::Targets;
use crate::core::grid::{Cell, Grid};
use crate::core::motion::{Heading, Pose};
use crate::solvers::flow::FlowGuides;
use crate::solvers::rotation::{Commitments, Turner};

/// Headings and the step's scratch space.
pub struct Turning {
    facing: Vec<Heading>,
    next_facing: Vec<Heading>,
    poses: Vec<Pose>,
    turner: Turner,
    /// Cells robots set out for and have not reached.
    held: Commitments,
    /// The step's cell moves as planned, before they became turns.
    chosen: Vec<Cell>,
}

impl Turning {
    /// Every robot facing east, as LoRR starts them.
    pub fn new(grid: &Grid, starts: &[Cell]) -> Turning {
        let n = starts.len();
        Turning {
            facing: vec![Heading::East; n],
            next_facing: vec![Heading::East; n],
            poses: Vec::with_capacity(n),
            turner: Turner::new(grid),
            held: Commitments::new(n),
            chosen: starts.to_vec(),
        }
    }

    /// What PIBT plans the step with ([`crate::solvers::pibt::Pibt::step_holding`]):
    /// every robot's heading, and the cells robots hold.
    pub fn for_step(&mut self, grid: &Grid, positions: &[Cell]) -> (&[Heading], &[(usize, Cell)]) {
        (&self.facing, self.held.held(grid, positions))
    }

    /// Every robot's heading.
    pub fn facing(&self) -> &[Heading] {
        &self.facing
    }

    /// Makes the cell moves `next` one rotation-model step (`next` becomes
    /// every robot's cell after it; its heading is kept for [`Turning::advance`])
    /// and records the cells robots set out for. A robot not facing its next
    /// cell turns towards it; one that stays turns towards its flow guide's
    /// next cell, else its best neighbour by distance where one is closer to
    /// its goal. Returns a robot whose step is not one action (a bug).
    pub fn commit(
        &mut self,
        targets: &dyn Targets,
        positions: &[Cell],
        flow: Option<&FlowGuides>,
        next: &mut [Cell],
    ) -> Result<(), usize> {
        let grid = targets.grid();
        self.pose_up(positions);
        self.chosen.copy_from_slice(next);
        self.turner.commit(grid, &self.poses, next, &mut self.next_facing, |r| wish(targets, positions, flow, r));
        self.held.record(positions, &self.chosen, next);
        match self
            .poses
            .iter()
            .enumerate()
            .find(|(r, p)| p.turn_to(grid, Pose::new(next[*r], self.next_facing[*r])).is_none())
        {
            Some((robot, _)) => Err(robot),
            None => Ok(()),
        }
    }

    /// Faces every robot as `headings` say (a session taken up again); the
    /// cells robots held are let go.
    pub fn face(&mut self, headings: &[Heading]) {
        self.facing.copy_from_slice(headings);
        self.next_facing.copy_from_slice(headings);
        self.held = Commitments::new(headings.len());
    }

    /// After the step: the headings [`Turning::commit`] worked out.
    pub fn advance(&mut self) {
        std::mem::swap(&mut self.facing, &mut self.next_facing);
    }

    fn pose_up(&mut self, positions: &[Cell]) {
        self.poses.clear();
        self.poses.extend(positions.iter().zip(&self.facing).map(|(&c, &h)| Pose::new(c, h)));
    }
}

/// The heading a robot that stays would like: towards its flow guide's
/// next cell, else its nearest neighbour to the goal where one is nearer.
fn wish(targets: &dyn Targets, positions: &[Cell], flow: Option<&FlowGuides>, robot: usize) -> Option<Heading> {
    let grid = targets.grid();
    let at = positions[robot];
    let guided = flow.and_then(|f| f.next(robot, at));
    let here = targets.cost_to_go(robot, at);
    Heading::ALL
        .into_iter()
        .filter_map(|h| grid.step(at, h.as_move()).map(|c| (c, h)))
        .filter(|&(c, _)| guided.map_or(targets.cost_to_go(robot, c) < here, |g| g == c))
        .min_by_key(|&(c, _)| targets.cost_to_go(robot, c))
        .map(|(_, h)| h)
}
