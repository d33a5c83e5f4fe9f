//! `himap dataset`: expert solutions → training samples, stored compactly.
//!
//! One sample per (agent i, time step t) with t < arrival(i) (REFERENCE.md's
//! arrival: the last entry into the goal, from [`PlanMetrics`]): the
//! observation of agent i in the expert's configuration at t, its goal vector
//! and the expert's action from t to t + 1, encoded by the planner's own
//! [`Encoder`]. With the planner's default technique "finished agents as
//! obstacles", an agent j is drawn as an obstacle in others' observations from
//! its arrival on (t ≥ arrival(j), when it sits on its goal for good); before
//! that, even while it passes over its goal, it is an ordinary agent, because
//! the expert moves it again.
//!
//! ## Files
//!
//! A dataset is a folder: `manifest.json` and `shard-NNNN.safetensors`. Each
//! shard holds `n` samples as
//! - `maps`: U8 `n × ⌈C·V·V / 8⌉`, the observation's C channels (4 for the
//!   paper's, 8 with cost-to-go; the manifest's `options.observation`)
//!   bit-packed (bit k of byte j is element 8j + k of the channel-major map,
//!   least significant bit first);
//! - `vectors`: F32 `n × 3`, the goal vectors exactly as encoded;
//! - `actions`: U8 `n`, the expert action (`core::Action` order);
//! - `origins`: U32 `n × 4`: instance index (into the manifest), agent, time
//!   step, symmetry (0 = as recorded, 1–7 = [`Symmetry::ALL`] when augmented).
//!
//! The manifest records the sources (instance files, map and instance
//! fingerprints, solution files), the expert's name and settings, counts per
//! action, and the share of instances the expert failed to solve (no solution
//! file), which are left out.

pub use crate::core::fingerprint::{instance_fingerprint, map_fingerprint};
use crate::core::formats::folder::{list_instances, InstanceFiles, LoadError};
use crate::core::grid::{Action, Cell};
use crate::core::IoError;
use crate::core::{validate, Instance, PlanMetrics, Solution};
use crate::policy::observation::{
    Encoder, ObservationBatch, ObservationError, ObservationKind, ObservationSpec, World, GOAL_VECTOR,
};
use crate::policy::train::augment::Symmetry;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;
use thiserror::Error;

pub const FORMAT: &str = "himap-dataset";
pub const FORMAT_VERSION: u32 = 1;
pub const MANIFEST: &str = "manifest.json";

