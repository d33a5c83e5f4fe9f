//! A session's journal: what its thread did, written to the session store
//! so that another process can take the session up where it was.
//!
//! Every step is an [`Entry`] (its moves and its assignments, as taken) and
//! so is every command that changed something (as applied); every
//! `sessions.snapshot_steps` steps a [`Kept`] state goes with the step's
//! entry, and the entries before it are dropped. Taking a session up is its
//! creation, its latest state, and its entries after it, put down in order
//! (`actor::Actor::replay`): no step is planned again.
//!
//! Nothing a session does is seen before it is durable: a step's events are
//! published to followers, and a command's answer sent, only once the
//! writer has committed the entry ([`Journal::record`]), so a client never
//! sees a step that a crash would take back. The session thread does not
//! wait for the disk: the writer commits on its own thread, in batches, and
//! publishes after. With the `memory` store nothing is written and the
//! publication is immediate.

use crate::core::grid::Cell;
use crate::core::motion::Heading;
use crate::planner::lifelong::resume::SessionState;
use crate::planner::lifelong::tasks::Errands;
use crate::planner::lifelong::PositionReport;
use crate::service::session::once::Stamp;
use crate::service::session::store::writer::StoreWriter;
use crate::service::session::store::Write;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use uuid::Uuid;

/// One thing a session did, as the journal keeps it (robots by index,
/// cells by their number on the map, headings in LoRR's numbering).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Entry {
    /// The tasks given before the first step.
    Prepared {
        assigned: Vec<(usize, usize)>,
    },
    Step {
        t: usize,
        seconds: f64,
        overran: bool,
        /// Robots that moved or turned, and where to.
        moved: Vec<(usize, u32)>,
        /// Their headings, lined up with `moved` (the rotation model).
        headings: Option<Vec<u8>>,
        assigned: Vec<(usize, usize)>,
    },
    /// A command carries its idempotency key, if it came with one.
    Goals {
        goals: Vec<(usize, Option<u32>)>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        key: Option<Stamp>,
    },
    Tasks {
        tasks: Vec<Vec<u32>>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        key: Option<Stamp>,
    },
    Positions {
        reports: Vec<(usize, u32, bool)>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        key: Option<Stamp>,
    },
    Paused,
    Resumed,
    /// The server paused the session: its store refused writes.
    StorePaused,
    /// The server resumed the session it paused: the store took them.
    StoreResumed,
}

impl Entry {
    pub fn goals(goals: &[(usize, Option<Cell>)], key: Option<Stamp>) -> Entry {
        Entry::Goals { goals: goals.iter().map(|&(r, g)| (r, g.map(|c| c.0))).collect(), key }
    }

    pub fn tasks(tasks: &[Errands], key: Option<Stamp>) -> Entry {
        Entry::Tasks { tasks: tasks.iter().map(|t| t.iter().map(|c| c.0).collect()).collect(), key }
    }

    pub fn positions(reports: &[PositionReport], key: Option<Stamp>) -> Entry {
        Entry::Positions { reports: reports.iter().map(|p| (p.robot, p.at.0, p.by_hand)).collect(), key }
    }

    pub fn step(
        t: usize,
        seconds: f64,
        overran: bool,
        moved: &[(usize, Cell)],
        headings: Option<&[Heading]>,
        assigned: &[(usize, usize)],
    ) -> Entry {
        Entry::Step {
            t,
            seconds,
            overran,
            moved: moved.iter().map(|&(r, c)| (r, c.0)).collect(),
            headings: headings.map(|h| h.iter().map(|h| h.index() as u8).collect()),
            assigned: assigned.to_vec(),
        }
    }
}

/// What a session's state in the store holds: the planner's session and
/// what its thread counts beside it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Kept {
    pub session: SessionState,
    /// The last event published with this state (the next is `seq + 1`).
    pub seq: u64,
    pub paused: bool,
    /// Paused by the server for its store (resumed once the store is back).
    #[serde(default)]
    pub paused_for_store: bool,
    pub goals_reached: u64,
    pub overruns: u64,
    /// The answers of the last keyed commands, by key: a retry after a
    /// restart gets its first answer even when the state has dropped the
    /// command's entry.
    #[serde(default)]
    pub answers: Vec<(Stamp, serde_json::Value)>,
}

/// The session thread's side of the journal.
pub struct Journal {
    id: Uuid,
    /// None: the `memory` store (nothing written, publication at once).
    writer: Option<Arc<StoreWriter>>,
    /// The index the next entry gets (from 1).
    next_index: u64,
    steps_since_state: usize,
    state_every: usize,
    /// Taking the session up: entries already in the store are put down
    /// again, not written.
    replaying: bool,
}

