//! The per-agent inference techniques: masking moves into obstacles or off the
//! map, the re-visit ban (technique 1), the softmax temperature (technique 2)
//! and the choice of an action.

use crate::core::{Action, Cell, Grid};
use rand::Rng;

/// Which actions an agent at `at` may take: on the map, not into an obstacle,
/// and (with a window) not into a cell it occupied in `recent` (its last H
/// positions before the current one). Stay is banned too when `at` is in the
/// window. All false means a forced stay.
pub fn allowed_actions(grid: &Grid, at: Cell, recent: &[Cell]) -> [bool; Action::COUNT] {
    let mut allowed = [false; Action::COUNT];
    for a in Action::ALL {
        if let Some(dest) = grid.step(at, a) {
            allowed[a.index()] = !recent.contains(&dest);
        }
    }
    allowed
}

/// softmax(logits / τ) restricted to the allowed actions (the others get 0 and
/// the rest is renormalised). Computed over the allowed actions only, so it
/// cannot underflow to all zeros. Returns None when nothing is allowed.
pub fn masked_softmax(
    logits: &[f32],
    temperature: f32,
    allowed: &[bool; Action::COUNT],
) -> Option<[f32; Action::COUNT]> {
    let max = (0..Action::COUNT).filter(|&a| allowed[a]).map(|a| logits[a]).fold(f32::NEG_INFINITY, f32::max);
    if max == f32::NEG_INFINITY {
        return None;
    }
    let mut p = [0.0f32; Action::COUNT];
    let mut sum = 0.0;
    for a in 0..Action::COUNT {
        if allowed[a] {
            // NaN logits (a broken model) count as the smallest value.
            let z = ((logits[a] - max) / temperature).exp();
            p[a] = if z.is_finite() { z } else { 0.0 };
            sum += p[a];
        }
    }
    if sum <= 0.0 {
        // Only reachable with NaN logits: fall back to uniform over the allowed.
        for a in 0..Action::COUNT {
            p[a] = if allowed[a] { 1.0 } else { 0.0 };
        }
        sum = allowed.iter().filter(|&&x| x).count() as f32;
    }
    for x in &mut p {
        *x /= sum;
    }
    Some(p)
}

/// Samples an action from `p` (or the most probable one, lowest index on ties).
/// Actions with probability 0 are never chosen.
pub fn choose(p: &[f32; Action::COUNT], greedy: bool, rng: &mut impl Rng) -> Action {
    let best = || {
        (0..Action::COUNT).fold(None, |best: Option<usize>, a| match best {
            Some(b) if p[b] >= p[a] => Some(b),
            _ if p[a] > 0.0 => Some(a),
            b => b,
        })
    };
    let index = if greedy {
        best()
    } else {
        let u: f32 = rng.random::<f32>();
        let mut acc = 0.0;
        let mut pick = None;
        for (a, &pa) in p.iter().enumerate() {
            if pa > 0.0 {
                acc += pa;
                pick = Some(a);
                if u < acc {
                    break;
                }
            }
        }
        pick
    };
    index.and_then(Action::from_index).unwrap_or(Action::Stay)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::Coord;
    use rand::SeedableRng;

    #[test]
    fn temperature_flattens_the_distribution() {
        let logits = [2.0, 0.0, 0.0, 0.0, 0.0];
        let all = [true; 5];
        let p1 = masked_softmax(&logits, 1.0, &all).unwrap();
        let p2 = masked_softmax(&logits, 2.0, &all).unwrap();
        let e = std::f32::consts::E;
        assert!((p1[0] - e * e / (e * e + 4.0)).abs() < 1e-6);
        assert!((p2[0] - e / (e + 4.0)).abs() < 1e-6);
        assert!((p2.iter().sum::<f32>() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn masked_actions_get_zero_and_are_never_sampled() {
        let logits = [100.0, 0.0, 0.0, 0.0, -100.0];
        let allowed = [false, false, false, false, true];
        let p = masked_softmax(&logits, 2.0, &allowed).unwrap();
        assert_eq!(p, [0.0, 0.0, 0.0, 0.0, 1.0]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        for _ in 0..100 {
            assert_eq!(choose(&p, false, &mut rng), Action::Stay);
        }
        assert_eq!(masked_softmax(&logits, 2.0, &[false; 5]), None);
    }

    #[test]
    fn greedy_takes_the_best_allowed() {
        let p = masked_softmax(&[0.0, 3.0, 1.0, 3.0, 0.0], 2.0, &[true; 5]).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        assert_eq!(choose(&p, true, &mut rng), Action::Right);
    }

    #[test]
    fn the_window_bans_moves_and_stays() {
        let g = Grid::new(3, 3, vec![true, true, true, true, true, true, true, true, false]).unwrap();
        let c = |x, y| g.cell(Coord::new(x, y)).unwrap();
        // Centre (1,1); came from above (1,0) two steps ago and was on (1,1) before.
        let allowed = allowed_actions(&g, c(1, 1), &[c(1, 1), c(1, 0)]);
        assert_eq!(allowed, [true, true, false, true, false]);
        // Corner (0,0): up/left off the map.
        assert_eq!(allowed_actions(&g, c(0, 0), &[]), [true, true, false, false, true]);
        // (2,1): down is the obstacle (2,2).
        assert_eq!(allowed_actions(&g, c(2, 1), &[]), [false, false, true, true, true]);
    }
}
