//! How PIBT orders an agent's candidate cells: the [`Preference`] trait
//! (what a learned policy implements to order cells inside PIBT) and its
//! plain form, shortest distance first ([`DistancePreference`]).

use crate::core::distance::Targets;
use crate::core::Cell;
use crate::solvers::guidance::Guidance;
use crate::solvers::guides::Guides;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// Orders an agent's candidate cells (its neighbours and its own cell), most
/// preferred first.
pub trait Preference {
    fn order(&mut self, targets: &dyn Targets, agent: usize, from: Cell, candidates: &mut Vec<Cell>);

    /// Whether `agent`'s order is by distance alone, so that PIBT may break
    /// its ties in favour of cells nobody stands on (as LaCAM2 does): among
    /// equally short ways, one that pushes nobody.
    fn ties_by_occupancy(&self, _agent: usize) -> bool {
        false
    }

    /// With `ties_by_occupancy`: guide paths whose next cell PIBT tries
    /// first where the guide says so ([`Guides::guide`]).
    fn guidance(&self) -> Option<&dyn Guides> {
        None
    }

    /// The last say over `agent`'s candidates, once PIBT's own tie rules
    /// have ordered them (a learned policy overruling those rules where it
    /// is confident). Does nothing by default.
    fn rerank(&mut self, _targets: &dyn Targets, _agent: usize, _from: Cell, _candidates: &mut Vec<Cell>) {}
}

/// Shortest distance to the goal first, then a seeded shuffle; with guide
/// paths, PIBT puts the guide's next cell first for an agent on time.
pub struct DistancePreference {
    rng: ChaCha8Rng,
    guidance: Option<Arc<Guidance>>,
}

impl DistancePreference {
    pub fn new(seed: u64) -> Self {
        DistancePreference { rng: ChaCha8Rng::seed_from_u64(seed), guidance: None }
    }

    /// With guide paths (see [`Preference::guidance`]).
    pub fn guided(seed: u64, guidance: Arc<Guidance>) -> Self {
        DistancePreference { rng: ChaCha8Rng::seed_from_u64(seed), guidance: Some(guidance) }
    }
}

impl Preference for DistancePreference {
    fn order(&mut self, targets: &dyn Targets, agent: usize, _from: Cell, candidates: &mut Vec<Cell>) {
        candidates.shuffle(&mut self.rng);
        candidates.sort_by_key(|&c| targets.cost_to_go(agent, c));
    }

    fn ties_by_occupancy(&self, _agent: usize) -> bool {
        true
    }

    fn guidance(&self) -> Option<&dyn Guides> {
        self.guidance.as_deref().map(|g| g as &dyn Guides)
    }
}
