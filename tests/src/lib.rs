//! The helpers of every test of the workspace, and the integration tests that start the real
//! release binaries over real iceoryx2 services and real zenoh sessions.
//!
//! The binaries are built by `scripts/test.sh` (`cargo build --release --bins`) before the
//! tests run; the tests use them from the same target directory as themselves.
//!
//! # Where a test goes
//!
//! One test binary per concern, in `tests/tests/` (a folder with `main.rs` where a concern has
//! parts):
//!
//! | concern | binary | what it holds |
//! |---|---|---|
//! | a run that fails | `faults/` | the fault table (`matrix.rs`: every fault over transport x protocol x pace, a seeded sample by default, all of it with `scripts/faults.sh`), faults of one transport (`iceoryx2.rs`, `zenoh.rs`), what a crashed run leaves and who removes it (`leftovers.rs`), runs started by hand in any order (`start_order.rs`) |
//! | input that is refused | `bad_input/` | topology, scenario and private files (`files.rs`), data files (`data.rs`), what only the pre-flight sees (`preflight.rs`), runtime fields and flags (`runtime.rs`) |
//! | processes compute what the simulator computes | `equivalence/` | per transport (`transports.rs`), per protocol (`protocols.rs`), runs side by side (`concurrent.rs`) |
//! | what a run computes | `numerics/` | error-controlled ticks (`adaptive.rs`), the hold policy (`hold.rs`) |
//! | runs paced in real time | `pacing.rs` | |
//! | the data scenarios against scikit-learn | `data/` | |
//! | the accuracy planner against measured runs | `planner.rs` | |
//! | what an observer learns | `privacy/` | the wire (`wire.rs`), attacks on quadratics (`attack.rs`) and on data (`data.rs`) |
//! | what a run writes | `outputs/` | the output directory (`directory.rs`), summaries (`summary.rs`), recordings, reports, the main script |
//! | cores and scheduling | `placement.rs` | |
//! | several hosts (root) | `hosts.rs` | |
//! | the crates' layers | `layers.rs` | |
//!
//! Tests of one library crate that need no process stay in that crate: file formats in
//! `shared/formats/tests/`, whole scenarios through the simulator in `shared/protocol/tests/`.
//! Those compile [`files`] and [`inproc`] as modules of their own, so that there is one copy
//! of every helper.
//!
//! # Helpers
//!
//! - [`files`]: shipped scenarios and topologies, scratch directories, scenario copies, edits.
//! - [`inproc`]: loading and running a scenario in this process, its summary.
//! - [`runs`]: the binaries (`simulate`, `launch`), their outputs, the processes of a run and
//!   what it leaves behind; [`serial`], the one lock of the tests that must run alone.
//! - [`procs`]: processes under a test's control ([`Proc`], [`RunGuard`]), a run's processes
//!   started by hand over either transport.
//! - [`netns`]: emulated hosts (network namespaces).

pub mod files;
pub mod inproc;
pub mod netns;
pub mod procs;
pub mod runs;

pub use files::*;
pub use procs::*;
pub use runs::*;
