//! himap: HiMAP (heuristics-informed imitation learning for multi-agent path
//! finding) as a library, a pipeline CLI and a fleet-planning service.
//!
//! Layers, each importing only those before it:
//! `core` (grid, formats, instance, distances, solution, metrics, validator) →
//! `solvers` (search-based MAPF, core only) → `policy` (the only module that
//! touches tch) → `planner` (episodes, techniques, the batched inference engine,
//! evaluation) → `pipeline` (generate → label → dataset → train → evaluate) and
//! `service` (HTTP/SSE fleet planning) → `cli` (thin shells). `render` (SVG
//! and animations of a plan) uses `core` only.
pub mod cli;
pub mod core;
pub mod pipeline;
pub mod planner;
pub mod policy;
pub mod render;
pub mod service;
pub mod solvers;
