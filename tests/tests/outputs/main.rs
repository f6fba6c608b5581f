//! What a run writes, through the real binaries.
//!
//! | module | what |
//! |---|---|
//! | `directory` | the output directory belongs to one run at a time; earlier results are kept unless `--force` |
//! | `summary` | `summary.json` without the pre-flight, and `coordinator summarize` with some private files missing |
//! | `recording` | `launch --record` and `coordinator recording` |
//! | `report` | `coordinator report`: figures and `report.md` |
//! | `script` | the README's main job, `scripts/ring6.sh` |
//! | `float_roundtrip` | every `f64` of the trajectories, `clock.csv` and `summary.json` reads back bit-exact |
//! | `clock_log` | `coordinator simulate`'s `clock.csv` with error-controlled ticks: one row per attempt |
//!
//! Trajectories of stopped runs: `faults/`; the tick log of paced runs: `pacing.rs`.

mod clock_log;
mod directory;
mod float_roundtrip;
mod recording;
mod report;
mod script;
mod summary;
