//! The in-memory transport (being written).
