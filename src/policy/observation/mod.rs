//! The observation encoder (pure Rust, no tch): what one agent sees, written
//! straight into a batch buffer that the network (inference) and the training
//! data pipeline both consume. There is one copy of this logic.
//!
//! Per agent, a `view`×`view` square centred on it (row-major, row = map row),
//! the paper's four channels in the network's order (REFERENCE.md):
//! 0. positions: 1 where an agent stands (itself included);
//! 1. own goal: 1 at its own goal if the goal is inside the view;
//! 2. others' goals: for every *other* agent visible in the view, its goal,
//!    clamped onto the view's border (each coordinate independently) when outside;
//! 3. obstacles: 1 for obstacles, for cells off the map, and for agents drawn as
//!    obstacles (finished agents when that technique is on; such an agent is in
//!    neither the positions channel nor the others'-goals channel).
//!
//! The cost-to-go observation ([`ObservationKind::CostToGo`]) adds DHC's four
//! heuristic channels, one per move in [`Action::MOVES`] order (down, right,
//! up, left):
//! 4–7. 1 at a free cell of the view where that move leads to a cell strictly
//!    closer to the agent's own goal (BFS distance on the map, so walls and
//!    dead ends are seen as they are, not as the Euclidean goal vector sees them).
//!
//! The traffic observation ([`ObservationKind::Traffic`], issue 27) adds,
//! after those, what the robots around want to do next, one channel per move
//! in the same order:
//! 8–11. 1 at the cell of every *other* agent in the view for which that move
//!    leads strictly closer to its own goal. An agent on its goal, or drawn as
//!    an obstacle, marks none. Who is coming head-on down an aisle, and who
//!    is in the way but content to stay, is what congestion is made of.
//!
//! Every channel is 0/1, so the dataset keeps bit-packing them. The paper's
//! goal vector `(d_row/|d|, d_col/|d|, |d|)` from the agent to its goal
//! (Euclidean), `(0, 0, 0)` on the goal, comes with both.

use crate::core::distance::{Targets, UNREACHABLE};
use crate::core::grid::{Action, Cell};
use thiserror::Error;

/// Number of the paper's observation channels.
pub const CHANNELS: usize = 4;
/// Channels of the cost-to-go observation: the paper's and one per move.
pub const COST_TO_GO_CHANNELS: usize = CHANNELS + 4;
/// Channels of the traffic observation: the cost-to-go ones and the others'
/// shorter moves.
pub const TRAFFIC_CHANNELS: usize = COST_TO_GO_CHANNELS + 4;
/// Length of the goal vector.
pub const GOAL_VECTOR: usize = 3;

pub const CH_POSITIONS: usize = 0;
pub const CH_OWN_GOAL: usize = 1;
pub const CH_OTHER_GOALS: usize = 2;
pub const CH_OBSTACLES: usize = 3;
/// The first of the four "this move shortens my path" channels.
pub const CH_SHORTER_MOVES: usize = 4;
/// The first of the four "this move shortens that other agent's path" channels.
pub const CH_OTHERS_MOVES: usize = 8;

/// The channel groups that belong to moves, one channel per move in
/// [`Action::MOVES`] order: a symmetry of the view permutes each group.
pub const MOVE_CHANNEL_GROUPS: [usize; 2] = [CH_SHORTER_MOVES, CH_OTHERS_MOVES];

/// The move a channel belongs to, as (its group's first channel, the move's
/// index in [`Action::MOVES`]); None for a channel of cells alone.
pub fn move_channel(ch: usize) -> Option<(usize, usize)> {
    MOVE_CHANNEL_GROUPS.iter().find(|&&g| (g..g + 4).contains(&ch)).map(|&g| (g, ch - g))
}

/// Which observation a model was trained on, recorded in its file and in its
/// dataset's manifest so a model meets only the encoder it was made for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObservationKind {
    /// The paper's: [`CHANNELS`] maps and a [`GOAL_VECTOR`]-long goal vector.
    #[default]
    Paper,
    /// The paper's channels plus the four shorter-move channels.
    CostToGo,
    /// The cost-to-go channels plus the four others'-moves channels.
    Traffic,
}

