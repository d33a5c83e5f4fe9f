//! The shared session store: one PostgreSQL database for any number of
//! replicas. Each live session is held by one replica under a lease (its
//! row's `holder`, `epoch` and `lease_until`): the holder renews every lease
//! it holds with each write batch (about every step, and every third of a
//! lease when nothing is written), and a write is made only under a lease
//! still held at the epoch it was taken at, in the same transaction, so a
//! replica that lost a session (it stalled past its lease and another took
//! the session over) cannot write after the new holder has begun: its
//! writes are refused (fenced) and it stops the session. Lease times are
//! the database's clock, the one clock all replicas share.
//!
//! The schema comes from `migrations/postgres/`, applied in order under an
//! advisory lock (replicas starting together migrate once).

use super::{Creation, Holder, Replica, SessionStore, StoreError, Stored, Write};
use crate::service::lock;
use postgres::{Client, NoTls, Transaction};
use std::collections::{HashMap, HashSet};
use std::sync::Mutex;
use std::time::Duration;
use uuid::Uuid;

/// The migrations, in order: the schema is at version `MIGRATIONS.len()`.
const MIGRATIONS: &[&str] = &[include_str!("../../../../migrations/postgres/0001_sessions.sql")];

/// The advisory lock migrations run under (any number, the same for all).
const MIGRATION_LOCK: i64 = 0x6869_6d61_7031;

/// How long a connection attempt waits, so that a store that is down is
/// found down in seconds rather than at the TCP timeout.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(3);

/// Ended sessions' rows are kept this long (their holder keeps them
/// readable for `sessions.retention_seconds`; past it the row only costs).
const ENDED_KEPT: Duration = Duration::from_secs(24 * 3600);

pub struct PostgresStore {
    config: postgres::Config,
    replica: Replica,
    /// The writer thread's connection, and one for everything else (taking
    /// sessions up, asking who holds one), so that a reader never waits
    /// behind a batch. None: not connected (reconnected on the next call).
    writing: Mutex<Option<Client>>,
    reading: Mutex<Option<Client>>,
    /// The sessions this replica holds, and the epoch it holds each at.
    held: Mutex<HashMap<Uuid, i64>>,
}

fn io(e: postgres::Error) -> StoreError {
    StoreError::Io(e.to_string())
}

impl PostgresStore {
    /// Connects to `url` and brings the schema up to date. A database whose
    /// schema is newer than this build is refused.
    pub fn open(url: &str, replica: Replica) -> Result<PostgresStore, StoreError> {
        // The URL may carry a password: errors name the host, not the URL.
        let fail = |message: String| StoreError::Open { path: redacted(url).into(), message };
        let mut config: postgres::Config = url.parse().map_err(|e: postgres::Error| fail(e.to_string()))?;
        config.connect_timeout(CONNECT_TIMEOUT).application_name("himap");
        let mut client = config.connect(NoTls).map_err(|e| fail(e.to_string()))?;
        migrate(&mut client).map_err(fail)?;
        Ok(PostgresStore {
            config,
            replica,
            writing: Mutex::new(Some(client)),
            reading: Mutex::new(None),
            held: Mutex::new(HashMap::new()),
        })
    }

    /// Runs `f` on the connection in `slot`, connecting first when there is
    /// none or it broke; a connection that breaks under `f` is dropped.
    fn with<T>(
        &self,
        slot: &Mutex<Option<Client>>,
        f: impl FnOnce(&mut Client) -> Result<T, postgres::Error>,
    ) -> Result<T, StoreError> {
        let mut slot = lock(slot);
        let client = match slot.take().filter(|c| !c.is_closed()) {
            Some(client) => slot.insert(client),
            None => slot.insert(self.config.connect(NoTls).map_err(io)?),
        };
        let result = f(client);
        if client.is_closed() {
            *slot = None;
        }
        result.map_err(io)
    }

    fn lease_seconds(&self) -> f64 {
        self.replica.lease.as_secs_f64()
    }
}

impl Drop for PostgresStore {
    fn drop(&mut self) {
        // Each blocking client runs a runtime of its own, which may not be
        // dropped on a thread of the server's (the last handle on the store
        // may go there at shutdown): they go on a thread of their own.
        let take = |slot: &mut Mutex<Option<Client>>| slot.get_mut().unwrap_or_else(|p| p.into_inner()).take();
        let clients = (take(&mut self.writing), take(&mut self.reading));
        if clients.0.is_some() || clients.1.is_some() {
            let _ = std::thread::spawn(move || drop(clients)).join();
        }
    }
}

/// `url` without its password.
fn redacted(url: &str) -> String {
    match (url.find("://"), url.rfind('@')) {
        (Some(scheme), Some(at)) if at > scheme => format!("{}://…@{}", &url[..scheme], &url[at + 1..]),
        _ => url.to_owned(),
    }
}

