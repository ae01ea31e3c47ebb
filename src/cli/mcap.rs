//! `vigil mcap info`, and the `--mcap` flags of `vigil vista run` / `vigil cml run`: a robot
//! log opened as the same in-memory sequence the folder form feeds the pipeline, and the
//! results written back as Foxglove MCAP (`--mcap-out`). The work is in `vigil::mcap`.

use super::Summary;
use std::path::{Path, PathBuf};
use vigil::mcap::foxglove::{self, FoxgloveWriter, Schema};
use vigil::mcap::read::parse_duration_ns;
use vigil::mcap::ros::{CalibSource, OdomFrame};
use vigil::mcap::{sonar, vista, McapFile, StampSource};
use vigil::output::AtomicFile;

#[derive(clap::Subcommand, Debug)]
pub enum McapCmd {
    /// List the topics of an MCAP file: message types, encodings, counts, and which ones
    /// vigil can read.
    Info(InfoArgs),
}

#[derive(clap::Args, Debug)]
pub struct InfoArgs {
    /// The MCAP file.
    pub file: PathBuf,
    /// Write the listing as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn run(cmd: McapCmd) -> anyhow::Result<()> {
    match cmd {
        McapCmd::Info(a) => info(a),
    }
}

fn info(a: InfoArgs) -> anyhow::Result<()> {
    let f = McapFile::open(&a.file)?;
    let topics = f.topics()?;
    let w = topics
        .iter()
        .map(|t| t.topic.len())
        .max()
        .unwrap_or(5)
        .max(5);
    let ws = topics
        .iter()
        .map(|t| t.schema.len())
        .max()
        .unwrap_or(4)
        .max(4);
    super::say(format!(
        "{:<w$}  {:<ws$}  {:<8}  {:>8}  vigil",
        "topic", "type", "encoding", "messages"
    ));
    for t in &topics {
        let usable = match t.kind() {
            Some(k) => k.usage().to_string(),
            None if vigil::mcap::ros::Kind::of_schema(&t.schema).is_some() => {
                format!("not read (encoding {} is not cdr)", t.message_encoding)
            }
            None => "-".to_string(),
        };
        super::say(format!(
            "{:<w$}  {:<ws$}  {:<8}  {:>8}  {usable}",
            t.topic, t.schema, t.message_encoding, t.messages
        ));
    }
    let usable = topics.iter().filter(|t| t.kind().is_some()).count();
    Summary::new("mcap info")
        .field("file", a.file.display().to_string())
        .field("topics", topics.len())
        .field("usable_topics", usable)
        .field("messages", topics.iter().map(|t| t.messages).sum::<usize>())
        .field("listing", &topics)
        .emit(a.json.as_deref())
}

fn parse_tolerance(s: &str) -> Result<i64, String> {
    parse_duration_ns(s)
}

