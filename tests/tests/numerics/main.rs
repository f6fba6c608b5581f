//! What runs compute, through the real binaries (in process and as processes, bit-identical):
//!
//! | module | what |
//! |---|---|
//! | `adaptive` | error-controlled ticks: whole-path accuracy against a refined reference, rejections over iceoryx2 and zenoh, the error norm on the wire |
//! | `hold` | the hold end policy on both paper examples |
//!
//! The numerics of whole scenarios run through the simulator alone (closed loops, generator
//! accuracy, the quasi-steady switch) are in `shared/protocol/tests/`; their bad fields in
//! `bad_input/runtime.rs`.

mod adaptive;
mod hold;
