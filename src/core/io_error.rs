//! The one I/O error of the library: what failed to read or write, and why.

use std::path::{Path, PathBuf};
use thiserror::Error;

/// Its message names the path and the reason; the reason is deliberately not
/// also the error's `source()`, or a chain printer (`{:#}`) says it twice.
#[derive(Debug, Error)]
#[error("{path}: {error}")]
pub struct IoError {
    pub path: PathBuf,
    pub error: std::io::Error,
}

impl IoError {
    /// For `map_err`: the error of an operation on `path`.
    pub fn at(path: &Path) -> impl FnOnce(std::io::Error) -> IoError + '_ {
        move |error| IoError { path: path.to_owned(), error }
    }
}
