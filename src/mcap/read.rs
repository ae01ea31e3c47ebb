//! Reading an MCAP file: its topics, and the messages of the topics asked for, with errors
//! that name the file, the topic, the message and the field.

use super::ros::Kind;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Errors reading a robot log. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum McapError {
    /// The file could not be read.
    #[error("{path}: cannot read: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// The file itself: not MCAP, truncated, damaged, a chunk compression this build cannot
    /// read.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// A topic: missing, of the wrong type or encoding, without messages.
    #[error("{path}: topic {topic}: {reason}")]
    Topic {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// What was wrong.
        reason: String,
    },
    /// One message: the topic, its index on the topic (from 0), its log time, the field.
    #[error("{path}: topic {topic}, message {index} (log time {log_time} ns): {reason}")]
    Message {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Index of the message on its topic (from 0).
        index: usize,
        /// Its log time (ns since the epoch).
        log_time: u64,
        /// What was wrong.
        reason: String,
    },
    /// Something given with the log (a flag, a sidecar) that does not fit it.
    #[error("{path}: {what}: {reason}")]
    Input {
        /// The file.
        path: PathBuf,
        /// The flag or file.
        what: String,
        /// What was wrong.
        reason: String,
    },
}

/// One channel of the file, with its message count and log-time span.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TopicInfo {
    /// Topic name.
    pub topic: String,
    /// MCAP channel id.
    pub channel_id: u16,
    /// Schema name (`sensor_msgs/msg/Image`), empty without a schema.
    pub schema: String,
    /// Schema encoding (`ros2msg`, …).
    pub schema_encoding: String,
    /// Message encoding (`cdr`, …).
    pub message_encoding: String,
    /// Messages on the channel.
    pub messages: usize,
    /// Log time of the first message (ns since the epoch).
    pub first_log_time: Option<u64>,
    /// Log time of the last message (ns since the epoch).
    pub last_log_time: Option<u64>,
}

impl TopicInfo {
    /// The message type vigil can decode from it, if any (CDR encoding required).
    pub fn kind(&self) -> Option<Kind> {
        Kind::of_schema(&self.schema).filter(|_| self.message_encoding == "cdr")
    }
}

/// An MCAP file read into memory.
pub struct McapFile {
    /// The file read.
    pub path: PathBuf,
    bytes: Vec<u8>,
}

/// One message handed to [`McapFile::for_each`].
pub(crate) struct Msg<'m> {
    /// Which of the requested topics (index into the list given).
    pub topic: usize,
    /// Index of the message on its topic, from 0.
    pub index: usize,
    /// MCAP log time (ns since the epoch).
    pub log_time: u64,
    /// The serialised message.
    pub data: &'m [u8],
}

