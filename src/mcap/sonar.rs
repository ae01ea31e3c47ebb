//! A sonar log as a CML [`SonarSequence`]: one image topic, each message a frame at its stamp,
//! with the sidecar-equivalent (sensor, geometry, sweep) given once for the topic, from a
//! sidecar file or the `[sidecar]` table of a settings file. The result is the same
//! in-memory sequence the folder form opens, so `vigil cml run --mcap` runs the one
//! pipeline.

use super::read::{seconds, McapError, McapFile, StampSource};
use super::ros::Kind;
use crate::image::Gray8;
use crate::params::cml::CmlConfig;
use crate::sonar::sim::SequenceSettings;
use crate::sonar::{FrameMeta, SonarSequence, SonarTruth};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// What to read from the log.
#[derive(Clone, Debug)]
pub struct SonarSource {
    /// The MCAP file.
    pub mcap: PathBuf,
    /// The sonar image topic (`sensor_msgs/msg/Image` or `CompressedImage`).
    pub topic: String,
    /// A frame sidecar (`*.toml`, as in a sequence folder): its `time` and `image` keys
    /// are ignored (the time is the message stamp).
    pub sidecar: Option<PathBuf>,
    /// Sequence settings (a `sequence.toml`), optionally with a `[sidecar]` table.
    pub settings: Option<PathBuf>,
    /// Ground truth (`truth.json`).
    pub truth: Option<PathBuf>,
    /// Which timestamp gives the frame time.
    pub stamps: StampSource,
    /// Frame times in seconds since the epoch (default: since the first frame).
    pub absolute_time: bool,
}

impl SonarSource {
    /// Reads `topic` of `mcap` with header stamps and no sidecar, settings or truth.
    pub fn new(mcap: &Path, topic: &str) -> Self {
        Self {
            mcap: mcap.to_path_buf(),
            topic: topic.into(),
            sidecar: None,
            settings: None,
            truth: None,
            stamps: StampSource::Header,
            absolute_time: false,
        }
    }
}

/// A sonar log opened as a sequence, with the settings that came with it.
#[derive(Clone, Debug)]
pub struct SonarLog {
    /// The frames, with their images held in memory.
    pub sequence: SonarSequence,
    /// The sequence settings and `[tracker]` / `[sensor]` / `[health]` tables of
    /// `--settings`, and that file.
    pub settings: Option<SequenceSettings>,
    /// The `[tracker]`, `[sensor]` and `[health]` tables of `--settings` (empty without).
    pub config: CmlConfig,
    /// The settings file, if one was given.
    pub settings_path: Option<PathBuf>,
    /// Stamp of each frame (ns) and the image's `header.frame_id`.
    pub stamps_ns: Vec<i64>,
    /// The images' `header.frame_id`.
    pub frame_id: String,
    /// Images whose pixels could not be decoded (the frame is skipped by the run).
    pub undecodable_images: usize,
    /// Where the sidecar-equivalent came from.
    pub sidecar_from: PathBuf,
}

fn read_text(p: &Path, mcap: &Path, what: &str) -> Result<String, McapError> {
    std::fs::read_to_string(p).map_err(|e| McapError::Input {
        path: mcap.to_path_buf(),
        what: what.into(),
        reason: format!("{}: cannot read: {e}", p.display()),
    })
}

/// Parses a sidecar-equivalent table (the time set to 0, `image` dropped) with the folder
/// form's validation ([`FrameMeta::parse`]); errors name `path` and the key.
fn sidecar_meta(mut t: toml::Table, path: &Path) -> Result<FrameMeta, McapError> {
    t.insert("time".into(), toml::Value::Float(0.0));
    t.remove("image");
    let text = toml::to_string(&t).unwrap_or_default();
    FrameMeta::parse(&text, path).map_err(|e| McapError::Input {
        path: path.to_path_buf(),
        what: "sidecar".into(),
        reason: e.to_string(),
    })
}

/// Reads `--settings`: the sequence settings, the config tables and the `[sidecar]` table.
#[allow(clippy::type_complexity)]
fn read_settings(
    p: &Path,
    mcap: &Path,
) -> Result<(SequenceSettings, CmlConfig, Option<toml::Table>), McapError> {
    let text = read_text(p, mcap, "--settings")?;
    let bad = |e: String| McapError::Input {
        path: p.to_path_buf(),
        what: "--settings".into(),
        reason: e.trim().replace('\n', " "),
    };
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let sidecar = match table.remove("sidecar") {
        None => None,
        Some(toml::Value::Table(t)) => Some(t),
        Some(v) => return Err(bad(format!("[sidecar] must be a table, found {v}"))),
    };
    let (settings, config) =
        crate::params::cml::split_sequence_table(table).map_err(|e| bad(e.to_string()))?;
    Ok((settings, config, sidecar))
}

