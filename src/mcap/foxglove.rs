//! Writing vigil's results as MCAP with Foxglove schemas in JSON encoding, to open beside
//! the input log in Foxglove:
//!
//! | topic                    | schema                  | what                                   |
//! |--------------------------|-------------------------|----------------------------------------|
//! | `/vigil/vista/disparity` | `foxglove.RawImage`     | disparity per frame, `32FC1` (px; +inf = invalid) |
//! | `/vigil/vista/obstacles` | `foxglove.SceneUpdate`  | obstacle ellipsoids per frame          |
//! | `/vigil/vista/camera`    | `foxglove.PoseInFrame`  | the camera pose per frame              |
//! | `/vigil/vista/trajectory`| `foxglove.PosesInFrame` | all camera poses, once at the end      |
//! | `/vigil/cml/pose`        | `foxglove.PoseInFrame`  | the vehicle estimate per frame         |
//! | `/vigil/cml/trajectory`  | `foxglove.PosesInFrame` | the estimated trajectory, at the end   |
//! | `/vigil/cml/map`         | `foxglove.SceneUpdate`  | map targets (2σ ellipses), at the end  |
//!
//! Each message is logged at the stamp of the input frame it belongs to. Every schema record
//! holds a JSON Schema (`jsonschema` encoding) of the fields written.

use crate::vista::obstacles::CameraPose;
use crate::vista::tracker::ObstacleReport;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// The Foxglove message types vigil writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Schema {
    /// `foxglove.RawImage`: an image.
    RawImage,
    /// `foxglove.SceneUpdate`: 3-D entities (obstacle boxes, tracks).
    SceneUpdate,
    /// `foxglove.PoseInFrame`: one pose.
    PoseInFrame,
    /// `foxglove.PosesInFrame`: a path of poses.
    PosesInFrame,
}

fn num(d: &str) -> Value {
    json!({"type": "number", "description": d})
}

fn time_schema(d: &str) -> Value {
    json!({
        "type": "object", "title": "time", "description": d,
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
        }
    })
}

fn vec3_schema(d: &str) -> Value {
    json!({
        "title": "foxglove.Vector3", "type": "object", "description": d,
        "properties": {"x": num("x"), "y": num("y"), "z": num("z")}
    })
}

fn pose_schema(d: &str) -> Value {
    json!({
        "title": "foxglove.Pose", "type": "object", "description": d,
        "properties": {
            "position": vec3_schema("Position"),
            "orientation": {
                "title": "foxglove.Quaternion", "type": "object", "description": "Orientation",
                "properties": {"x": num("x"), "y": num("y"), "z": num("z"), "w": num("w")}
            }
        }
    })
}

