//! Corridor walks behind PIBT's swap (the remedy of "Improving LaCAM",
//! IJCAI 2023, for two robots meeting head-on in a one-cell aisle), derived
//! here from what the operation must achieve.
//!
//! Plain PIBT resolves a head-on meeting by pushing: the higher-priority
//! robot `i` advances and the other, `j`, retreats ahead of it. That only
//! helps if `j` reaches a branch (a cell with a side exit) before `i` stops;
//! if `i`'s goal or a dead end comes first, `j` is still on the wrong side and
//! the two push each other back and forth for ever. The swap instead backs
//! `i` up, pulling `j` along, to the nearest branch behind `i`, where they can
//! pass. These walks decide when pushing is futile and whether pulling can
//! reach a branch; they look only at the map, the distances and the robots
//! parked on goals in dead ends (which are not exits: they will not move).

use crate::core::distance::Targets;
use crate::core::Cell;

/// Passable neighbours of `at` other than `except`, not counting dead ends
/// occupied by a robot on its own goal. Returns how many there are (capped at
/// 2, which is all the walks need) and one of them.
fn exits(targets: &dyn Targets, occupant: &[u32], at: Cell, except: Cell) -> (usize, Option<Cell>) {
    let grid = targets.grid();
    let mut count = 0;
    let mut some = None;
    for n in grid.neighbors(at) {
        if n == except || parked_in_dead_end(targets, occupant, n) {
            continue;
        }
        count += 1;
        some = Some(n);
        if count == 2 {
            break;
        }
    }
    (count, some)
}

fn parked_in_dead_end(targets: &dyn Targets, occupant: &[u32], cell: Cell) -> bool {
    let k = occupant[cell.index()];
    k != u32::MAX && targets.goals()[k as usize] == cell && targets.grid().neighbors(cell).count() == 1
}

/// Would `i` (on `pi`) pushing `j` (on `pj`) along the corridor be futile?
/// Simulates `i` following `j` while `i` gets closer to its goal: pushing
/// works as soon as `j` stands on a branch (it can step aside); it is futile
/// if `j` is driven into a dead end, or if `i` stops (its goal, or the way
/// turns away from it) while `j` still wants to come back past `i`.
pub fn push_is_futile(targets: &dyn Targets, occupant: &[u32], i: usize, j: usize, pi: Cell, pj: Cell) -> bool {
    let (di, dj) = (|c: Cell| targets.cost_to_go(i, c), |c: Cell| targets.cost_to_go(j, c));
    let (mut pi, mut pj) = (pi, pj);
    for _ in 0..targets.grid().num_cells() {
        if di(pj) >= di(pi) {
            // `i` stops on `pi`: futile if `j` must still get past it.
            return dj(pi) < dj(pj);
        }
        match exits(targets, occupant, pj, pi) {
            (0, _) => return true,
            (1, Some(next)) => (pi, pj) = (pj, next),
            _ => return false,
        }
    }
    false
}

/// Can `i` (on `pi`) back away from `j` (on `pj`), pulling `j` after it, and
/// reach a branch where the two can pass? Walks away from `j` until `i`'s
/// cell has a side exit (yes) or a dead end (no).
pub fn pull_reaches_branch(targets: &dyn Targets, occupant: &[u32], pi: Cell, pj: Cell) -> bool {
    let (start, mut pi, mut pj) = (pi, pi, pj);
    for _ in 0..targets.grid().num_cells() {
        match exits(targets, occupant, pi, pj) {
            (0, _) => return false,
            (1, Some(next)) => (pj, pi) = (pi, next),
            _ => return true,
        }
        if pi == start {
            return false; // a ring of corridor cells: no branch anywhere
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::formats::map::parse_map;
    use crate::core::{Coord, Instance};
    use std::sync::Arc;

    /// An aisle between junctions at columns 1 and 8.
    fn aisle(agents: &[(Coord, Coord)]) -> Instance {
        let text = "type octile\nheight 3\nwidth 10\nmap\n@.@@@@@@.@\n..........\n@.@@@@@@.@\n";
        Instance::new(Arc::new(parse_map(text).unwrap()), agents).unwrap()
    }

    #[test]
    fn pushing_is_futile_when_the_pusher_stops_before_a_branch() {
        let c = Coord::new;
        // Robot 0 at x=5 heads for x=3; robot 1 at x=4 heads for x=6.
        let inst = aisle(&[(c(5, 1), c(3, 1)), (c(4, 1), c(6, 1))]);
        let g = inst.grid();
        let occupant = vec![u32::MAX; g.num_cells()];
        let (at0, at1) = (inst.starts()[0], inst.starts()[1]);
        assert!(push_is_futile(&inst, &occupant, 0, 1, at0, at1));
        assert!(pull_reaches_branch(&inst, &occupant, at0, at1));
        // With robot 0 bound for the far end, robot 1 reaches the junction first.
        let far = aisle(&[(c(5, 1), c(0, 1)), (c(4, 1), c(6, 1))]);
        assert!(!push_is_futile(&far, &occupant, 0, 1, at0, at1));
    }
}