#[derive(Debug, Error)]
pub enum DatasetError {
    #[error(transparent)]
    Io(#[from] crate::core::IoError),
    #[error(transparent)]
    Load(#[from] LoadError),
    #[error(transparent)]
    View(#[from] ObservationError),
    #[error("{path}: {reason}")]
    Bad { path: PathBuf, reason: String },
    #[error("no instances given")]
    NoInstances,
}

/// How a dataset is built.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetOptions {
    /// Observation side (the planner's model view).
    pub view: usize,
    /// Which observation the samples hold (the model trained on them takes it).
    pub observation: ObservationKind,
    /// Technique 3 as the planner applies it at inference (default on).
    pub finished_as_obstacles: bool,
    /// Also store the 7 non-trivial symmetric images of every sample.
    pub augment: bool,
    /// Only the first N steps of every expert plan (aggregation rounds record
    /// the expert's answer near where the learner went wrong); None: all.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub record_steps: Option<usize>,
    /// Samples per shard file.
    pub shard_samples: usize,
    /// Worker threads (0: all cores).
    pub threads: usize,
    /// The expert's name and settings, recorded in the manifest (e.g.
    /// `himap-eecbs w=1.2`); the solution files' own `#` headers are recorded too.
    pub expert: String,
}

impl Default for DatasetOptions {
    fn default() -> Self {
        DatasetOptions {
            view: 11,
            observation: ObservationKind::Paper,
            finished_as_obstacles: true,
            augment: false,
            record_steps: None,
            shard_samples: 1 << 18,
            threads: 0,
            expert: String::from("unknown"),
        }
    }
}

impl DatasetOptions {
    /// The observation the samples are encoded as (the view checked).
    pub fn spec(&self) -> Result<ObservationSpec, ObservationError> {
        ObservationSpec::new(self.observation, self.view)
    }
}

/// One instance and where its expert solution is (or would be).
#[derive(Clone, Debug)]
pub struct Source {
    pub files: InstanceFiles,
    pub solution: PathBuf,
}

/// Every instance of the folders with its solution in `solutions` (expert layout).
pub fn sources(dirs: &[PathBuf], solutions: &Path) -> Result<Vec<Source>, DatasetError> {
    let mut out = Vec::new();
    for dir in dirs {
        for files in list_instances(dir)? {
            let solution = crate::core::formats::folder::solution_path(solutions, dir, &files.name);
            out.push(Source { files, solution });
        }
    }
    Ok(out)
}

/// Bytes of one bit-packed observation map.
pub fn packed_len(spec: ObservationSpec) -> usize {
    spec.map_len().div_ceil(8)
}

/// Packs a 0/1 map into bits (LSB first).
pub fn pack_bits(map: &[f32], out: &mut Vec<u8>) {
    for chunk in map.chunks(8) {
        let mut byte = 0u8;
        for (k, &x) in chunk.iter().enumerate() {
            if x != 0.0 {
                byte |= 1 << k;
            }
        }
        out.push(byte);
    }
}

/// Samples in memory, in the shard layout.
#[derive(Clone, Debug, PartialEq)]
pub struct Samples {
    pub spec: ObservationSpec,
    pub maps: Vec<u8>,
    pub vectors: Vec<f32>,
    pub actions: Vec<u8>,
    pub origins: Vec<u32>,
}

impl Samples {
    pub fn new(spec: ObservationSpec) -> Samples {
        Samples { spec, maps: Vec::new(), vectors: Vec::new(), actions: Vec::new(), origins: Vec::new() }
    }

    pub fn len(&self) -> usize {
        self.actions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    pub fn packed_map(&self, i: usize) -> &[u8] {
        let n = packed_len(self.spec);
        &self.maps[i * n..(i + 1) * n]
    }

    pub fn vector(&self, i: usize) -> &[f32] {
        &self.vectors[i * GOAL_VECTOR..(i + 1) * GOAL_VECTOR]
    }

    /// (instance, agent, step, symmetry) of sample `i`.
    pub fn origin(&self, i: usize) -> [u32; 4] {
        let o = &self.origins[i * 4..i * 4 + 4];
        [o[0], o[1], o[2], o[3]]
    }

    fn push(&mut self, map: &[f32], vector: &[f32], action: Action, origin: [u32; 4]) {
        pack_bits(map, &mut self.maps);
        self.vectors.extend_from_slice(vector);
        self.actions.push(action as u8);
        self.origins.extend_from_slice(&origin);
    }

    /// Appends one sample already bit-packed (merging datasets).
    pub fn push_packed(&mut self, map: &[u8], vector: &[f32], action: u8, origin: [u32; 4]) {
        debug_assert_eq!(map.len(), packed_len(self.spec));
        self.maps.extend_from_slice(map);
        self.vectors.extend_from_slice(vector);
        self.actions.push(action);
        self.origins.extend_from_slice(&origin);
    }

    fn extend(&mut self, other: &Samples) {
        self.maps.extend_from_slice(&other.maps);
        self.vectors.extend_from_slice(&other.vectors);
        self.actions.extend_from_slice(&other.actions);
        self.origins.extend_from_slice(&other.origins);
    }

    /// Samples `range` as safetensors bytes.
    fn to_shard_bytes(&self, range: std::ops::Range<usize>) -> Result<Vec<u8>, String> {
        let n = range.len();
        let m = packed_len(self.spec);
        let maps = &self.maps[range.start * m..range.end * m];
        let vectors: Vec<u8> =
            self.vectors[range.start * 3..range.end * 3].iter().flat_map(|x| x.to_le_bytes()).collect();
        let actions = &self.actions[range.clone()];
        let origins: Vec<u8> =
            self.origins[range.start * 4..range.end * 4].iter().flat_map(|x| x.to_le_bytes()).collect();
        let e = |e: safetensors::SafeTensorError| format!("{e:?}");
        let views = vec![
            ("maps", TensorView::new(Dtype::U8, vec![n, m], maps).map_err(e)?),
            ("vectors", TensorView::new(Dtype::F32, vec![n, 3], &vectors).map_err(e)?),
            ("actions", TensorView::new(Dtype::U8, vec![n], actions).map_err(e)?),
            ("origins", TensorView::new(Dtype::U32, vec![n, 4], &origins).map_err(e)?),
        ];
        let info = Some(HashMap::from([(
            FORMAT.to_string(),
            format!("{{\"view\":{},\"observation\":\"{}\"}}", self.spec.view, self.spec.kind),
        )]));
        safetensors::serialize(views, &info).map_err(e)
    }

    /// Reads one shard, checking names, dtypes and shapes.
    pub fn read_shard(path: &Path, spec: ObservationSpec) -> Result<Samples, DatasetError> {
        let bytes = std::fs::read(path).map_err(IoError::at(path))?;
        let bad = |reason: String| DatasetError::Bad { path: path.to_owned(), reason };
        let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(format!("not a safetensors file ({e:?})")))?;
        let get = |name: &str, dtype: Dtype| -> Result<(Vec<usize>, &[u8]), DatasetError> {
            let t = st.tensor(name).map_err(|_| bad(format!("missing tensor `{name}`")))?;
            if t.dtype() != dtype {
                return Err(bad(format!("tensor `{name}` is {:?}, expected {dtype:?}", t.dtype())));
            }
            Ok((t.shape().to_vec(), t.data()))
        };
        let m = packed_len(spec);
        let (ms, maps) = get("maps", Dtype::U8)?;
        let n = ms.first().copied().unwrap_or(0);
        let (vs, vectors) = get("vectors", Dtype::F32)?;
        let (as_, actions) = get("actions", Dtype::U8)?;
        let (os, origins) = get("origins", Dtype::U32)?;
        if ms != [n, m] || vs != [n, 3] || as_ != [n] || os != [n, 4] {
            return Err(bad(format!("shapes {ms:?} {vs:?} {as_:?} {os:?} do not fit {n} samples of the {spec}")));
        }
        if let Some(&a) = actions.iter().find(|&&a| a as usize >= Action::COUNT) {
            return Err(bad(format!("action {a} out of range")));
        }
        let f32s = |b: &[u8]| b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        let u32s = |b: &[u8]| b.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        Ok(Samples {
            spec,
            maps: maps.to_vec(),
            vectors: f32s(vectors),
            actions: actions.to_vec(),
            origins: u32s(origins),
        })
    }
}

/// Encodes every sample of one solved instance (`instance_index` goes into the origins).
///
/// The solution must be valid and bring every agent home (checked by the caller).
pub fn encode_solution(
    instance: &Instance,
    solution: &Solution,
    options: &DatasetOptions,
    instance_index: u32,
    encoder: &mut Encoder,
    out: &mut Samples,
) {
    let grid = instance.grid();
    let metrics = PlanMetrics::compute(instance, solution, None);
    // Agents not home at the end never finish: they record every step.
    let arrival: Vec<usize> = metrics.arrival.iter().map(|a| a.unwrap_or(usize::MAX)).collect();
    let n = instance.num_agents();
    let spec = encoder.spec();
    let mut batch = ObservationBatch::new(spec);
    let mut positions: Vec<Cell> = instance.starts().to_vec();
    let mut next: Vec<Cell> = positions.clone();
    let mut finished = vec![false; n];
    let mut acting = Vec::with_capacity(n);
    let mut map_t = vec![0f32; spec.map_len()];
    let mut vec_t = [0f32; GOAL_VECTOR];
    let horizon = solution.horizon().min(options.record_steps.unwrap_or(usize::MAX));
    for t in 0..horizon {
        for a in 0..n {
            let at = |t| solution.position(a, t).and_then(|c| grid.cell(c)).expect("validated solution");
            positions[a] = at(t);
            next[a] = at(t + 1);
            finished[a] = arrival[a] <= t;
        }
        acting.clear();
        acting.extend((0..n).filter(|&a| t < arrival[a]));
        if acting.is_empty() {
            break;
        }
        let drawn: &[bool] = if options.finished_as_obstacles { &finished } else { &[] };
        let world = World { targets: instance, positions: &positions, drawn_as_obstacles: drawn };
        batch.clear(spec);
        encoder.encode(&world, &acting, &mut batch);
        for (row, &a) in acting.iter().enumerate() {
            let action = Action::between(grid.coord(positions[a]), grid.coord(next[a])).expect("validated solution");
            let (map, vector) = (batch.map(row), batch.vector(row));
            out.push(map, vector, action, [instance_index, a as u32, t as u32, 0]);
            if options.augment {
                for (s, sym) in Symmetry::ALL.iter().enumerate().skip(1) {
                    sym.observation(spec, map, vector, &mut map_t, &mut vec_t);
                    out.push(&map_t, &vec_t, sym.action(action), [instance_index, a as u32, t as u32, s as u32]);
                }
            }
        }
    }
}

/// One instance in the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InstanceRecord {
    pub map: PathBuf,
    pub scen: PathBuf,
    pub agents: usize,
    pub map_id: String,
    pub instance_id: String,
    pub solution: PathBuf,
    /// `solved`, `unsolved` (no solution file) or `invalid: <why>`.
    pub status: String,
    pub samples: u64,
    /// The solution file's first `#` line, if any (the expert's own record).
    pub expert_header: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardRecord {
    pub file: String,
    pub samples: u64,
}

/// `manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub format_version: u32,
    pub options: DatasetOptions,
    pub bytes_per_map: usize,
    pub samples: u64,
    /// Samples per expert action, `core::Action` order (down, right, up, left, stay).
    pub action_counts: [u64; Action::COUNT],
    pub instances_total: usize,
    pub instances_solved: usize,
    /// Instances without a solution file (the expert failed), left out.
    pub instances_unsolved: usize,
    /// Instances whose solution file did not check out, left out.
    pub instances_invalid: usize,
    pub unsolved_share: f64,
    pub instances: Vec<InstanceRecord>,
    pub shards: Vec<ShardRecord>,
    pub build_seconds: f64,
}

impl Manifest {
    pub fn load(dir: &Path) -> Result<Manifest, DatasetError> {
        let path = dir.join(MANIFEST);
        let text = std::fs::read_to_string(&path).map_err(IoError::at(&path))?;
        let m: Manifest =
            serde_json::from_str(&text).map_err(|e| DatasetError::Bad { path: path.clone(), reason: e.to_string() })?;
        if m.format != FORMAT || m.format_version != FORMAT_VERSION {
            return Err(DatasetError::Bad {
                path,
                reason: format!("format {} v{}, expected {FORMAT} v{FORMAT_VERSION}", m.format, m.format_version),
            });
        }
        m.options.spec().map_err(|e| DatasetError::Bad { path, reason: e.to_string() })?;
        Ok(m)
    }