impl Schema {
    /// The Foxglove schema name (e.g. "foxglove.RawImage").
    pub fn name(self) -> &'static str {
        match self {
            Self::RawImage => "foxglove.RawImage",
            Self::SceneUpdate => "foxglove.SceneUpdate",
            Self::PoseInFrame => "foxglove.PoseInFrame",
            Self::PosesInFrame => "foxglove.PosesInFrame",
        }
    }

    /// The JSON Schema of the fields vigil writes.
    pub(crate) fn json_schema(self) -> Value {
        let stamped = |title: &str, desc: &str, mut props: serde_json::Map<String, Value>| {
            props.insert("timestamp".into(), time_schema("Timestamp"));
            props.insert(
                "frame_id".into(),
                json!({"type": "string", "description": "Frame of reference"}),
            );
            json!({"title": title, "description": desc, "type": "object", "properties": props})
        };
        let obj = |v: Value| v.as_object().cloned().unwrap_or_default();
        match self {
            Self::RawImage => stamped(
                "foxglove.RawImage",
                "A raw image",
                obj(json!({
                    "width": {"type": "integer", "minimum": 0},
                    "height": {"type": "integer", "minimum": 0},
                    "encoding": {"type": "string", "description": "Pixel encoding (32FC1: one little-endian float32 per pixel)"},
                    "step": {"type": "integer", "minimum": 0, "description": "Bytes per row"},
                    "data": {"type": "string", "contentEncoding": "base64", "description": "Pixel data"}
                })),
            ),
            Self::PoseInFrame => stamped(
                "foxglove.PoseInFrame",
                "A timestamped pose in a named coordinate frame",
                obj(json!({"pose": pose_schema("Pose in the frame")})),
            ),
            Self::PosesInFrame => stamped(
                "foxglove.PosesInFrame",
                "An array of timestamped poses in a named coordinate frame",
                obj(
                    json!({"poses": {"type": "array", "items": pose_schema("Pose"), "description": "Poses"}}),
                ),
            ),
            Self::SceneUpdate => {
                let color = json!({
                    "title": "foxglove.Color", "type": "object",
                    "properties": {"r": num("red 0–1"), "g": num("green 0–1"), "b": num("blue 0–1"), "a": num("alpha 0–1")}
                });
                let sphere = json!({
                    "title": "foxglove.SpherePrimitive", "type": "object",
                    "description": "A sphere or ellipsoid",
                    "properties": {
                        "pose": pose_schema("Centre and orientation"),
                        "size": vec3_schema("Diameter along each axis"),
                        "color": color
                    }
                });
                let entity = stamped(
                    "foxglove.SceneEntity",
                    "A visual element in a 3D scene",
                    obj(json!({
                        "id": {"type": "string"},
                        "lifetime": {
                            "type": "object", "title": "duration",
                            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}
                        },
                        "frame_locked": {"type": "boolean"},
                        "metadata": {"type": "array", "items": {
                            "title": "foxglove.KeyValuePair", "type": "object",
                            "properties": {"key": {"type": "string"}, "value": {"type": "string"}}
                        }},
                        "spheres": {"type": "array", "items": sphere}
                    })),
                );
                json!({
                    "title": "foxglove.SceneUpdate",
                    "description": "An update to the entities displayed in a 3D scene",
                    "type": "object",
                    "properties": {
                        "deletions": {"type": "array", "items": {
                            "title": "foxglove.SceneEntityDeletion", "type": "object",
                            "properties": {
                                "timestamp": time_schema("Entities earlier than this are deleted"),
                                "type": {"type": "integer", "description": "0: matching id, 1: all"},
                                "id": {"type": "string"}
                            }
                        }},
                        "entities": {"type": "array", "items": entity}
                    }
                })
            }
        }
    }
}

