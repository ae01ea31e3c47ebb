//! Robot logs: MCAP files (ROS 2 bags) in, Foxglove MCAP out.
//!
//! * [`read`] — the file, its topics, the messages of the topics asked for (chunks
//!   uncompressed, zstd or lz4);
//! * `cdr` (crate-internal) — the CDR serialisation of ROS 2 messages; [`ros`] — the messages vigil reads
//!   (`sensor_msgs/msg/Image`, `CompressedImage`, `CameraInfo`, `nav_msgs/msg/Odometry`);
//! * [`vista`] / [`sonar`] — a log as the same in-memory sequence the folder form opens
//!   (stereo pairs matched by stamp, poses from odometry; sonar frames with a sidecar);
//! * [`foxglove`] — results written back as MCAP with Foxglove schemas (JSON).
//!
//! Errors name the file, the topic, the message (index on its topic and log time) and the
//! field.

pub(crate) mod cdr; // its reader and writer are crate-internal
pub mod foxglove;
pub mod read;
pub mod ros;
pub mod sonar;
pub mod vista;

pub use read::{McapError, McapFile, StampSource, TopicInfo};
