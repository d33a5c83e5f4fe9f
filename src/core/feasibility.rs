//! Cheap proofs that an instance cannot be solved: LaCAM runs them before a
//! search that could only prove it by exhausting the joint configuration
//! space (hopeless beyond a handful of robots), and the generator redraws a
//! scenario they condemn.
//!
//! On a free component that is a simple path (no branch, no cycle) robots can
//! never pass each other, so their order along the path is fixed: if their
//! goals lie in another order, no plan exists. (Generated maps with isolated
//! pockets produce exactly this: two robots in a 2–3 cell pocket that must
//! trade places.) A robot whose goal is in another component is also hopeless.

use crate::core::{Cell, Instance};

/// True when the robots at `from` provably cannot all reach their goals.
pub fn proves_unsolvable(instance: &Instance, from: &[Cell]) -> bool {
    let grid = instance.grid();
    let (label, sizes) = grid.components();
    let goals = instance.goals();
    let component = |c: Cell| label[c.index()];
    if from.iter().zip(goals).any(|(&s, &g)| component(s).is_none() || component(s) != component(g)) {
        return true;
    }
    // Robots per component, to look only at path components holding two or more.
    let mut robots: Vec<Vec<usize>> = vec![Vec::new(); sizes.len()];
    for (a, &s) in from.iter().enumerate() {
        if let Some(id) = component(s) {
            robots[id as usize].push(a);
        }
    }
    robots.iter().filter(|r| r.len() >= 2).any(|r| order_is_violated_on_a_path(instance, from, r))
}

/// If the component of `robots` is a simple path, whether the robots' goals
/// are out of their order along it.
fn order_is_violated_on_a_path(instance: &Instance, from: &[Cell], robots: &[usize]) -> bool {
    let grid = instance.grid();
    // Walk from one end; any cell of degree 3+, or no end at all (a cycle), is not a path.
    let mut at = from[robots[0]];
    let mut prev = None;
    loop {
        let degree = grid.neighbors(at).count();
        if degree > 2 {
            return false;
        }
        match grid.neighbors(at).find(|&n| Some(n) != prev) {
            Some(next) if degree == 2 || prev.is_none() => {
                prev = Some(at);
                at = next;
                if at == from[robots[0]] {
                    return false; // a cycle
                }
            }
            _ => break, // `at` is an end
        }
    }
    // Number the cells from that end.
    let mut position = std::collections::HashMap::new();
    let (mut cell, mut before) = (at, None);
    loop {
        if grid.neighbors(cell).count() > 2 {
            return false;
        }
        position.insert(cell, position.len());
        match grid.neighbors(cell).find(|&n| Some(n) != before) {
            Some(next) if !position.contains_key(&next) => {
                before = Some(cell);
                cell = next;
            }
            _ => break,
        }
    }
    let mut by_start: Vec<usize> = robots.to_vec();
    by_start.sort_by_key(|&a| position[&from[a]]);
    by_start.windows(2).any(|w| position[&instance.goals()[w[0]]] > position[&instance.goals()[w[1]]])
}