fn migrate(client: &mut Client) -> Result<(), String> {
    let known = MIGRATIONS.len() as i32;
    let text = |e: postgres::Error| e.to_string();
    let mut tx = client.transaction().map_err(text)?;
    tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK]).map_err(text)?;
    tx.batch_execute("CREATE TABLE IF NOT EXISTS himap_schema (version INTEGER NOT NULL)").map_err(text)?;
    let version: i32 = match tx.query_opt("SELECT version FROM himap_schema", &[]).map_err(text)? {
        Some(row) => row.get(0),
        None => {
            tx.execute("INSERT INTO himap_schema (version) VALUES (0)", &[]).map_err(text)?;
            0
        }
    };
    if version > known {
        return Err(format!("its schema is version {version}; this build knows versions up to {known}"));
    }
    for (i, sql) in MIGRATIONS.iter().enumerate().skip(version as usize) {
        tx.batch_execute(sql).map_err(|e| format!("migration {}: {e}", i + 1))?;
    }
    tx.execute("UPDATE himap_schema SET version = $1", &[&known]).map_err(text)?;
    tx.commit().map_err(text)
}

/// What a committed batch changed in what this replica holds.
#[derive(Default)]
struct Outcome {
    created: Vec<Uuid>,
    /// Ended or released: no longer held.
    gone: Vec<Uuid>,
    /// Held before the batch and no longer this replica's (taken over), or
    /// written to without being held: refused.
    fenced: Vec<Uuid>,
}

impl SessionStore for PostgresStore {
    fn is_durable(&self) -> bool {
        true
    }

    fn renew_every(&self) -> Option<Duration> {
        Some(self.replica.lease / 3)
    }

    fn write(&self, writes: &[Write]) -> Result<Vec<Uuid>, StoreError> {
        let (ids, epochs): (Vec<Uuid>, Vec<i64>) = lock(&self.held).iter().map(|(&id, &e)| (id, e)).unzip();
        let (me, seconds) = (&self.replica.id, self.lease_seconds());
        let outcome = self.with(&self.writing, |client| {
            let mut tx = client.transaction()?;
            let renewed = tx.query(
                "UPDATE sessions s SET lease_until = now() + make_interval(secs => $3) \
                 FROM unnest($1::uuid[], $2::bigint[]) AS h (id, epoch) \
                 WHERE s.id = h.id AND s.epoch = h.epoch AND s.holder = $4 AND s.ended_at IS NULL \
                 RETURNING s.id",
                &[&ids, &epochs, &seconds, me],
            )?;
            let mut holding: HashSet<Uuid> = renewed.iter().map(|r| r.get(0)).collect();
            let mut outcome = Outcome {
                fenced: ids.iter().copied().filter(|id| !holding.contains(id)).collect(),
                ..Outcome::default()
            };
            for write in writes {
                let id = write.session();
                match write {
                    Write::Create { creation, .. } => {
                        create(&mut tx, id, creation, &self.replica)?;
                        holding.insert(id);
                        outcome.created.push(id);
                    }
                    // Not (or no longer) this replica's: refused, named once.
                    _ if !holding.contains(&id) => {
                        if !outcome.fenced.contains(&id) {
                            outcome.fenced.push(id);
                        }
                    }
                    Write::Entry { index, entry, .. } => {
                        tx.execute(
                            "INSERT INTO entries (session, idx, body) VALUES ($1, $2, $3)",
                            &[&id, &(*index as i64), entry],
                        )?;
                    }
                    Write::State { after, state, .. } => {
                        let after = *after as i64;
                        tx.execute(
                            "INSERT INTO states (session, after, body) VALUES ($1, $2, $3) \
                             ON CONFLICT (session) DO UPDATE SET after = excluded.after, body = excluded.body",
                            &[&id, &after, state],
                        )?;
                        tx.execute("DELETE FROM entries WHERE session = $1 AND idx <= $2", &[&id, &after])?;
                    }
                    Write::End { .. } => {
                        tx.execute("DELETE FROM entries WHERE session = $1", &[&id])?;
                        tx.execute("DELETE FROM states WHERE session = $1", &[&id])?;
                        tx.execute("UPDATE sessions SET ended_at = now(), body = ''::bytea WHERE id = $1", &[&id])?;
                        holding.remove(&id);
                        outcome.gone.push(id);
                    }
                    Write::Release { .. } => {
                        tx.execute("UPDATE sessions SET holder = NULL, lease_until = now() WHERE id = $1", &[&id])?;
                        holding.remove(&id);
                        outcome.gone.push(id);
                    }
                }
            }
            tx.commit()?;
            Ok(outcome)
        })?;
        let mut held = lock(&self.held);
        for id in &outcome.created {
            held.insert(*id, 1);
        }
        for id in outcome.gone.iter().chain(&outcome.fenced) {
            held.remove(id);
        }
        Ok(outcome.fenced)
    }

