//! The training data in memory: a dataset folder loaded whole (bit-packed, so
//! the paper's ≈1.3 M samples take ≈90 MB), split by map (by instance on a
//! single map) into training and validation, and served as shuffled batches of f32 rows by a background
//! thread, so unpacking overlaps the optimiser step.

use crate::policy::observation::{ObservationSpec, GOAL_VECTOR};
use crate::policy::train::dataset::{packed_len, read_all, DatasetError, Manifest, Samples};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::{BTreeSet, HashSet};
use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;

/// A loaded dataset.
pub struct Dataset {
    pub manifest: Manifest,
    pub samples: Samples,
}

/// Byte → its eight bits as f32 (LSB first): unpacking is a table copy.
fn bit_table() -> Box<[[f32; 8]; 256]> {
    let mut t = Box::new([[0f32; 8]; 256]);
    for (b, row) in t.iter_mut().enumerate() {
        for (k, x) in row.iter_mut().enumerate() {
            *x = ((b >> k) & 1) as f32;
        }
    }
    t
}

impl Dataset {
    pub fn load(dir: &Path) -> Result<Dataset, DatasetError> {
        let (manifest, samples) = read_all(dir)?;
        Ok(Dataset { manifest, samples })
    }

    /// `dir` and then the aggregated datasets `extra` (issue 15's rounds),
    /// as one: an extra sample equal to one already loaded (same bits, goal
    /// vector and action) is left out, so a configuration the expert has
    /// already answered does not gain weight by being met again. The base
    /// dataset is kept whole, its repeats included: they are the expert's
    /// own distribution. Returns the dataset and the samples left out.
    pub fn load_with(dir: &Path, extra: &[PathBuf]) -> Result<(Dataset, usize), DatasetError> {
        let mut data = Dataset::load(dir)?;
        if extra.is_empty() {
            return Ok((data, 0));
        }
        let mut seen: HashSet<u64> = (0..data.len()).map(|i| sample_key(&data.samples, i)).collect();
        let mut left_out = 0;
        for more in extra {
            let (manifest, samples) = read_all(more)?;
            if manifest.spec() != data.spec() {
                return Err(DatasetError::Bad {
                    path: more.clone(),
                    reason: format!("holds the {}, the base dataset the {}", manifest.spec(), data.spec()),
                });
            }
            let offset = data.manifest.instances.len() as u32;
            for i in 0..samples.len() {
                if !seen.insert(sample_key(&samples, i)) {
                    left_out += 1;
                    continue;
                }
                let mut origin = samples.origin(i);
                origin[0] += offset;
                data.samples.push_packed(samples.packed_map(i), samples.vector(i), samples.actions[i], origin);
            }
            data.manifest.instances.extend(manifest.instances);
            data.manifest.shards.extend(manifest.shards);
        }
        data.manifest.samples = data.len() as u64;
        Ok((data, left_out))
    }