impl McapFile {
    /// Reads `path`; an empty file or one without the MCAP magic is an error.
    pub fn open(path: &Path) -> Result<Self, McapError> {
        let bytes = std::fs::read(path).map_err(|e| McapError::Io {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        if bytes.len() < ::mcap::MAGIC.len() || bytes[..::mcap::MAGIC.len()] != ::mcap::MAGIC[..] {
            return Err(McapError::File {
                path: path.to_path_buf(),
                reason: format!(
                    "not an MCAP file (it does not start with the MCAP magic; {} bytes)",
                    bytes.len()
                ),
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            bytes,
        })
    }

    fn stream_error(&self, e: ::mcap::McapError, after: usize) -> McapError {
        let reason = match &e {
            ::mcap::McapError::UnsupportedCompression(c) => format!(
                "a chunk is compressed with '{c}', which this build of vigil cannot read \
                 (it reads uncompressed, zstd and lz4 chunks)"
            ),
            _ => format!(
                "not a complete MCAP file (truncated or damaged) after {after} messages: {e}"
            ),
        };
        McapError::File {
            path: self.path.clone(),
            reason,
        }
    }

    /// Every channel with its message count, in channel-id order. Reads the whole file, so a
    /// truncated or damaged file is reported here.
    pub fn topics(&self) -> Result<Vec<TopicInfo>, McapError> {
        let stream =
            ::mcap::MessageStream::new(&self.bytes).map_err(|e| self.stream_error(e, 0))?;
        let mut by_id: BTreeMap<u16, TopicInfo> = BTreeMap::new();
        for (n, m) in stream.enumerate() {
            let m = m.map_err(|e| self.stream_error(e, n))?;
            let c = &m.channel;
            let t = by_id.entry(c.id).or_insert_with(|| TopicInfo {
                topic: c.topic.clone(),
                channel_id: c.id,
                schema: c.schema.as_ref().map_or(String::new(), |s| s.name.clone()),
                schema_encoding: c
                    .schema
                    .as_ref()
                    .map_or(String::new(), |s| s.encoding.clone()),
                message_encoding: c.message_encoding.clone(),
                messages: 0,
                first_log_time: None,
                last_log_time: None,
            });
            t.messages += 1;
            t.first_log_time = Some(t.first_log_time.map_or(m.log_time, |v| v.min(m.log_time)));
            t.last_log_time = Some(t.last_log_time.map_or(m.log_time, |v| v.max(m.log_time)));
        }
        // Channels without messages are listed from the summary when there is one.
        if let Ok(Some(s)) = ::mcap::Summary::read(&self.bytes) {
            for (id, c) in &s.channels {
                by_id.entry(*id).or_insert_with(|| TopicInfo {
                    topic: c.topic.clone(),
                    channel_id: *id,
                    schema: c.schema.as_ref().map_or(String::new(), |s| s.name.clone()),
                    schema_encoding: c
                        .schema
                        .as_ref()
                        .map_or(String::new(), |s| s.encoding.clone()),
                    message_encoding: c.message_encoding.clone(),
                    messages: 0,
                    first_log_time: None,
                    last_log_time: None,
                });
            }
        }
        Ok(by_id.into_values().collect())
    }

    /// Checks that `topic` exists, carries CDR and one of `kinds`, and has messages; returns
    /// the kind. `flag` names the option that asked for it.
    pub fn require(
        &self,
        topics: &[TopicInfo],
        topic: &str,
        flag: &str,
        kinds: &[Kind],
    ) -> Result<Kind, McapError> {
        let terr = |reason: String| McapError::Topic {
            path: self.path.clone(),
            topic: topic.to_string(),
            reason,
        };
        let want = kinds
            .iter()
            .map(|k| k.schema())
            .collect::<Vec<_>>()
            .join(" or ");
        let found: Vec<&TopicInfo> = topics.iter().filter(|t| t.topic == topic).collect();
        let Some(t) = found.first() else {
            let list = topics
                .iter()
                .map(|t| format!("{} ({}, {} messages)", t.topic, t.schema, t.messages))
                .collect::<Vec<_>>()
                .join(", ");
            return Err(terr(format!(
                "not in the file ({flag}); its topics: {}",
                if list.is_empty() { "none".into() } else { list }
            )));
        };
        if found.len() > 1 {
            return Err(terr(format!(
                "{} channels publish it; vigil reads topics with one channel",
                found.len()
            )));
        }
        if t.message_encoding != "cdr" {
            return Err(terr(format!(
                "message encoding '{}' is not supported ({flag}): vigil decodes ROS 2 messages in 'cdr'",
                t.message_encoding
            )));
        }
        let Some(k) = Kind::of_schema(&t.schema).filter(|k| kinds.contains(k)) else {
            return Err(terr(format!(
                "carries '{}', not {want} ({flag})",
                if t.schema.is_empty() {
                    "no schema"
                } else {
                    &t.schema
                }
            )));
        };
        if t.messages == 0 {
            return Err(terr(format!("has no messages ({flag})")));
        }
        Ok(k)
    }

    /// Calls `f` for every message of `topics` in file order (log order for a file written
    /// in order). An error from `f` stops the pass.
    pub(crate) fn for_each(
        &self,
        topics: &[&str],
        mut f: impl FnMut(&Msg) -> Result<(), McapError>,
    ) -> Result<(), McapError> {
        let stream =
            ::mcap::MessageStream::new(&self.bytes).map_err(|e| self.stream_error(e, 0))?;
        let mut counts = vec![0usize; topics.len()];
        for (n, m) in stream.enumerate() {
            let m = m.map_err(|e| self.stream_error(e, n))?;
            if let Some(ti) = topics.iter().position(|t| *t == m.channel.topic) {
                let msg = Msg {
                    topic: ti,
                    index: counts[ti],
                    log_time: m.log_time,
                    data: &m.data,
                };
                counts[ti] += 1;
                f(&msg)?;
            }
        }
        Ok(())
    }

    /// An error about message `m` of `topic`.
    pub(crate) fn msg_error(
        &self,
        topic: &str,
        m: &Msg,
        reason: impl std::fmt::Display,
    ) -> McapError {
        McapError::Message {
            path: self.path.clone(),
            topic: topic.to_string(),
            index: m.index,
            log_time: m.log_time,
            reason: reason.to_string(),
        }
    }
}

/// Which timestamp orders and pairs messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum StampSource {
    /// `header.stamp` of the message (acquisition time).
    #[default]
    Header,
    /// The MCAP log time (when the recorder received it).
    Log,
}

impl StampSource {
    /// Parses "header" or "log".
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "header" => Ok(Self::Header),
            "log" => Ok(Self::Log),
            _ => Err(format!("'{s}': expected header or log")),
        }
    }

