//! The multi-process runtime computes exactly what the in-process simulator computes: every
//! trajectory file is identical to the last bit to `coordinator simulate`'s.
//!
//! | module | what |
//! |---|---|
//! | `transports` | both paper examples and the quadratic ring over iceoryx2 and zenoh, on several topologies; the masked mode over zenoh |
//! | `protocols` | the per-stage and per-tick protocols, byte for byte, and how the protocol is chosen |
//! | `concurrent` | runs at the same time do not cross |
//!
//! Error-controlled ticks and the hold policy check the same in `numerics/`, a paced run in
//! `pacing.rs`, several hosts in `hosts.rs`.

mod concurrent;
mod protocols;
mod transports;
