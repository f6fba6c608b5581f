//! The natural clock `s(t) = integral_{t0}^{t} alpha(mu(r)) dr` and the tick schedule.
//!
//! In `s` the optimum-seeking generator is autonomous and not stiff, and `s -> infinity` as
//! `t -> T + t0`. Ticks are placed uniformly in `s` (the default) so they crowd geometrically
//! towards `T` in `t`. With `dt = dmu / mu^2`, `s(mu) = integral_{mu0}^{mu} alpha(v) / v^2 dv`:
//! closed forms exist for `k mu` and `k mu^p`; other families use Gauss-Legendre quadrature in
//! `ln mu` and a safeguarded Newton/bisection root-finder for the inverse.
//!
//! The files, from the bottom up: `natural` (the clock itself), `tick` (the tick type) and
//! `schedule` (the spacings and the whole schedule of a run). The error-controlled tick source
//! ([`crate::step_control::AdaptiveTicks`]) is built on the first two and is used by the third,
//! so the dependencies run one way: `natural`, `tick` <- `step_control` <- `schedule`.

pub(crate) mod natural;
mod schedule;
pub(crate) mod tick;

pub use natural::NaturalClock;
pub use schedule::{Schedule, Spacing};
pub use tick::Tick;

#[cfg(test)]
mod tests;
