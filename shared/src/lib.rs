//! dptco engine: the mathematics of distributed prescribed-time convex optimization
//! (DPTCO), plus the wire types and transport glue of the multi-process runtime.
//!
//! The engine modules ([`gains`], [`clock`], [`objective`], [`generator`], [`plant`],
//! [`controller`], [`tracking`], [`stiff`], [`engine`], [`simulate`], [`solver`],
//! [`conditions`]) are pure state updates: no I/O, no IPC, testable alone. [`topology`],
//! [`scenario`] and [`output`] read and write files ([`append_file`]: appends through a shared
//! mapping). [`wire`] holds every type that crosses
//! process boundaries and [`ipc`] the iceoryx2 glue; the engine never touches either.
//! [`privacy`] derives the masks of the masked privacy mode; [`attack`] is what an observer
//! of a [`recording`] can reconstruct from it.

pub mod append_file;
pub mod args;
pub mod attack;
pub mod clock;
pub mod conditions;
pub mod controller;
pub mod engine;
pub mod gains;
pub mod generator;
pub mod ipc;
pub mod objective;
pub mod output;
pub mod placement;
pub mod plant;
pub mod privacy;
pub mod recording;
pub mod scaffold;
pub mod scenario;
pub mod simulate;
pub mod solver;
pub mod stiff;
pub mod topology;
pub mod tracking;
pub mod wire;

/// Largest problem dimension `m` the runtime supports (the wire's slice capacity is checked
/// against the scenario's dimension at start-up).
pub const MAX_DIMENSION: usize = 64;
