//! The high level: Explicit Estimation Search over the constraint tree.
//!
//! Each node N has a cost c(N) (sum of path lengths), a lower bound
//! f(N) = lb(N) + h(N) (lb: sum of the low level's per-agent lower bounds,
//! h: admissible heuristic), a distance-to-go d(N) (its number of conflicts) and
//! an inadmissible cost estimate f̂(N) = c(N) + ĥ(N) with
//! ĥ(N) = h(N) + ε̄_c · d(N) / (1 − ε̄_d), where ε̄_c and ε̄_d are the average
//! one-step errors of cost and distance learned online from each expanded node
//! and its best child, the one with fewest conflicts (the EECBS paper, after
//! Thayer & Ruml's EES). f̂ is fixed when a node is generated.
//!
//! Three orders over the unexpanded nodes: CLEANUP by f, OPEN by f̂, and FOCAL,
//! the nodes with f̂ ≤ w · min f̂, by d. With LB = min f:
//! pick FOCAL's best if its f̂ ≤ w · LB, else OPEN's best if its f̂ ≤ w · LB,
//! else CLEANUP's best. Every pick has c(N) ≤ w · LB (ĥ ≥ 0, and the low level
//! keeps c ≤ w · lb), so the first conflict-free pick is within the bound.

use super::avoidance::ConflictAvoidance;
use super::conflicts::{all_conflicts, pair_conflicts, Cardinality, Conflict, ConflictKind};
use super::constraints::{Constraint, ConstraintTable};
use super::ct_node::{Child, CtNode, Estimate, Learning, NodeId};
use super::heuristic::vertex_cover_bound;
use super::low_level::{LowLevel, OutOfBudget, Query};
use super::mdd::Mdd;
use super::paths::{length, trim_goal_waits, Path};
use super::{EecbsConfig, EecbsError, EecbsSolution, Limit, SearchStats, Switches};
use crate::core::distance::DistanceTable;
use crate::core::{Cell, Grid, Instance};
use crate::solvers::budget::{Budget, Exhausted};
use crate::solvers::hash::FxMap;
use std::collections::BTreeSet;
use std::ops::Bound::{Excluded, Included};
use std::rc::Rc;
use std::time::Duration;

/// Slack for comparing f̂ with w · f (products of floats).
const EPS: f64 = 1e-9;
/// Joint-MDD transitions allowed per agent pair before the pair is assumed independent.
const JOINT_MDD_BUDGET: usize = 50_000;

enum Pick {
    Focal,
    Open,
    Cleanup,
}

pub(super) struct Search<'a> {
    grid: &'a Grid,
    starts: &'a [Cell],
    goals: &'a [Cell],
    distances: &'a DistanceTable,
    w: f64,
    switches: Switches,
    budget: Budget,
    time_limit: Duration,
    node_limit: Option<u64>,
    nodes: Vec<CtNode>,
    /// Estimated bytes held by `nodes`, for the budget's memory limit.
    node_bytes: usize,
    /// (f, d, id)
    cleanup: BTreeSet<(u64, usize, NodeId)>,
    /// (f̂, d, id)
    open: BTreeSet<(Estimate, usize, NodeId)>,
    /// (d, f̂, id) for the open nodes with f̂ ≤ focal_bound.
    focal: BTreeSet<(usize, Estimate, NodeId)>,
    focal_bound: f64,
    learning: Learning,
    low: LowLevel,
    avoid: ConflictAvoidance,
    stats: SearchStats,
    lower_bound: u64,
    next_mdd_id: u64,
    /// Joint-MDD results by (MDD id, MDD id): MDDs are shared by many nodes.
    pair_cache: FxMap<(u64, u64), Option<bool>>,
}