    /// The stamp (ns) this source picks from a message's header stamp and log time.
    pub fn pick(self, header_ns: i64, log_time: u64) -> i64 {
        match self {
            Self::Header => header_ns,
            Self::Log => log_time.min(i64::MAX as u64) as i64,
        }
    }
}

/// Parses a duration: `5ms`, `0.005s`, `5000us`, `5000000ns` or a bare number of seconds;
/// returns nanoseconds (≥ 0).
pub fn parse_duration_ns(s: &str) -> Result<i64, String> {
    let t = s.trim();
    let (num, scale) = [("ms", 1e6), ("us", 1e3), ("ns", 1.0), ("s", 1e9)]
        .iter()
        .find_map(|(suf, k)| t.strip_suffix(suf).map(|n| (n, *k)))
        .unwrap_or((t, 1e9));
    let v: f64 = num
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a duration like 5ms, 0.005s or 0.005"))?;
    let ns = v * scale;
    if !(0.0..1e18).contains(&ns) {
        return Err(format!("'{s}' must be a duration ≥ 0"));
    }
    Ok(ns.round() as i64)
}

/// Seconds between two nanosecond stamps, `(a − b) / 10⁹` correctly rounded from the
/// integer difference (so `200000000` ns gives exactly `0.2`).
pub fn seconds(a: i64, b: i64) -> f64 {
    (a as i128 - b as i128) as f64 / 1e9
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations() {
        assert_eq!(parse_duration_ns("5ms").unwrap(), 5_000_000);
        assert_eq!(parse_duration_ns("0.005s").unwrap(), 5_000_000);
        assert_eq!(parse_duration_ns("0.005").unwrap(), 5_000_000);
        assert_eq!(parse_duration_ns("250us").unwrap(), 250_000);
        assert_eq!(parse_duration_ns("7ns").unwrap(), 7);
        assert!(parse_duration_ns("-1ms").is_err());
        assert!(parse_duration_ns("fast").unwrap_err().contains("fast"));
        assert_eq!(
            seconds(1_700_000_000_200_000_000, 1_700_000_000_000_000_000),
            0.2
        );
    }
}