impl ObservationKind {
    /// Input channels of the observation maps.
    pub fn channels(self) -> usize {
        match self {
            ObservationKind::Paper => CHANNELS,
            ObservationKind::CostToGo => COST_TO_GO_CHANNELS,
            ObservationKind::Traffic => TRAFFIC_CHANNELS,
        }
    }

    /// Whether this observation's channels begin with all of `other`'s, in
    /// its order (each kind extends the one before it), so a network made
    /// for `other` reads this one the same once its new inputs weigh zero.
    pub fn extends(self, other: ObservationKind) -> bool {
        self.channels() >= other.channels()
    }

    /// Length of the goal vector.
    pub fn goal_vector(self) -> usize {
        GOAL_VECTOR
    }

    pub fn as_str(self) -> &'static str {
        match self {
            ObservationKind::Paper => "paper",
            ObservationKind::CostToGo => "cost-to-go",
            ObservationKind::Traffic => "traffic",
        }
    }
}

impl std::fmt::Display for ObservationKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for ObservationKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "paper" => Ok(ObservationKind::Paper),
            "cost-to-go" => Ok(ObservationKind::CostToGo),
            "traffic" => Ok(ObservationKind::Traffic),
            other => Err(format!("unknown observation `{other}` (paper, cost-to-go, traffic)")),
        }
    }
}

/// The shape of one observation: which channels, and the view side. Batches,
/// encoders, datasets and policies each carry one, and a batch reaches only a
/// policy of the same shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ObservationSpec {
    pub kind: ObservationKind,
    pub view: usize,
}

impl ObservationSpec {
    /// Checks the view side.
    pub fn new(kind: ObservationKind, view: usize) -> Result<ObservationSpec, ObservationError> {
        Ok(ObservationSpec { kind, view: check_view(view)? })
    }

    /// The paper's observation at `view` (checked).
    pub fn paper(view: usize) -> Result<ObservationSpec, ObservationError> {
        ObservationSpec::new(ObservationKind::Paper, view)
    }

    pub fn channels(self) -> usize {
        self.kind.channels()
    }

    /// Floats per observation map (`channels × view × view`).
    pub fn map_len(self) -> usize {
        self.channels() * self.view * self.view
    }
}

impl std::fmt::Display for ObservationSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} observation at view {}", self.kind, self.view)
    }
}

#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum ObservationError {
    #[error("the view side must be odd and at least 3, got {0}")]
    BadView(usize),
}

/// The smallest view side, for buffers that never receive a row.
pub const MIN_VIEW: usize = 3;

/// The shape of buffers that never receive a row (episodes without a policy).
pub const NO_OBSERVATION: ObservationSpec = ObservationSpec { kind: ObservationKind::Paper, view: MIN_VIEW };

/// Checks a view side: odd so the agent is at the centre.
pub fn check_view(view: usize) -> Result<usize, ObservationError> {
    if view < 3 || view.is_multiple_of(2) {
        return Err(ObservationError::BadView(view));
    }
    Ok(view)
}

/// Observations of many agents, contiguous as the network takes them:
/// `maps` is `rows × channels × view × view`, `vectors` is `rows × GOAL_VECTOR`.
/// Reused across steps: `clear` keeps the allocation, so encoding a step
/// allocates nothing once the buffer has grown to its working size.
#[derive(Clone, Debug)]
pub struct ObservationBatch {
    spec: ObservationSpec,
    rows: usize,
    maps: Vec<f32>,
    vectors: Vec<f32>,
}

impl ObservationBatch {
    pub fn new(spec: ObservationSpec) -> ObservationBatch {
        ObservationBatch { spec, rows: 0, maps: Vec::new(), vectors: Vec::new() }
    }

