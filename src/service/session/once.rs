//! Commands applied once per idempotency key. A controller that retries a
//! command (its first try timed out, or the connection dropped before the
//! answer came) sends the same `Idempotency-Key` (gRPC: `idempotency_key`)
//! and gets the first try's answer, whether that try is still in the
//! session's queue or long applied; the command is applied once.
//!
//! A key is claimed before its command is queued, and its answer is recorded
//! by a task of its own, so a first try whose client went away (or whose
//! request the timeout layer cut) still leaves its answer for the retry.
//! A key reused with another body is refused: it would otherwise answer a
//! command that was never applied. Answers that say "try again"
//! (503: the queue was full) are not kept, so the retry is applied.
//!
//! Per session the keys of the last `max_keys` commands are kept, and
//! answers of at most `max_bytes` in all; older keys are forgotten (a retry
//! that late is applied again).

use crate::service::error::ApiError;
use crate::service::lock;
use axum::http::StatusCode;
use serde_json::Value;
use std::collections::{HashMap, VecDeque};
use std::sync::Mutex;
use tokio::sync::watch;

/// What a command answered.
pub type Answer = Result<Value, ApiError>;

/// A keyed command's key and its body's digest, journaled with the command
/// so that the next process knows the key's answer too (a retry sent there
/// after a crash gets it, and is not applied again).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Stamp {
    pub key: String,
    pub digest: u64,
}

/// The longest key accepted, in bytes.
pub const MAX_KEY_LEN: usize = 128;

struct Kept {
    body: u64,
    answer: watch::Receiver<Option<Answer>>,
    /// Bytes of the answer once settled (0 while pending).
    bytes: usize,
}

#[derive(Default)]
struct Inner {
    by_key: HashMap<String, Kept>,
    /// Keys in the order they were claimed (the oldest is forgotten first).
    order: VecDeque<String>,
    bytes: usize,
}

pub struct Answers {
    inner: Mutex<Inner>,
    max_keys: usize,
    max_bytes: usize,
}

/// What a key's claim found.
pub enum Claim {
    /// The key is new: apply the command, then [`Answers::settle`] it.
    First(watch::Sender<Option<Answer>>),
    /// The key's command was applied or is queued: its answer, once it has one.
    Replay(watch::Receiver<Option<Answer>>),
    /// The key came with another body.
    Reused,
}

impl Answers {
    pub fn new(max_keys: usize, max_bytes: usize) -> Answers {
        Answers { inner: Mutex::new(Inner::default()), max_keys: max_keys.max(1), max_bytes }
    }

    /// Claims `key` for the command `what` (its kind) with `body`.
    pub fn claim(&self, key: &str, what: &str, body: &[u8]) -> Claim {
        self.claim_digest(key, digest(what, body))
    }

    fn claim_digest(&self, key: &str, body: u64) -> Claim {
        let mut inner = lock(&self.inner);
        if let Some(kept) = inner.by_key.get(key) {
            return if kept.body == body { Claim::Replay(kept.answer.clone()) } else { Claim::Reused };
        }
        let (sender, answer) = watch::channel(None);
        inner.by_key.insert(key.to_owned(), Kept { body, answer, bytes: 0 });
        inner.order.push_back(key.to_owned());
        self.forget_old(&mut inner);
        Claim::First(sender)
    }

    /// Records the answer of the command `key` claimed, and hands it to
    /// whoever waits on the key.
    pub fn settle(&self, key: &str, sender: &watch::Sender<Option<Answer>>, answer: Answer) {
        let retry = matches!(&answer, Err(e) if e.status == StatusCode::SERVICE_UNAVAILABLE);
        let bytes = match &answer {
            Ok(v) => v.to_string().len(),
            Err(e) => e.body.message.len() + e.body.code.len(),
        } + key.len();
        {
            let mut inner = lock(&self.inner);
            if retry {
                if inner.by_key.remove(key).is_some() {
                    inner.order.retain(|k| k != key);
                }
            } else if let Some(kept) = inner.by_key.get_mut(key) {
                kept.bytes = bytes;
                inner.bytes += bytes;
                self.forget_old(&mut inner);
            }
        }
        sender.send_replace(Some(answer));
    }

