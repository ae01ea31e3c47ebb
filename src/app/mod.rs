//! The app layer's library part: file formats, batch I/O and plots of the pipelines, so
//! that [`crate::pipeline`] holds stage order and scratch only (`tests/layering.rs`).
//! The command line itself is `src/cli` (feature `cli`).

pub mod cml_io;
pub mod vista_io;