    /// The samples' observation (checked when the manifest loads).
    pub fn spec(&self) -> ObservationSpec {
        ObservationSpec { kind: self.options.observation, view: self.options.view }
    }
}

enum Outcome {
    Solved(Samples, Option<String>),
    Unsolved,
    Invalid(String),
}

fn label_one(
    source: &Source,
    index: u32,
    options: &DatasetOptions,
    encoder: &mut Encoder,
) -> Result<(Identity, Outcome), LoadError> {
    let instance = source.files.load(None)?;
    let ids = Identity {
        agents: instance.num_agents(),
        map_id: map_fingerprint(instance.grid()),
        instance_id: instance_fingerprint(&instance),
    };
    // The instance (with its distance tables) is dropped here: only samples are kept.
    Ok((ids, label_loaded(instance, source, index, options, encoder)))
}

/// What the manifest records of an instance.
struct Identity {
    agents: usize,
    map_id: String,
    instance_id: String,
}

fn label_loaded(
    instance: Instance,
    source: &Source,
    index: u32,
    options: &DatasetOptions,
    encoder: &mut Encoder,
) -> Outcome {
    let text = match std::fs::read_to_string(&source.solution) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Outcome::Unsolved,
        Err(e) => return Outcome::Invalid(format!("{}: {e}", source.solution.display())),
    };
    let header = text.lines().find(|l| l.starts_with('#')).map(|l| l.trim_start_matches('#').trim().to_string());
    let solution = match Solution::parse(&text) {
        Ok(s) => s,
        Err(e) => return Outcome::Invalid(format!("unreadable solution: {e}")),
    };
    if let Err(v) = validate(&instance, &solution) {
        return Outcome::Invalid(format!("invalid solution: {v}"));
    }
    if !PlanMetrics::compute(&instance, &solution, None).all_arrived() {
        return Outcome::Invalid("not every agent reaches its goal".into());
    }
    let mut samples = Samples::new(encoder.spec());
    encode_solution(&instance, &solution, options, index, encoder, &mut samples);
    Outcome::Solved(samples, header)
}

