//! dptco privacy: the masked mode's key pairs and pairwise masks ([`masks`]) and what an
//! observer of a recorded run can reconstruct from it ([`attack`]).
//!
//! Key pairs come from the operating system's random source here, never in the engine: the
//! engine takes a finished mask as a plain vector.

pub mod attack;
pub mod masks;
