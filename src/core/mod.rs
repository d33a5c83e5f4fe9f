//! The core layer: grid and formats, instances, distances, solutions, metrics
//! and the independent validator. Imports nothing else from the crate.
pub mod distance;
pub mod feasibility;
pub mod fingerprint;
pub mod formats;
pub mod generator;
pub mod goal_tables;
pub mod grid;
pub mod instance;
pub mod io_error;
pub mod lifelong;
pub mod metrics;
pub mod motion;
pub mod process;
pub mod solution;
pub mod validator;

pub use grid::{Action, Cell, Coord, Grid};
pub use instance::{Instance, InstanceError};
pub use io_error::IoError;
pub use metrics::PlanMetrics;
pub use solution::Solution;
pub use validator::{validate, StepChecker, Violation};
