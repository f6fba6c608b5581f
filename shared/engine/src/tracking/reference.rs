//! The reference a tracking loop follows over one tick: the generator's estimate plus the
//! agent's formation offset, and its time derivative through the natural clock.

use crate::clock::NaturalClock;
use crate::generator::DenseOutput;

/// The reference `r(t) = varpi_i(t) + offset` over one tick, from the generator's dense output.
pub struct Reference<'a> {
    /// The generator's dense output over the tick.
    pub dense: &'a DenseOutput,
    /// The natural clock, to map `t` to the dense output's `theta`.
    pub clock: &'a NaturalClock,
    /// Tick start time.
    pub t0: f64,
    /// The agent's formation offset.
    pub offset: &'a [f64],
    /// The hold phase: `r` stays at the dense output's start (the last estimate), `r' = 0`.
    pub frozen: bool,
}

impl Reference<'_> {
    /// `r(t)` and `r'(t)`.
    pub fn at(&self, t: f64, r: &mut [f64], rdot: &mut [f64]) {
        let theta = if self.dense.h > 0.0 {
            self.clock.s_between(self.t0, t) / self.dense.h
        } else {
            0.0
        };
        self.dense.eval(theta, r, rdot);
        let rate = if self.frozen { 0.0 } else { self.clock.rate(t) };
        for i in 0..r.len() {
            r[i] += self.offset[i];
            rdot[i] *= rate;
        }
    }
}
