//! The planner's one step, apart from what drives it: the [`episode`]
//! (observe, then apply the policy's logits: techniques, sampling,
//! conflicts or the PIBT shield, the step check), the goals it steers by
//! ([`aim`]: fixed for a plan, open for a session), the `shield`,
//! `conflicts`, `techniques` and, in the rotation model, `turning`.
//! Drivers (the batched `engine`, `eval`'s driver, the service's run, the
//! lifelong session) share one way to take a step: [`crate::planner::pending`].

pub mod aim;
pub mod conflicts;
pub mod episode;
pub mod shield;
pub mod techniques;
pub(crate) mod turning;
