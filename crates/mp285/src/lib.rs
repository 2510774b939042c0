//! mp285 (being written).
