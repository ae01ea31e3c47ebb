//! Sonar side of the CML pipeline: the frame format and its geometry ([`frame`]), blob
//! features from the front end's components ([`features`]) and a seeded sonar simulator
//! ([`sim`]).
//!
//! Coordinates: positions are relative to the sonar head, x forward, y to the left, bearings
//! counter-clockwise from x (positive to port), in metres and radians.

pub mod features;
pub mod frame;
pub mod segment;
pub mod settings;
pub mod sim;

pub use features::{blob_features, Blob, BlobOptions};
pub use frame::{Frame, FrameMeta, Geometry, Sensor, SonarError, SonarSequence, SonarTruth};
