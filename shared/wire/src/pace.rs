//! How a run is paced in real time: the pace the coordinator keeps (`--pace
//! realtime[:SPEED]`), what a late tick does (`[runtime] on_late`), and one entry of the
//! coordinator's tick log ([`TickTiming`]: when a tick was due, released and completed).
//!
//! Times are wall seconds since the start-up barrier (every agent ready). Tick `k` covers
//! `[t_k, t_{k+1}]` of the scenario's time; paced at `SPEED`, it is due (released no earlier
//! than) `(t_k - t0) / SPEED` and on time if its last round completed by
//! `(t_{k+1} - t0) / SPEED`. Its lateness is the completion time minus that deadline.

use serde::{Deserialize, Serialize};
use std::str::FromStr;
use thiserror::Error;

/// How fast the coordinator releases ticks.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Pace {
    /// Every tick as soon as the previous one completed (simulated time).
    #[default]
    AsFast,
    /// Tick `k` no earlier than `(t_k - t0) / speed` wall seconds after the start.
    RealTime {
        /// Scenario seconds per wall second (1 is real time).
        speed: f64,
    },
}

/// A `--pace` value that is not `asfast`, `realtime` or `realtime:SPEED`.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("invalid pace {given:?}: expected `asfast`, `realtime` or `realtime:SPEED` with SPEED a finite number > 0")]
pub struct PaceError {
    /// The rejected text.
    pub given: String,
}

impl FromStr for Pace {
    type Err = PaceError;

    fn from_str(s: &str) -> Result<Pace, PaceError> {
        let err = || PaceError { given: s.into() };
        match s.split_once(':') {
            None if s == "asfast" => Ok(Pace::AsFast),
            None if s == "realtime" => Ok(Pace::RealTime { speed: 1.0 }),
            Some(("realtime", speed)) => match speed.parse::<f64>() {
                Ok(speed) if speed.is_finite() && speed > 0.0 => Ok(Pace::RealTime { speed }),
                _ => Err(err()),
            },
            _ => Err(err()),
        }
    }
}

impl std::fmt::Display for Pace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Pace::AsFast => write!(f, "asfast"),
            Pace::RealTime { speed } => write!(f, "realtime:{speed:?}"),
        }
    }
}

impl Pace {
    /// The speed, for a paced run.
    pub fn speed(&self) -> Option<f64> {
        match self {
            Pace::AsFast => None,
            Pace::RealTime { speed } => Some(*speed),
        }
    }
}

/// `[runtime] on_late`: what a paced run does when a tick completes after its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LatePolicy {
    /// Carry on late and report it in `summary.json` (`pace`).
    #[default]
    Report,
    /// Stop the run with an error at the first late tick.
    Deadline,
}

/// One tick of the coordinator's log.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TickTiming {
    /// Tick number.
    pub k: u64,
    /// Start time of the tick.
    pub t: f64,
    /// End time of the tick.
    pub t_next: f64,
    /// Paced runs: the earliest release, `(t - t0) / speed` wall seconds after the start.
    pub due_s: Option<f64>,
    /// When the coordinator broadcast the tick's first round.
    pub release_s: f64,
    /// When the tick's last round completed (every agent reported).
    pub done_s: f64,
    /// Paced runs: `done_s - (t_next - t0) / speed`; positive is late.
    pub lateness_s: Option<f64>,
}

impl TickTiming {
    /// The tick's wall time, from release to completion.
    pub fn latency_s(&self) -> f64 {
        self.done_s - self.release_s
    }

    /// Whether a paced tick completed after its deadline.
    pub fn is_late(&self) -> bool {
        self.lateness_s.is_some_and(|l| l > 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pace_values_parse() {
        assert_eq!("asfast".parse(), Ok(Pace::AsFast));
        assert_eq!("realtime".parse(), Ok(Pace::RealTime { speed: 1.0 }));
        assert_eq!("realtime:0.5".parse(), Ok(Pace::RealTime { speed: 0.5 }));
        for bad in [
            "",
            "real",
            "realtime:",
            "realtime:0",
            "realtime:-1",
            "realtime:inf",
        ] {
            let e = bad.parse::<Pace>().unwrap_err().to_string();
            assert!(e.contains("realtime:SPEED"), "{e}");
        }
        let p: Pace = "realtime:2".parse().unwrap();
        assert_eq!(p.to_string().parse(), Ok(p));
    }
}
