//! The natural clock of a generator gain: `s(mu)` in closed form or by quadrature, and its
//! inverse.

use crate::gains::{GainFn, Horizon};

/// The natural clock of a generator gain `alpha` over a horizon.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NaturalClock {
    /// Generator gain `alpha(mu)`.
    pub alpha: GainFn,
    /// Prescribed time and initial time.
    pub horizon: Horizon,
}

/// Nodes and weights of 8-point Gauss-Legendre quadrature on [-1, 1] (as tabulated, to more
/// digits than `f64` keeps).
#[allow(clippy::excessive_precision)]
const GL8: [(f64, f64); 8] = [
    (-0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
    (-0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (-0.525_532_409_916_329_0, 0.313_706_645_877_887_3),
    (-0.183_434_642_495_649_8, 0.362_683_783_378_362_0),
    (0.183_434_642_495_649_8, 0.362_683_783_378_362_0),
    (0.525_532_409_916_329_0, 0.313_706_645_877_887_3),
    (0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
];

impl NaturalClock {
    /// `s` as a function of `mu` (for `mu >= mu0`).
    pub fn s_of_mu(&self, mu: f64) -> f64 {
        let mu0 = self.horizon.mu0();
        match self.alpha {
            GainFn::Linear { k } => k * (mu / mu0).ln(),
            GainFn::Power { k, p } if (p - 1.0).abs() < 1e-15 => k * (mu / mu0).ln(),
            GainFn::Power { k, p } => k * (mu.powf(p - 1.0) - mu0.powf(p - 1.0)) / (p - 1.0),
            _ => self.quadrature(mu0, mu),
        }
    }

    /// `mu` as a function of `s` (the inverse of [`Self::s_of_mu`]).
    pub fn mu_of_s(&self, s: f64) -> f64 {
        let mu0 = self.horizon.mu0();
        if s <= 0.0 {
            return mu0;
        }
        match self.alpha {
            GainFn::Linear { k } => mu0 * (s / k).exp(),
            GainFn::Power { k, p } if (p - 1.0).abs() < 1e-15 => mu0 * (s / k).exp(),
            GainFn::Power { k, p } => {
                let base = mu0.powf(p - 1.0) + s * (p - 1.0) / k;
                if base <= 0.0 {
                    f64::INFINITY
                } else {
                    base.powf(1.0 / (p - 1.0))
                }
            }
            _ => self.invert(s),
        }
    }

    /// `s(t)`.
    pub fn s_of_t(&self, t: f64) -> f64 {
        self.s_of_mu(self.horizon.mu(t))
    }

    /// `t(s)`.
    pub fn t_of_s(&self, s: f64) -> f64 {
        self.horizon.t_of_mu(self.mu_of_s(s))
    }

    /// `ds/dt = alpha(mu(t))`.
    pub fn rate(&self, t: f64) -> f64 {
        self.alpha.value(self.horizon.mu(t))
    }

    /// Integral of `alpha(v)/v^2` from `a` to `b`, in `u = ln v`, composite Gauss-Legendre on
    /// panels short enough for the integrand's growth.
    pub(super) fn quadrature(&self, a: f64, b: f64) -> f64 {
        if b <= a {
            return 0.0;
        }
        let (ua, ub) = (a.ln(), b.ln());
        let growth = self.alpha.delta(b) / b; // d ln(integrand) / du at the top, roughly
        let panels = ((ub - ua) * (1.0 + growth)).ceil().clamp(4.0, 20_000.0) as usize;
        let width = (ub - ua) / panels as f64;
        let mut sum = 0.0;
        for j in 0..panels {
            let mid = ua + (j as f64 + 0.5) * width;
            for (x, w) in GL8 {
                let u = mid + 0.5 * width * x;
                let v = u.exp();
                sum += w * 0.5 * width * self.alpha.value(v) / v;
            }
        }
        sum
    }

    /// Bisection in `ln mu` on a growing bracket down to a narrow interval, then safeguarded
    /// Newton (plain Newton creeps where `s` grows like an exponential).
    fn invert(&self, s: f64) -> f64 {
        let mu0 = self.horizon.mu0();
        let (mut lo, mut hi) = (mu0.ln(), mu0.ln() + 1.0);
        while self.s_of_mu(hi.exp()) < s {
            lo = hi;
            hi += (hi - mu0.ln()).max(1.0);
            if hi > 700.0 {
                return f64::INFINITY;
            }
        }
        while hi - lo > 1e-6 * (1.0 + hi.abs()) {
            let mid = 0.5 * (lo + hi);
            if self.s_of_mu(mid.exp()) < s {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let mut u = 0.5 * (lo + hi);
        for _ in 0..60 {
            let mu = u.exp();
            let f = self.s_of_mu(mu) - s;
            if f > 0.0 {
                hi = u;
            } else {
                lo = u;
            }
            // ds/du = alpha(mu) / mu.
            let mut next = u - f / (self.alpha.value(mu) / mu);
            if !(next > lo && next < hi) {
                next = 0.5 * (lo + hi);
            }
            if (next - u).abs() <= 4.0 * f64::EPSILON * u.abs().max(1.0) {
                return next.exp();
            }
            u = next;
        }
        u.exp()
    }

    /// `s(t_b) - s(t_a)`, accurate for short intervals (quadrature over `[t_a, t_b]` only
    /// where no closed form exists).
    pub fn s_between(&self, t_a: f64, t_b: f64) -> f64 {
        match self.alpha {
            GainFn::Linear { .. } | GainFn::Power { .. } => self.s_of_t(t_b) - self.s_of_t(t_a),
            _ => {
                let (ma, mb) = (self.horizon.mu(t_a), self.horizon.mu(t_b));
                if mb >= ma {
                    self.quadrature(ma, mb)
                } else {
                    -self.quadrature(mb, ma)
                }
            }
        }
    }
}