/// The `--mcap` flags of `vigil vista run`.
#[derive(clap::Args, Debug, Clone)]
pub struct VistaMcapArgs {
    /// Read the stereo sequence from this MCAP file (ROS 2 bag) instead of a folder.
    #[arg(long, conflicts_with = "sequence", requires_all = ["left_topic", "right_topic"])]
    pub mcap: Option<PathBuf>,
    /// Left / right image topics (sensor_msgs/msg/Image or CompressedImage).
    #[arg(long, requires = "mcap")]
    pub left_topic: Option<String>,
    #[arg(long, requires = "mcap")]
    pub right_topic: Option<String>,
    /// Odometry topic (nav_msgs/msg/Odometry) with the left camera's pose.
    #[arg(long, requires = "mcap")]
    pub odom_topic: Option<String>,
    /// How the odometry orientation sits on the camera: body (x forward, y left, z up) or
    /// optical (x right, y down, z forward).
    #[arg(long, default_value = "body", value_parser = OdomFrame::parse, requires = "mcap")]
    pub odom_frame: OdomFrame,
    /// Poses file (poses.csv, one row per stereo pair in stamp order) instead of --odom-topic.
    #[arg(long, requires = "mcap")]
    pub poses: Option<PathBuf>,
    /// Camera info topics (sensor_msgs/msg/CameraInfo); default the camera_info topic beside
    /// each image topic. Or give --calib FILE.
    #[arg(long, requires = "mcap")]
    pub left_info_topic: Option<String>,
    #[arg(long, requires = "mcap")]
    pub right_info_topic: Option<String>,
    /// Calibration from the camera infos: auto (P when both are rectified, else K, D, R, P),
    /// rectified (the images are rectified: P only) or raw (K, D, R, P; vigil rectifies).
    #[arg(long, default_value = "auto", value_parser = parse_calib_source, requires = "mcap")]
    pub calib_from: CalibSource,
    /// Largest left/right stamp difference of a stereo pair (and largest distance of a
    /// frame outside the odometry's span): 5ms, 0.005s or 0.005 (seconds).
    #[arg(long, default_value = "5ms", value_parser = parse_tolerance, requires = "mcap")]
    pub stamp_tolerance: i64,
    /// Stamps that order and pair the messages: header (header.stamp) or log (MCAP log time).
    #[arg(long, default_value = "header", value_parser = StampSource::parse, requires = "mcap")]
    pub stamps: StampSource,
    /// Frame times in seconds since the epoch (default: since the first frame).
    #[arg(long, requires = "mcap")]
    pub absolute_time: bool,
    /// Write the results as MCAP with Foxglove schemas (disparity, obstacles, camera poses).
    #[arg(long)]
    pub mcap_out: Option<PathBuf>,
}

fn parse_calib_source(s: &str) -> Result<CalibSource, String> {
    match s {
        "auto" => Ok(CalibSource::Auto),
        "rectified" => Ok(CalibSource::Rectified),
        "raw" => Ok(CalibSource::Raw),
        _ => Err(format!("'{s}': expected auto, rectified or raw")),
    }
}

impl VistaMcapArgs {
    /// The log source, when `--mcap` is given.
    pub fn source(
        &self,
        calib: Option<PathBuf>,
        truth: Option<PathBuf>,
    ) -> Option<vista::VistaSource> {
        let m = self.mcap.as_ref()?;
        let mut s = vista::VistaSource::new(
            m,
            self.left_topic.as_deref().unwrap_or(""),
            self.right_topic.as_deref().unwrap_or(""),
        );
        s.odom_topic = self.odom_topic.clone();
        s.poses = self.poses.clone();
        s.left_info_topic = self.left_info_topic.clone();
        s.right_info_topic = self.right_info_topic.clone();
        s.calib = calib;
        s.calib_source = self.calib_from;
        s.truth = truth;
        s.tolerance_ns = self.stamp_tolerance;
        s.odom_frame = self.odom_frame;
        s.stamps = self.stamps;
        s.absolute_time = self.absolute_time;
        Some(s)
    }
}

/// Adds the pairing report of a log to a run summary.
pub fn vista_summary(s: &mut Summary, log: &vista::VistaLog) {
    let r = &log.report;
    s.push("mcap", log.sequence.dir.display().to_string());
    s.push("left_messages", r.left_messages);
    s.push("right_messages", r.right_messages);
    s.push("unmatched_left", r.unmatched_left.len());
    s.push("unmatched_right", r.unmatched_right.len());
    s.push("no_pose", r.no_pose.len());
    s.push("max_pair_dt_ms", r.max_pair_dt_ns as f64 / 1e6);
    s.push("odometry_messages", r.odometry_messages);
    s.push("interpolated_poses", r.interpolated_poses);
    s.push("undecodable_images", r.undecodable_images);
    s.push("calib_from", r.calib_from.clone());
    if !r.unmatched_left.is_empty() || !r.unmatched_right.is_empty() || !r.no_pose.is_empty() {
        s.push("unmatched_left_stamps_ns", &r.unmatched_left);
        s.push("unmatched_right_stamps_ns", &r.unmatched_right);
        s.push("no_pose_stamps_ns", &r.no_pose);
    }
}