    pub fn spec(&self) -> ObservationSpec {
        self.samples.spec
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The map (by fingerprint) of sample `i`.
    pub fn map_of(&self, i: usize) -> &str {
        &self.manifest.instances[self.samples.origin(i)[0] as usize].map_id
    }

    /// Splits the samples into training and validation by map: a seeded
    /// shuffle of the distinct maps puts `⌈fraction · maps⌉` of them (at
    /// least one when the fraction is positive and there are two or more) in
    /// validation, so no map is in both. A dataset on a single map (one
    /// customer's floor, `himap finetune`) is split the same way by instance
    /// instead, so no scenario is in both. Returns (training, validation)
    /// sample indices, each ascending.
    pub fn split_held_out(&self, fraction: f64, seed: u64) -> (Vec<u32>, Vec<u32>) {
        let instances = &self.manifest.instances;
        let maps: BTreeSet<&str> = instances.iter().map(|r| r.map_id.as_str()).collect();
        // The unit held out, per instance of the manifest.
        let unit_of: Vec<usize> = if maps.len() >= 2 {
            let index: Vec<&str> = maps.iter().copied().collect();
            instances.iter().map(|r| index.binary_search(&r.map_id.as_str()).unwrap_or(0)).collect()
        } else {
            (0..instances.len()).collect()
        };
        let units = unit_of.iter().copied().max().map_or(0, |m| m + 1);
        let mut order: Vec<usize> = (0..units).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
        let mut k = (fraction.clamp(0.0, 1.0) * units as f64).ceil() as usize;
        if fraction > 0.0 && units >= 2 {
            k = k.clamp(1, units - 1);
        }
        let mut held_out = vec![false; units];
        for &u in &order[..k.min(units)] {
            held_out[u] = true;
        }
        let (mut train, mut valid) = (Vec::new(), Vec::new());
        for i in 0..self.len() {
            if held_out[unit_of[self.samples.origin(i)[0] as usize]] {
                valid.push(i as u32);
            } else {
                train.push(i as u32);
            }
        }
        (train, valid)
    }
}

/// A 64-bit digest of sample `i`'s observation and action (dedup key; at a
/// few million samples a collision is a one-in-10^6 chance of dropping one).
fn sample_key(samples: &Samples, i: usize) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    samples.packed_map(i).hash(&mut h);
    for x in samples.vector(i) {
        x.to_bits().hash(&mut h);
    }
    samples.actions[i].hash(&mut h);
    h.finish()
}

/// One batch as the network takes it.
#[derive(Clone, Debug, Default)]
pub struct Batch {
    pub rows: usize,
    /// `rows × C × V × V` (C: the observation's channels).
    pub maps: Vec<f32>,
    /// `rows × 3`.
    pub vectors: Vec<f32>,
    /// Expert actions.
    pub actions: Vec<i64>,
}

/// Unpacks the samples `indices` into `batch`.
pub fn fill_batch(data: &Dataset, indices: &[u32], table: &[[f32; 8]; 256], batch: &mut Batch) {
    let spec = data.spec();
    let per = spec.map_len();
    let m = packed_len(spec);
    batch.rows = indices.len();
    batch.maps.clear();
    batch.maps.reserve(indices.len() * m * 8);
    batch.vectors.clear();
    batch.actions.clear();
    for &i in indices {
        let i = i as usize;
        let start = batch.maps.len();
        for &byte in &data.samples.maps[i * m..(i + 1) * m] {
            batch.maps.extend_from_slice(&table[byte as usize]);
        }
        batch.maps.truncate(start + per);
        batch.vectors.extend_from_slice(&data.samples.vectors[i * GOAL_VECTOR..(i + 1) * GOAL_VECTOR]);
        batch.actions.push(data.samples.actions[i] as i64);
    }
}

/// Batches of `indices` in order (shuffle them first for training), `batch`
/// rows each (the last may be short), unpacked `prefetch` batches ahead on a
/// background thread.
pub fn batches(data: Arc<Dataset>, indices: Vec<u32>, batch: usize, prefetch: usize) -> Receiver<Batch> {
    let (tx, rx) = sync_channel(prefetch.max(1));
    std::thread::spawn(move || {
        let table = bit_table();
        for chunk in indices.chunks(batch.max(1)) {
            let mut b = Batch::default();
            fill_batch(&data, chunk, &table, &mut b);
            if tx.send(b).is_err() {
                break;
            }
        }
    });
    rx
}

/// The training order of one epoch: a shuffle seeded by (seed, epoch), so a
/// resumed run sees the same order as an uninterrupted one.
pub fn epoch_order(train: &[u32], seed: u64, epoch: usize) -> Vec<u32> {
    let mut order = train.to_vec();
    let s = crate::core::generator::mix_seed(seed, epoch as u64);
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(s));
    order
}

/// Unpacks one stored sample (tests and parity checks).
pub fn unpack_sample(data: &Samples, i: usize) -> (Vec<f32>, Vec<f32>, u8) {
    let per = data.spec.map_len();
    let mut map = Vec::with_capacity(per + 8);
    let table = bit_table();
    for &b in data.packed_map(i) {
        map.extend_from_slice(&table[b as usize]);
    }
    map.truncate(per);
    (map, data.vector(i).to_vec(), data.actions[i])
}