    pub fn with_capacity(spec: ObservationSpec, rows: usize) -> ObservationBatch {
        ObservationBatch {
            spec,
            rows: 0,
            maps: Vec::with_capacity(rows * spec.map_len()),
            vectors: Vec::with_capacity(rows * GOAL_VECTOR),
        }
    }

    pub fn spec(&self) -> ObservationSpec {
        self.spec
    }

    pub fn view(&self) -> usize {
        self.spec.view
    }

    /// Floats per observation map.
    pub fn map_len(&self) -> usize {
        self.spec.map_len()
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn is_empty(&self) -> bool {
        self.rows == 0
    }

    pub fn maps(&self) -> &[f32] {
        &self.maps
    }

    pub fn vectors(&self) -> &[f32] {
        &self.vectors
    }

    /// Empties the batch, keeping its memory; may change its shape.
    pub fn clear(&mut self, spec: ObservationSpec) {
        self.spec = spec;
        self.rows = 0;
        self.maps.clear();
        self.vectors.clear();
    }

    /// Appends every row of another batch of the same shape.
    pub fn extend_from(&mut self, other: &ObservationBatch) {
        debug_assert_eq!(self.spec, other.spec);
        self.maps.extend_from_slice(&other.maps);
        self.vectors.extend_from_slice(&other.vectors);
        self.rows += other.rows;
    }

    /// Appends one zeroed row and returns its map and vector.
    pub fn push_zeroed(&mut self) -> (&mut [f32], &mut [f32]) {
        let per = self.map_len();
        let m = self.maps.len();
        let v = self.vectors.len();
        self.maps.resize(m + per, 0.0);
        self.vectors.resize(v + GOAL_VECTOR, 0.0);
        self.rows += 1;
        (&mut self.maps[m..], &mut self.vectors[v..])
    }

    /// Row `row`'s map, channel-major.
    pub fn map(&self, row: usize) -> &[f32] {
        let per = self.map_len();
        &self.maps[row * per..(row + 1) * per]
    }

    pub fn vector(&self, row: usize) -> &[f32] {
        &self.vectors[row * GOAL_VECTOR..(row + 1) * GOAL_VECTOR]
    }

    /// Value of channel `ch` at view row `r`, column `c` of row `row`.
    pub fn at(&self, row: usize, ch: usize, r: usize, c: usize) -> f32 {
        let v = self.view();
        self.map(row)[(ch * v + r) * v + c]
    }
}

/// The world state one step is encoded from.
#[derive(Clone, Copy)]
pub struct World<'a> {
    /// The map, every agent's goal and its cost-to-go (read by the
    /// cost-to-go channels only): an instance's, or a lifelong session's
    /// goals of the moment.
    pub targets: &'a dyn Targets,
    /// Every agent's cell, agent order.
    pub positions: &'a [Cell],
    /// Agents drawn only as obstacles (finished agents with the technique on).
    /// Empty means none.
    pub drawn_as_obstacles: &'a [bool],
}

const EMPTY: u32 = u32::MAX;

/// Encodes observations; holds a cell → agent table reused across steps so
/// that finding the agents in a view is a look-up, not a scan of all agents.
#[derive(Clone, Debug)]
pub struct Encoder {
    spec: ObservationSpec,
    occupant: Vec<u32>,
}

impl Encoder {
    pub fn new(spec: ObservationSpec) -> Result<Encoder, ObservationError> {
        check_view(spec.view)?;
        Ok(Encoder { spec, occupant: Vec::new() })
    }

    pub fn spec(&self) -> ObservationSpec {
        self.spec
    }

    pub fn view(&self) -> usize {
        self.spec.view
    }

    /// Appends the observations of `agents` (in that order) to `out`, whose
    /// shape must be this encoder's.
    pub fn encode(&mut self, world: &World<'_>, agents: &[usize], out: &mut ObservationBatch) {
        assert_eq!(out.spec(), self.spec, "batch shape differs from the encoder's");
        let grid = world.targets.grid();
        if self.occupant.len() != grid.num_cells() {
            self.occupant = vec![EMPTY; grid.num_cells()];
        }
        for (agent, &c) in world.positions.iter().enumerate() {
            self.occupant[c.index()] = agent as u32;
        }
        for &agent in agents {
            self.encode_one(world, agent, out);
        }
        for &c in world.positions {
            self.occupant[c.index()] = EMPTY;
        }
    }

