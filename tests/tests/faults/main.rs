//! Faults injected into real multi-process runs (real `coordinator` and `agent` processes
//! over real iceoryx2 shared memory and real zenoh sessions on loopback): a run either
//! finishes correctly or stops everywhere, within a stated bound, with an error that names who
//! failed, and leaves nothing of itself behind for the next run (RELIABILITY.md).
//!
//! | module | what |
//! |---|---|
//! | `matrix` | the fault table: an agent killed, an agent hung (SIGSTOP), the coordinator killed (under the launcher and started by hand), an agent that reports a non-finite state, each over transport {iceoryx2, zenoh} x protocol {per-stage, per-tick} x pace {asfast, realtime:0.1}; a seeded sample by default, the whole table with `scripts/faults.sh`; and 20 random kill points (long) |
//! | `checkpoints` | a run resumed by hand (`coordinator run --resume`, `agent --resume`) byte-identical; checkpoints refused (a flipped bit, another run, another scenario); a full disk during a checkpoint; a checkpoint directory that cannot be written; `--restarts` with `--no-preflight` |
//! | `recovery` | fault survival (`launch --restarts`): 20 seeded kill points (agents and the coordinator, SIGKILL and a SIGSTOP hang) over iceoryx2 per-tick and per-stage and over zenoh, for Example 1, Example 2 and a data scenario, each completing byte-identical to an undisturbed run (long); two faults in one run; restarts used up |
//! | `iceoryx2` | faults only iceoryx2 has: foreign publishers, a second launch with a live run's id |
//! | `zenoh` | faults only zenoh has: foreign sessions, a wrong endpoint, a port in use, another wire version |
//! | `leftovers` | what a crashed run or a killed launcher leaves, and who removes it |
//! | `start_order` | runs started by hand over iceoryx2 in any order (agents first, all at once), with and without a killed agent: each leaves nothing |
//!
//! Across network namespaces (a lost host, a partition) see `hosts.rs`. The only timing
//! assertions are the liveness bounds of RELIABILITY.md, as bounded waits; other waits have
//! generous limits so that a broken run fails instead of hanging. Every test of this binary
//! takes [`serial`]: the liveness bounds should not depend on what else runs on the two
//! cores, and a launch's start-up clean would remove the leftovers `leftovers` looks at.

mod checkpoints;
mod iceoryx2;
mod leftovers;
mod matrix;
mod recovery;
mod start_order;
mod zenoh;
