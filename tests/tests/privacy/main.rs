//! What an observer of a real multi-process run learns (PRIVACY.md).
//!
//! | module | what |
//! |---|---|
//! | `wire` | a spy attached to every iceoryx2 service: only clock data, `varpi` and (masked) one public key per agent cross it, and the coordinator needs no private file |
//! | `attack` | the observers' attacks on the quadratics of `quadratic-scalar-ring6`, plain and masked |
//! | `data` | the same on the private data of the data scenarios |
//!
//! Foreign sessions and publishers (who may write on the wire): `faults/`. Every test takes
//! [`serial`](dptco_tests::serial): the spy must keep up with its run on a two-core machine.
//! Run with `--nocapture` to see the numbers.

mod attack;
mod data;
mod wire;
