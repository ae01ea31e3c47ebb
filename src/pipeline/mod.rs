//! Pipelines: stage order and scratch buffers; persistent state (maps, tracks) is passed in.

pub mod cml;
pub mod vista;
