//! The drive loops (being written).
