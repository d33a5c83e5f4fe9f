//! The embedded session store: SQLite in one file, in WAL mode with
//! `synchronous = NORMAL`. A commit is durable against the process dying
//! (kill -9, a crash, the pod's OOM kill): the WAL is in the file system's
//! hands. A power cut may lose the last commits (those since the last WAL
//! checkpoint's sync); `FULL` would sync every commit, for a step's worth of
//! writes a second on the disk's latency.
//!
//! The schema comes from `migrations/sqlite/`, applied in order by
//! `PRAGMA user_version`.

use super::{Creation, SessionStore, StoreError, Stored, Write};
use rusqlite::{params, Connection, OptionalExtension};
use std::path::Path;
use std::sync::Mutex;
use uuid::Uuid;

/// The store's file under `sessions.data_dir`.
pub const FILE_NAME: &str = "sessions.db";

/// The migrations, in order: the schema is at version `MIGRATIONS.len()`.
const MIGRATIONS: &[&str] = &[include_str!("../../../../migrations/sqlite/0001_sessions.sql")];

pub struct SqliteStore {
    connection: Mutex<Connection>,
}

fn io(e: rusqlite::Error) -> StoreError {
    StoreError::Io(e.to_string())
}

impl SqliteStore {
    /// Opens (or creates) the store at `path`, its directory included, and
    /// brings its schema up to date. A file newer than this build is refused.
    pub fn open(path: &Path) -> Result<SqliteStore, StoreError> {
        let fail = |message: String| StoreError::Open { path: path.to_owned(), message };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| fail(e.to_string()))?;
        }
        let mut connection = Connection::open(path).map_err(|e| fail(e.to_string()))?;
        connection
            .execute_batch("PRAGMA journal_mode = WAL; PRAGMA synchronous = NORMAL; PRAGMA foreign_keys = ON;")
            .map_err(|e| fail(e.to_string()))?;
        connection.busy_timeout(std::time::Duration::from_secs(5)).map_err(|e| fail(e.to_string()))?;
        migrate(&mut connection).map_err(fail)?;
        Ok(SqliteStore { connection: Mutex::new(connection) })
    }
}

fn migrate(connection: &mut Connection) -> Result<(), String> {
    let version: i64 = connection.query_row("PRAGMA user_version", [], |r| r.get(0)).map_err(|e| e.to_string())?;
    let known = MIGRATIONS.len() as i64;
    if version > known {
        return Err(format!("its schema is version {version}; this build knows versions up to {known}"));
    }
    let tx = connection.transaction().map_err(|e| e.to_string())?;
    for (i, sql) in MIGRATIONS.iter().enumerate().skip(version as usize) {
        tx.execute_batch(sql).map_err(|e| format!("migration {}: {e}", i + 1))?;
    }
    tx.pragma_update(None, "user_version", known).map_err(|e| e.to_string())?;
    tx.commit().map_err(|e| e.to_string())
}

impl SessionStore for SqliteStore {
    fn is_durable(&self) -> bool {
        true
    }

    fn write(&self, writes: &[Write]) -> Result<Vec<Uuid>, StoreError> {
        let mut connection = crate::service::lock(&self.connection);
        let tx = connection.transaction().map_err(io)?;
        for write in writes {
            match write {
                Write::Create { id, creation } => {
                    let now = std::time::SystemTime::now()
                        .duration_since(std::time::UNIX_EPOCH)
                        .map_or(0, |d| d.as_secs() as i64);
                    tx.execute(
                        "INSERT INTO sessions (id, body, seed, model, created_at) VALUES (?1, ?2, ?3, ?4, ?5)",
                        params![id.to_string(), creation.body, creation.seed as i64, creation.model, now],
                    )
                    .map_err(io)?;
                }
                Write::Entry { id, index, entry } => {
                    tx.execute(
                        "INSERT INTO entries (session, idx, body) VALUES (?1, ?2, ?3)",
                        params![id.to_string(), *index as i64, entry],
                    )
                    .map_err(io)?;
                }
                Write::State { id, after, state } => {
                    let id = id.to_string();
                    tx.execute(
                        "INSERT INTO states (session, after, body) VALUES (?1, ?2, ?3) \
                         ON CONFLICT (session) DO UPDATE SET after = excluded.after, body = excluded.body",
                        params![id, *after as i64, state],
                    )
                    .map_err(io)?;
                    tx.execute("DELETE FROM entries WHERE session = ?1 AND idx <= ?2", params![id, *after as i64])
                        .map_err(io)?;
                }
                Write::End { id, .. } => {
                    tx.execute("DELETE FROM sessions WHERE id = ?1", params![id.to_string()]).map_err(io)?;
                }
                // One process holds the file: nobody else to hand it to.
                Write::Release { .. } => {}
            }
        }
        tx.commit().map_err(io)?;
        Ok(Vec::new())
    }

