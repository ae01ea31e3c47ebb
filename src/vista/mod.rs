//! VISTA stereo obstacle detection: fovea graph, max-flow, partition, obstacles, tracker.

pub mod attention;
pub mod eval;
#[cfg(test)]
mod flow_oracle;
pub mod fovea;
pub mod graph;
pub mod ground;
pub mod maxflow;
pub mod obstacles;
pub mod partition;
pub mod segment;
pub mod sim;
pub mod tracker;
