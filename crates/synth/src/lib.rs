//! Seeded synthetic microscope scenes (placeholder; see crate description).
#![warn(missing_docs)]
