//! The eight symmetries of the square (rotations and mirror images) acting on
//! encoded observations and actions, for the optional dataset augmentation.
//!
//! A symmetry is a signed permutation matrix `M` acting on offsets
//! `(d_row, d_col)`. It maps a view cell at offset `o` from the centre to
//! `M·o`, a goal vector `(u_row, u_col, |d|)` to `(M·u, |d|)` and an action
//! with delta `δ` to the action with delta `M·δ`. Every part of the encoding
//! commutes with it (the view is a centred square, clamping onto its border is
//! per coordinate, the goal vector's length is symmetric), so transforming an
//! encoded sample equals encoding the transformed world exactly; the tests
//! check that against the encoder.

use crate::core::grid::{Action, Cell, Grid};
use crate::policy::observation::{move_channel, ObservationSpec, GOAL_VECTOR};

/// Position of a move in [`Action::MOVES`] (the shorter-move channels' order).
fn move_index(action: Action) -> usize {
    Action::MOVES.iter().position(|&m| m == action).expect("a symmetry maps moves to moves")
}

/// One of the eight symmetries: `(d_row, d_col) ↦ (a·d_row + b·d_col, c·d_row + d·d_col)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Symmetry {
    m: [[i32; 2]; 2],
}

impl Symmetry {
    /// Identity, the three rotations, then the four mirror images.
    pub const ALL: [Symmetry; 8] = [
        Symmetry { m: [[1, 0], [0, 1]] },
        Symmetry { m: [[0, -1], [1, 0]] },
        Symmetry { m: [[-1, 0], [0, -1]] },
        Symmetry { m: [[0, 1], [-1, 0]] },
        Symmetry { m: [[-1, 0], [0, 1]] },
        Symmetry { m: [[1, 0], [0, -1]] },
        Symmetry { m: [[0, 1], [1, 0]] },
        Symmetry { m: [[0, -1], [-1, 0]] },
    ];

    pub fn is_identity(self) -> bool {
        self == Symmetry::ALL[0]
    }

    /// Whether rows and columns trade places (the map's sides swap).
    pub fn swaps_axes(self) -> bool {
        self.m[0][0] == 0
    }

    #[inline]
    pub fn apply(self, (dr, dc): (i32, i32)) -> (i32, i32) {
        (self.m[0][0] * dr + self.m[0][1] * dc, self.m[1][0] * dr + self.m[1][1] * dc)
    }

    pub fn action(self, action: Action) -> Action {
        let d = self.apply(action.delta());
        Action::ALL.into_iter().find(|a| a.delta() == d).expect("a symmetry permutes the moves")
    }

    /// Transforms one encoded observation (`channels × view × view`, and its
    /// goal vector). A move channel (shorter moves, others' moves) belongs to a move, so it goes
    /// where the symmetry takes that move: the "down" plane of a sample
    /// rotated a quarter turn is its image's "right" plane, moved.
    pub fn observation(
        self,
        spec: ObservationSpec,
        map: &[f32],
        vector: &[f32],
        map_out: &mut [f32],
        vector_out: &mut [f32],
    ) {
        let view = spec.view;
        let half = (view / 2) as i32;
        let plane = view * view;
        for ch in 0..spec.channels() {
            let to = match move_channel(ch) {
                Some((group, k)) => group + move_index(self.action(Action::MOVES[k])),
                None => ch,
            };
            for r in 0..view {
                for c in 0..view {
                    let (tr, tc) = self.apply((r as i32 - half, c as i32 - half));
                    let (tr, tc) = ((tr + half) as usize, (tc + half) as usize);
                    map_out[to * plane + tr * view + tc] = map[ch * plane + r * view + c];
                }
            }
        }
        debug_assert_eq!(vector.len(), GOAL_VECTOR);
        // Entries of M are 0 and ±1: only swaps and sign changes, exact in f32.
        let pick = |k: usize| -> f32 {
            let [a, b] = self.m[k];
            a as f32 * vector[0] + b as f32 * vector[1]
        };
        vector_out[0] = pick(0) + 0.0;
        vector_out[1] = pick(1) + 0.0;
        vector_out[2] = vector[2];
    }

    /// The transformed map and a function taking cells of `grid` to cells of it
    /// (used to transform whole worlds, e.g. to check the encoder).
    pub fn grid(self, grid: &Grid) -> (Grid, impl Fn(Cell) -> Cell + '_) {
        let (h, w) = (grid.height() as i32, grid.width() as i32);
        let (nh, nw) = if self.swaps_axes() { (w, h) } else { (h, w) };
        // The image of (row, col) from the top-left corner, shifted back onto
        // the new map along each axis that the symmetry reverses.
        let flip_r = self.m[0][0] + self.m[0][1] < 0;
        let flip_c = self.m[1][0] + self.m[1][1] < 0;
        let map_cell = move |r: i32, c: i32| -> (i32, i32) {
            let (tr, tc) = self.apply((r, c));
            (tr + if flip_r { nh - 1 } else { 0 }, tc + if flip_c { nw - 1 } else { 0 })
        };
        let mut passable = vec![false; (nh * nw) as usize];
        for r in 0..h {
            for c in 0..w {
                let (tr, tc) = map_cell(r, c);
                passable[(tr * nw + tc) as usize] = grid.is_passable(Cell((r * w + c) as u32));
            }
        }
        let out = Grid::new(nw as u32, nh as u32, passable).expect("same number of cells");
        let to = move |cell: Cell| {
            let (r, c) = grid.row_col(cell);
            let (tr, tc) = map_cell(r as i32, c as i32);
            Cell((tr * nw + tc) as u32)
        };
        (out, to)
    }
}
