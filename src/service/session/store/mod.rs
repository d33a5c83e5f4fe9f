//! Where sessions are kept so that they outlive the process (`[sessions]
//! store`): each session's creation request, a state every
//! `sessions.snapshot_steps` steps, and between states its journal (each
//! step as taken, each command as applied, in order; [`super::journal`]).
//!
//! One trait, two stores: `sqlite` (the default: a file under
//! `sessions.data_dir`, so a lone server that restarts takes its sessions up
//! again) and `memory` (nothing kept: a restart ends every session, as
//! before; for tests and for servers that want no disk). Calls are
//! synchronous and made off the async runtime: by the store's one writer
//! thread ([`writer`]) and at start-up.

pub mod sqlite;
pub mod writer;

use std::path::PathBuf;
use std::sync::Arc;
use uuid::Uuid;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("the session store at {path}: {message}")]
    Open { path: PathBuf, message: String },
    #[error("the session store: {0}")]
    Io(String),
    /// A stored session that cannot be read back (written by another
    /// version, or damaged): refused whole, named.
    #[error("stored session {id}: {message}")]
    Corrupt { id: Uuid, message: String },
    #[error("`sessions.store` is {0:?}; it takes `sqlite` or `memory`")]
    Unknown(String),
}

/// How a session was created: enough to build it again as it was.
#[derive(Clone, Debug, PartialEq)]
pub struct Creation {
    /// The `POST /sessions` body as it came.
    pub body: Vec<u8>,
    /// The seed the parser was given (sessions without one in their body).
    pub seed: u64,
    /// The model chosen for it (None in `pibt`).
    pub model: Option<String>,
}

/// One write, of one session; a batch of them commits together.
#[derive(Clone, Debug)]
pub enum Write {
    Create {
        id: Uuid,
        creation: Creation,
    },
    /// Journal entry `index` (from 1, in order), serialized.
    Entry {
        id: Uuid,
        index: u64,
        entry: Vec<u8>,
    },
    /// The state after entry `after` (0: before any); entries up to it and
    /// older states are no longer needed and are dropped.
    State {
        id: Uuid,
        after: u64,
        state: Vec<u8>,
    },
    /// The session has ended: it is not taken up again, and its journal goes.
    End {
        id: Uuid,
    },
}

impl Write {
    /// Bytes this write puts in the store (its payload).
    pub fn bytes(&self) -> usize {
        match self {
            Write::Create { creation, .. } => creation.body.len(),
            Write::Entry { entry, .. } => entry.len(),
            Write::State { state, .. } => state.len(),
            Write::End { .. } => 0,
        }
    }
}

/// A session the store holds that has not ended.
#[derive(Clone, Debug)]
pub struct Stored {
    pub id: Uuid,
    pub creation: Creation,
    /// The latest state and the entry it follows (None: entries from the first).
    pub state: Option<(u64, Vec<u8>)>,
    /// The entries after the state, in order: `(index, entry)`.
    pub entries: Vec<(u64, Vec<u8>)>,
}

pub trait SessionStore: Send + Sync {
    /// Whether what is written outlives the process (a `memory` store's does not).
    fn is_durable(&self) -> bool;

    /// Commits `writes` together, in order: all of them or none.
    fn write(&self, writes: &[Write]) -> Result<(), StoreError>;

    /// Every session not ended, to be taken up again.
    fn live(&self) -> Result<Vec<Stored>, StoreError>;
}

/// Keeps nothing: a restart ends every session.
pub struct MemoryStore;

impl SessionStore for MemoryStore {
    fn is_durable(&self) -> bool {
        false
    }

    fn write(&self, _: &[Write]) -> Result<(), StoreError> {
        Ok(())
    }

    fn live(&self) -> Result<Vec<Stored>, StoreError> {
        Ok(Vec::new())
    }
}

/// What `sessions.store` may name.
pub const KINDS: &[&str] = &["sqlite", "memory"];

/// The store `sessions.store` names, opened (its schema brought up to date).
pub fn open(kind: &str, data_dir: &std::path::Path) -> Result<Arc<dyn SessionStore>, StoreError> {
    match kind {
        "memory" => Ok(Arc::new(MemoryStore)),
        "sqlite" => Ok(Arc::new(sqlite::SqliteStore::open(&data_dir.join(sqlite::FILE_NAME))?)),
        other => Err(StoreError::Unknown(other.to_owned())),
    }
}
