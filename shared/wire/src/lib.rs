//! dptco's run-time vocabulary: the words every process of a run, and every file that records
//! one, share.
//!
//! - [`message`]: every message that crosses a process boundary (`WireTick`, `EstimateHeader`,
//!   `Done`, `PublicKey`), fixed-layout for shared memory, and [`message::WireMessage`], one
//!   of them as an observer or a recording sees it;
//! - [`envelope`]: the same messages between hosts, sealed in a versioned encoding;
//! - [`tag`]: round tags `(k, stage)` and the next-round rule;
//! - [`protocol`]: which round protocol a run uses (per stage or per tick);
//! - [`pace`]: the real-time pace, the late-tick policy and one entry of the tick log;
//! - [`failure`]: which agent stopped a run, at which round, and why.
//!
//! Built on `dptco-engine` (the tick a message carries); knows no transport and no file.

pub mod envelope;
pub mod failure;
pub mod message;
pub mod pace;
pub mod protocol;
pub mod tag;
