//! dptco engine: the mathematics of distributed prescribed-time convex optimization (DPTCO).
//!
//! Pure state updates, no I/O, no IPC, no randomness: gains and the natural clock
//! ([`gains`], [`clock`]), objectives ([`objective`], the data families' samples in [`data_fit`]), the distributed generator
//! ([`generator`]), plants and controllers ([`plant`], [`controller`]), the local tracking loop
//! and its stiff integrator ([`tracking`], [`stiff`]), one agent's whole state ([`engine`]) and
//! the step controller of error-controlled ticks ([`step_control`]) and the centralised solver
//! used to judge runs ([`solver`], its double-double gradients in [`refine`]). Every input
//! arrives as a plain value; transports and key material live in the crates above this one,
//! and so do the files, though the parameter types derive `serde` so that the scenario files
//! deserialise into them directly (their field names are the files' schema). The
//! crate's `Cargo.toml` is the proof: its normal dependencies are `nalgebra`, `serde` and
//! `thiserror`, and a test (`tests/tests/layers.rs` of the workspace) fails if that list grows
//! an I/O crate.

pub mod clock;
pub mod controller;
pub mod data_fit;
pub mod engine;
pub mod gains;
pub mod generator;
pub mod objective;
pub mod plant;
pub mod refine;
pub mod solver;
pub mod step_control;
pub mod stiff;
pub mod tracking;

/// Largest problem dimension `m` the runtime supports (the wire's slice capacity is checked
/// against the scenario's dimension at start-up).
pub const MAX_DIMENSION: usize = 64;