/// Reads the log into a CML sequence.
pub fn open(src: &SonarSource) -> Result<SonarLog, McapError> {
    let f = McapFile::open(&src.mcap)?;
    let topics = f.topics()?;
    let kind = f.require(
        &topics,
        &src.topic,
        "--sonar-topic",
        &[Kind::Image, Kind::CompressedImage],
    )?;
    let input = |what: &str, reason: String| McapError::Input {
        path: f.path.clone(),
        what: what.into(),
        reason,
    };
    let (settings, config, table) = match &src.settings {
        Some(p) => {
            let (s, c, t) = read_settings(p, &f.path)?;
            (Some(s), c, t)
        }
        None => (None, CmlConfig::default(), None),
    };
    let (meta, sidecar_from) = match (&src.sidecar, table) {
        (Some(_), Some(_)) => {
            return Err(input(
                "--sonar-sidecar",
                "the settings file has a [sidecar] table too: give the sidecar once".into(),
            ))
        }
        (Some(p), None) => {
            let text = read_text(p, &f.path, "--sonar-sidecar")?;
            let t: toml::Table = toml::from_str(&text).map_err(|e| McapError::Input {
                path: p.clone(),
                what: "sidecar".into(),
                reason: crate::error::toml_error(&text, &e),
            })?;
            (sidecar_meta(t, p)?, p.clone())
        }
        (None, Some(t)) => {
            let p = src.settings.clone().unwrap_or_default();
            (sidecar_meta(t, &p)?, p)
        }
        (None, None) => {
            return Err(input(
                "sidecar",
                "a sonar image needs its sidecar (sensor, geometry): give --sonar-sidecar FILE or a [sidecar] table in --settings FILE".into(),
            ))
        }
    };
    let topic = src.topic.as_str();
    // (stamp, index on the topic, log time, frame id, image)
    type SonarMsg = (i64, usize, u64, String, Result<Gray8, String>);
    let mut msgs: Vec<SonarMsg> = Vec::new();
    f.for_each(&[topic], |m| {
        let (stamp, frame_id, img) = super::vista::decode_image(&f, topic, kind, m, src.stamps)?;
        msgs.push((stamp, m.index, m.log_time, frame_id, img));
        Ok(())
    })?;
    msgs.sort_by_key(|m| (m.0, m.1));
    for w in msgs.windows(2) {
        if w[0].0 == w[1].0 {
            return Err(McapError::Message {
                path: f.path.clone(),
                topic: topic.into(),
                index: w[1].1,
                log_time: w[1].2,
                reason: format!(
                    "stamp {} ns repeats the stamp of message {}: frames must have distinct times",
                    w[1].0, w[0].1
                ),
            });
        }
    }
    let t0 = msgs.first().map_or(0, |m| m.0);
    let frame_id = msgs.first().map_or(String::new(), |m| m.3.clone());
    let mut frames = Vec::with_capacity(msgs.len());
    let mut memory = Vec::with_capacity(msgs.len());
    let mut stamps_ns = Vec::with_capacity(msgs.len());
    let mut undecodable = 0;
    for (stamp, index, _, _, img) in msgs {
        let mut m = meta.clone();
        m.time = if src.absolute_time {
            stamp as f64 / 1e9
        } else {
            seconds(stamp, t0)
        };
        frames.push((
            PathBuf::from(format!("{}#{topic}[{index}]", f.path.display())),
            m,
        ));
        undecodable += img.is_err() as usize;
        memory.push(img);
        stamps_ns.push(stamp);
    }
    let truth = match &src.truth {
        Some(p) => Some(SonarTruth::load(p).map_err(|e| input("--truth", e.to_string()))?),
        None => None,
    };
    Ok(SonarLog {
        sequence: SonarSequence {
            dir: f.path.clone(),
            frames,
            truth,
            unreadable: Vec::new(),
            memory: Some(Arc::new(memory)),
        },
        settings,
        config,
        settings_path: src.settings.clone(),
        stamps_ns,
        frame_id,
        undecodable_images: undecodable,
        sidecar_from,
    })
}
