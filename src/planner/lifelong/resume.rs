//! A session taken up again from what its journal kept: a state
//! ([`Session::state`], written every so many steps) and, after it, the
//! steps as they were taken and the commands as they were applied.
//!
//! Taking a step up again never plans it: its moves and its assignments
//! are put down as they were ([`Session::replay_step`]), and what follows
//! from them (errands reached, tasks finished, tasks revealed) is worked
//! out by the same code a live step uses. A learned planner need not step
//! the same way twice, so re-planning the past would not give the past.
//! Commands are applied again by the session's own methods: given the same
//! state they do the same thing.
//!
//! What a state leaves out is rebuilt or starts over: goal tables and flow
//! guides (the next steps compute them, as for a new goal), open tasks'
//! measures (the next assignments), the cells robots held while turning,
//! and the sampling's random state.

use super::tasks::{BoardState, BoardStateError, Errands};
use super::{Session, SessionError, SessionOptions, StepReport};
use crate::core::grid::{Cell, Grid};
use crate::core::motion::Heading;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Everything of a session that its next steps depend on and a journal
/// cannot rebuild.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SessionState {
    /// Steps taken.
    pub t: usize,
    pub positions: Vec<Cell>,
    /// In the rotation model, LoRR's numbering (0 east, clockwise).
    pub headings: Option<Vec<u8>>,
    /// Per robot: its controller's goal.
    pub goals: Vec<Option<Cell>>,
    pub board: BoardState,
    /// Whether free robots took their first tasks.
    pub started: bool,
}

/// Why a state or a recorded step does not fit the session.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ResumeError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Board(#[from] BoardStateError),
    #[error("the state has {got} robots' {what}, the session {expected} robots")]
    Robots { what: &'static str, expected: usize, got: usize },
    #[error("the state's headings are not all LoRR headings (0 to 3), or the session's action model has none")]
    Headings,
    #[error("robot {robot}'s goal in the state is not a free cell of the map")]
    Goal { robot: usize },
    #[error("the recorded step is step {got}; the session is at step {at}")]
    OutOfOrder { at: usize, got: usize },
    #[error("the recorded step moves robot {robot}, which the session does not have, or off the map")]
    Move { robot: usize },
    #[error("the recorded step gives robot {robot} task {task}, which is not open for it")]
    Assignment { robot: usize, task: usize },
}

/// One step as it was taken: robots that moved (or turned) to where they
/// went, with their headings in the rotation model, and the tasks given
/// after the move.
#[derive(Clone, Copy, Debug)]
pub struct TakenStep<'a> {
    pub t: usize,
    pub moved: &'a [(usize, Cell)],
    /// Lined up with `moved` (the rotation model).
    pub headings: Option<&'a [Heading]>,
    pub assigned: &'a [(usize, usize)],
}

impl Session {
    /// What a journal keeps of the session now.
    pub fn state(&self) -> SessionState {
        SessionState {
            t: self.t(),
            positions: self.positions().to_vec(),
            headings: self.headings().map(|h| h.iter().map(|h| h.index() as u8).collect()),
            goals: self.goal_of.clone(),
            board: self.board.state(),
            started: self.started,
        }
    }

    /// The session `state` was taken of, built on the same map, first tasks
    /// and options as it was (from its creation request). All or nothing: a
    /// state that does not fit them is refused.
    pub fn restore(
        grid: Arc<Grid>,
        first_tasks: Vec<Errands>,
        pool_size: usize,
        options: SessionOptions,
        state: SessionState,
    ) -> Result<Session, ResumeError> {
        let mut session = Session::new(grid, &state.positions, first_tasks, pool_size, options)?;
        let n = session.num_robots();
        if state.goals.len() != n {
            return Err(ResumeError::Robots { what: "goals", expected: n, got: state.goals.len() });
        }
        if let Some(robot) = state.goals.iter().position(|g| g.is_some_and(|c| !session.is_free_cell(c))) {
            return Err(ResumeError::Goal { robot });
        }
        let headings = match (&state.headings, session.headings().is_some()) {
            (None, false) => None,
            (Some(h), true) if h.len() == n => {
                let all: Option<Vec<Heading>> = h.iter().map(|&i| Heading::ALL.get(i as usize).copied()).collect();
                Some(all.ok_or(ResumeError::Headings)?)
            }
            (Some(h), true) => return Err(ResumeError::Robots { what: "headings", expected: n, got: h.len() }),
            _ => return Err(ResumeError::Headings),
        };
        session.board.load(state.board)?;
        session.goal_of = state.goals;
        session.started = state.started;
        session.episode.resume_at(state.t, &state.positions, headings.as_deref());
        Ok(session)
    }

    /// Puts down step `step.t` as it was taken (it must be the next step):
    /// its moves, then what they finish, then its assignments. Returns the
    /// step's report as the live step made it (no time, no policy rows).
    /// The caller checks the move with the validator, as for a live step.
    pub fn replay_step(&mut self, step: TakenStep<'_>) -> Result<StepReport, ResumeError> {
        let at = self.t();
        if step.t != at + 1 {
            return Err(ResumeError::OutOfOrder { at, got: step.t });
        }
        let n = self.num_robots();
        let mut next = self.positions().to_vec();
        for &(robot, cell) in step.moved {
            if robot >= n || cell.index() >= self.grid.num_cells() {
                return Err(ResumeError::Move { robot });
            }
            next[robot] = cell;
        }
        let headings = match (step.headings, self.headings()) {
            (Some(moved), Some(now)) if moved.len() == step.moved.len() => {
                let mut all = now.to_vec();
                for (&(robot, _), &h) in step.moved.iter().zip(moved) {
                    all[robot] = h;
                }
                Some(all)
            }
            (None, None) => None,
            _ => return Err(ResumeError::Headings),
        };
        self.episode.resume_at(step.t, &next, headings.as_deref());
        self.started = true;
        let mut report = self.settle();
        self.give(step.assigned)?;
        report.assigned = step.assigned.to_vec();
        Ok(report)
    }