    /// Keeps `answer` for `stamp`'s key, as if its command had just been
    /// answered (a session taken up from its journal); a key already kept
    /// stays as it is.
    pub fn remember(&self, stamp: &Stamp, answer: Value) {
        if let Claim::First(sender) = self.claim_digest(&stamp.key, stamp.digest) {
            self.settle(&stamp.key, &sender, Ok(answer));
        }
    }

    /// Answers kept now, in bytes.
    pub fn bytes(&self) -> usize {
        lock(&self.inner).bytes
    }

    fn forget_old(&self, inner: &mut Inner) {
        while inner.order.len() > self.max_keys || (inner.bytes > self.max_bytes && inner.order.len() > 1) {
            let Some(oldest) = inner.order.pop_front() else { break };
            if let Some(kept) = inner.by_key.remove(&oldest) {
                inner.bytes -= kept.bytes;
            }
        }
    }
}

/// The command's kind and body as one number, the same in every process and
/// build (it is journaled): FNV-1a over the kind, a zero byte, the body.
pub fn digest(what: &str, body: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in what.as_bytes().iter().chain([0u8].iter()).chain(body) {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Waits for the answer of a claimed key (the recording task always settles
/// it; were it to die first, the caller gets a 500 rather than a hang).
pub async fn answer_of(mut answer: watch::Receiver<Option<Answer>>) -> Answer {
    match answer.wait_for(Option::is_some).await {
        Ok(a) => a.clone().expect("waited for Some"),
        Err(_) => Err(ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "the command's first try ended without an answer",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_key_answers_its_first_answer_and_refuses_another_body() {
        let answers = Answers::new(8, 1 << 20);
        let Claim::First(tx) = answers.claim("k", "tasks", b"body") else { panic!("a new key") };
        let Claim::Replay(pending) = answers.claim("k", "tasks", b"body") else { panic!("the same key and body") };
        assert!(pending.borrow().is_none(), "not yet answered");
        answers.settle("k", &tx, Ok(json!({"task_ids": [7]})));
        assert_eq!(pending.borrow().clone().unwrap().unwrap(), json!({"task_ids": [7]}));
        assert!(matches!(answers.claim("k", "tasks", b"other"), Claim::Reused));
    }

    #[test]
    fn a_remembered_key_answers_a_retry_and_the_digest_is_fixed() {
        let answers = Answers::new(8, 1 << 20);
        let stamp = Stamp { key: "k".into(), digest: digest("tasks", b"body") };
        answers.remember(&stamp, json!({"task_ids": [3]}));
        let Claim::Replay(kept) = answers.claim("k", "tasks", b"body") else { panic!("remembered") };
        assert_eq!(kept.borrow().clone().unwrap().unwrap(), json!({"task_ids": [3]}));
        assert!(matches!(answers.claim("k", "goals", b"body"), Claim::Reused), "another kind, another digest");
        // Journaled: it must not change between builds.
        assert_eq!(digest("tasks", b"body"), 0xa8b7b30d2ab8bc0f);
    }

    #[test]
    fn a_try_again_answer_is_not_kept() {
        let answers = Answers::new(8, 1 << 20);
        let Claim::First(tx) = answers.claim("k", "tasks", b"b") else { panic!() };
        answers.settle("k", &tx, Err(ApiError::overloaded(1)));
        assert!(matches!(answers.claim("k", "tasks", b"b"), Claim::First(_)), "the retry is applied");
    }

    #[test]
    fn old_keys_are_forgotten_by_count_and_by_bytes() {
        let answers = Answers::new(2, 1 << 20);
        for key in ["a", "b", "c"] {
            let Claim::First(tx) = answers.claim(key, "tasks", b"") else { panic!() };
            answers.settle(key, &tx, Ok(json!(1)));
        }
        assert!(matches!(answers.claim("a", "tasks", b""), Claim::First(_)), "`a` was the oldest of three");
        let small = Answers::new(100, 64);
        for key in ["a", "b"] {
            let Claim::First(tx) = small.claim(key, "tasks", b"") else { panic!() };
            small.settle(key, &tx, Ok(json!("x".repeat(40))));
        }
        assert!(small.bytes() <= 64, "{} bytes kept", small.bytes());
        assert!(matches!(small.claim("b", "tasks", b""), Claim::Replay(_)), "the newest stays");
    }
}
