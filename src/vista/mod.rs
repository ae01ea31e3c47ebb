//! VISTA stereo obstacle detection: fovea graph, max-flow, partition, obstacles, tracker.

#[doc(hidden)] // the max-flow test oracle, not API
pub mod dinic;
pub mod eval;
pub mod fovea;
pub mod graph;
pub mod ground;
pub mod maxflow;
pub mod obstacles;
pub mod partition;
pub mod segment;
pub mod sim;
pub mod tracker;