/// Says on stderr what the pairing dropped.
pub fn vista_warn(log: &vista::VistaLog, tol_ns: i64) {
    let r = &log.report;
    for (what, v) in [
        ("left image(s) without a right image", &r.unmatched_left),
        ("right image(s) without a left image", &r.unmatched_right),
        ("stereo pair(s) without a pose", &r.no_pose),
    ] {
        if !v.is_empty() {
            eprintln!(
                "vigil: {} {what} within {} ms, not used (stamps in the summary; first {} ns)",
                v.len(),
                tol_ns as f64 / 1e6,
                v[0]
            );
        }
    }
}

/// A Foxglove MCAP being written atomically (renamed into place by [`FoxOut::commit`]).
pub struct FoxOut {
    file: AtomicFile,
}

impl FoxOut {
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        Ok(Self {
            file: AtomicFile::create(path)?,
        })
    }

    /// The writer, borrowing the file until it is finished.
    pub fn writer(
        &mut self,
    ) -> anyhow::Result<FoxgloveWriter<&mut std::io::BufWriter<std::fs::File>>> {
        let p = self.file.path().to_path_buf();
        FoxgloveWriter::new(self.file.writer())
            .map_err(|e| anyhow::anyhow!("{}: cannot write MCAP: {e}", p.display()))
    }

    pub fn commit(self) -> anyhow::Result<()> {
        Ok(self.file.commit()?)
    }
}

/// Writes one VISTA frame: disparity, obstacles, camera pose.
pub fn vista_frame<W: std::io::Write + std::io::Seek>(
    w: &mut FoxgloveWriter<W>,
    log: &vista::VistaLog,
    k: usize,
    fo: &vigil::pipeline::vista::FrameOutput,
) -> ::mcap::McapResult<()> {
    let ns = log.stamps_ns[k];
    let pose = &log.sequence.poses[k].1;
    let d = &fo.disparity;
    w.write(
        "/vigil/vista/disparity",
        Schema::RawImage,
        ns,
        &foxglove::raw_image_f32(ns, &log.camera_frame, d.width, d.height, &d.data),
    )?;
    w.write(
        "/vigil/vista/obstacles",
        Schema::SceneUpdate,
        ns,
        &foxglove::obstacles_update(ns, &log.world_frame, pose, &fo.obstacles),
    )?;
    w.write(
        "/vigil/vista/camera",
        Schema::PoseInFrame,
        ns,
        &serde_json::json!({
            "timestamp": foxglove::time(ns),
            "frame_id": log.world_frame,
            "pose": foxglove::camera_pose(pose),
        }),
    )
}

/// Writes the trajectory of all camera poses (once, at the last frame).
pub fn vista_trajectory<W: std::io::Write + std::io::Seek>(
    w: &mut FoxgloveWriter<W>,
    log: &vista::VistaLog,
    n: usize,
) -> ::mcap::McapResult<()> {
    let Some(&last) = log.stamps_ns.get(n.saturating_sub(1)) else {
        return Ok(());
    };
    let poses: Vec<serde_json::Value> = log.sequence.poses[..n]
        .iter()
        .map(|(_, p)| foxglove::camera_pose(p))
        .collect();
    w.write(
        "/vigil/vista/trajectory",
        Schema::PosesInFrame,
        last,
        &serde_json::json!({
            "timestamp": foxglove::time(last), "frame_id": log.world_frame, "poses": poses
        }),
    )
}