    fn take_up(&self, most: usize) -> Result<Vec<Stored>, StoreError> {
        if most == 0 {
            return Ok(Vec::new());
        }
        let mine: Vec<Uuid> = lock(&self.held).keys().copied().collect();
        let (me, address, seconds) = (&self.replica.id, &self.replica.address, self.lease_seconds());
        let grpc = &self.replica.grpc_address;
        let most = most.min(i64::MAX as usize) as i64;
        let taken = self.with(&self.reading, |client| {
            let mut tx = client.transaction()?;
            tx.execute(
                "DELETE FROM sessions WHERE ended_at < now() - make_interval(secs => $1)",
                &[&ENDED_KEPT.as_secs_f64()],
            )?;
            // SKIP LOCKED: replicas sweeping at once take different sessions.
            let rows = tx.query(
                "UPDATE sessions SET holder = $1, epoch = epoch + 1, \
                     lease_until = now() + make_interval(secs => $2), address = $3, grpc_address = $6 \
                 WHERE id IN (SELECT id FROM sessions \
                     WHERE ended_at IS NULL AND (holder IS NULL OR lease_until < now()) AND NOT (id = ANY($4)) \
                     ORDER BY created_at, id LIMIT $5 FOR UPDATE SKIP LOCKED) \
                 RETURNING id, epoch, body, seed, model, created_at",
                &[me, &seconds, address, &mine, &most, grpc],
            )?;
            let mut taken = Vec::with_capacity(rows.len());
            for row in rows {
                let id: Uuid = row.get(0);
                let state = tx
                    .query_opt("SELECT after, body FROM states WHERE session = $1", &[&id])?
                    .map(|r| (r.get::<_, i64>(0) as u64, r.get::<_, Vec<u8>>(1)));
                let entries = tx
                    .query("SELECT idx, body FROM entries WHERE session = $1 ORDER BY idx", &[&id])?
                    .iter()
                    .map(|r| (r.get::<_, i64>(0) as u64, r.get::<_, Vec<u8>>(1)))
                    .collect();
                let creation = Creation { body: row.get(2), seed: row.get::<_, i64>(3) as u64, model: row.get(4) };
                let created: std::time::SystemTime = row.get(5);
                taken.push((created, row.get::<_, i64>(1), Stored { id, creation, state, entries }));
            }
            tx.commit()?;
            Ok(taken)
        })?;
        let mut held = lock(&self.held);
        let mut stored = Vec::with_capacity(taken.len());
        let mut taken = taken;
        taken.sort_by_key(|(created, _, s)| (*created, s.id));
        for (_, epoch, session) in taken {
            held.insert(session.id, epoch);
            stored.push(session);
        }
        Ok(stored)
    }

    fn leases(&self) -> usize {
        lock(&self.held).len()
    }

    fn forget(&self, id: Uuid) {
        lock(&self.held).remove(&id);
    }

    fn holder(&self, id: Uuid) -> Result<Option<Holder>, StoreError> {
        let row = self.with(&self.reading, |client| {
            client.query_opt(
                "SELECT holder, address, lease_until > now(), ended_at IS NOT NULL, grpc_address \
                 FROM sessions WHERE id = $1",
                &[&id],
            )
        })?;
        Ok(row.map(|r| Holder {
            mine: r.get::<_, Option<String>>(0).as_deref() == Some(self.replica.id.as_str()),
            at_this_address: r.get::<_, String>(1) == self.replica.address,
            address: r.get(1),
            live: r.get::<_, Option<String>>(0).is_some() && r.get(2),
            ended: r.get(3),
            grpc_address: r.get(4),
        }))
    }
}

/// A new session's row, held by this replica from its first epoch.
fn create(tx: &mut Transaction<'_>, id: Uuid, creation: &Creation, me: &Replica) -> Result<(), postgres::Error> {
    tx.execute(
        "INSERT INTO sessions (id, body, seed, model, holder, epoch, lease_until, address, grpc_address) \
         VALUES ($1, $2, $3, $4, $5, 1, now() + make_interval(secs => $6), $7, $8)",
        &[
            &id,
            &creation.body,
            &(creation.seed as i64),
            &creation.model,
            &me.id,
            &me.lease.as_secs_f64(),
            &me.address,
            &me.grpc_address,
        ],
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_url_is_named_without_its_password() {
        assert_eq!(redacted("postgres://u:secret@db:5432/himap"), "postgres://…@db:5432/himap");
        assert_eq!(redacted("postgres://db/himap"), "postgres://db/himap");
    }
}
