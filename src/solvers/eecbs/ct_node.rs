//! The constraint tree's nodes (a node, a child before it joins the tree),
//! the f̂ order of the ordered sets, and the online one-step errors behind ĥ
//! (see `high_level`).

use super::conflicts::Conflict;
use super::constraints::Constraint;
use super::mdd::Mdd;
use super::paths::Path;
use crate::core::Cell;
use std::rc::Rc;

/// ε̄_d is kept below 1, where the distance estimate d / (1 − ε̄_d) would be infinite.
const MAX_DISTANCE_ERROR: f64 = 0.99;

pub(super) type NodeId = usize;

/// An f̂ value with a total order, for the ordered sets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Estimate(pub(super) f64);

impl Eq for Estimate {}
impl PartialOrd for Estimate {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Estimate {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

pub(super) struct CtNode {
    pub(super) parent: Option<NodeId>,
    /// The constraints this node adds to its parent's.
    pub(super) constraints: Vec<Constraint>,
    pub(super) paths: Vec<Path>,
    pub(super) lower_bounds: Vec<u32>,
    /// Per agent, the MDD at its current path length (built on demand).
    pub(super) mdds: Vec<Option<Rc<Mdd>>>,
    pub(super) conflicts: Vec<Conflict>,
    pub(super) cost: u64,
    pub(super) lb: u64,
    pub(super) h: u64,
    pub(super) f_hat: f64,
}

impl CtNode {
    /// What the node holds, roughly: its own fields, one path handle, bound and
    /// MDD slot per agent, its conflicts and constraints, and the one path it
    /// replanned (paths it shares with its parent are counted there).
    pub(super) fn estimated_bytes(&self) -> usize {
        let per_agent =
            std::mem::size_of::<Path>() + std::mem::size_of::<u32>() + std::mem::size_of::<Option<Rc<Mdd>>>();
        let new_path = self.paths.iter().map(|p| p.len()).max().unwrap_or(0) * std::mem::size_of::<Cell>();
        std::mem::size_of::<CtNode>()
            + self.paths.len() * per_agent
            + self.conflicts.capacity() * std::mem::size_of::<Conflict>()
            + self.constraints.capacity() * std::mem::size_of::<Constraint>()
            + new_path
    }

    pub(super) fn f(&self) -> u64 {
        self.lb + self.h
    }

    pub(super) fn d(&self) -> usize {
        self.conflicts.len()
    }
}

/// A child before it joins the tree (it may be bypassed into its parent instead).
pub(super) struct Child {
    pub(super) constraints: Vec<Constraint>,
    pub(super) replanned: Vec<usize>,
    pub(super) paths: Vec<Path>,
    pub(super) lower_bounds: Vec<u32>,
    pub(super) mdds: Vec<Option<Rc<Mdd>>>,
    pub(super) conflicts: Vec<Conflict>,
    pub(super) cost: u64,
}

/// Running averages of the one-step errors.
#[derive(Default)]
pub(super) struct Learning {
    pub(super) cost_error: f64,
    pub(super) distance_error: f64,
    pub(super) samples: u64,
}

impl Learning {
    pub(super) fn record(&mut self, parent: &CtNode, child: &CtNode) {
        let parent_f = (parent.cost + parent.h) as f64;
        let child_f = (child.cost + child.h) as f64;
        self.cost_error += child_f - parent_f;
        self.distance_error += child.d() as f64 - (parent.d() as f64 - 1.0);
        self.samples += 1;
    }

    /// ĥ for a node with heuristic `h` and `d` conflicts.
    pub(super) fn estimate(&self, h: u64, d: usize) -> f64 {
        if self.samples == 0 {
            return h as f64;
        }
        let n = self.samples as f64;
        let cost_error = (self.cost_error / n).max(0.0);
        let distance_error = (self.distance_error / n).min(MAX_DISTANCE_ERROR);
        h as f64 + cost_error * d as f64 / (1.0 - distance_error)
    }
}