    /// Gives tasks as a recorded assignment gave them (the first tasks given
    /// before step 1, or a step's).
    pub fn give(&mut self, assigned: &[(usize, usize)]) -> Result<(), ResumeError> {
        self.started = true;
        for &(robot, task) in assigned {
            if self.goal_of.get(robot).is_none_or(|g| g.is_some()) || !self.board.give(robot, task) {
                return Err(ResumeError::Assignment { robot, task });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::motion::ActionModel;
    use crate::planner::lifelong::SessionConfig;
    use crate::policy::observation::NO_OBSERVATION;

    fn floor() -> Arc<Grid> {
        Arc::new(Grid::new(8, 8, vec![true; 64]).unwrap())
    }

    fn options(model: ActionModel) -> SessionOptions {
        let config = SessionConfig { action_model: model, ..SessionConfig::default() };
        config.options(NO_OBSERVATION, 64 << 20).unwrap()
    }

    fn tasks() -> Vec<Errands> {
        (0..40u32).map(|k| vec![Cell((k * 7) % 64), Cell((k * 13 + 5) % 64)]).collect()
    }

    fn started(model: ActionModel) -> Session {
        let starts = [Cell(0), Cell(9), Cell(18), Cell(27), Cell(36)];
        let mut s = Session::new(floor(), &starts, tasks(), 6, options(model)).unwrap();
        s.prepare();
        s
    }

    /// A live session and one restored from its state at step 5 and then
    /// given its steps 6..=20 as they were taken stand in the same place
    /// with the same work.
    fn replay_matches(model: ActionModel) {
        let mut live = started(model);
        for _ in 0..5 {
            live.step(None).unwrap();
        }
        live.post_tasks(vec![vec![Cell(63)], vec![Cell(7), Cell(56)]]).unwrap();
        live.set_goals(&[(4, Some(Cell(60)))]).unwrap();
        let state = live.state();
        let mut again = Session::restore(floor(), tasks(), 6, options(model), state.clone()).unwrap();
        assert_eq!(again.state(), live.state(), "restored as it was taken");
        for _ in 0..15 {
            let before = live.positions().to_vec();
            let before_h = live.headings().map(<[Heading]>::to_vec);
            let report = live.step(None).unwrap();
            let moved: Vec<(usize, Cell)> = (0..before.len())
                .filter(|&r| {
                    before[r] != live.positions()[r]
                        || before_h.as_ref().is_some_and(|h| h[r] != live.headings().unwrap()[r])
                })
                .map(|r| (r, live.positions()[r]))
                .collect();
            let headings: Option<Vec<Heading>> = live.headings().map(|h| moved.iter().map(|&(r, _)| h[r]).collect());
            let step =
                TakenStep { t: report.t, moved: &moved, headings: headings.as_deref(), assigned: &report.assigned };
            let replayed = again.replay_step(step).unwrap();
            assert_eq!(
                (replayed.finished, replayed.errands, replayed.revealed),
                (report.finished, report.errands, report.revealed)
            );
            let (a, b) = (again.state(), live.state());
            assert_eq!((a.t, &a.positions, &a.headings, &a.goals), (b.t, &b.positions, &b.headings, &b.goals));
            assert_eq!(
                (a.board.holding, a.board.known, a.board.finished),
                (b.board.holding, b.board.known, b.board.finished)
            );
            assert_eq!(again.open_tasks(), live.open_tasks());
        }
        assert!(live.tasks_finished() > 0, "the test saw tasks finish");
    }

    #[test]
    fn a_restored_session_given_its_steps_is_where_the_live_one_is() {
        replay_matches(ActionModel::Grid);
    }

    #[test]
    fn a_restored_session_keeps_its_headings_in_the_rotation_model() {
        replay_matches(ActionModel::Rotation);
    }

    #[test]
    fn a_state_that_does_not_fit_is_refused_whole() {
        let live = started(ActionModel::Grid);
        let mut state = live.state();
        state.goals.pop();
        let err = Session::restore(floor(), tasks(), 6, options(ActionModel::Grid), state).err();
        assert_eq!(err, Some(ResumeError::Robots { what: "goals", expected: 5, got: 4 }));
        let mut state = live.state();
        state.board.open.push((999, vec![Cell(1000)]));
        let err = Session::restore(floor(), tasks(), 6, options(ActionModel::Grid), state).err();
        assert_eq!(err, Some(ResumeError::Board(BoardStateError::Task { task: 999 })));
        let mut state = live.state();
        state.headings = Some(vec![0; 5]);
        let err = Session::restore(floor(), tasks(), 6, options(ActionModel::Grid), state).err();
        assert_eq!(err, Some(ResumeError::Headings), "headings in the grid model");
    }

    #[test]
    fn a_step_out_of_order_or_giving_a_task_not_open_is_refused() {
        let mut s = started(ActionModel::Grid);
        let skip = TakenStep { t: 3, moved: &[], headings: None, assigned: &[] };
        assert_eq!(s.replay_step(skip).err(), Some(ResumeError::OutOfOrder { at: 0, got: 3 }));
        let held = s.held_task(0).map(|(task, _, _)| task).unwrap();
        let taken = TakenStep { t: 1, moved: &[], headings: None, assigned: &[(1, held)] };
        assert!(matches!(s.replay_step(taken), Err(ResumeError::Assignment { robot: 1, .. })));
    }
}