    fn take_up(&self, most: usize) -> Result<Vec<Stored>, StoreError> {
        let connection = crate::service::lock(&self.connection);
        let mut sessions = connection
            .prepare("SELECT id, body, seed, model FROM sessions ORDER BY created_at, id LIMIT ?1")
            .map_err(io)?;
        let rows = sessions
            .query_map(params![most.min(i64::MAX as usize) as i64], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    r.get::<_, Vec<u8>>(1)?,
                    r.get::<_, i64>(2)?,
                    r.get::<_, Option<String>>(3)?,
                ))
            })
            .map_err(io)?;
        let mut live = Vec::new();
        for row in rows {
            let (id, body, seed, model) = row.map_err(io)?;
            let id = Uuid::parse_str(&id)
                .map_err(|e| StoreError::Corrupt { id: Uuid::nil(), message: format!("a session id {id:?}: {e}") })?;
            let key = id.to_string();
            let state = connection
                .query_row("SELECT after, body FROM states WHERE session = ?1", params![key], |r| {
                    Ok((r.get::<_, i64>(0)? as u64, r.get::<_, Vec<u8>>(1)?))
                })
                .optional()
                .map_err(io)?;
            let mut entries = connection
                .prepare_cached("SELECT idx, body FROM entries WHERE session = ?1 ORDER BY idx")
                .map_err(io)?;
            let entries = entries
                .query_map(params![key], |r| Ok((r.get::<_, i64>(0)? as u64, r.get::<_, Vec<u8>>(1)?)))
                .map_err(io)?
                .collect::<Result<Vec<_>, _>>()
                .map_err(io)?;
            live.push(Stored { id, creation: Creation { body, seed: seed as u64, model }, state, entries });
        }
        Ok(live)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_store() -> (tempdir::Dir, SqliteStore) {
        let dir = tempdir::Dir::new();
        let store = SqliteStore::open(&dir.path().join("s").join(FILE_NAME)).unwrap();
        (dir, store)
    }

    mod tempdir {
        /// A directory removed when dropped (the tests' own, under the target's temp).
        pub struct Dir(std::path::PathBuf);
        impl Dir {
            pub fn new() -> Dir {
                let path = std::env::temp_dir().join(format!("himap-store-{}", uuid::Uuid::new_v4()));
                std::fs::create_dir_all(&path).unwrap();
                Dir(path)
            }
            pub fn path(&self) -> &std::path::Path {
                &self.0
            }
        }
        impl Drop for Dir {
            fn drop(&mut self) {
                let _ = std::fs::remove_dir_all(&self.0);
            }
        }
    }

    fn creation() -> Creation {
        Creation { body: b"{\"map\":\"x\"}".to_vec(), seed: 7, model: Some("m".into()) }
    }

    #[test]
    fn a_state_drops_the_entries_it_includes_and_an_ended_session_goes() {
        let (_dir, store) = temp_store();
        let (a, b) = (Uuid::new_v4(), Uuid::new_v4());
        let entry = |id, index: u64| Write::Entry { id, index, entry: vec![index as u8] };
        store.write(&[Write::Create { id: a, creation: creation() }, entry(a, 1), entry(a, 2), entry(a, 3)]).unwrap();
        store.write(&[Write::Create { id: b, creation: creation() }, entry(b, 1)]).unwrap();
        store.write(&[Write::State { id: a, after: 2, state: b"s2".to_vec() }, entry(a, 4)]).unwrap();
        let live = store.take_up(usize::MAX).unwrap();
        assert_eq!(live.len(), 2);
        let sa = live.iter().find(|s| s.id == a).unwrap();
        assert_eq!(sa.creation, creation());
        assert_eq!(sa.state, Some((2, b"s2".to_vec())));
        assert_eq!(sa.entries, vec![(3, vec![3]), (4, vec![4])]);
        store.write(&[Write::End { id: b }]).unwrap();
        assert_eq!(store.take_up(usize::MAX).unwrap().iter().map(|s| s.id).collect::<Vec<_>>(), vec![a]);
    }

    #[test]
    fn a_batch_that_fails_writes_nothing() {
        let (_dir, store) = temp_store();
        let a = Uuid::new_v4();
        store.write(&[Write::Create { id: a, creation: creation() }]).unwrap();
        // The same entry twice breaks the batch's key: nothing of it stays.
        let entry = Write::Entry { id: a, index: 1, entry: vec![1] };
        assert!(store.write(&[entry.clone(), entry]).is_err());
        assert!(store.take_up(usize::MAX).unwrap()[0].entries.is_empty());
    }

    #[test]
    fn the_store_outlives_its_connection_and_refuses_a_newer_schema() {
        let dir = tempdir::Dir::new();
        let path = dir.path().join(FILE_NAME);
        let a = Uuid::new_v4();
        SqliteStore::open(&path).unwrap().write(&[Write::Create { id: a, creation: creation() }]).unwrap();
        assert_eq!(SqliteStore::open(&path).unwrap().take_up(9).unwrap()[0].id, a);
        let c = Connection::open(&path).unwrap();
        c.pragma_update(None, "user_version", 99).unwrap();
        drop(c);
        let err = SqliteStore::open(&path).err().unwrap().to_string();
        assert!(err.contains("version 99"), "{err}");
    }
}
