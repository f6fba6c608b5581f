//! dptco's operating-system code: every `unsafe` block of the project outside the transports'
//! own shared memory, behind small safe functions.
//!
//! - [`placement`]: which cores a run's processes run on (`--placement`), and [`probe`], the
//!   handoff probe behind `--placement auto`;
//! - [`sched`]: a process's cores and kernel scheduling policy, of this process or of a child
//!   between `fork` and `exec`;
//! - [`append_file`]: the trajectory's append-only file, written through a shared mapping;
//! - [`process`]: whether a process exists, and signals;
//! - [`fd`]: a descriptor that child processes inherit (the output directory's lock);
//! - [`limits`]: the open-file limit;
//! - [`socket`]: the process's TCP sockets closed without blocking (no `SO_LINGER`).
//!
//! Linux only. Knows nothing of dptco's data: no scenario, no transport, no file format.

pub mod append_file;
pub mod fd;
pub mod limits;
pub mod placement;
pub mod probe;
pub mod process;
pub mod sched;
pub mod socket;
