//! Where sessions are kept so that they outlive the process (`[sessions]
//! store`): each session's creation request, a state every
//! `sessions.snapshot_steps` steps, and between states its journal (each
//! step as taken, each command as applied, in order; [`super::journal`]).
//!
//! One trait, three stores: `sqlite` (the default: a file under
//! `sessions.data_dir`, so a lone server that restarts takes its sessions up
//! again), `postgres://…` (one database that any number of replicas share:
//! each live session is held by one of them under a lease, [`postgres`]) and
//! `memory` (nothing kept: a restart ends every session, as before; for
//! tests and for servers that want no disk). Calls are synchronous and made
//! off the async runtime: by the store's one writer thread ([`writer`]), at
//! start-up and by the takeover sweep (`spawn_blocking`).

pub mod postgres;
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
    #[error("`sessions.store` is {0:?}; it takes `sqlite`, `memory` or a `postgres://` URL")]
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
    /// This replica lets the session go (it is stopping, the session's
    /// state written just before): another takes it up at once, without
    /// waiting for the lease to run out. Nothing for a store one process holds.
    Release {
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
            Write::End { .. } | Write::Release { .. } => 0,
        }
    }

    pub fn session(&self) -> Uuid {
        match self {
            Write::Create { id, .. }
            | Write::Entry { id, .. }
            | Write::State { id, .. }
            | Write::End { id }
            | Write::Release { id } => *id,
        }
    }
}

/// Who holds a session in a store replicas share.
#[derive(Clone, Debug, PartialEq)]
pub struct Holder {
    /// Where its holder answers (`sessions.advertise`), and its gRPC
    /// listener (None: it runs none).
    pub address: String,
    pub grpc_address: Option<String>,
    /// This replica holds it.
    pub mine: bool,
    /// Its holder's address is this replica's, yet it is not this replica:
    /// a process that died at the address this one took over (a restarted
    /// pod); its lease is about to run out.
    pub at_this_address: bool,
    /// Its lease has not run out (false: its holder stopped renewing it,
    /// and a replica is about to take it over).
    pub live: bool,
    /// It has ended (its holder keeps it readable for its retention).
    pub ended: bool,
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

    /// How often this replica's leases are to be renewed, for a store that
    /// replicas share (None: one process holds the store, no leases).
    fn renew_every(&self) -> Option<std::time::Duration> {
        None
    }

    /// Commits `writes` together, in order: all of them or none, except
    /// those of sessions another replica has taken over (fenced: this one's
    /// lease ran out), which are refused and named in the answer. Renews
    /// the leases this replica holds (an empty batch only renews them).
    fn write(&self, writes: &[Write]) -> Result<Vec<Uuid>, StoreError>;

    /// Sessions not ended that no live replica holds, at most `most`, now
    /// held by this one, to be taken up. A store one process holds has no
    /// leases: every session not ended, the first `most` (called at start).
    fn take_up(&self, most: usize) -> Result<Vec<Stored>, StoreError>;

    /// Leases this replica holds (0 for a store one process holds).
    fn leases(&self) -> usize {
        0
    }

    /// Stops renewing `id`'s lease: this replica could not take it up (its
    /// lease runs out and another, or this one later, tries again).
    fn forget(&self, _id: Uuid) {}

    /// Who holds `id` (None: no such session, or a store one process holds).
    fn holder(&self, _id: Uuid) -> Result<Option<Holder>, StoreError> {
        Ok(None)
    }
}

/// Keeps nothing: a restart ends every session.
pub struct MemoryStore;

impl SessionStore for MemoryStore {
    fn is_durable(&self) -> bool {
        false
    }

    fn write(&self, _: &[Write]) -> Result<Vec<Uuid>, StoreError> {
        Ok(Vec::new())
    }

    fn take_up(&self, _: usize) -> Result<Vec<Stored>, StoreError> {
        Ok(Vec::new())
    }
}

/// What `sessions.store` may name: these, or a PostgreSQL URL.
pub const KINDS: &[&str] = &["sqlite", "memory"];

/// Whether `store` names a PostgreSQL database.
pub fn is_postgres(store: &str) -> bool {
    store.starts_with("postgres://") || store.starts_with("postgresql://")
}

/// This replica as a store replicas share knows it.
#[derive(Clone, Debug)]
pub struct Replica {
    /// Unique to this process (a replica that restarts is a new one).
    pub id: String,
    /// Where the other replicas reach its session routes, over HTTP and
    /// over gRPC (None: no gRPC listener).
    pub address: String,
    pub grpc_address: Option<String>,
    pub lease: std::time::Duration,
}

/// The store `sessions.store` names, opened (its schema brought up to date).
pub fn open(kind: &str, data_dir: &std::path::Path, replica: &Replica) -> Result<Arc<dyn SessionStore>, StoreError> {
    match kind {
        "memory" => Ok(Arc::new(MemoryStore)),
        "sqlite" => Ok(Arc::new(sqlite::SqliteStore::open(&data_dir.join(sqlite::FILE_NAME))?)),
        url if is_postgres(url) => Ok(Arc::new(postgres::PostgresStore::open(url, replica.clone())?)),
        other => Err(StoreError::Unknown(other.to_owned())),
    }
}
