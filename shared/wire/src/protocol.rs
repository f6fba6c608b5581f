//! Which round protocol a multi-process run uses (`--protocol`, `[runtime] protocol`): one
//! coordinator round per Runge-Kutta stage, or one per tick with the agents chaining the
//! stages among themselves. The values, and the floating-point operations that make them, are
//! the same under both; only the waits differ.

use serde::{Deserialize, Serialize};
use std::str::FromStr;
use thiserror::Error;

/// The round protocol of a run, chosen by the coordinator (agents need no configuration).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Protocol {
    /// One coordinator round per stage: broadcast `(k, stage)`, wait for every agent's report.
    PerStage,
    /// One coordinator round per tick: broadcast tick `k` once; each agent computes stage `j`
    /// as soon as its neighbours' stage `j - 1` values are in, and reports once per tick.
    #[default]
    PerTick,
}

impl Protocol {
    /// The name used on the command line, in the scenario and in `summary.json`.
    pub fn name(self) -> &'static str {
        match self {
            Protocol::PerStage => "per-stage",
            Protocol::PerTick => "per-tick",
        }
    }
}

impl std::fmt::Display for Protocol {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A `--protocol` value that is neither `per-stage` nor `per-tick`.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("invalid protocol {given:?}: expected `per-stage` or `per-tick`")]
pub struct ProtocolError {
    /// The rejected text.
    pub given: String,
}

impl FromStr for Protocol {
    type Err = ProtocolError;

    fn from_str(s: &str) -> Result<Protocol, ProtocolError> {
        match s {
            "per-stage" => Ok(Protocol::PerStage),
            "per-tick" => Ok(Protocol::PerTick),
            _ => Err(ProtocolError { given: s.into() }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_others_are_refused() {
        for p in [Protocol::PerStage, Protocol::PerTick] {
            assert_eq!(p.name().parse::<Protocol>(), Ok(p));
            assert_eq!(p.to_string(), p.name());
        }
        let err = "per_tick".parse::<Protocol>().unwrap_err().to_string();
        assert!(
            err.contains("per_tick") && err.contains("per-stage"),
            "{err}"
        );
    }

    #[test]
    fn the_serde_names_are_the_command_line_names() {
        #[derive(Deserialize)]
        struct R {
            protocol: Protocol,
        }
        let r: R = toml::from_str("protocol = \"per-stage\"").unwrap();
        assert_eq!(r.protocol, Protocol::PerStage);
        assert!(toml::from_str::<R>("protocol = \"stage\"").is_err());
    }
}
