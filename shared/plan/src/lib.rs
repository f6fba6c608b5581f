//! dptco's centralised view of a scenario: what needs every private file at once, before a run
//! and after it. No process of a run uses it; the single-host tools do (`coordinator plan`,
//! `simulate`, `launch`'s pre-flight and analysis, `summarize`, `report`).
//!
//! - [`linear`]: the planner's mathematics, the generator linearised at the optimum, its
//!   spectrum, the scheme's stable steps and the error after a schedule's steps;
//! - [`accuracy`]: the planner for a scenario: predicts the error at `t_end` and recommends a
//!   `max_step` and gain constants for a target;
//! - [`stability`]: whether the generator's step is inside the scheme's stability region;
//! - [`conditions`]: the paper's design conditions, reported as warnings;
//! - [`judge`]: the after-run summary, each agent against the centralised optimum `z*`.
//!
//! Built on `dptco-engine` (the mathematics) and `dptco-formats` (the files).

pub mod accuracy;
pub mod conditions;
pub mod judge;
pub mod linear;
pub mod stability;