/// A Foxglove `time` of a nanosecond stamp (negative stamps clamp to 0).
pub fn time(ns: i64) -> Value {
    let ns = ns.max(0);
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn vec3(v: [f64; 3]) -> Value {
    json!({"x": v[0], "y": v[1], "z": v[2]})
}

/// A Foxglove pose: position, orientation quaternion (x, y, z, w).
pub fn pose(p: [f64; 3], q: [f64; 4]) -> Value {
    json!({"position": vec3(p), "orientation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}})
}

/// Rotation by `a` radians about z, as (x, y, z, w).
pub fn yaw_quaternion(a: f64) -> [f64; 4] {
    let (s, c) = (0.5 * a).sin_cos();
    [0.0, 0.0, s, c]
}

/// The camera pose as a Foxglove pose whose x axis looks forward (REP 103 body axes).
pub fn camera_pose(p: &CameraPose) -> Value {
    pose(
        p.position,
        super::ros::pose_quaternion(p, super::ros::OdomFrame::Body),
    )
}

/// Standard base64 (RFC 4648, with padding).
pub fn base64(b: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(b.len().div_ceil(3) * 4);
    for c in b.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        s.push(A[(n >> 18) as usize & 63] as char);
        s.push(A[(n >> 12) as usize & 63] as char);
        s.push(if c.len() > 1 {
            A[(n >> 6) as usize & 63] as char
        } else {
            '='
        });
        s.push(if c.len() > 2 {
            A[n as usize & 63] as char
        } else {
            '='
        });
    }
    s
}

/// A `foxglove.RawImage` of float32 values (`32FC1`).
pub fn raw_image_f32(ns: i64, frame_id: &str, width: usize, height: usize, data: &[f32]) -> Value {
    let mut bytes = Vec::with_capacity(data.len() * 4);
    for v in data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    json!({
        "timestamp": time(ns), "frame_id": frame_id, "width": width, "height": height,
        "encoding": "32FC1", "step": width * 4, "data": base64(&bytes)
    })
}

/// A sphere entity (an ellipsoid of diameters `size` along the axes of `q`).
#[allow(clippy::too_many_arguments)]
pub fn sphere_entity(
    ns: i64,
    frame_id: &str,
    id: &str,
    position: [f64; 3],
    q: [f64; 4],
    size: [f64; 3],
    rgba: [f64; 4],
    metadata: &[(&str, String)],
) -> Value {
    json!({
        "timestamp": time(ns), "frame_id": frame_id, "id": id,
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false,
        "metadata": metadata.iter().map(|(k, v)| json!({"key": k, "value": v})).collect::<Vec<_>>(),
        "spheres": [{
            "pose": pose(position, q), "size": vec3(size),
            "color": {"r": rgba[0], "g": rgba[1], "b": rgba[2], "a": rgba[3]}
        }]
    })
}

/// A `foxglove.SceneUpdate` that replaces everything on its topic with `entities`.
pub fn scene_update(ns: i64, entities: Vec<Value>) -> Value {
    json!({
        "deletions": [{"timestamp": time(ns), "type": 1, "id": ""}],
        "entities": entities
    })
}

/// The obstacle hypotheses of one frame as ellipsoids: centre, diameters 2 × the semi-axes
/// (width along the camera's horizontal right axis, depth along its horizontal forward
/// axis, height vertical), red for the nearest collision obstacle, orange for other
/// collision obstacles, blue otherwise.
pub fn obstacles_update(
    ns: i64,
    frame_id: &str,
    cam: &CameraPose,
    obs: &[ObstacleReport],
) -> Value {
    let q = yaw_quaternion(-cam.heading_deg.to_radians());
    let ents = obs
        .iter()
        .map(|o| {
            let rgba = if o.nearest {
                [1.0, 0.1, 0.1, 0.6]
            } else if o.collision {
                [1.0, 0.6, 0.1, 0.5]
            } else {
                [0.2, 0.5, 1.0, 0.4]
            };
            sphere_entity(
                ns,
                frame_id,
                &format!("obstacle/{}", o.id),
                o.position,
                q,
                [2.0 * o.axes[0], 2.0 * o.axes[2], 2.0 * o.axes[1]],
                rgba,
                &[
                    ("id", o.id.to_string()),
                    ("range_m", format!("{:.3}", o.range)),
                    ("confidence", format!("{:.3}", o.confidence)),
                    ("collision", o.collision.to_string()),
                    ("nearest", o.nearest.to_string()),
                    ("measured", o.measured.to_string()),
                ],
            )
        })
        .collect();
    scene_update(ns, ents)
}

/// Diameters and orientation angle of the 2σ ellipse of a 2×2 covariance.
pub fn ellipse_2sigma(c: [[f64; 2]; 2]) -> ([f64; 2], f64) {
    let (a, b, d) = (c[0][0], c[0][1], c[1][1]);
    let tr = 0.5 * (a + d);
    let disc = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    let (l1, l2) = ((tr + disc).max(0.0), (tr - disc).max(0.0));
    let ang = 0.5 * (2.0 * b).atan2(a - d);
    ([4.0 * l1.sqrt(), 4.0 * l2.sqrt()], ang)
}

/// Writes Foxglove JSON messages into an MCAP file.
pub struct FoxgloveWriter<W: Write + Seek> {
    w: ::mcap::Writer<W>,
    channels: BTreeMap<String, u16>,
    schemas: BTreeMap<Schema, u16>,
    counts: BTreeMap<String, u32>,
}

impl<W: Write + Seek> FoxgloveWriter<W> {
    /// Starts an MCAP file on `w` (the header is written at once).
    pub fn new(w: W) -> ::mcap::McapResult<Self> {
        let opts = ::mcap::WriteOptions::new()
            .library("vigil")
            .compression(None);
        Ok(Self {
            w: opts.create(w)?,
            channels: BTreeMap::new(),
            schemas: BTreeMap::new(),
            counts: BTreeMap::new(),
        })
    }

    /// Writes `msg` on `topic` (registered with `schema` on first use) at log time `ns`.
    pub fn write(
        &mut self,
        topic: &str,
        schema: Schema,
        ns: i64,
        msg: &Value,
    ) -> ::mcap::McapResult<()> {
        let sid = match self.schemas.get(&schema) {
            Some(&s) => s,
            None => {
                let text = serde_json::to_string_pretty(&schema.json_schema()).unwrap_or_default();
                let s = self
                    .w
                    .add_schema(schema.name(), "jsonschema", text.as_bytes())?;
                self.schemas.insert(schema, s);
                s
            }
        };
        let cid = match self.channels.get(topic) {
            Some(&c) => c,
            None => {
                let c = self.w.add_channel(sid, topic, "json", &BTreeMap::new())?;
                self.channels.insert(topic.to_string(), c);
                c
            }
        };
        let seq = self.counts.entry(topic.to_string()).or_insert(0);
        let t = ns.max(0) as u64;
        self.w.write_to_known_channel(
            &::mcap::records::MessageHeader {
                channel_id: cid,
                sequence: *seq,
                log_time: t,
                publish_time: t,
            },
            serde_json::to_string(msg).unwrap_or_default().as_bytes(),
        )?;
        *seq += 1;
        Ok(())
    }

    /// Messages written per topic.
    pub fn counts(&self) -> &BTreeMap<String, u32> {
        &self.counts
    }

    /// Writes the summary and the end of the file.
    pub fn finish(mut self) -> ::mcap::McapResult<BTreeMap<String, u32>> {
        self.w.finish()?;
        Ok(self.counts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (i, o) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(i.as_bytes()), o);
        }
    }

    #[test]
    fn ellipse_of_a_rotated_covariance() {
        // σ = 2 along 30°, σ = 1 across: 2σ diameters 8 and 4.
        let a = 30f64.to_radians();
        let (s, c) = a.sin_cos();
        let (l1, l2) = (4.0, 1.0);
        let cov = [
            [l1 * c * c + l2 * s * s, (l1 - l2) * s * c],
            [(l1 - l2) * s * c, l1 * s * s + l2 * c * c],
        ];
        let (d, ang) = ellipse_2sigma(cov);
        assert!(
            (d[0] - 8.0).abs() < 1e-12 && (d[1] - 4.0).abs() < 1e-12,
            "{d:?}"
        );
        assert!((ang - a).abs() < 1e-12, "{ang}");
    }

    #[test]
    fn schemas_are_json_objects_with_their_titles() {
        for s in [
            Schema::RawImage,
            Schema::SceneUpdate,
            Schema::PoseInFrame,
            Schema::PosesInFrame,
        ] {
            let j = s.json_schema();
            assert_eq!(j["title"], s.name());
            assert_eq!(j["type"], "object");
        }
        assert!(
            Schema::SceneUpdate.json_schema()["properties"]["entities"]["items"]["properties"]
                ["spheres"]
                .is_object()
        );
        assert_eq!(time(1_500_000_000), json!({"sec": 1, "nsec": 500_000_000}));
    }
}
