//! Benchmark folders: `NNN.map` beside `NNN.scen`, as in the MovingAI-style test
//! sets this project reads and `himap generate` writes.

use crate::core::formats::{map::parse_map, scen::parse_scen};
use crate::core::instance::Instance;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use thiserror::Error;

/// One map/scenario pair found in a folder.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct InstanceFiles {
    /// The shared file stem, e.g. `007`.
    pub name: String,
    pub map: PathBuf,
    pub scen: PathBuf,
}

#[derive(Debug, Error)]
pub enum LoadError {
    #[error(transparent)]
    Io(#[from] crate::core::IoError),
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: no .scen files in this folder")]
    EmptyFolder { path: PathBuf },
    #[error("{path}: no map `{map}` beside it")]
    MissingMap { path: PathBuf, map: PathBuf },
}

fn read(path: &Path) -> Result<String, LoadError> {
    std::fs::read_to_string(path).map_err(|error| LoadError::Io(crate::core::IoError { path: path.to_owned(), error }))
}

/// Every `.scen` in a folder with its `.map` of the same stem, sorted by name.
pub fn list_instances(dir: &Path) -> Result<Vec<InstanceFiles>, LoadError> {
    let entries =
        std::fs::read_dir(dir).map_err(|error| LoadError::Io(crate::core::IoError { path: dir.to_owned(), error }))?;
    let mut found = Vec::new();
    for entry in entries {
        let path = entry.map_err(|error| LoadError::Io(crate::core::IoError { path: dir.to_owned(), error }))?.path();
        if path.extension().and_then(|e| e.to_str()) != Some("scen") {
            continue;
        }
        let map = path.with_extension("map");
        if !map.is_file() {
            return Err(LoadError::MissingMap { path, map });
        }
        let name = path.file_stem().and_then(|s| s.to_str()).unwrap_or_default().to_string();
        found.push(InstanceFiles { name, map, scen: path });
    }
    if found.is_empty() {
        return Err(LoadError::EmptyFolder { path: dir.to_owned() });
    }
    found.sort();
    Ok(found)
}

/// Reads, parses and validates one instance (the first `agents` rows, or all).
pub fn load_instance(map: &Path, scen: &Path, agents: Option<usize>) -> Result<Instance, LoadError> {
    let parse =
        |path: &Path, e: &dyn std::fmt::Display| LoadError::Parse { path: path.to_owned(), message: e.to_string() };
    let grid = parse_map(&read(map)?).map_err(|e| parse(map, &e))?;
    let scenario = parse_scen(&read(scen)?).map_err(|e| parse(scen, &e))?;
    Instance::from_scenario(Arc::new(grid), &scenario, agents).map_err(|e| parse(scen, &e))
}

/// Where an instance's expert solution lives:
/// `ROOT/<folder's parent name>/<folder name>/<case>.solution`. Two components
/// keep the 40×40 and 80×80 `agents-NNN` folders of one batch apart. The
/// labeller writes here and the dataset builder reads here.
pub fn solution_path(root: &Path, dir: &Path, case: &str) -> PathBuf {
    let name = |p: Option<&Path>| {
        p.and_then(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "root".into())
    };
    root.join(name(dir.parent())).join(name(Some(dir))).join(format!("{case}.solution"))
}

impl InstanceFiles {
    pub fn load(&self, agents: Option<usize>) -> Result<Instance, LoadError> {
        load_instance(&self.map, &self.scen, agents)
    }
}
