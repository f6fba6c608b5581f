//! Bad input through the real binaries: every bad file, field or flag is refused with exit
//! code 2 and a message that names the file, the field (or the line and the column, or the
//! flag) and what is wrong, before any process of the run starts and before anything is
//! created (RELIABILITY.md).
//!
//! | module | what |
//! |---|---|
//! | `files` | topology, scenario and private files; flags; the open-file limit; the processes started alone |
//! | `data` | the data files and `[objective]` of the data families |
//! | `preflight` | what only the whole scenario shows (the pre-flight of `launch`), and what an agent refuses on its own without it |
//! | `runtime` | adaptive tolerances, hold fields, pace, late policy, protocol, zenoh key and endpoint |
//!
//! The library-level messages are tested in `shared/formats/tests/`.

mod data;
mod files;
mod preflight;
mod runtime;