/// The `--mcap` flags of `vigil cml run`.
#[derive(clap::Args, Debug, Clone)]
pub struct CmlMcapArgs {
    /// Read the sonar frames from this MCAP file (ROS 2 bag) instead of a folder.
    #[arg(long, conflicts_with_all = ["sequence", "observations"], requires = "sonar_topic")]
    pub mcap: Option<PathBuf>,
    /// Sonar image topic (sensor_msgs/msg/Image or CompressedImage), one frame per message.
    #[arg(long, requires = "mcap")]
    pub sonar_topic: Option<String>,
    /// The frames' sidecar (a frame *.toml as in a sequence folder: sensor, geometry,
    /// scan_duration, sweep; its time and image are ignored). Or a [sidecar] table in
    /// --settings.
    #[arg(long, requires = "mcap")]
    pub sonar_sidecar: Option<PathBuf>,
    /// Sequence settings (a sequence.toml: levels, noise, [tracker]/[sensor]/[health], and
    /// optionally [sidecar]).
    #[arg(long, requires = "mcap")]
    pub settings: Option<PathBuf>,
    /// Stamps that order the frames: header (header.stamp) or log (MCAP log time).
    #[arg(long, default_value = "header", value_parser = StampSource::parse, requires = "mcap")]
    pub stamps: StampSource,
    /// Frame times in seconds since the epoch (default: since the first frame).
    #[arg(long, requires = "mcap")]
    pub absolute_time: bool,
    /// Write the results as MCAP with Foxglove schemas (map, trajectory, vehicle poses).
    #[arg(long, requires = "mcap")]
    pub mcap_out: Option<PathBuf>,
}

impl CmlMcapArgs {
    pub fn source(&self, truth: Option<PathBuf>) -> Option<sonar::SonarSource> {
        let m = self.mcap.as_ref()?;
        let mut s = sonar::SonarSource::new(m, self.sonar_topic.as_deref().unwrap_or(""));
        s.sidecar = self.sonar_sidecar.clone();
        s.settings = self.settings.clone();
        s.truth = truth;
        s.stamps = self.stamps;
        s.absolute_time = self.absolute_time;
        Some(s)
    }
}

/// Writes the CML results: the vehicle pose per frame, the trajectory and the final map.
pub fn write_cml(
    path: &Path,
    log: &sonar::SonarLog,
    r: &vigil::params::cml_result::CmlResult,
) -> anyhow::Result<std::collections::BTreeMap<String, u32>> {
    let mut out = FoxOut::create(path)?;
    let counts = {
        let mut w = out.writer()?;
        let err =
            |e: ::mcap::McapError| anyhow::anyhow!("{}: cannot write MCAP: {e}", path.display());
        let frame = if log.frame_id.is_empty() {
            "world".to_string()
        } else {
            format!("{}_world", log.frame_id)
        };
        let stamp = |i: usize| log.stamps_ns.get(i).copied().unwrap_or(0);
        let mut poses = Vec::new();
        for fr in &r.frames {
            let ns = stamp(fr.index);
            let p = foxglove::pose(
                [fr.state[0], fr.state[1], 0.0],
                foxglove::yaw_quaternion(fr.state[2]),
            );
            w.write(
                "/vigil/cml/pose",
                Schema::PoseInFrame,
                ns,
                &serde_json::json!({"timestamp": foxglove::time(ns), "frame_id": frame, "pose": p}),
            )
            .map_err(err)?;
            poses.push(p);
        }
        let last = r.frames.last().map_or(0, |f| stamp(f.index));
        w.write(
            "/vigil/cml/trajectory",
            Schema::PosesInFrame,
            last,
            &serde_json::json!({"timestamp": foxglove::time(last), "frame_id": frame, "poses": poses}),
        )
        .map_err(err)?;
        let ents = r
            .map
            .targets()
            .map(|e| {
                let (d, ang) = foxglove::ellipse_2sigma([
                    [e.P[(0, 0)], e.P[(0, 1)]],
                    [e.P[(1, 0)], e.P[(1, 1)]],
                ]);
                foxglove::sphere_entity(
                    last,
                    &frame,
                    &format!("target/{}", e.id),
                    [e.x[0], e.x[1], 0.0],
                    foxglove::yaw_quaternion(ang),
                    [d[0].max(0.02), d[1].max(0.02), 0.02],
                    [0.1, 0.8, 0.2, 0.6],
                    &[
                        ("id", e.id.to_string()),
                        ("size_m2", format!("{:.4}", e.x[2])),
                        ("phi1", format!("{:.4}", e.x[3])),
                    ],
                )
            })
            .collect();
        w.write(
            "/vigil/cml/map",
            Schema::SceneUpdate,
            last,
            &foxglove::scene_update(last, ents),
        )
        .map_err(err)?;
        w.finish().map_err(err)?
    };
    out.commit()?;
    Ok(counts)
}
