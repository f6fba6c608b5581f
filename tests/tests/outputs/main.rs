//! What a run writes, through the real binaries.
//!
//! | module | what |
//! |---|---|
//! | `directory` | the output directory belongs to one run at a time; earlier results are kept unless `--force` |
//! | `summary` | `summary.json` without the pre-flight, and `coordinator summarize` with some private files missing |
//! | `recording` | `launch --record` and `coordinator recording` |
//! | `report` | `coordinator report`: figures and `report.md` |
//! | `script` | the README's main job, `scripts/ring6.sh` |
//!
//! Trajectories of stopped runs: `faults/`; the tick log `clock.csv`: `pacing.rs`.

mod directory;
mod recording;
mod report;
mod script;
mod summary;
