//! Stable fingerprints of maps and instances: FNV-1a over their contents, so
//! the same map under two file names is one map. A dataset's manifest, the
//! pipeline's leak check, a fine-tuned model's metadata and the service's
//! model selection all name maps by these.

use crate::core::{Cell, Grid, Instance};

/// FNV-1a, 64 bits: stable fingerprints for maps and instances.
struct Fnv(u64);

impl Fnv {
    fn new() -> Fnv {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }
    fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}

fn hash_grid(h: &mut Fnv, grid: &Grid) {
    h.bytes(&grid.width().to_le_bytes());
    h.bytes(&grid.height().to_le_bytes());
    for i in 0..grid.num_cells() {
        h.bytes(&[grid.is_passable(Cell(i as u32)) as u8]);
    }
}

/// Identifies a map by its contents (the same map under two file names is one map).
pub fn map_fingerprint(grid: &Grid) -> String {
    let mut h = Fnv::new();
    hash_grid(&mut h, grid);
    h.hex()
}

/// Identifies an instance by its map and every agent's start and goal.
pub fn instance_fingerprint(instance: &Instance) -> String {
    let mut h = Fnv::new();
    hash_grid(&mut h, instance.grid());
    for (s, g) in instance.starts().iter().zip(instance.goals()) {
        h.bytes(&s.0.to_le_bytes());
        h.bytes(&g.0.to_le_bytes());
    }
    h.hex()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_map_is_named_by_its_cells_not_its_file() {
        let open = Grid::new(2, 2, vec![true; 4]).expect("grid");
        let same = Grid::new(2, 2, vec![true; 4]).expect("grid");
        let walled = Grid::new(2, 2, vec![true, false, true, true]).expect("grid");
        let tall = Grid::new(1, 4, vec![true; 4]).expect("grid");
        assert_eq!(map_fingerprint(&open), map_fingerprint(&same));
        assert_ne!(map_fingerprint(&open), map_fingerprint(&walled));
        assert_ne!(map_fingerprint(&open), map_fingerprint(&tall));
        assert_eq!(map_fingerprint(&open).len(), 16);
    }
}