impl Journal {
    /// The journal of session `id`, whose next entry is `next_index`.
    pub fn new(id: Uuid, writer: Option<Arc<StoreWriter>>, state_every: usize, next_index: u64) -> Journal {
        Journal { id, writer, next_index, steps_since_state: 0, state_every: state_every.max(1), replaying: false }
    }

    pub fn set_replaying(&mut self, replaying: bool) {
        self.replaying = replaying;
    }

    /// Whether what is recorded outlives the process.
    pub fn is_durable(&self) -> bool {
        self.writer.is_some()
    }

    /// Whether what is recorded now is written (a durable store, not
    /// replaying): an entry is worth making only then.
    pub fn records(&self) -> bool {
        self.is_durable() && !self.replaying
    }

    /// Whether a step recorded now should carry the session's state.
    pub fn state_due(&self) -> bool {
        self.is_durable() && self.steps_since_state + 1 >= self.state_every
    }

    /// Writes `writes` (the session's creation) ahead of everything else.
    pub fn create(&self, writes: Vec<Write>) {
        if let Some(writer) = &self.writer {
            writer.submit(writes, Box::new(|| {}));
        }
    }

    /// Waits until everything recorded so far is durable and published (a
    /// new session is answered only then), for `within` at most; whether it was.
    pub fn wait(&self, within: std::time::Duration) -> bool {
        self.writer.as_ref().is_none_or(|writer| writer.flush(within))
    }

    /// Whether another replica has taken the session over (its writes here
    /// are refused: this replica must stop it).
    pub fn lost(&self) -> bool {
        self.writer.as_ref().is_some_and(|w| w.lost(self.id))
    }

    /// Lets the session go to another replica, after what is recorded
    /// (nothing for a store one process holds); `then` once it is done.
    pub fn release(&mut self, then: impl FnOnce() + Send + 'static) {
        let Some(writer) = self.writer.as_ref().filter(|_| !self.replaying) else { return then() };
        writer.submit(vec![Write::Release { id: self.id }], Box::new(then));
    }

    /// Whether the store refuses writes now (what is recorded waits).
    pub fn store_down(&self) -> bool {
        self.writer.as_ref().is_some_and(|w| w.is_down())
    }

    /// Records `entry` (None: nothing changed; `then` still waits for what
    /// is ahead of it, so that answers and events keep their order), with
    /// `state` after it when given, and runs `then` once that is durable.
    /// Returns the state's bytes, when one was written.
    pub fn record(
        &mut self,
        entry: Option<&Entry>,
        state: Option<&Kept>,
        then: impl FnOnce() + Send + 'static,
    ) -> Option<usize> {
        let Some(writer) = self.writer.as_ref().filter(|_| !self.replaying) else {
            then();
            return None;
        };
        let mut writes = Vec::with_capacity(2);
        if let Some(entry) = entry {
            if matches!(entry, Entry::Step { .. }) {
                self.steps_since_state += 1;
            }
            let index = self.next_index;
            self.next_index += 1;
            writes.push(Write::Entry { id: self.id, index, entry: encode(entry) });
        }
        let mut state_bytes = None;
        if let Some(state) = state {
            self.steps_since_state = 0;
            let state = encode(state);
            state_bytes = Some(state.len());
            writes.push(Write::State { id: self.id, after: self.next_index - 1, state });
        }
        writer.submit(writes, Box::new(then));
        state_bytes
    }

    /// The session has ended: it is dropped from the store.
    pub fn end(&mut self, then: impl FnOnce() + Send + 'static) {
        let Some(writer) = self.writer.as_ref().filter(|_| !self.replaying) else { return then() };
        writer.submit(vec![Write::End { id: self.id }], Box::new(then));
    }
}

fn encode<T: Serialize>(value: &T) -> Vec<u8> {
    // Plain data (numbers, vectors, options): serializing it cannot fail.
    serde_json::to_vec(value).expect("a journal entry serializes")
}

/// Reads an entry or a state back; the error says what did not fit.
pub fn decode<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, String> {
    serde_json::from_slice(bytes).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_read_back_as_written() {
        let entries = [
            Entry::Prepared { assigned: vec![(0, 3)] },
            Entry::step(4, 0.25, true, &[(1, Cell(9))], Some(&[Heading::West]), &[(2, 5)]),
            Entry::goals(&[(0, Some(Cell(4))), (1, None)], None),
            Entry::tasks(&[vec![Cell(1), Cell(2)]], Some(Stamp { key: "k".into(), digest: 9 })),
            Entry::positions(&[PositionReport { robot: 3, at: Cell(8), by_hand: true }], None),
            Entry::Paused,
            Entry::Resumed,
        ];
        for entry in entries {
            assert_eq!(decode::<Entry>(&encode(&entry)), Ok(entry));
        }
        assert!(decode::<Entry>(b"{\"step\":{\"t\":1}}").is_err(), "a step without its fields");
    }
}
