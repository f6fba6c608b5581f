//! The tick, the one tick type of the system.

use serde::{Deserialize, Serialize};

/// One tick of the schedule: the interval `[t, t_next]`, i.e. `[s, s + h]`. The one tick type
/// of the whole system: the clock broadcasts it (with a stage, as a round), the engine steps
/// with it and recordings keep it; only the wire has its own `#[repr(C)]` form, converted in
/// one place.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Tick {
    /// Tick number, from 0.
    pub k: u64,
    /// Start time.
    pub t: f64,
    /// End time.
    pub t_next: f64,
    /// Natural clock at `t`.
    pub s: f64,
    /// Step in `s`: `s(t_next) - s(t)`.
    pub h: f64,
    /// `mu(t)`.
    pub mu: f64,
}