/// Builds a dataset in `out` from `sources`: encodes them on `options.threads`
/// threads, writes the shards and the manifest (last, so a folder with a
/// manifest is complete). Fails on an unreadable instance; instances without a
/// solution count as unsolved, those with a bad solution as invalid.
pub fn build(sources: &[Source], options: &DatasetOptions, out: &Path) -> Result<Manifest, DatasetError> {
    if sources.is_empty() {
        return Err(DatasetError::NoInstances);
    }
    let spec = options.spec()?;
    let started = Instant::now();
    std::fs::create_dir_all(out).map_err(IoError::at(out))?;
    let threads = match options.threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    };
    let next = AtomicUsize::new(0);
    type Labelled = Option<Result<(Identity, Outcome), LoadError>>;
    let results: Mutex<Vec<Labelled>> = Mutex::new((0..sources.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads.min(sources.len()) {
            scope.spawn(|| {
                let mut encoder = Encoder::new(spec).expect("view checked");
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= sources.len() {
                        break;
                    }
                    let r = label_one(&sources[i], i as u32, options, &mut encoder);
                    results.lock().expect("no worker panics while holding the lock")[i] = Some(r);
                }
            });
        }
    });
    let results = results.into_inner().expect("workers done");
    let mut all = Samples::new(spec);
    let mut records = Vec::with_capacity(sources.len());
    let (mut solved, mut unsolved, mut invalid) = (0, 0, 0);
    for (source, result) in sources.iter().zip(results) {
        let (ids, outcome) = result.expect("every instance was labelled")?;
        let (status, count, header) = match outcome {
            Outcome::Solved(s, header) => {
                solved += 1;
                all.extend(&s);
                ("solved".to_string(), s.len() as u64, header)
            }
            Outcome::Unsolved => {
                unsolved += 1;
                ("unsolved".to_string(), 0, None)
            }
            Outcome::Invalid(reason) => {
                invalid += 1;
                (format!("invalid: {reason}"), 0, None)
            }
        };
        records.push(InstanceRecord {
            map: source.files.map.clone(),
            scen: source.files.scen.clone(),
            agents: ids.agents,
            map_id: ids.map_id,
            instance_id: ids.instance_id,
            solution: source.solution.clone(),
            status,
            samples: count,
            expert_header: header,
        });
    }
    let mut action_counts = [0u64; Action::COUNT];
    for &a in &all.actions {
        action_counts[a as usize] += 1;
    }
    let per = options.shard_samples.max(1);
    let mut shards = Vec::new();
    for (k, start) in (0..all.len()).step_by(per).enumerate() {
        let end = (start + per).min(all.len());
        let file = format!("shard-{k:04}.safetensors");
        let path = out.join(&file);
        let bytes =
            all.to_shard_bytes(start..end).map_err(|reason| DatasetError::Bad { path: path.clone(), reason })?;
        std::fs::write(&path, bytes).map_err(IoError::at(&path))?;
        shards.push(ShardRecord { file, samples: (end - start) as u64 });
    }
    let manifest = Manifest {
        format: FORMAT.into(),
        format_version: FORMAT_VERSION,
        options: options.clone(),
        bytes_per_map: packed_len(spec),
        samples: all.len() as u64,
        action_counts,
        instances_total: sources.len(),
        instances_solved: solved,
        instances_unsolved: unsolved,
        instances_invalid: invalid,
        unsolved_share: unsolved as f64 / sources.len() as f64,
        instances: records,
        shards,
        build_seconds: started.elapsed().as_secs_f64(),
    };
    let path = out.join(MANIFEST);
    let json = serde_json::to_string_pretty(&manifest)
        .map_err(|e| DatasetError::Bad { path: path.clone(), reason: e.to_string() })?;
    std::fs::write(&path, json).map_err(IoError::at(&path))?;
    Ok(manifest)
}

/// Every sample of a dataset folder, in shard order.
pub fn read_all(dir: &Path) -> Result<(Manifest, Samples), DatasetError> {
    let manifest = Manifest::load(dir)?;
    let mut all = Samples::new(manifest.spec());
    for shard in &manifest.shards {
        let s = Samples::read_shard(&dir.join(&shard.file), manifest.spec())?;
        if s.len() as u64 != shard.samples {
            return Err(DatasetError::Bad {
                path: dir.join(&shard.file),
                reason: format!("{} samples, the manifest says {}", s.len(), shard.samples),
            });
        }
        all.extend(&s);
    }
    Ok((manifest, all))
}
