//! Conflict resolution (technique 4, always on), the reference's rules applied
//! until none remain:
//! - a swap (two agents exchanging cells) sends both back;
//! - at a vertex conflict an agent that is not moving keeps its cell and every
//!   mover into it is sent back; otherwise the mover with the lowest agent index
//!   keeps it and the others are sent back.
//!
//! "Sent back" means staying on the current cell, which can create new
//! conflicts (a chain), hence the loop. Every round sends at least one more
//! agent back for good, so it ends after at most agents + 1 rounds.

use crate::core::Cell;

const EMPTY: u32 = u32::MAX;

/// Reusable cell tables for one grid.
#[derive(Clone, Debug)]
pub struct ConflictResolver {
    current_owner: Vec<u32>,
    next_owner: Vec<u32>,
}

impl ConflictResolver {
    pub fn new(num_cells: usize) -> ConflictResolver {
        ConflictResolver { current_owner: vec![EMPTY; num_cells], next_owner: vec![EMPTY; num_cells] }
    }

    /// Rewrites `next` (each agent's intended cell, a stay or a 4-neighbour move
    /// of `current`) until it has no vertex or swap conflict. Returns how many
    /// agents were sent back.
    pub fn resolve(&mut self, current: &[Cell], next: &mut [Cell]) -> usize {
        let mut sent_back = 0;
        for (agent, &c) in current.iter().enumerate() {
            self.current_owner[c.index()] = agent as u32;
        }
        loop {
            let mut changed = false;
            // Swaps.
            for i in 0..next.len() {
                if next[i] == current[i] {
                    continue;
                }
                let j = self.current_owner[next[i].index()];
                if j != EMPTY && j as usize != i && next[j as usize] == current[i] {
                    let j = j as usize;
                    next[i] = current[i];
                    next[j] = current[j];
                    sent_back += 2;
                    changed = true;
                }
            }
            // Vertices, in agent order so the lowest-index mover claims first.
            for i in 0..next.len() {
                let cell = next[i].index();
                let owner = self.next_owner[cell];
                if owner == EMPTY {
                    self.next_owner[cell] = i as u32;
                    continue;
                }
                let owner = owner as usize;
                if next[i] == current[i] {
                    // i is not moving: it keeps its cell, the earlier mover goes back.
                    next[owner] = current[owner];
                    self.next_owner[cell] = i as u32;
                } else {
                    // The owner stays, or moves with a lower index: it keeps the cell.
                    next[i] = current[i];
                }
                sent_back += 1;
                changed = true;
            }
            // Clear the claims: every claimed cell is now some agent's next or
            // current cell (an agent sent back claimed its old target).
            for i in 0..next.len() {
                self.next_owner[next[i].index()] = EMPTY;
                self.next_owner[current[i].index()] = EMPTY;
            }
            if !changed {
                break;
            }
        }
        for &c in current {
            self.current_owner[c.index()] = EMPTY;
        }
        sent_back
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(current: &[u32], next: &[u32]) -> Vec<u32> {
        let cur: Vec<Cell> = current.iter().map(|&c| Cell(c)).collect();
        let mut nxt: Vec<Cell> = next.iter().map(|&c| Cell(c)).collect();
        let mut r = ConflictResolver::new(64);
        r.resolve(&cur, &mut nxt);
        // The tables are clean afterwards.
        assert!(r.current_owner.iter().all(|&o| o == EMPTY) && r.next_owner.iter().all(|&o| o == EMPTY));
        nxt.iter().map(|c| c.0).collect()
    }

    // Cells on a 1-D corridor 0..8 of an 8-wide row: neighbours are ±1.

    #[test]
    fn a_swap_sends_both_back() {
        assert_eq!(run(&[1, 2], &[2, 1]), vec![1, 2]);
    }

    #[test]
    fn a_stayer_keeps_its_cell_against_movers() {
        // Agent 2 stays on 3; agents 0 (from 2) and 1 (from 4) move into it.
        assert_eq!(run(&[2, 4, 3], &[3, 3, 3]), vec![2, 4, 3]);
    }

    #[test]
    fn the_lowest_index_mover_wins_an_empty_cell() {
        assert_eq!(run(&[4, 2, 12], &[3, 3, 3]), vec![3, 2, 12]);
        assert_eq!(run(&[2, 4], &[3, 3]), vec![3, 4]);
        assert_eq!(run(&[4, 2], &[3, 3]), vec![3, 2]);
    }

    #[test]
    fn a_chain_unwinds() {
        // 0 → 1 → 2 → 3 follow each other; 3's target 4 is taken by 4 staying.
        // 3 goes back, so 2 now moves into a stayer, then 1, then 0.
        assert_eq!(run(&[0, 1, 2, 3, 4], &[1, 2, 3, 4, 4]), vec![0, 1, 2, 3, 4]);
        // The same chain with a free head moves as a whole.
        assert_eq!(run(&[0, 1, 2, 3], &[1, 2, 3, 4]), vec![1, 2, 3, 4]);
    }

    #[test]
    fn a_sent_back_agent_wins_its_own_cell() {
        // 0 and 1 swap (both back); 2 was moving into 1's cell: back too.
        assert_eq!(run(&[1, 2, 9], &[2, 1, 1]), vec![1, 2, 9]);
        // Vertex loser returns to a cell someone else is entering: that one goes back.
        // 0: 5→6, 1: 7→6 (loses to 0, returns to 7), 2: 8→7 → back to 8.
        assert_eq!(run(&[5, 7, 8], &[6, 6, 7]), vec![6, 7, 8]);
    }
}
