//! The answers of a session's commands, in one place: the live command's
//! answer (`api`) and the one a session taken up from its journal keeps
//! for the command's idempotency key (`actor`) are the same document.

use crate::service::session::session_request::RobotIndex;
use serde_json::{json, Value};

/// `POST /sessions/{id}/goals`: the tasks the goals took back.
pub fn goals(released: &[usize]) -> Value {
    json!({"released_tasks": released})
}

/// `POST /sessions/{id}/tasks`: the posted tasks' ids.
pub fn tasks(ids: std::ops::Range<usize>) -> Value {
    json!({"task_ids": ids.collect::<Vec<_>>()})
}

/// `POST /sessions/{id}/positions`: how many reports, and the robots whose
/// work was dropped (by id).
pub fn positions(accepted: usize, dropped: &[usize], robots: &RobotIndex) -> Value {
    let dropped: Vec<&str> = dropped.iter().map(|&r| robots.id(r)).collect();
    json!({"accepted": accepted, "dropped_work": dropped})
}
