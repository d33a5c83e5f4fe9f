//! File formats: MovingAI maps and scenarios, and benchmark folders of them.
//! (The solution format lives with the solution type in `core::solution`.)
pub mod folder;
pub mod lorr;
pub mod lorr_result;
pub mod map;
pub mod scen;