impl<'a> Search<'a> {
    pub fn new(instance: &'a Instance, config: &EecbsConfig, budget: Budget) -> Search<'a> {
        Search {
            grid: instance.grid(),
            starts: instance.starts(),
            goals: instance.goals(),
            distances: instance.distances(),
            w: config.suboptimality,
            switches: config.switches,
            budget,
            time_limit: config.time_limit,
            node_limit: config.node_limit,
            nodes: Vec::new(),
            node_bytes: 0,
            cleanup: BTreeSet::new(),
            open: BTreeSet::new(),
            focal: BTreeSet::new(),
            focal_bound: 0.0,
            learning: Learning::default(),
            low: LowLevel::default(),
            avoid: ConflictAvoidance::new(instance.grid().num_cells()),
            stats: SearchStats::default(),
            lower_bound: 0,
            next_mdd_id: 0,
            pair_cache: FxMap::default(),
        }
    }

    pub fn run(&mut self) -> Result<EecbsSolution, EecbsError> {
        let root = self.root()?;
        let root_id = self.push(root);
        self.finish_node(root_id, None);
        let root_lower_bound = self.nodes[root_id].lb;
        self.insert(root_id);
        loop {
            if let Err(why) = self.budget.check().and_then(|()| self.budget.check_memory(self.node_bytes)) {
                return Err(self.exhausted(why));
            }
            if let Some(limit) = self.node_limit {
                if self.stats.nodes_expanded >= limit {
                    return Err(self.limit(Limit::Nodes(limit)));
                }
            }
            let Some((id, lower_bound)) = self.select() else {
                return Err(EecbsError::NoSolution { stats: Box::new(self.stats.clone()) });
            };
            self.lower_bound = self.lower_bound.max(lower_bound);
            if self.nodes[id].conflicts.is_empty() {
                return Ok(self.solution(id, root_lower_bound));
            }
            self.stats.nodes_expanded += 1;
            if self.expand(id).map_err(|OutOfBudget(why)| self.exhausted(why))? {
                return Ok(self.solution(id, root_lower_bound));
            }
        }
    }

    fn exhausted(&self, why: Exhausted) -> EecbsError {
        self.limit(match why {
            Exhausted::Time => Limit::Time(self.time_limit),
            Exhausted::Stopped => Limit::Stopped,
            Exhausted::Memory { bytes } => Limit::Memory(bytes),
        })
    }

    fn limit(&self, limit: Limit) -> EecbsError {
        EecbsError::LimitReached { limit, lower_bound: self.lower_bound, stats: Box::new(self.stats.clone()) }
    }

    /// Plans every agent alone, each avoiding the paths planned before it.
    fn root(&mut self) -> Result<CtNode, EecbsError> {
        let n = self.starts.len();
        let mut paths: Vec<Path> = Vec::with_capacity(n);
        let mut lower_bounds = Vec::with_capacity(n);
        for agent in 0..n {
            let table = ConstraintTable::new(agent, self.goals[agent], std::iter::empty());
            self.avoid.fill(paths.iter().enumerate());
            let found = self
                .plan(agent, &table)
                .map_err(|OutOfBudget(why)| self.exhausted(why))?
                .ok_or_else(|| EecbsError::NoSolution { stats: Box::new(self.stats.clone()) })?;
            paths.push(Rc::from(found.0));
            lower_bounds.push(found.1);
        }
        let conflicts = all_conflicts(&paths);
        let cost = paths.iter().map(|p| length(p) as u64).sum();
        let lb = lower_bounds.iter().map(|&l| l as u64).sum();
        Ok(CtNode {
            parent: None,
            constraints: Vec::new(),
            mdds: vec![None; n],
            paths,
            lower_bounds,
            conflicts,
            cost,
            lb,
            h: 0,
            f_hat: 0.0,
        })
    }

    /// One low-level search for `agent` against the table already in `self.avoid`.
    fn plan(&mut self, agent: usize, table: &ConstraintTable) -> Result<Option<(Vec<Cell>, u32)>, OutOfBudget> {
        let q = Query {
            grid: self.grid,
            start: self.starts[agent],
            goal: self.goals[agent],
            distance: self.distances.of_agent(agent),
            constraints: table,
            avoid: &self.avoid,
            suboptimality: self.w,
            budget: &self.budget,
        };
        let found = self.low.search(&q)?;
        self.stats.low_level_searches += 1;
        Ok(found.map(|f| {
            self.stats.low_level_expansions += f.expanded;
            (f.path, f.lower_bound)
        }))
    }

    /// The constraints binding `agent` at `node`, plus `extra` (a child's own).
    fn table(&self, agent: usize, node: Option<NodeId>, extra: &[Constraint]) -> ConstraintTable {
        let mut all: Vec<Constraint> = extra.to_vec();
        let mut at = node;
        while let Some(id) = at {
            all.extend_from_slice(&self.nodes[id].constraints);
            at = self.nodes[id].parent;
        }
        ConstraintTable::new(agent, self.goals[agent], all.iter())
    }

    fn push(&mut self, node: CtNode) -> NodeId {
        self.node_bytes += node.estimated_bytes();
        self.nodes.push(node);
        self.stats.nodes_generated += 1;
        self.nodes.len() - 1
    }

    /// Classification (if needed for the heuristic), h with path-max, and f̂.
    fn finish_node(&mut self, id: NodeId, parent_f: Option<u64>) {
        if self.switches.heuristic {
            let edges = self.dependency_edges(id);
            let node = &self.nodes[id];
            let mut h = vertex_cover_bound(&edges) as u64;
            if let Some(pf) = parent_f {
                // Path-max: a child's subtree is part of its parent's.
                h = h.max(pf.saturating_sub(node.lb));
            }
            self.nodes[id].h = h;
        }
        let node = &self.nodes[id];
        let f_hat = node.cost as f64 + self.learning.estimate(node.h, node.d());
        self.nodes[id].f_hat = f_hat;
    }

    /// Classifies the node's unclassified conflicts with its agents' MDDs.
    fn classify(&mut self, id: NodeId) {
        for k in 0..self.nodes[id].conflicts.len() {
            let c = self.nodes[id].conflicts[k];
            if c.class != Cardinality::Unknown {
                continue;
            }
            let m1 = self.mdd(id, c.a1);
            let m2 = self.mdd(id, c.a2);
            self.nodes[id].conflicts[k].classify(&m1, &m2);
        }
    }

    /// The agent's MDD of shortest paths under the node's constraints. Built
    /// from its lower bound up: an empty level proves no path that short exists,
    /// so the bound rises (the path itself is a witness, so this stops at its length).
    fn mdd(&mut self, id: NodeId, agent: usize) -> Rc<Mdd> {
        if let Some(m) = &self.nodes[id].mdds[agent] {
            return m.clone();
        }
        let table = self.table(agent, Some(id), &[]);
        let path_length = length(&self.nodes[id].paths[agent]);
        let mut level = self.nodes[id].lower_bounds[agent];
        let mdd = loop {
            self.next_mdd_id += 1;
            let mdd = Mdd::build(
                self.grid,
                self.starts[agent],
                self.goals[agent],
                self.distances.of_agent(agent),
                &table,
                level,
                self.next_mdd_id,
            );
            if !mdd.is_empty() || level >= path_length {
                break Rc::new(mdd);
            }
            level += 1;
        };
        let node = &mut self.nodes[id];
        if level > node.lower_bounds[agent] {
            node.lb += (level - node.lower_bounds[agent]) as u64;
            node.lower_bounds[agent] = level;
        }
        node.mdds[agent] = Some(mdd.clone());
        mdd
    }

    /// DG edges: conflicting pairs whose shortest-path MDDs admit no
    /// conflict-free pair of paths, so one of the two must be longer.
    fn dependency_edges(&mut self, id: NodeId) -> Vec<(usize, usize)> {
        let mut pairs: Vec<(usize, usize)> =
            self.nodes[id].conflicts.iter().map(|c| (c.a1.min(c.a2), c.a1.max(c.a2))).collect();
        pairs.sort_unstable();
        pairs.dedup();
        let mut edges = Vec::new();
        for (a, b) in pairs {
            let (ma, mb) = (self.mdd(id, a), self.mdd(id, b));
            let key = (ma.id, mb.id);
            let compatible = match self.pair_cache.get(&key) {
                Some(&known) => known,
                None => {
                    let known = ma.compatible(&mb, JOINT_MDD_BUDGET);
                    self.pair_cache.insert(key, known);
                    known
                }
            };
            // Unknown (over budget) counts as compatible: the bound stays admissible.
            if compatible == Some(false) {
                edges.push((a, b));
            }
        }
        edges
    }

    fn insert(&mut self, id: NodeId) {
        let n = &self.nodes[id];
        let (f, d, f_hat) = (n.f(), n.d(), Estimate(n.f_hat));
        self.cleanup.insert((f, d, id));
        self.open.insert((f_hat, d, id));
        if f_hat.0 <= self.focal_bound + EPS {
            self.focal.insert((d, f_hat, id));
        }
        self.update_focal();
    }

    /// Keeps FOCAL = { n in OPEN : f̂(n) ≤ w · min f̂ } as min f̂ moves.
    fn update_focal(&mut self) {
        let Some(&(best, _, _)) = self.open.first() else { return };
        let bound = self.w * best.0;
        let old = self.focal_bound;
        let key = |v: f64| (Estimate(v + EPS), usize::MAX, usize::MAX);
        if bound > old {
            for &(f_hat, d, id) in self.open.range((Excluded(key(old)), Included(key(bound)))) {
                self.focal.insert((d, f_hat, id));
            }
        } else if bound < old {
            for &(f_hat, d, id) in self.open.range((Excluded(key(bound)), Included(key(old)))) {
                self.focal.remove(&(d, f_hat, id));
            }
        }
        self.focal_bound = bound;
    }

    /// EES's choice; returns the node and the lower bound LB = min f at the time.
    fn select(&mut self) -> Option<(NodeId, u64)> {
        let &(lb, _, best_f) = self.cleanup.first()?;
        let bound = self.w * lb as f64 + EPS;
        let (id, pick) = match (self.focal.first(), self.open.first()) {
            (Some(&(_, f_hat, id)), _) if f_hat.0 <= bound => (id, Pick::Focal),
            (_, Some(&(f_hat, _, id))) if f_hat.0 <= bound => (id, Pick::Open),
            _ => (best_f, Pick::Cleanup),
        };
        match pick {
            Pick::Focal => self.stats.picks_focal += 1,
            Pick::Open => self.stats.picks_open += 1,
            Pick::Cleanup => self.stats.picks_cleanup += 1,
        }
        let n = &self.nodes[id];
        let (f, d, f_hat) = (n.f(), n.d(), Estimate(n.f_hat));
        self.cleanup.remove(&(f, d, id));
        self.open.remove(&(f_hat, d, id));
        self.focal.remove(&(d, f_hat, id));
        self.update_focal();
        Some((id, lb))
    }

    /// Splits the node's chosen conflict; true when bypasses left it conflict-free.
    fn expand(&mut self, id: NodeId) -> Result<bool, OutOfBudget> {
        loop {
            let conflict = self.choose_conflict(id);
            self.count(&conflict);
            let mut children = Vec::with_capacity(2);
            let mut bypassed = false;
            for constraints in conflict.branches(self.switches.target_reasoning) {
                let Some(child) = self.child(id, constraints)? else { continue };
                if self.switches.bypass && self.is_bypass(id, &child) {
                    self.adopt(id, child);
                    bypassed = true;
                    break;
                }
                children.push(child);
            }
            if bypassed {
                self.stats.bypasses += 1;
                if self.nodes[id].conflicts.is_empty() {
                    return Ok(true);
                }
                continue;
            }
            let parent_f = self.nodes[id].f();
            let mut best: Option<NodeId> = None;
            for child in children {
                let cid = self.push(CtNode {
                    parent: Some(id),
                    constraints: child.constraints,
                    paths: child.paths,
                    lower_bounds: child.lower_bounds,
                    mdds: child.mdds,
                    conflicts: child.conflicts,
                    cost: child.cost,
                    lb: 0,
                    h: 0,
                    f_hat: 0.0,
                });
                let node = &mut self.nodes[cid];
                node.lb = node.lower_bounds.iter().map(|&l| l as u64).sum();
                self.finish_node(cid, Some(parent_f));
                self.insert(cid);
                // The best child for learning is the one closest to a solution:
                // fewest conflicts, then lowest estimate. (Ranking by cost first
                // measured 10-100x slower on hard 64-agent instances: it learns a
                // distance error near 1, which inflates every f̂ past the bound.)
                let key = |n: &CtNode| (n.d() as u64, n.cost + n.h);
                if best.is_none_or(|b| key(&self.nodes[cid]) < key(&self.nodes[b])) {
                    best = Some(cid);
                }
            }
            if let Some(b) = best {
                self.learning.record(&self.nodes[id], &self.nodes[b]);
            }
            // Expanded nodes keep only what their descendants read: constraints and parent.
            let node = &mut self.nodes[id];
            node.paths = Vec::new();
            node.mdds = Vec::new();
            node.conflicts = Vec::new();
            node.lower_bounds = Vec::new();
            return Ok(false);
        }
    }

    fn choose_conflict(&mut self, id: NodeId) -> Conflict {
        if self.switches.prioritize_conflicts {
            self.classify(id);
            *self.nodes[id].conflicts.iter().min_by_key(|c| c.priority()).expect("a node with conflicts")
        } else {
            *self.nodes[id].conflicts.iter().min_by_key(|c| (c.time(), c.a1, c.a2)).expect("a node with conflicts")
        }
    }

    fn count(&mut self, c: &Conflict) {
        let s = &mut self.stats;
        match c.class {
            Cardinality::Cardinal => s.cardinal += 1,
            Cardinality::SemiCardinal => s.semi_cardinal += 1,
            Cardinality::NonCardinal => s.non_cardinal += 1,
            Cardinality::Unknown => s.unclassified += 1,
        }
        match c.kind {
            ConflictKind::Vertex { .. } => s.vertex += 1,
            ConflictKind::Edge { .. } => s.edge += 1,
            ConflictKind::Target { .. } => s.target += 1,
        }
    }

    /// The child of `id` with `constraints` added; None when some agent has no path.
    fn child(&mut self, id: NodeId, constraints: Vec<Constraint>) -> Result<Option<Child>, OutOfBudget> {
        let n = self.starts.len();
        let parent = &self.nodes[id];
        let replanned: Vec<usize> =
            (0..n).filter(|&a| constraints.iter().any(|c| c.violated_by(a, &parent.paths[a]))).collect();
        let mut paths = parent.paths.clone();
        let mut lower_bounds = parent.lower_bounds.clone();
        let mut mdds = parent.mdds.clone();
        for &a in &replanned {
            let table = self.table(a, Some(id), &constraints);
            self.avoid.fill(paths.iter().enumerate().filter(|&(k, _)| k != a));
            let Some((path, lb)) = self.plan(a, &table)? else { return Ok(None) };
            paths[a] = Rc::from(path);
            // The child's constraints include the parent's: its bound never drops.
            lower_bounds[a] = lower_bounds[a].max(lb);
            mdds[a] = None;
        }
        let mut conflicts: Vec<Conflict> =
            self.nodes[id].conflicts.iter().filter(|c| !replanned.iter().any(|&a| c.involves(a))).copied().collect();
        for &a in &replanned {
            for k in 0..n {
                if k != a && (!replanned.contains(&k) || k > a) {
                    pair_conflicts(a, &paths[a], k, &paths[k], &mut conflicts);
                }
            }
        }
        let cost = paths.iter().map(|p| length(p) as u64).sum();
        Ok(Some(Child { constraints, replanned, paths, lower_bounds, mdds, conflicts, cost }))
    }

    /// ICBS's bypass, kept bounded: one replanned path, no higher cost, fewer conflicts.
    fn is_bypass(&self, id: NodeId, child: &Child) -> bool {
        let parent = &self.nodes[id];
        // Allowing any cost up to w × LB measured 4x faster at 64 agents but
        // 2.8 % dearer solutions than the C++ EECBS (BENCHMARKS.md): not taken.
        child.replanned.len() == 1 && child.cost <= parent.cost && child.conflicts.len() < parent.conflicts.len()
    }

    /// Takes the child's path into the parent. The parent keeps its own lower
    /// bounds (valid for its weaker constraints); its cost does not rise, so
    /// c ≤ w · lb still holds.
    fn adopt(&mut self, id: NodeId, child: Child) {
        let a = child.replanned[0];
        let node = &mut self.nodes[id];
        // Its MDD depends on the node's constraints only, so it stays.
        node.paths[a] = child.paths[a].clone();
        node.conflicts = child.conflicts;
        node.cost = child.cost;
    }

    fn solution(&self, id: NodeId, root_lower_bound: u64) -> EecbsSolution {
        let paths: Vec<Vec<Cell>> = self.nodes[id].paths.iter().map(|p| trim_goal_waits(p)).collect();
        let sum_of_costs = paths.iter().map(|p| (p.len() - 1) as u64).sum();
        EecbsSolution {
            paths,
            sum_of_costs,
            lower_bound: self.lower_bound,
            root_lower_bound,
            stats: self.stats.clone(),
            elapsed: Duration::ZERO,
        }
    }
}