    fn encode_one(&self, world: &World<'_>, agent: usize, out: &mut ObservationBatch) {
        let v = self.spec.view as i64;
        let half = v / 2;
        let grid = world.targets.grid();
        let goals = world.targets.goals();
        let (w, h) = (grid.width() as i64, grid.height() as i64);
        let (r0, c0) = grid.row_col(world.positions[agent]);
        let (r0, c0) = (r0 as i64, c0 as i64);
        let (gr, gc) = grid.row_col(goals[agent]);
        let (gr, gc) = (gr as i64, gc as i64);
        let plane = (v * v) as usize;
        let shorter_moves = self.spec.kind.extends(ObservationKind::CostToGo);
        let others_moves = self.spec.kind.extends(ObservationKind::Traffic);
        let to_goal = |c: Cell| world.targets.cost_to_go(agent, c);
        let (map, vector) = out.push_zeroed();
        let idx = |ch: usize, lr: i64, lc: i64| ch * plane + (lr * v + lc) as usize;
        for lr in 0..v {
            let r = r0 + lr - half;
            for lc in 0..v {
                let c = c0 + lc - half;
                if r < 0 || c < 0 || r >= h || c >= w {
                    map[idx(CH_OBSTACLES, lr, lc)] = 1.0;
                    continue;
                }
                let cell = Cell((r * w + c) as u32);
                if !grid.is_passable(cell) {
                    map[idx(CH_OBSTACLES, lr, lc)] = 1.0;
                    continue;
                }
                if shorter_moves {
                    let here = to_goal(cell);
                    if here != UNREACHABLE {
                        for (k, &m) in Action::MOVES.iter().enumerate() {
                            if grid.step(cell, m).is_some_and(|n| to_goal(n) < here) {
                                map[idx(CH_SHORTER_MOVES + k, lr, lc)] = 1.0;
                            }
                        }
                    }
                }
                let occ = self.occupant[cell.index()];
                if occ == EMPTY {
                    continue;
                }
                let occ = occ as usize;
                if occ != agent && world.drawn_as_obstacles.get(occ).copied().unwrap_or(false) {
                    map[idx(CH_OBSTACLES, lr, lc)] = 1.0;
                    continue;
                }
                map[idx(CH_POSITIONS, lr, lc)] = 1.0;
                if occ != agent {
                    let (or, oc) = grid.row_col(goals[occ]);
                    let gl_r = (or as i64 - r0 + half).clamp(0, v - 1);
                    let gl_c = (oc as i64 - c0 + half).clamp(0, v - 1);
                    map[idx(CH_OTHER_GOALS, gl_r, gl_c)] = 1.0;
                    if others_moves {
                        let theirs = world.targets.cost_to_go(occ, cell);
                        if theirs != UNREACHABLE {
                            for (k, &m) in Action::MOVES.iter().enumerate() {
                                if grid.step(cell, m).is_some_and(|n| world.targets.cost_to_go(occ, n) < theirs) {
                                    map[idx(CH_OTHERS_MOVES + k, lr, lc)] = 1.0;
                                }
                            }
                        }
                    }
                }
            }
        }
        let (lr, lc) = (gr - r0 + half, gc - c0 + half);
        if (0..v).contains(&lr) && (0..v).contains(&lc) {
            map[idx(CH_OWN_GOAL, lr, lc)] = 1.0;
        }
        let (dr, dc) = ((gr - r0) as f32, (gc - c0) as f32);
        let d = (dr * dr + dc * dc).sqrt();
        if d > 0.0 {
            vector.copy_from_slice(&[dr / d, dc / d, d]);
        }
    }
}

#[cfg(test)]
mod tests;
